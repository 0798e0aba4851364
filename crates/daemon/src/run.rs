//! What `quadd` does for each command line: resolve the configuration (file, then flags),
//! set up iceoryx2, the recorder and the clock, run the executor, and report.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde_json::json;

use crate::cli::{Cli, Command, RunArgs};
use crate::clock::{RealtimeClock, SimClock, realtime_setup};
use crate::executor::{RunOutcome, StopReason};
use crate::ipc::{self, IpcError, Publishers};
use crate::stats::Percentiles;
use quadd_config::scenario::{ScenarioError, ScenarioName, paper_run, paper_scenario};
use quadd_config::{Config, ConfigError};
use quadd_log::recorder::{Recorder, RecorderConfig, RecorderError, RecorderStats};
use quadd_logtools::replay::{self, ReplayError};
use quadd_process::paths::{NamedPath, Role};

/// Every way a `quadd` invocation can fail. [`DaemonError::exit_code`] maps them to the pinned
/// exit codes.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Bad configuration (exit 2).
    #[error("configuration: {0}")]
    Config(#[from] ConfigError),
    /// A request this build cannot serve, or bad arguments (exit 2).
    #[error("{0}")]
    Usage(String),
    /// The scenario cannot run (exit 2).
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// iceoryx2 failed (exit 1).
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The recorder failed (exit 1).
    #[error(transparent)]
    Recorder(#[from] RecorderError),
    /// A paper example failed inside a tick (exit 1).
    #[error("run failed: {0}")]
    Tick(quadd_sim::SimError),
    /// Camera calibration failed (exit 1; a bad board or folder is a usage error, exit 2).
    #[error("calibration: {0}")]
    Vision(quadd_vision::VisionError),
    /// A vision scenario failed to run (exit 1).
    #[error(transparent)]
    VisionRun(#[from] crate::vision_run::VisionRunError),
    /// Replay could not read the log (exit 1), or it is not a replayable log (exit 2).
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// `--camera` cannot be used (exit 2; exit 1 if its capture thread could not start).
    #[error(transparent)]
    Camera(#[from] crate::camera::CameraError),
    /// `--hardware`: the vehicle was not armed — no heartbeat, a pre-arm check failed, ARM
    /// refused, or a signal during the waits (exit 1; see [`crate::hardware`]).
    #[error("{0}")]
    PreArm(String),
    /// An input or output of the command (exit 2 for a bad argument, 1 for a failed write).
    #[error(transparent)]
    Command(#[from] quadd_process::CommandError),
    /// Writing the summary or another output failed (exit 1).
    #[error("{what}: {source}")]
    Io {
        /// What was written.
        what: String,
        /// The cause.
        source: std::io::Error,
    },
}

impl DaemonError {
    /// The exit code: 2 for bad arguments or configuration, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            DaemonError::Config(_)
            | DaemonError::Usage(_)
            | DaemonError::Scenario(_)
            | DaemonError::Replay(ReplayError::Format { .. }) => 2,
            // A `--camera` that cannot deliver its first frame — missing, not a video, a 404,
            // a stream that stalls, a wrong frame size — is refused before anything flies,
            // like a bad argument; only a thread the system would not start is not the
            // camera's fault.
            DaemonError::Camera(e) => {
                if matches!(e, crate::camera::CameraError::Thread { .. }) {
                    1
                } else {
                    2
                }
            }
            DaemonError::Command(e) => e.exit_code(),
            _ => 1,
        }
    }
}

pub use quadd_process::Outcome;

/// Runs one `quadd` invocation.
pub fn run(cli: &Cli) -> Result<Outcome, DaemonError> {
    crate::status::allow(!cli.quiet);
    if let Some(cmd) = &cli.command {
        return match cmd {
            Command::Replay { log, summary } => {
                let mut paths = vec![NamedPath {
                    option: "FILE.mcap",
                    path: log,
                    role: Role::Input,
                }];
                if let Some(s) = summary {
                    paths.push(NamedPath {
                        option: "--summary",
                        path: s,
                        role: Role::Output,
                    });
                }
                quadd_process::paths::check(&paths)?;
                replay_command(log, summary.as_deref())
            }
            Command::Emulate(args) => crate::emulate::emulate(&crate::emulate::EmulateOptions {
                pty: args.pty,
                camera_port: args.camera_port,
                seed: args.seed,
                config: args.config.clone(),
                summary: args.summary.clone(),
                no_local_position: args.no_local_position,
                autopilot: args.autopilot.map(crate::cli::AutopilotArg::autopilot),
                no_barometer: args.no_barometer,
                guid_options: args.guid_options,
            }),
            Command::Check(args) => {
                let run = RunArgs {
                    config: args.config.clone(),
                    baud: args.baud,
                    calibration: args.calibration.clone(),
                    ..RunArgs::default()
                };
                let config = resolve_config(&run, Some(&args.hardware))?;
                crate::check::check(&config, args.camera.as_deref())
            }
            Command::Calibrate {
                images,
                board,
                square,
                out,
            } => calibrate(images, board, *square, out),
            Command::Pad { config, out, dpi } => pad_command(config.as_deref(), out, *dpi),
            Command::Completions { shell } => write_stdout(&crate::docs::completions(*shell)),
            Command::Man => {
                write_stdout(&crate::docs::man_page().map_err(|source| DaemonError::Io {
                    what: "rendering the man page".into(),
                    source,
                })?)
            }
            Command::Docs { out } => {
                crate::docs::write_pages(out).map_err(|source| DaemonError::Io {
                    what: format!("writing the docs into {}", out.display()),
                    source,
                })?;
                Ok(Outcome::Success)
            }
            // quadd convert / report (issue 14).
            Command::Convert { input, out } => {
                quadd_logtools::convert::command(input, out.as_deref()).map_err(DaemonError::from)
            }
            Command::Report { input, out } => {
                quadd_logtools::report::command(input, out.as_deref()).map_err(DaemonError::from)
            }
        };
    }
    check_combination(cli)?;
    if cli.mode.print_config {
        let mut out = std::io::stdout().lock();
        out.write_all(Config::default().to_documented_toml().as_bytes())
            .map_err(|source| DaemonError::Io {
                what: "stdout".into(),
                source,
            })?;
        return Ok(Outcome::Success);
    }
    let config = resolve_config(&cli.run, cli.mode.hardware.as_deref())?;
    check_run_paths(&cli.run, &config, cli.mode.hardware.is_some())?;
    if cli.mode.hardware.is_some() {
        let scenario = match cli.run.scenario {
            None => None,
            Some(s) => Some(
                quadd_sim::scenario::VisionScenario::from_name(s.name()).ok_or_else(|| {
                    DaemonError::Usage(format!(
                        "--scenario {} is a --sim scenario; --hardware flies hover or landing",
                        s.name()
                    ))
                })?,
            ),
        };
        return crate::hardware::hardware(
            &config,
            scenario,
            cli.run.camera.as_deref(),
            cli.run.summary.as_deref(),
            cli.run.gcs.as_deref(),
        );
    }
    sim(&config, cli.run.summary.as_deref(), cli.run.gcs.as_deref())
}

/// The files of a `--sim` or `--hardware` run, checked before anything starts
/// ([`quadd_process::paths`]): `--config` and the calibration are inputs; the log, the hardware
/// run's `.tlog` and `--summary` are outputs.
fn check_run_paths(args: &RunArgs, config: &Config, hardware: bool) -> Result<(), DaemonError> {
    let log = log_path(
        config,
        if hardware {
            "hardware"
        } else {
            config.sim.scenario.as_str()
        },
    );
    let tlog = quadd_link::tlog::tlog_path(&log);
    let calibration = PathBuf::from(&config.camera.calibration_file);
    let mut paths = Vec::new();
    if let Some(c) = &args.config {
        paths.push(NamedPath {
            option: "--config",
            path: c,
            role: Role::Input,
        });
    }
    if !config.camera.calibration_file.is_empty() {
        paths.push(NamedPath {
            option: "camera.calibration_file",
            path: &calibration,
            role: Role::Input,
        });
    }
    paths.push(NamedPath {
        option: if args.log.is_some() {
            "--log"
        } else {
            "log.path"
        },
        path: &log,
        role: Role::Log,
    });
    if hardware {
        paths.push(NamedPath {
            option: "the log's .tlog",
            path: &tlog,
            role: Role::Output,
        });
    }
    if let Some(s) = &args.summary {
        paths.push(NamedPath {
            option: "--summary",
            path: s,
            role: Role::Output,
        });
    }
    Ok(quadd_process::paths::check(&paths)?)
}

/// A log that cannot be created at start-up (a missing folder, no permission, ...) is a bad
/// `--log` (exit 2); failures while recording stay exit 1.
pub fn log_start_error(e: RecorderError) -> DaemonError {
    match e {
        RecorderError::Io { .. } | RecorderError::Mcap { .. } => DaemonError::Usage(e.to_string()),
        RecorderError::Panicked => DaemonError::Recorder(e),
    }
}

/// Writes `bytes` to stdout (`quadd completions`, `quadd man`).
fn write_stdout(bytes: &[u8]) -> Result<Outcome, DaemonError> {
    let mut out = std::io::stdout().lock();
    out.write_all(bytes)
        .and_then(|()| out.flush())
        .map_err(|source| DaemonError::Io {
            what: "stdout".into(),
            source,
        })?;
    Ok(Outcome::Success)
}

/// Refuses options that do not belong to the chosen mode (`--scenario` without `--sim`, ...).
pub fn check_combination(cli: &Cli) -> Result<(), DaemonError> {
    let r = &cli.run;
    if r.scenario.is_some() && !cli.mode.sim && cli.mode.hardware.is_none() {
        return Err(DaemonError::Usage(
            "--scenario needs --sim or --hardware".into(),
        ));
    }
    let sim_only = [
        ("--duration", r.duration.is_some()),
        ("--seed", r.seed.is_some()),
        ("--realtime", r.realtime),
    ];
    let hardware_only = [
        ("--baud", r.baud.is_some()),
        ("--camera", r.camera.is_some()),
        ("--calibration", r.calibration.is_some()),
    ];
    if !cli.mode.sim
        && let Some((flag, _)) = sim_only.iter().find(|(_, set)| *set)
    {
        return Err(DaemonError::Usage(format!("{flag} needs --sim")));
    }
    if cli.mode.hardware.is_none()
        && let Some((flag, _)) = hardware_only.iter().find(|(_, set)| *set)
    {
        return Err(DaemonError::Usage(format!(
            "{flag} needs --hardware DEVICE"
        )));
    }
    if r.gcs.is_some() && !(r.realtime || cli.mode.hardware.is_some()) {
        return Err(DaemonError::Usage(
            "--gcs streams a live run: it needs --sim --realtime".into(),
        ));
    }
    if cli.mode.print_config {
        let any =
            r.config.is_some() || r.log.is_some() || r.instance.is_some() || r.summary.is_some();
        if any {
            return Err(DaemonError::Usage(
                "--print-config prints the defaults and takes no other option".into(),
            ));
        }
    }
    Ok(())
}

/// The configuration of a run: the file (or the defaults), then the command-line flags.
pub fn resolve_config(args: &RunArgs, hardware: Option<&str>) -> Result<Config, DaemonError> {
    let mut config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    if let Some(s) = args.scenario {
        config.sim.scenario = s.name().into();
    }
    if let Some(d) = args.duration {
        config.sim.duration_s = d;
        if !(d.is_finite() && d > 0.0 && d <= quadd_config::MAX_DURATION_S) {
            return Err(DaemonError::Usage(format!(
                "--duration {d}: must be a number of seconds > 0 and at most {} (one day)",
                quadd_config::MAX_DURATION_S
            )));
        }
    }
    if let Some(s) = args.seed {
        config.sim.seed = s;
    }
    if let Some(l) = &args.log {
        config.log.path = l.display().to_string();
    }
    if let Some(i) = &args.instance {
        config.loop_.instance.clone_from(i);
    }
    if args.realtime {
        config.loop_.realtime = true;
    }
    if let Some(d) = hardware {
        config.link.device = d.into();
        config.loop_.realtime = true;
    }
    if let Some(b) = args.baud {
        config.link.baud = b;
    }
    if let Some(c) = &args.calibration {
        config.camera.calibration_file = c.display().to_string();
    }
    config.check("<command line>")?;
    Ok(config)
}

/// The effective log path of `config` for `scenario`.
pub fn log_path(config: &Config, scenario: &str) -> PathBuf {
    if config.log.path.is_empty() {
        PathBuf::from(format!("quadd-{scenario}.mcap"))
    } else {
        PathBuf::from(&config.log.path)
    }
}

/// A `--sim` run.
fn sim(
    config: &Config,
    summary_path: Option<&Path>,
    gcs: Option<&str>,
) -> Result<Outcome, DaemonError> {
    let name = ScenarioName::parse(&config.sim.scenario)
        .ok_or_else(|| DaemonError::Usage(format!("unknown scenario `{}`", config.sim.scenario)))?;
    let vision = name.vision();
    if vision.is_some() {
        config
            .check_simulated_profile()
            .map_err(DaemonError::Usage)?;
    }
    if let Some(w) = vision.and_then(|_| config.touchdown_view_warning()) {
        quadd_files::output::warn(&w);
    }
    let paper = match vision {
        None => Some(paper_scenario(name, config)?),
        Some(_) => None,
    };
    let duration_s = if config.sim.duration_s > 0.0 {
        config.sim.duration_s
    } else {
        match (&paper, vision) {
            (Some(p), _) => p.default_duration_s,
            (None, Some(v)) => v.default_duration_s(),
            (None, None) => 0.0,
        }
    };
    let period_s = config.loop_.period_s();
    let instance = config.loop_.instance.as_str();
    let gcs = match gcs {
        None => None,
        Some(_) if vision.is_none() => {
            return Err(DaemonError::Usage(
                "--gcs streams the vision scenarios (hover, landing) and --hardware".into(),
            ));
        }
        Some(spec) => Some(
            crate::gcs::GcsStream::open(
                spec,
                crate::gcs::GcsConfig {
                    identity: crate::gcs::Identity::Vehicle,
                    ..crate::gcs::GcsConfig::default()
                },
            )
            .map_err(|e| DaemonError::Usage(e.to_string()))?,
        ),
    };

    ipc::quiet_logs();
    let (cleanup, alive) = ipc::cleanup_and_check(instance)?;
    if alive {
        return Err(DaemonError::Usage(format!(
            "a quadd with instance `{instance}` is already running; pick another with --instance"
        )));
    }
    if cleanup.unfinished_services > 0 {
        quadd_files::output::warn(&format!(
            "quadd: removed {} iceoryx2 service(s) of instance `{instance}` left unfinished by a \
             quadd killed while creating them",
            cleanup.unfinished_services
        ));
    }
    if cleanup.removed + cleanup.failed > 0 {
        quadd_files::output::warn(&format!(
            "quadd: removed stale iceoryx2 resources of {} dead quadd node(s){}",
            cleanup.removed,
            if cleanup.failed > 0 {
                format!(", {} could not be removed", cleanup.failed)
            } else {
                String::new()
            }
        ));
    }
    let mut publishers = Publishers::new(ipc::create_node(instance)?, instance)?;
    quadd_process::signals::install().map_err(|source| DaemonError::Io {
        what: "installing the SIGINT/SIGTERM handler".into(),
        source,
    })?;

    let path = log_path(config, name.as_str());
    let mut metadata = BTreeMap::new();
    metadata.insert("version".into(), env!("CARGO_PKG_VERSION").into());
    metadata.insert("scenario".into(), name.as_str().into());
    metadata.insert("seed".into(), config.sim.seed.to_string());
    metadata.insert("duration_s".into(), duration_s.to_string());
    metadata.insert(
        "profile".into(),
        if vision.is_some() { "flight" } else { "paper" }.into(),
    );
    metadata.insert("config".into(), config.resolved().to_documented_toml());
    let images = vision.and_then(|_| quadd_config::vision::image_log_config(config));
    let recorder = Recorder::start_with_images(
        &RecorderConfig {
            path: path.clone(),
            chunk_size_bytes: config.log.chunk_size_bytes,
            zstd_level: config.log.zstd_level,
            queue_capacity: config.log.queue_capacity_ticks as usize,
            drop_when_full: config.loop_.realtime,
            metadata,
        },
        images,
    )
    .map_err(log_start_error)?;

    let realtime = config.loop_.realtime;
    let period_ns = (period_s * 1e9).round() as u64;
    if realtime {
        let l = &config.loop_;
        let report = realtime_setup(l.realtime_priority, l.lock_memory, l.cpu);
        if !report.refused.is_empty() {
            quadd_files::output::warn(&format!(
                "quadd: warning: real-time setup refused: {}; running with normal scheduling",
                report.refused.join(", ")
            ));
        }
    }
    let (outcome, (rec_stats, rec_error), mut extra, met) = match (paper, vision) {
        (Some(scenario), _) => {
            let run = paper_run(scenario, config, Some(duration_s));
            let result = if realtime {
                crate::executor::run_paper(
                    &run,
                    config,
                    &mut RealtimeClock::new(period_ns),
                    Some(&mut publishers),
                    Some(&recorder),
                )
            } else {
                crate::executor::run_paper(
                    &run,
                    config,
                    &mut SimClock::new(period_ns),
                    Some(&mut publishers),
                    Some(&recorder),
                )
            };
            // Finish the log whatever happened, then report.
            drop(publishers);
            let ended = crate::executor::log_outcome::of_sim(result.as_ref().map(|o| (o, true)));
            let (rec_stats, rec_error) = recorder.finish_with(&ended);
            let outcome = result.map_err(|e| match e {
                quadd_sim::SimError::Config(m) => DaemonError::Usage(format!(
                    "configuration of the {} scenario: {m}",
                    name.as_str()
                )),
                other => DaemonError::Tick(other),
            })?;
            // The success rule of the paper examples (Python's `success` too), reported; the
            // exit code is the run's: a shortened example is a valid run that need not have
            // converged yet.
            let met =
                outcome.stop != StopReason::Failed && run.scenario.regulated(&outcome.final_state);
            let mut json = serde_json::Map::new();
            json.insert("regulated".into(), json!(met));
            let human = format!(
                "  regulated       {} (|attitude| < 1e-3 rad and |z - z_d| < 1 cm{})\n",
                if met { "yes" } else { "NO" },
                if matches!(
                    run.scenario.controller.supervisor.policy,
                    quadd_controller::SwitchPolicy::Never
                ) {
                    ""
                } else {
                    ", and x, y within 1 cm after mode 2"
                }
            );
            (outcome, (rec_stats, rec_error), Some((json, human)), true)
        }
        (None, Some(v)) => {
            publishers.enable_camera(instance)?;
            let result = if realtime {
                let mut clock = RealtimeClock::new(period_ns);
                crate::vision_run::run(
                    v,
                    config,
                    duration_s,
                    &mut clock,
                    Some(&mut publishers),
                    Some(&recorder),
                    gcs,
                )
            } else {
                let mut clock = SimClock::new(period_ns);
                crate::vision_run::run(
                    v,
                    config,
                    duration_s,
                    &mut clock,
                    Some(&mut publishers),
                    Some(&recorder),
                    gcs,
                )
            };
            drop(publishers);
            let ended = result.as_ref().map(|(o, vr)| (o, vr.mission_met));
            let ended = crate::executor::log_outcome::of_sim(ended.map_err(|e| &e.0));
            let (rec_stats, rec_error) = recorder.finish_with(&ended);
            let (outcome, vr) = result.map_err(|e| match e.0 {
                quadd_sim::SimError::Config(m)
                | quadd_sim::SimError::Flight(quadd_flight::FlightError::Config(m)) => {
                    DaemonError::Usage(format!("configuration of the {} scenario: {m}", v.name()))
                }
                other => DaemonError::VisionRun(crate::vision_run::VisionRunError(other)),
            })?;
            let met = vr.mission_met;
            (
                outcome,
                (rec_stats, rec_error),
                Some((vr.json(v), vr.human(v))),
                met,
            )
        }
        (None, None) => return Err(DaemonError::Usage("no scenario".into())),
    };
    note_log_error(&mut extra, rec_error.as_ref());
    report_run(
        name.as_str(),
        duration_s,
        realtime,
        config.sim.seed,
        &path,
        &outcome,
        rec_stats,
        summary_path,
        extra,
    )?;
    if let Some(why) = &outcome.failure {
        quadd_files::output::warn(&format!("quadd: error: {why}"));
    }
    // The summary is out; a log that could not be written completely fails the run (exit 1).
    if let Some(e) = rec_error {
        return Err(DaemonError::Recorder(e));
    }
    Ok(match outcome.stop {
        StopReason::Completed if met => Outcome::Success,
        StopReason::Signal(_) => Outcome::Success,
        StopReason::Completed | StopReason::Failsafe(_) | StopReason::Failed => {
            Outcome::MissionFailed
        }
    })
}

/// Adds a recorder failure (a full disk) to the summary: the key `log_error` and a human line.
pub fn note_log_error(
    extra: &mut Option<(serde_json::Map<String, serde_json::Value>, String)>,
    error: Option<&RecorderError>,
) {
    let Some(e) = error else { return };
    let (json, human) = extra.get_or_insert_with(Default::default);
    json.insert("log_error".into(), json!(e.to_string()));
    let _ = writeln!(
        human,
        "  LOG INCOMPLETE  {e}: recording stopped there (the chunks before it are readable)"
    );
}

/// Prints the human summary of a run and writes its JSON summary to `summary_path`.
#[expect(
    clippy::too_many_arguments,
    reason = "each argument is one part of the report"
)]
pub fn report_run(
    scenario: &str,
    duration_s: f64,
    realtime: bool,
    seed: u64,
    log: &Path,
    outcome: &RunOutcome,
    recorder: RecorderStats,
    summary_path: Option<&Path>,
    extra: Option<(serde_json::Map<String, serde_json::Value>, String)>,
) -> Result<(), DaemonError> {
    let report = SimReport {
        scenario,
        duration_s,
        realtime,
        seed,
        log,
        outcome,
        recorder,
        extra,
    };
    // The summary file first: a closed terminal must not lose it.
    if let Some(p) = summary_path {
        write_summary(p, &report.json())?;
    }
    quadd_files::output::say(&report.human());
    Ok(())
}

/// Writes a `--summary` JSON file whole or not at all (a temporary name beside it, renamed when
/// complete: `quadd_files`).
pub fn write_summary(path: &Path, summary: &serde_json::Value) -> Result<(), DaemonError> {
    let text = serde_json::to_string_pretty(summary).unwrap_or_default() + "\n";
    quadd_files::write(path, text.as_bytes()).map_err(|source| DaemonError::Io {
        what: format!("writing the summary {}", path.display()),
        source,
    })
}

/// The report of a `--sim` run.
struct SimReport<'a> {
    scenario: &'a str,
    duration_s: f64,
    realtime: bool,
    seed: u64,
    log: &'a Path,
    outcome: &'a RunOutcome,
    recorder: RecorderStats,
    /// Scenario-specific summary keys and human lines (vision scenarios).
    extra: Option<(serde_json::Map<String, serde_json::Value>, String)>,
}

impl SimReport<'_> {
    fn json(&self) -> serde_json::Value {
        let o = self.outcome;
        let period = Percentiles::from(&o.stats.period);
        let compute = Percentiles::from(&o.stats.compute);
        let mut v = json!({
            "scenario": self.scenario,
            "duration_s": o.final_t,
            "requested_duration_s": self.duration_s,
            "ticks": o.stats.ticks,
            "deadline_misses": o.stats.deadline_misses,
            "loop_period_us": period,
            "compute_us": compute,
            "start_latency_us": self.realtime.then(|| Percentiles::from(&o.stats.latency)),
            "final_state": o.final_state,
            "realtime": self.realtime,
            "seed": self.seed,
            "wall_time_s": o.wall_s,
            "realtime_factor": if o.wall_s > 0.0 { o.final_t / o.wall_s } else { 0.0 },
            "stop": stop_name(o.stop),
            "mode_switches": o.transitions.iter().map(|(t, m)| json!({"t": t, "mode": m})).collect::<Vec<_>>(),
            "events": o.events.iter().map(|e| json!({"t": e.t, "kind": e.kind.name(), "value": if e.value.is_finite() { json!(e.value) } else { json!(null) }})).collect::<Vec<_>>(),
            "log": {
                "path": self.log.display().to_string(),
                "messages": self.recorder.messages,
                "dropped_ticks": self.recorder.dropped,
                "chunks": self.recorder.chunks,
                "images_written": self.recorder.images_written,
                "images_dropped": self.recorder.images_dropped,
                "image_bytes": self.recorder.image_bytes,
                "image_encode_ms_mean": image_encode_ms_mean(&self.recorder),
                "image_encode_ms_max": self.recorder.image_encode_ns_max as f64 * 1e-6,
            },
            "ipc_send_errors": o.ipc_send_errors,
        });
        if let (Some(why), Some(map)) = (&o.failure, v.as_object_mut()) {
            map.insert("reason".into(), json!(why));
        }
        if let (Some((extra, _)), Some(map)) = (&self.extra, v.as_object_mut()) {
            for (k, val) in extra {
                map.insert(k.clone(), val.clone());
            }
        }
        v
    }

    fn human(&self) -> String {
        let o = self.outcome;
        let p = Percentiles::from(&o.stats.period);
        let c = Percentiles::from(&o.stats.compute);
        let x = &o.final_state;
        let factor = if o.wall_s > 0.0 {
            o.final_t / o.wall_s
        } else {
            0.0
        };
        let mut s = String::new();
        let _ = writeln!(
            s,
            "quadd {}: scenario {} ({}, seed {})",
            if self.scenario == "hardware" {
                "--hardware"
            } else {
                "--sim"
            },
            self.scenario,
            if self.realtime {
                "real time"
            } else {
                "lockstep, as fast as possible"
            },
            self.seed
        );
        let _ = writeln!(
            s,
            "  result          {}",
            match o.stop {
                StopReason::Completed => "completed".to_string(),
                StopReason::Signal(sig) => format!("stopped by signal {sig} (log finished)"),
                StopReason::Failsafe(k) => format!("FAILED: failsafe {}", k.name()),
                StopReason::Failed => format!(
                    "FAILED: {}",
                    o.failure.as_deref().unwrap_or("the run failed")
                ),
            }
        );
        let _ = writeln!(
            s,
            "  {}       {:.3} s in {:.3} s wall time ({:.1}x real time)",
            if self.scenario == "hardware" {
                "flown    "
            } else {
                "simulated"
            },
            o.final_t,
            o.wall_s,
            factor
        );
        let _ = writeln!(
            s,
            "  ticks           {} at {:.0} Hz, {} deadline misses",
            o.stats.ticks,
            1e6 / p.p50.max(1.0),
            o.stats.deadline_misses
        );
        let _ = writeln!(
            s,
            "  loop period     p50 {:.0} us, p99 {:.0} us, max {:.0} us{}",
            p.p50,
            p.p99,
            p.max,
            if self.realtime { "" } else { " (simulated)" }
        );
        let _ = writeln!(
            s,
            "  compute / tick  p50 {:.0} us, p99 {:.0} us, max {:.0} us",
            c.p50, c.p99, c.max
        );
        for (t, m) in &o.transitions {
            let _ = writeln!(s, "  mode switch     t = {t:.3} s -> mode {m}");
        }
        let _ = writeln!(
            s,
            "  final state     position [{:+.4}, {:+.4}, {:+.4}] m, velocity [{:+.4}, {:+.4}, {:+.4}] m/s",
            x[0], x[1], x[2], x[3], x[4], x[5]
        );
        let _ = writeln!(
            s,
            "                  attitude [{:+.5}, {:+.5}, {:+.5}] rad, rates [{:+.5}, {:+.5}, {:+.5}] rad/s",
            x[6], x[7], x[8], x[9], x[10], x[11]
        );
        let _ = writeln!(
            s,
            "  log             {} ({} messages, {} ticks dropped)",
            self.log.display(),
            self.recorder.messages,
            self.recorder.dropped
        );
        let r = &self.recorder;
        if r.images_written + r.images_dropped > 0 {
            let _ = writeln!(
                s,
                "  camera images   {} written ({:.1} MB encoded), {} dropped; encode {:.2} ms \
                 mean, {:.2} ms max (recorder thread)",
                r.images_written,
                r.image_bytes as f64 * 1e-6,
                r.images_dropped,
                image_encode_ms_mean(r),
                r.image_encode_ns_max as f64 * 1e-6
            );
        }
        if let Some((_, human)) = &self.extra {
            s += human;
        }
        s
    }
}

/// Mean recorder-thread encode time of one image [ms] (0 without images).
fn image_encode_ms_mean(r: &RecorderStats) -> f64 {
    if r.images_written == 0 {
        0.0
    } else {
        r.image_encode_ns as f64 * 1e-6 / r.images_written as f64
    }
}

fn stop_name(s: StopReason) -> String {
    match s {
        StopReason::Completed => "completed".into(),
        StopReason::Signal(sig) => format!("signal {sig}"),
        StopReason::Failsafe(k) => k.name().into(),
        StopReason::Failed => "failed".into(),
    }
}

/// `quadd calibrate`: intrinsics from the chessboard images in `images` (OpenCV
/// `calibrateCamera` through the vision crate), written as OpenCV YAML to `out`.
fn calibrate(
    images: &Path,
    board: &str,
    square_m: f64,
    out: &Path,
) -> Result<Outcome, DaemonError> {
    use quadd_vision::VisionError;
    use quadd_vision::calibrate::{CalibrationOptions, Chessboard, calibrate_from_dir};
    let usage = |e: VisionError| match e {
        VisionError::InvalidConfig(m) => DaemonError::Usage(m),
        VisionError::Io { path, reason } => {
            DaemonError::Usage(format!("{}: {reason}", path.display()))
        }
        other => DaemonError::Vision(other),
    };
    if !(square_m.is_finite() && square_m > 0.0) {
        return Err(DaemonError::Usage(format!(
            "--square {square_m}: must be a size in metres > 0"
        )));
    }
    let board = Chessboard::parse(board, square_m).map_err(usage)?;
    let result =
        calibrate_from_dir(images, &board, &CalibrationOptions::default()).map_err(usage)?;
    result
        .intrinsics
        .save_yaml(out, Some(result.rms_px))
        .map_err(DaemonError::Vision)?;
    let k = &result.intrinsics;
    quadd_files::output::say(&format!(
        "quadd calibrate: {} views used, {} rejected{}\n  fx {:.2} fy {:.2} cx {:.2} cy {:.2} px, \
         RMS reprojection error {:.3} px\n  written to {}\n",
        result.views_used,
        result.views_rejected.len(),
        if result.views_rejected.is_empty() {
            String::new()
        } else {
            format!(" ({})", result.views_rejected.join(", "))
        },
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        result.rms_px,
        out.display()
    ));
    Ok(Outcome::Success)
}

/// `quadd pad`: the configuration's `[pad]` as a sheet to print at 1:1
/// ([`quadd_vision::pad_print`]). A bad path, extension, dpi or pad is exit 2; a failed write
/// exit 1 (the target is left as it was).
fn pad_command(
    config_path: Option<&Path>,
    out: &Path,
    dpi: Option<u32>,
) -> Result<Outcome, DaemonError> {
    use quadd_vision::VisionError;
    use quadd_vision::pad_print::{self, PrintFormat};
    let mut paths = vec![NamedPath {
        option: "--out",
        path: out,
        role: Role::Output,
    }];
    if let Some(c) = config_path {
        paths.push(NamedPath {
            option: "--config",
            path: c,
            role: Role::Input,
        });
    }
    quadd_process::paths::check(&paths)?;
    let usage = |e: VisionError| match e {
        VisionError::InvalidConfig(m) => DaemonError::Usage(format!("quadd pad: {m}")),
        VisionError::UnknownDictionary(_) => DaemonError::Usage(format!("quadd pad: pad.{e}")),
        other => DaemonError::Io {
            what: format!("writing {}", out.display()),
            source: std::io::Error::other(other.to_string()),
        },
    };
    // The arguments before the configuration: a wrong extension or dpi is reported as such.
    let format = PrintFormat::from_path(out).map_err(usage)?;
    if let Some(d) = dpi {
        pad_print::check_dpi(d).map_err(usage)?;
    }
    let config = match config_path {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let pad = &config.pad;
    let sheet = pad_print::sheet(pad).map_err(usage)?;
    pad_print::write(pad, out, dpi).map_err(usage)?;
    let (w_mm, h_mm) = (sheet.width_m * 1000.0, sheet.height_m * 1000.0);
    let size = if format == PrintFormat::Png {
        let d = dpi.unwrap_or(pad_print::DPI_DEFAULT);
        let (w, h) = sheet.png_size_px(d);
        format!("{w_mm:.1} x {h_mm:.1} mm ({w} x {h} px at {d} dpi)")
    } else {
        format!("{w_mm:.1} x {h_mm:.1} mm")
    };
    quadd_files::output::say(&format!(
        "quadd pad: {} marker(s) of {}, sheet {size}, touchdown point {:.1} mm from the left \
         and {:.1} mm from the top edge\n  written to {}; print at 100 % (actual size) and check \
         the 100 mm bar\n",
        pad.markers.len(),
        pad.dictionary,
        sheet.origin_x_m * 1000.0,
        sheet.origin_y_m * 1000.0,
        out.display()
    ));
    Ok(Outcome::Success)
}

fn replay_command(log: &Path, summary: Option<&Path>) -> Result<Outcome, DaemonError> {
    let report = replay::replay(log)?;
    if let Some(p) = summary {
        let text = serde_json::to_string_pretty(&report.json()).unwrap_or_default();
        std::fs::write(p, text + "\n").map_err(|source| DaemonError::Io {
            what: format!("writing {}", p.display()),
            source,
        })?;
    }
    quadd_files::output::say(&report.human());
    Ok(
        if report.mismatches == 0 && report.compared > 0 && report.unpaired == 0 {
            Outcome::Success
        } else {
            Outcome::MissionFailed
        },
    )
}
