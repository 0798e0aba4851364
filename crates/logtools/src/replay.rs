//! `quadd replay LOG.mcap`: feeds the recorded inputs back through the controller and checks
//! that the recorded commands come out bit for bit.
//!
//! **What the inputs are.** In the paper profile the controller is state feedback: at each tick
//! the supervisor and the law see the tick time and `/estimate/state` (equal to the truth, as in
//! the paper). Replay rebuilds the controller from the configuration stored in the log's `quadd`
//! metadata and runs it on the one stepper in a world that plays the recorded estimates back
//! ([`quadd_flight::paper::StateFeedback::tick`] on each, in order — the supervisor keeps its
//! state from tick to tick, as in the run), and compares mode, u, M and Ω with the recorded
//! `/control/command`. JSON numbers round-trip f64 exactly, so any difference is a real one: an
//! altered input, a different configuration or a change in the controller code.
//!
//! **Vision scenarios** (`hover`, `landing`). The onboard stack (detector → estimator →
//! mission → two-mode controller → allocation, `quadd_flight::FlightStack`) is rebuilt
//! from the stored configuration exactly as the run built it ([`quadd_config::vision::vision_options`])
//! and armed at t = 0. Its inputs are in the log: `/imu` every tick, `/baro` per barometer
//! sample and `/vision/detection` per processed camera frame — the detector's raw ArUco corners
//! of the frame, which the pose stage turns into the marker fix (the image search itself is not
//! re-run; nothing downstream depends on it). The recorder writes a tick's `/baro` and
//! `/vision/detection` before its `/imu`, so at each `/imu` the tick is complete: replay feeds
//! it to the same `FlightStack::tick_with` and compares, bit for bit, the estimate with
//! `/estimate/state` (fields `estimate.x` …) and then mode, u, M and Ω with `/control/command`.
//! The truth, the plant and the seed play no part: the stack never saw them.
//!
//! A log cut short (SIGKILL) replays up to its last complete chunk and says so; a damaged one
//! (a chunk whose CRC or compression fails: one flipped byte) is refused as corrupted (exit 2).

use std::cell::RefCell;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use mcap::read::Options;
use nalgebra::{Vector2, Vector3};
use quadd_dynamics::sensors::{BaroSample, ImuSample};
use quadd_flight::paper::{StateFeedback, StateFeedbackOutput, StateInput};
use quadd_flight::stack::{CameraInput, FlightStack, RecordedCorners, SensorFrame, StackOutput};
use quadd_sim::SimError;
use quadd_sim::faults::FaultSchedule;
use quadd_sim::scenario::VisionScenario;
use quadd_sim::session::{Flow, Observer, Session, SessionSpec, Tick, World};
use quadd_vision::detect::RawMarker;
use serde_json::json;

use quadd_config::Config;
use quadd_config::scenario::{PaperScenario, ScenarioName, paper_scenario};
use quadd_log::recorder::{BaroJson, CommandJson, DetectionJson, ImuJson, StateJson};
use quadd_log::topics;

/// Why a log could not be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a quadd log.
    #[error("{path}: {why}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

/// The first difference found.
#[derive(Debug, Clone, PartialEq)]
pub struct Mismatch {
    /// Tick time [s].
    pub t: f64,
    /// Index of the compared tick.
    pub tick: u64,
    /// The field that differs.
    pub field: &'static str,
    /// Recorded value.
    pub recorded: f64,
    /// Replayed value.
    pub replayed: f64,
}

/// The result of a replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayReport {
    /// The log.
    pub path: PathBuf,
    /// Scenario of the log.
    pub scenario: String,
    /// Ticks compared.
    pub compared: u64,
    /// Ticks whose command differed.
    pub mismatches: u64,
    /// The first one.
    pub first: Option<Mismatch>,
    /// Recorded ticks that could not be paired and checked: an estimate without its command
    /// (or, in vision scenarios, without its `/imu`), a command without its estimate, or a
    /// tick whose time does not follow the previous one. Any makes the replay fail.
    pub unpaired: u64,
    /// The log ended without its summary (killed run); replay stopped at the last readable
    /// message.
    pub truncated: bool,
    /// Set when the log's message index or summary is damaged: what, and that replay did not
    /// use it (the messages are read from their checked chunks).
    pub damage: Option<String>,
}

impl ReplayReport {
    /// The human report.
    pub fn human(&self) -> String {
        let mut s = format!(
            "quadd replay: {} (scenario {})\n  compared        {} ticks{}\n",
            self.path.display(),
            self.scenario,
            self.compared,
            if self.truncated {
                " (log truncated: replayed its readable prefix)"
            } else {
                ""
            }
        );
        match &self.first {
            None if self.unpaired > 0 => {
                let _ = writeln!(
                    s,
                    "  result          FAILED: {} recorded ticks unpaired (an estimate without \
                     its command or input, a command without its estimate, or a time out of \
                     order): not every tick was checked",
                    self.unpaired
                );
            }
            None if self.compared > 0 => s += "  result          identical: 0 mismatches\n",
            None => s += "  result          FAILED: nothing to compare\n",
            Some(m) => {
                let _ = writeln!(
                    s,
                    "  result          FAILED: {} mismatching ticks\n  first mismatch  tick {} \
                     (t = {:.3} s): {} recorded {:e}, replayed {:e}",
                    self.mismatches, m.tick, m.t, m.field, m.recorded, m.replayed
                );
            }
        }
        if self.unpaired > 0 && self.first.is_some() {
            let _ = writeln!(s, "  unpaired        {} recorded ticks", self.unpaired);
        }
        if let Some(d) = &self.damage {
            let _ = writeln!(s, "  log damage      {d}");
        }
        s
    }

    /// The JSON report.
    pub fn json(&self) -> serde_json::Value {
        json!({
            "log": self.path.display().to_string(),
            "scenario": self.scenario,
            "compared": self.compared,
            "mismatches": self.mismatches,
            "unpaired": self.unpaired,
            "truncated": self.truncated,
            "log_damage": self.damage,
            "first_mismatch": self.first.as_ref().map(|m| json!({
                "t": m.t, "tick": m.tick, "field": m.field,
                "recorded": m.recorded, "replayed": m.replayed,
            })),
        })
    }
}

fn compare(rec: &CommandJson, rep: &CommandJson) -> Option<(&'static str, f64, f64)> {
    let pairs = [
        ("t", rec.t, rep.t),
        ("mode", f64::from(rec.mode), f64::from(rep.mode)),
        ("u", rec.u, rep.u),
        ("mx", rec.mx, rep.mx),
        ("my", rec.my, rep.my),
        ("mz", rec.mz, rep.mz),
        ("omega[0]", rec.omega[0], rep.omega[0]),
        ("omega[1]", rec.omega[1], rep.omega[1]),
        ("omega[2]", rec.omega[2], rep.omega[2]),
        ("omega[3]", rec.omega[3], rep.omega[3]),
    ];
    pairs
        .into_iter()
        .find(|(_, a, b)| a.to_bits() != b.to_bits())
}

/// The first estimate field that differs (names `estimate.<field>`).
fn compare_state(rec: &StateJson, rep: &StateJson) -> Option<(&'static str, f64, f64)> {
    const NAMES: [&str; 13] = [
        "estimate.t",
        "estimate.x",
        "estimate.y",
        "estimate.z",
        "estimate.vx",
        "estimate.vy",
        "estimate.vz",
        "estimate.phi",
        "estimate.theta",
        "estimate.psi",
        "estimate.p",
        "estimate.q",
        "estimate.r",
    ];
    let (a, b) = (rec.to_sample(), rep.to_sample());
    let va = std::iter::once(a.t).chain(a.state);
    let vb = std::iter::once(b.t).chain(b.state);
    NAMES
        .into_iter()
        .zip(va.zip(vb))
        .map(|(n, (x, y))| (n, x, y))
        .find(|(_, x, y)| x.to_bits() != y.to_bits())
}

/// The running comparison of one replay.
struct Tally {
    report: ReplayReport,
}

impl Tally {
    /// An empty tally of the replay of `path`, a log of `scenario`.
    fn new(path: &Path, scenario: String, truncated: bool) -> Self {
        Self {
            report: ReplayReport {
                path: path.to_path_buf(),
                scenario,
                compared: 0,
                mismatches: 0,
                first: None,
                unpaired: 0,
                truncated,
                damage: None,
            },
        }
    }

    /// Books compared tick `tick` at `t` with its first difference, if any.
    fn book(&mut self, t: f64, diff: Option<(&'static str, f64, f64)>) {
        let tick = self.report.compared;
        self.report.compared += 1;
        if let Some((field, recorded, replayed)) = diff {
            self.report.mismatches += 1;
            if self.report.first.is_none() {
                self.report.first = Some(Mismatch {
                    t,
                    tick,
                    field,
                    recorded,
                    replayed,
                });
            }
        }
    }
}

/// The recorded estimate and command of the tick a [`ReplayWorld`] last sensed, for the
/// comparing observer.
#[derive(Debug, Default)]
struct Recorded {
    estimate: Option<StateJson>,
    command: Option<CommandJson>,
}

/// A world that plays a log's recorded stack inputs back, tick by tick: `/imu` every tick,
/// `/baro` and `/vision/detection` when the run had them (written before the tick's `/imu`).
/// Its actuators go nowhere; the tick's recorded estimate and command go to the comparing
/// observer through a shared slot.
struct ReplayWorld<'a> {
    stream: mcap::MessageStream<'a>,
    corners: RecordedCorners,
    recorded: Rc<RefCell<Recorded>>,
    t: f64,
    period_s: f64,
    truncated: bool,
    /// Recorded estimates and commands that belong to no replayed tick (their `/imu` is
    /// missing, or their time is not the tick's), and ticks out of time order.
    unpaired: u64,
    /// Time of the previous replayed tick [s].
    last_t: Option<f64>,
}

impl World for ReplayWorld<'_> {
    fn sense(&mut self) -> Result<Option<SensorFrame>, SimError> {
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
        let (mut baro, mut detection, mut estimate, mut command) = (None, None, None, None);
        for message in self.stream.by_ref() {
            let message = match message {
                Ok(m) => m,
                Err(e) => {
                    // The file ends inside a record: cut short (SIGKILL), replay the prefix.
                    // Anything else (a chunk CRC, a decompression or parse error) is damage.
                    corrupted(&e)?;
                    self.truncated = true;
                    return Ok(None);
                }
            };
            let topic = message.channel.topic.as_str();
            let bad = |e: serde_json::Error| SimError::Input(format!("bad {topic} message: {e}"));
            if topic == topics::BARO.log {
                baro = Some(serde_json::from_slice::<BaroJson>(&message.data).map_err(bad)?);
            } else if topic == topics::VISION_DETECTION.log {
                let d: DetectionJson = serde_json::from_slice(&message.data).map_err(bad)?;
                if d.overflow > 0 {
                    return Err(SimError::Input(format!(
                        "the frame captured at t = {} s had {} markers more than the log holds: \
                         it cannot be replayed exactly",
                        d.t_capture, d.overflow
                    )));
                }
                detection = Some(d);
            } else if topic == topics::ESTIMATE_STATE.log {
                let e = serde_json::from_slice::<StateJson>(&message.data).map_err(bad)?;
                self.unpaired += u64::from(estimate.replace(e).is_some());
            } else if topic == topics::CONTROL_COMMAND.log {
                let c = serde_json::from_slice::<CommandJson>(&message.data).map_err(bad)?;
                self.unpaired += u64::from(command.replace(c).is_some());
            } else if topic == topics::IMU.log {
                // The tick is complete: its inputs came before its `/imu`.
                let i: ImuJson = serde_json::from_slice(&message.data).map_err(bad)?;
                let t = i.t;
                let baro = baro.take().filter(|b: &BaroJson| same(b.t, t));
                let frame = detection.take().filter(|d: &DetectionJson| same(d.t, t));
                match frame.as_ref() {
                    None => self.corners.clear(),
                    Some(d) => self.corners.set(d.ok.then(|| {
                        d.markers.iter().map(|m| RawMarker {
                            id: m.id,
                            corners_px: m.corners.map(|[u, v]| Vector2::new(u, v)),
                        })
                    })),
                }
                // A recorded estimate or command of another time belongs to no tick: counted
                // here (the comparer counts the tick without it).
                let estimate = estimate.take();
                let command = command.take();
                self.unpaired += u64::from(estimate.is_some_and(|e| !same(e.t, t)))
                    + u64::from(command.is_some_and(|c| !same(c.t, t)));
                // Ticks follow each other in time (a negated or shuffled time is not a tick).
                if self
                    .last_t
                    .is_some_and(|last| t.partial_cmp(&last) != Some(std::cmp::Ordering::Greater))
                {
                    self.unpaired += 1;
                }
                self.last_t = Some(t);
                *self.recorded.borrow_mut() = Recorded {
                    estimate: estimate.filter(|e: &StateJson| same(e.t, t)),
                    command: command.filter(|c: &CommandJson| same(c.t, t)),
                };
                self.t = t;
                return Ok(Some(SensorFrame {
                    t,
                    imu: Some(ImuSample {
                        t,
                        gyro: Vector3::from(i.gyro),
                        accel: Vector3::from(i.accel),
                        mag: Vector3::from(i.mag),
                    }),
                    baro: baro.map(|b| BaroSample {
                        t: b.t,
                        altitude_m: b.altitude_m,
                    }),
                    frame_capture_t: frame.as_ref().map(|d| d.t_capture),
                }));
            }
        }
        self.unpaired += u64::from(estimate.is_some()) + u64::from(command.is_some());
        Ok(None)
    }

    fn camera(&self) -> CameraInput<'_> {
        self.corners.input()
    }

    fn actuate(
        &mut self,
        _out: &StackOutput,
        _on_step: &mut dyn FnMut(&quadd_dynamics::plant::PlantState),
    ) -> Result<(), SimError> {
        self.t += self.period_s;
        Ok(())
    }

    fn t(&self) -> f64 {
        self.t
    }
}

/// Compares every replayed tick with the recorded one.
struct Comparer {
    recorded: Rc<RefCell<Recorded>>,
    tally: Tally,
    progress: quadd_process::progress::Progress,
}

impl Observer for Comparer {
    fn on_tick(&mut self, tick: &Tick<'_>) -> Flow {
        let t = tick.sensors.t;
        self.progress.update(t);
        let rec = std::mem::take(&mut *self.recorded.borrow_mut());
        let Some(rec_cmd) = rec.command else {
            self.tally.report.unpaired += 1;
            return Flow::Continue;
        };
        if rec.estimate.is_none() {
            self.tally.report.unpaired += 1;
        }
        let est = StateJson::from_sample(&topics::StateSample {
            t,
            state: tick.out.estimate.state.into(),
        });
        let cmd = CommandJson::from_sample(&topics::CommandSample::of_stack(t, tick.out));
        let diff = rec
            .estimate
            .and_then(|r| compare_state(&r, &est))
            .or_else(|| compare(&rec_cmd, &cmd));
        self.tally.book(t, diff);
        Flow::Continue
    }
}

/// Replays a `hover`/`landing` log (see the [module docs](self)): the stack of the stored
/// configuration on the one stepper, in a [`ReplayWorld`], with a comparing observer.
fn replay_vision(
    path: &Path,
    bytes: &[u8],
    truncated: bool,
    config: &Config,
    scenario_name: String,
    scenario: VisionScenario,
) -> Result<ReplayReport, ReplayError> {
    let fmt = |why: String| ReplayError::Format {
        path: path.to_path_buf(),
        why,
    };
    let opts = quadd_config::vision::vision_options(scenario, config, 0.0);
    let cfg = opts.sim_config();
    let stack = FlightStack::new(&cfg.stack).map_err(|e| fmt(format!("flight stack: {e}")))?;
    let stream = mcap::MessageStream::new_with_options(
        bytes,
        // A missing end (a killed run) is allowed; every chunk's CRC is checked.
        Options::IgnoreEndMagic | Options::ValidateChunkCrcs,
    )
    .map_err(|e| fmt(format!("not an MCAP file: {e}")))?;
    let recorded = Rc::new(RefCell::new(Recorded::default()));
    let world = ReplayWorld {
        stream,
        corners: RecordedCorners::default(),
        recorded: Rc::clone(&recorded),
        t: 0.0,
        period_s: cfg.tick_s(),
        truncated: false,
        unpaired: 0,
        last_t: None,
    };
    let mut session = Session::new(
        world,
        stack,
        &SessionSpec {
            scenario,
            ticks: None,
            faults: FaultSchedule::default(),
            hover_settle_s: opts.hover_settle_s,
        },
    );
    let mut comparer = Comparer {
        recorded: Rc::clone(&recorded),
        tally: Tally::new(path, scenario_name, truncated),
        progress: progress(bytes),
    };
    let result = session.run(&mut comparer);
    let mut report = comparer.tally.report;
    report.truncated |= session.world().truncated;
    report.unpaired += session.world().unpaired;
    match result {
        Ok(_) => Ok(report),
        Err(SimError::Input(why)) => Err(fmt(why)),
        Err(_) => {
            // The stack failed on a recorded input the run had handled: a mismatch at that
            // tick, and the end of the comparison.
            let rec = std::mem::take(&mut *recorded.borrow_mut());
            let t = session.world().t;
            let mut tally = Tally { report };
            tally.book(
                t,
                Some(("u", rec.command.map_or(f64::NAN, |c| c.u), f64::NAN)),
            );
            Ok(tally.report)
        }
    }
}

/// The progress line of a replay of the log `bytes` (its length: the summary's last log time).
fn progress(bytes: &[u8]) -> quadd_process::progress::Progress {
    let end_s = mcap::Summary::read(bytes)
        .ok()
        .flatten()
        .and_then(|s| s.stats)
        .map(|st| st.message_end_time as f64 * 1e-9);
    quadd_process::progress::Progress::new(
        "replay",
        quadd_process::progress::Unit::LogSeconds,
        end_s,
    )
}

/// Whether `e` means the log was cut short: it ends in the middle of a record, or in the chunk
/// the writer was filling when it died (the mcap writer leaves that record's length at its
/// placeholder, `u64::MAX`, until the chunk is closed; read anyway, it ends mid-record). Every
/// complete chunk has passed [`quadd_log::integrity::check`]'s size and CRC checks before messages are decoded,
/// so damage inside one is reported there, not mistaken for a cut here.
fn cut_short(e: &mcap::McapError) -> bool {
    matches!(
        e,
        mcap::McapError::UnexpectedEof
            | mcap::McapError::UnexpectedEoc
            | mcap::McapError::RecordTooLarge { len: u64::MAX, .. }
    )
}

/// `Ok` when `e` means the log was cut short ([`cut_short`]); an input error naming the damage
/// otherwise (a flipped byte fails its chunk's CRC or decompression).
fn corrupted(e: &mcap::McapError) -> Result<(), SimError> {
    if cut_short(e) {
        Ok(())
    } else {
        Err(SimError::Input(format!(
            "the log is corrupted (not merely cut short): {e}"
        )))
    }
}

/// Largest log replay reads [B] (4 GiB: about 40 minutes of a landing with images).
pub const MAX_LOG_BYTES: u64 = 4 << 30;

/// Replays the log at `path`.
pub fn replay(path: &Path) -> Result<ReplayReport, ReplayError> {
    let fmt = |why: String| ReplayError::Format {
        path: path.to_path_buf(),
        why,
    };
    let io = |source| ReplayError::Io {
        path: path.to_path_buf(),
        source,
    };
    // Only regular files of bounded size: `/dev/zero` or a FIFO would be read forever.
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(fmt("not a regular file: replay reads MCAP log files".into()));
    }
    if meta.len() > MAX_LOG_BYTES {
        return Err(fmt(format!(
            "{} bytes: larger than the {MAX_LOG_BYTES} bytes replay reads",
            meta.len()
        )));
    }
    let mut bytes = std::fs::read(path).map_err(io)?;
    // Only the whole, checked records are decoded: a cut log replays its prefix and says so; a
    // corrupted one is refused (exit 2) before anything is decoded.
    let checked = match quadd_log::integrity::check(&bytes) {
        Ok(c) => c,
        Err(quadd_log::integrity::LogCheckError::NotMcap) => {
            return Err(fmt(
                "not a quadd log: not an MCAP file (no MCAP magic at the start)".into(),
            ));
        }
        Err(e) => return Err(fmt(e.to_string())),
    };
    let truncated = checked.truncated();
    let damage = checked.damage();
    if let Some(d) = &damage {
        quadd_files::output::warn(&format!(
            "quadd replay: {}: the log is damaged: {d}",
            path.display()
        ));
    }
    bytes.truncate(checked.valid_len);
    // The configuration, from the metadata written before any message.
    let mut meta = None;
    let reader = mcap::read::LinearReader::new_with_options(&bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| fmt(format!("not an MCAP file: {e}")))?;
    for record in reader {
        match record {
            Ok(mcap::records::Record::Metadata(m)) if m.name == "quadd" => {
                meta = Some(m.metadata);
                break;
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    let meta = meta.ok_or_else(|| fmt("no `quadd` metadata: not a quadd log".into()))?;
    let get = |k: &str| {
        meta.get(k)
            .cloned()
            .ok_or_else(|| fmt(format!("metadata lacks `{k}`")))
    };
    let config = Config::from_toml_str(&get("config")?, "<log metadata>")
        .map_err(|e| fmt(format!("stored configuration: {e}")))?;
    let scenario_name = get("scenario")?;
    let name = ScenarioName::parse(&scenario_name).ok_or_else(|| {
        fmt(format!(
            "scenario `{scenario_name}`: replay checks `quadd --sim` logs (example1..3, hover, \
             landing); `--hardware` logs are not replayable in this build"
        ))
    })?;
    if let Some(v) = name.vision() {
        return replay_vision(path, &bytes, truncated, &config, scenario_name, v).map(|mut r| {
            r.damage = damage;
            r
        });
    }
    let scenario = paper_scenario(name, &config).map_err(|e| fmt(e.to_string()))?;
    replay_paper(path, &bytes, truncated, &config, scenario_name, &scenario).map(|mut r| {
        r.damage = damage;
        r
    })
}

/// A world that plays a paper-profile log back: each tick's `/estimate/state` (the state
/// feedback the controller saw) and, through a shared slot to the comparing observer, the
/// `/control/command` recorded with it. Commands without their estimate are counted unpaired.
struct PaperReplayWorld<'a> {
    stream: mcap::MessageStream<'a>,
    recorded: Rc<RefCell<Option<CommandJson>>>,
    unpaired: u64,
    t: f64,
    truncated: bool,
    /// Time of the previous replayed tick [s].
    last_t: Option<f64>,
}

impl World<StateFeedback> for PaperReplayWorld<'_> {
    fn sense(&mut self) -> Result<Option<StateInput>, SimError> {
        let mut estimate: Option<topics::StateSample> = None;
        for message in self.stream.by_ref() {
            let message = match message {
                Ok(m) => m,
                Err(e) => {
                    // The file ends inside a record: cut short (SIGKILL), replay the prefix.
                    // Anything else (a chunk CRC, a decompression or parse error) is damage.
                    corrupted(&e)?;
                    self.truncated = true;
                    return Ok(None);
                }
            };
            let topic = message.channel.topic.as_str();
            let bad = |e: serde_json::Error| SimError::Input(format!("bad {topic} message: {e}"));
            if topic == topics::ESTIMATE_STATE.log {
                let s: StateJson = serde_json::from_slice(&message.data).map_err(bad)?;
                // An estimate whose command never came: a tick that cannot be checked.
                self.unpaired += u64::from(estimate.replace(s.to_sample()).is_some());
            } else if topic == topics::CONTROL_COMMAND.log {
                let recorded: CommandJson = serde_json::from_slice(&message.data).map_err(bad)?;
                let Some(est) = estimate
                    .take()
                    .filter(|e| e.t.to_bits() == recorded.t.to_bits())
                else {
                    self.unpaired += 1;
                    continue;
                };
                if self.last_t.is_some_and(|last| {
                    est.t.partial_cmp(&last) != Some(std::cmp::Ordering::Greater)
                }) {
                    self.unpaired += 1;
                }
                self.last_t = Some(est.t);
                *self.recorded.borrow_mut() = Some(recorded);
                self.t = est.t;
                return Ok(Some(StateInput {
                    t: est.t,
                    state: quadd_dynamics::State::from(est.state),
                    imu: None,
                }));
            }
        }
        self.unpaired += u64::from(estimate.is_some());
        Ok(None)
    }

    fn actuate(
        &mut self,
        _out: &StateFeedbackOutput,
        _on_step: &mut dyn FnMut(&quadd_dynamics::plant::PlantState),
    ) -> Result<(), SimError> {
        Ok(())
    }

    fn t(&self) -> f64 {
        self.t
    }
}

/// Compares every replayed paper-profile command with the recorded one.
struct PaperComparer {
    recorded: Rc<RefCell<Option<CommandJson>>>,
    tally: Tally,
    progress: quadd_process::progress::Progress,
}

impl Observer<StateFeedback> for PaperComparer {
    fn on_tick(&mut self, tick: &Tick<'_, StateFeedback>) -> Flow {
        let Some(recorded) = self.recorded.borrow_mut().take() else {
            return Flow::Continue;
        };
        self.progress.update(recorded.t);
        let replayed = CommandJson::from_sample(&topics::CommandSample::of_paper(tick.out));
        self.tally.book(recorded.t, compare(&recorded, &replayed));
        Flow::Continue
    }
}

/// Replays a paper-profile log (see the [module docs](self)): the controller of the stored
/// configuration on the one stepper, in a [`PaperReplayWorld`], with a comparing observer.
fn replay_paper(
    path: &Path,
    bytes: &[u8],
    truncated: bool,
    config: &Config,
    scenario_name: String,
    scenario: &PaperScenario,
) -> Result<ReplayReport, ReplayError> {
    let fmt = |why: String| ReplayError::Format {
        path: path.to_path_buf(),
        why,
    };
    let onboard = StateFeedback::new(
        &scenario.controller,
        &config.paper_vehicle(),
        scenario.setpoint,
    )
    .map_err(|e| fmt(format!("controller: {e}")))?;
    let stream = mcap::MessageStream::new_with_options(
        bytes,
        // A missing end (a killed run) is allowed; every chunk's CRC is checked.
        Options::IgnoreEndMagic | Options::ValidateChunkCrcs,
    )
    .map_err(|e| fmt(format!("not an MCAP file: {e}")))?;
    let recorded = Rc::new(RefCell::new(None));
    let world = PaperReplayWorld {
        stream,
        recorded: Rc::clone(&recorded),
        unpaired: 0,
        t: 0.0,
        truncated: false,
        last_t: None,
    };
    let mut session = Session::with_onboard(world, onboard, None);
    let mut comparer = PaperComparer {
        progress: progress(bytes),
        recorded: Rc::clone(&recorded),
        tally: Tally::new(path, scenario_name, truncated),
    };
    let result = session.run(&mut comparer);
    let mut report = comparer.tally.report;
    report.truncated |= session.world().truncated;
    report.unpaired += session.world().unpaired;
    match result {
        Ok(_) => Ok(report),
        Err(SimError::Input(why)) => Err(fmt(why)),
        Err(_) => {
            // The law failed on a recorded input the run had handled: a mismatch at that
            // tick, and the end of the comparison.
            let rec = recorded.borrow_mut().take();
            let mut tally = Tally { report };
            tally.book(
                session.world().t,
                Some(("u", rec.map_or(f64::NAN, |c| c.u), f64::NAN)),
            );
            Ok(tally.report)
        }
    }
}
