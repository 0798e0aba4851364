//! `quadd report FILE.mcap [-o FILE.html]`: the flight review of one quadd log (sim, hardware,
//! any scenario) as one self-contained HTML page — no script, no style sheet, no font or image
//! is fetched: styles and figures are inline, so the page opens offline and can be mailed.
//!
//! What it shows, from what the log carries (`docs/log-topics.md`, the `quadd` MCAP metadata):
//! * **Header**: scenario, seed, profile, version, a digest of the configuration (FNV-1a 64 of
//!   the TOML in the metadata), the outcome — from the log's closing `quadd.outcome` record
//!   ([`quadd_log::recorder::LogOutcome`]: completed, mission failed, signal, failsafe,
//!   control-law failure, not flown …); without one (an older quadd, SIGKILL) inferred from
//!   the `/events` (a stop request, a failsafe) or stated as unknown, never "completed"
//!   without evidence; a converted MAVLink log and an empty log say so —, the touchdown error
//!   and speed (sim: from `/truth/state` — the first return to the resting
//!   height after take-off, error from the pad at the origin, speed the last descent rate
//!   before it), duration, and the wall time (real time runs: the flown time; lockstep runs
//!   do not record it).
//! * **Path**: an oblique 3-D view and the top view with the pad (the logged `[pad]`'s extent).
//! * **Time plots**, each shaded by mission phase (`/events` `mission_phase`) with the control
//!   mode (`/control/command` `mode`) as a strip on top: altitude and vertical speed, attitude
//!   and rates (estimate, and truth in sim; the log has no attitude setpoint, which the page
//!   says), estimator error against truth (the log carries no covariance, so no ±3σ bounds —
//!   the page says so), marker visibility, detections and reprojection error, thrust, rotor
//!   speeds against `vehicle.rotor_speed_{min,max}_rad_s`, deadline misses.
//! * **Loop timing** histograms (period and compute per tick), **link health** (`/link/*`
//!   topics when a log has them, and link events), and the **event list**.
//!
//! Plots are inline SVG written by [`plot`] (why: see there), decimated so a 60 s 200 Hz log
//! gives a page well under 3 MB; values no plot can hold (1e308) are clipped or left out,
//! never drawn as NaN. A file that is not MCAP is a usage error (exit 2).
//!
//! **Memory.** The log is streamed chunk by chunk ([`quadd_log::integrity::Scanner`]) and
//! every series is reduced as it arrives ([`series`]: min/max buckets, thinned paths,
//! histograms with merging bins), so the resident set does not grow with the log: measured
//! with `/usr/bin/time -v` on a 596 MB `--sim --scenario hover --duration 120` log with PNG
//! images, 661 MB max RSS before (the whole file read), 83 MB now — as for a 2 s log (78 MB,
//! the binary and its libraries) — and 1.3 s instead of 2.9 s.
//!
//! **Integrity.** The log is checked as it is read ([`quadd_log::integrity`], as replay and
//! `quadrs.read_log` do): a corrupted log (a damaged chunk: one flipped byte) is an error (exit
//! 2); a log cut short (SIGKILL, disk full) is drawn from its whole records; a damaged message
//! index or summary (which the report does not use) is named; messages of quadd's topics that
//! do not decode are counted per topic; when none decodes the report refuses the log (exit 2).
//! stderr and the page's header say each of these.

pub mod plot;
pub mod series;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Deserialize;

use plot::{Band, HLine, PALETTE, Series, Shading, TimePlot, esc};
use quadd_log::integrity::{Entry, LogCheckError, Scanner};
use quadd_log::recorder::{CommandJson, OUTCOME_METADATA, StateJson};
use quadd_log::topics;
use quadd_process::{CommandError, Outcome};
use series::{Decimated, Hist, Thinned};

/// A report failure.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The input cannot be read (exit 2).
    #[error("{path}: {source}")]
    Input {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The input is not an MCAP file (exit 2).
    #[error("{path}: not an MCAP file ({reason})")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The input is a corrupted MCAP file: a complete record is damaged (exit 2). A log that
    /// is merely cut short is read up to its last whole record instead.
    #[error("{path}: {reason}")]
    Corrupted {
        /// The file.
        path: PathBuf,
        /// What is damaged.
        reason: String,
    },
    /// Not one message of the topics the report draws decodes as quadd's format (exit 2).
    #[error(
        "{path}: none of its {messages} messages on quadd's topics decodes as quadd's format: \
         nothing to report"
    )]
    Undecodable {
        /// The file.
        path: PathBuf,
        /// The messages that did not decode.
        messages: u64,
    },
    /// The page cannot be written (exit 1).
    #[error("{path}: {source}")]
    Output {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl From<ReportError> for CommandError {
    fn from(e: ReportError) -> Self {
        match e {
            ReportError::Input { .. }
            | ReportError::NotMcap { .. }
            | ReportError::Corrupted { .. }
            | ReportError::Undecodable { .. } => CommandError::Usage(e.to_string()),
            ReportError::Output { path, source } => {
                quadd_process::paths::output_error(&path, source)
            }
        }
    }
}

/// Most events, mode changes and deadline-miss marks a report keeps (the rest are counted).
pub const MAX_KEPT_EVENTS: usize = 10_000;

/// Most `/link/*` topics, and fields per topic, a report draws.
pub const MAX_LINK_SERIES: usize = 32;

/// A state topic reduced for the plots: each of the 12 states (pinned order) as a
/// [`Decimated`] time series, and the position as a [`Thinned`] path.
#[derive(Debug, Default, Clone)]
pub struct States {
    /// The 12 states against time [s].
    pub x: [Decimated; 12],
    /// North, east, down [m], thinned in time order.
    pub path: Thinned<3>,
    /// Time of the last sample [s].
    pub last_t: Option<f64>,
}

impl States {
    fn push(&mut self, t: f64, v: &[f64; 12]) {
        for (c, v) in self.x.iter_mut().zip(v) {
            c.push(t, *v);
        }
        self.path.push([v[0], v[1], v[2]]);
        self.last_t = Some(t);
    }

    /// Samples read.
    #[must_use]
    pub fn len(&self) -> u64 {
        self.path.len()
    }

    /// Whether none was read.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.path.is_empty()
    }
}

/// The touchdown measured from the truth as it streams in: the first return to the resting
/// height (within 2 mm of the first sample's z) after take-off (10 cm above it).
#[derive(Debug, Clone, Copy, Default)]
pub struct TouchdownFinder {
    z0: Option<f64>,
    airborne: bool,
    prev_vz: f64,
    found: Option<(f64, f64, [f64; 2], f64)>,
}

impl TouchdownFinder {
    /// Takes the true state `x` at `t` [s].
    pub fn push(&mut self, t: f64, x: &[f64; 12]) {
        if self.found.is_some() {
            return;
        }
        let z = x[2];
        let z0 = *self.z0.get_or_insert(z);
        if self.airborne && z >= z0 - 0.002 {
            self.found = Some((t, x[0].hypot(x[1]), [x[0], x[1]], self.prev_vz.max(0.0)));
        } else if !self.airborne && z < z0 - 0.1 {
            self.airborne = true;
        }
        self.prev_vz = x[5];
    }

    /// (time [s], horizontal error from the pad [m], [north, east] [m], descent speed [m/s]
    /// — the last before it), once found.
    #[must_use]
    pub fn touchdown(&self) -> Option<(f64, f64, [f64; 2], f64)> {
        self.found
    }
}

#[derive(Deserialize)]
struct MarkerIn {
    t: f64,
    visible: bool,
    x: Option<f64>,
    y: Option<f64>,
    z: Option<f64>,
    reproj_err_px: Option<f64>,
}

#[derive(Deserialize)]
struct TimingIn {
    t: f64,
    period_us: f64,
    compute_us: f64,
    deadline_miss: bool,
}

#[derive(Deserialize)]
struct EventIn {
    t: f64,
    kind: String,
    value: Option<f64>,
}

#[derive(Deserialize)]
struct DetectionIn {
    t: f64,
    markers: Vec<serde::de::IgnoredAny>,
}

#[derive(Deserialize)]
struct BaroIn {
    t: f64,
    altitude_m: f64,
}

/// A `/link/*` topic: each numeric field against time [s].
pub type LinkTopic = BTreeMap<String, Decimated>;

/// Everything the report reads from a log, reduced to bounded size as it is read.
#[derive(Debug, Default)]
pub struct LogData {
    /// The `quadd` metadata (scenario, seed, config, ...).
    pub meta: BTreeMap<String, String>,
    /// The `quadd.outcome` metadata: how the run ended (`stop`, `exit_code`, `reason`), when
    /// the log records it.
    pub outcome: Option<BTreeMap<String, String>>,
    /// The `quadd.convert` metadata of a log `quadd convert` wrote from a MAVLink tlog.
    pub converted: Option<BTreeMap<String, String>>,
    /// `/truth/state` (sim).
    pub truth: Option<States>,
    /// `/estimate/state`.
    pub estimate: Option<States>,
    /// Estimate − truth of the ticks that have both: position (3), velocity (3), attitude
    /// (3, ψ wrapped to ±π).
    pub error: Option<[Decimated; 9]>,
    /// The touchdown measured from the truth.
    pub touchdown: Option<(f64, f64, [f64; 2], f64)>,
    /// `/control/command`: u [N] and Ω₁..Ω₄ [rad/s].
    pub command: [Decimated; 5],
    /// Time of the first and last command [s].
    pub command_span: Option<(f64, f64)>,
    /// Control mode changes (t [s], new mode), from the first command on.
    pub modes: Vec<(f64, f64)>,
    /// `/vision/marker`: visible (0/1), north, east, down [m], reprojection error [px].
    pub marker: [Decimated; 5],
    /// Frames with the marker visible.
    pub marker_visible: u64,
    /// `/vision/detection`: raw ArUco markers found per frame.
    pub detection: Decimated,
    /// `/loop/timing`: compute time [µs] against time.
    pub compute: Decimated,
    /// Tick periods [µs].
    pub period_hist: Hist,
    /// Tick compute times [µs].
    pub compute_hist: Hist,
    /// Tick compute time summed [s].
    pub compute_total_s: f64,
    /// Ticks with a deadline miss.
    pub misses: u64,
    /// Times of deadline misses [s] (thinned).
    pub miss_marks: Thinned<1>,
    /// `/baro`: altitude [m].
    pub baro: Decimated,
    /// `/events`: t, kind, value (the first [`MAX_KEPT_EVENTS`]).
    pub events: Vec<(f64, String, f64)>,
    /// Events beyond [`MAX_KEPT_EVENTS`], counted only.
    pub events_dropped: u64,
    /// Numeric fields of `/link/*` topics: topic → field → values.
    pub link: BTreeMap<String, LinkTopic>,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Messages of the topics the report draws that decoded.
    pub decoded: u64,
    /// Messages of a topic the report draws that did not decode (not quadd's format), per
    /// topic: counted, not drawn.
    pub undecodable: BTreeMap<String, u64>,
    /// Log times of the first and last message [ns].
    pub log_span_ns: Option<(u64, u64)>,
    /// Chunks not read (a compression quadd does not write).
    pub undecoded_chunks: u64,
    /// Set when the message stream ended in an error (a log cut by a crash): its text.
    pub truncated: Option<String>,
    /// Set when the log's index or summary is damaged (and was not used): its text.
    pub damage: Option<String>,
    /// The last truth sample, for pairing with the estimate of its tick.
    last_truth: Option<(f64, [f64; 12])>,
    finder: TouchdownFinder,
}

impl LogData {
    /// Messages read.
    #[must_use]
    pub fn messages(&self) -> u64 {
        self.counts.values().sum()
    }

    /// Messages that did not decode.
    #[must_use]
    pub fn undecoded(&self) -> u64 {
        self.undecodable.values().sum()
    }

    fn event(&mut self, t: f64, kind: String, value: f64) {
        if self.events.len() < MAX_KEPT_EVENTS {
            self.events.push((t, kind, value));
        } else {
            self.events_dropped += 1;
        }
    }

    /// Takes one message of `topic` logged at `log_time` [ns]; returns whether the topic is
    /// one the report draws and the message decoded (`None`: a topic it does not draw).
    fn message(&mut self, topic: &str, log_time: u64, data: &[u8]) -> Option<bool> {
        let ok = match topic {
            t if t == topics::TRUTH_STATE.log => {
                let s = serde_json::from_slice::<StateJson>(data).ok();
                if let Some(s) = &s {
                    let v = s.to_sample().state;
                    self.truth.get_or_insert_with(States::default).push(s.t, &v);
                    self.finder.push(s.t, &v);
                    self.last_truth = Some((s.t, v));
                }
                s.is_some()
            }
            t if t == topics::ESTIMATE_STATE.log => {
                let s = serde_json::from_slice::<StateJson>(data).ok();
                if let Some(s) = &s {
                    let v = s.to_sample().state;
                    self.estimate
                        .get_or_insert_with(States::default)
                        .push(s.t, &v);
                    if let Some((tt, tv)) = self.last_truth.take()
                        && tt.to_bits() == s.t.to_bits()
                    {
                        let err = self.error.get_or_insert_with(Default::default);
                        for (k, c) in err.iter_mut().enumerate() {
                            let mut d = v[k] - tv[k];
                            if k == 8 {
                                d = (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                                    - std::f64::consts::PI;
                            }
                            c.push(s.t, d);
                        }
                    }
                }
                s.is_some()
            }
            t if t == topics::CONTROL_COMMAND.log => {
                let c = serde_json::from_slice::<CommandJson>(data).ok();
                if let Some(c) = &c {
                    let v = [c.u, c.omega[0], c.omega[1], c.omega[2], c.omega[3]];
                    for (col, v) in self.command.iter_mut().zip(v) {
                        col.push(c.t, v);
                    }
                    self.command_span = Some(self.command_span.map_or((c.t, c.t), |s| (s.0, c.t)));
                    let mode = f64::from(c.mode);
                    // Modes are small integers, exact in f64.
                    if self.modes.last().is_none_or(|m| (m.1 - mode).abs() > 0.5)
                        && self.modes.len() < MAX_KEPT_EVENTS
                    {
                        self.modes.push((c.t, mode));
                    }
                }
                c.is_some()
            }
            t if t == topics::VISION_MARKER.log => {
                let k = serde_json::from_slice::<MarkerIn>(data).ok();
                if let Some(k) = &k {
                    let vis = k.visible;
                    let g = |v: Option<f64>| if vis { v.unwrap_or(f64::NAN) } else { f64::NAN };
                    let v = [
                        f64::from(u8::from(vis)),
                        g(k.x),
                        g(k.y),
                        g(k.z),
                        g(k.reproj_err_px),
                    ];
                    for (col, v) in self.marker.iter_mut().zip(v) {
                        col.push(k.t, v);
                    }
                    self.marker_visible += u64::from(vis);
                }
                k.is_some()
            }
            t if t == topics::VISION_DETECTION.log => {
                let k = serde_json::from_slice::<DetectionIn>(data).ok();
                if let Some(k) = &k {
                    self.detection.push(k.t, k.markers.len() as f64);
                }
                k.is_some()
            }
            t if t == topics::LOOP_TIMING.log => {
                let k = serde_json::from_slice::<TimingIn>(data).ok();
                if let Some(k) = &k {
                    self.compute.push(k.t, k.compute_us);
                    self.period_hist.push(k.period_us);
                    self.compute_hist.push(k.compute_us);
                    if k.compute_us.is_finite() {
                        self.compute_total_s += k.compute_us * 1e-6;
                    }
                    if k.deadline_miss {
                        self.misses += 1;
                        self.miss_marks.push([k.t]);
                    }
                }
                k.is_some()
            }
            t if t == topics::BARO.log => {
                let b = serde_json::from_slice::<BaroIn>(data).ok();
                if let Some(b) = &b {
                    self.baro.push(b.t, b.altitude_m);
                }
                b.is_some()
            }
            t if t == topics::EVENTS.log => {
                let e = serde_json::from_slice::<EventIn>(data).ok();
                let ok = e.is_some();
                if let Some(e) = e {
                    self.event(e.t, e.kind, e.value.unwrap_or(f64::NAN));
                }
                ok
            }
            t if t.starts_with("/link/") => {
                let Ok(serde_json::Value::Object(o)) = serde_json::from_slice(data) else {
                    return Some(false);
                };
                if !self.link.contains_key(t) && self.link.len() >= MAX_LINK_SERIES {
                    return Some(true);
                }
                let entry = self.link.entry(t.to_string()).or_default();
                let time = o
                    .get("t")
                    .and_then(serde_json::Value::as_f64)
                    .unwrap_or(log_time as f64 * 1e-9);
                for (k, v) in &o {
                    let x = match v {
                        serde_json::Value::Number(x) => x.as_f64(),
                        serde_json::Value::Bool(b) => Some(f64::from(u8::from(*b))),
                        _ => None,
                    };
                    if k == "t" || (!entry.contains_key(k) && entry.len() >= MAX_LINK_SERIES) {
                        continue;
                    }
                    if let Some(x) = x {
                        entry.entry(k.clone()).or_default().push(time, x);
                    }
                }
                true
            }
            _ => return None,
        };
        Some(ok)
    }
}

/// Reads `path` into [`LogData`], streaming it record by record ([`Scanner`]): only the
/// current chunk and the bounded reductions are held, whatever the log's size.
pub fn read_log(path: &Path) -> Result<LogData, ReportError> {
    let in_err = |source| ReportError::Input {
        path: path.to_path_buf(),
        source,
    };
    // Only regular files: `/dev/zero` or a FIFO would be read forever (or block).
    let meta = std::fs::metadata(path).map_err(in_err)?;
    if !meta.is_file() {
        return Err(in_err(std::io::Error::other(
            "not a regular file (a device, FIFO, socket or folder): report reads MCAP log files",
        )));
    }
    let file = std::fs::File::open(path).map_err(in_err)?;
    // The integrity check replay and Python run too, as the log is read: a corrupted log is
    // an error, a cut one is read up to its last whole record and the page says so.
    let check_err = |e: LogCheckError| match e {
        LogCheckError::NotMcap => ReportError::NotMcap {
            path: path.to_path_buf(),
            reason: "no MCAP magic at the start".into(),
        },
        LogCheckError::Io(why) => in_err(std::io::Error::other(why)),
        e @ LogCheckError::Corrupted { .. } => ReportError::Corrupted {
            path: path.to_path_buf(),
            reason: e.to_string(),
        },
    };
    let mut scanner =
        Scanner::new(std::io::BufReader::with_capacity(1 << 16, file)).map_err(check_err)?;
    let mut d = LogData::default();
    let total = scanner.len();
    let mut progress = quadd_process::progress::Progress::new(
        "report",
        quadd_process::progress::Unit::Bytes,
        Some(total as f64),
    );
    while let Some(entry) = scanner.next_entry().map_err(check_err)? {
        match entry {
            Entry::Metadata(m) => match m.name.as_str() {
                "quadd" => d.meta = m.metadata,
                OUTCOME_METADATA => d.outcome = Some(m.metadata),
                "quadd.convert" => d.converted = Some(m.metadata),
                _ => {}
            },
            Entry::Message {
                topic,
                log_time,
                data,
            } => {
                let topic = topic.to_string();
                *d.counts.entry(topic.clone()).or_default() += 1;
                d.log_span_ns = Some(d.log_span_ns.map_or((log_time, log_time), |(a, b)| {
                    (a.min(log_time), b.max(log_time))
                }));
                match d.message(&topic, log_time, data) {
                    Some(true) => d.decoded += 1,
                    Some(false) => *d.undecodable.entry(topic).or_default() += 1,
                    None => {}
                }
            }
            Entry::UndecodedChunk { .. } => d.undecoded_chunks += 1,
        }
        progress.update(scanner.position() as f64);
    }
    progress.finish();
    let checked = scanner.finish().map_err(check_err)?;
    if checked.truncated() {
        d.truncated = Some(format!(
            "the log was cut short (the writer was killed or the disk filled): its first {} of \
             {total} bytes, the whole records, are shown",
            checked.valid_len
        ));
    }
    d.damage = checked.damage();
    d.touchdown = d.finder.touchdown();
    Ok(d)
}

/// FNV-1a 64 of `s` (a short, stable fingerprint of the configuration text).
fn fnv1a(s: &str) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Light fill colors of the mission phases (by phase index).
const PHASE_COLORS: [&str; 15] = [
    "#eeeeee", "#fde0c5", "#fcd5b5", "#f9e79f", "#d5f5e3", "#aed6f1", "#d2b4de", "#a9dfbf",
    "#abebc6", "#f5cba7", "#f1948a", "#e6b0aa", "#85c1e9", "#d5d8dc", "#ec7063",
];
/// Colors of the control modes 1 and 2.
const MODE_COLORS: [&str; 2] = ["#5d6d7e", "#e67e22"];

fn phase_name(i: f64) -> String {
    let names = quadd_sim::scenario::PHASE_NAMES;
    if i.is_finite() && i >= 0.0 && (i as usize) < names.len() {
        names[i as usize].to_string()
    } else {
        format!("phase {i}")
    }
}

fn shading(d: &LogData, t_end: f64) -> Shading {
    let mut sh = Shading::default();
    let phases: Vec<(f64, f64)> = d
        .events
        .iter()
        .filter(|e| e.1 == "mission_phase")
        .map(|e| (e.0, e.2))
        .collect();
    if !phases.is_empty() {
        let t0 = d.command_span.map_or(0.0, |c| c.0);
        let mut list = vec![(t0, 0.0)];
        list.extend(phases);
        for (k, (t, p)) in list.iter().enumerate() {
            let t1 = list.get(k + 1).map_or(t_end, |n| n.0);
            let idx = if p.is_finite() && *p >= 0.0 {
                (*p as usize).min(PHASE_COLORS.len() - 1)
            } else {
                0
            };
            sh.phases.push(Band {
                t0: *t,
                t1,
                label: phase_name(*p),
                color: PHASE_COLORS[idx],
            });
        }
    }
    for (k, (t, m)) in d.modes.iter().enumerate() {
        let t1 = d.modes.get(k + 1).map_or(t_end, |n| n.0);
        sh.modes.push(mode_band(*t, t1, *m));
    }
    sh
}

fn mode_band(t0: f64, t1: f64, m: f64) -> Band {
    Band {
        t0,
        t1,
        label: format!("mode {m}"),
        color: MODE_COLORS[usize::from(m >= 2.0)],
    }
}

/// Half the side of the square about the touchdown point that holds every marker of the
/// logged `[pad]` [m] (the default pad without a configuration in the log).
fn pad_half_extent_m(cfg: Option<&toml::Table>) -> f64 {
    let pad: quadd_vision::pad::PadConfig = cfg
        .and_then(|c| c.get("pad"))
        .and_then(|p| p.clone().try_into().ok())
        .unwrap_or_default();
    pad.markers
        .iter()
        .map(|m| m.center_north_m.abs().max(m.center_east_m.abs()) + m.size_m / 2.0)
        .fold(0.0, f64::max)
}

fn cfg_f64(cfg: Option<&toml::Table>, section: &str, key: &str) -> Option<f64> {
    let v = cfg?.get(section)?.get(key)?;
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

/// Whether the log was flown in real time: its configuration says (`loop.realtime`), a
/// hardware log always is; `None` when the log does not say (no configuration).
fn realtime_of(cfg: Option<&toml::Table>, scenario: &str) -> Option<bool> {
    cfg.and_then(|c| c.get("loop")?.get("realtime")?.as_bool())
        .or_else(|| (scenario == "hardware").then_some(true))
}

/// A span in seconds with no negative zero.
fn secs(v: f64) -> String {
    format!("{:.2}", v.max(0.0) + 0.0)
}

/// The outcome row: from the log's `quadd.outcome` record, else from its events, else
/// "unknown" — never "completed" without a record that says so.
fn outcome_text(d: &LogData, scenario: &str) -> String {
    let last_phase = d
        .events
        .iter()
        .rev()
        .find(|e| e.1 == "mission_phase")
        .map(|e| phase_name(e.2));
    let phase = last_phase
        .as_ref()
        .map_or(String::new(), |p| format!("; last phase {p}"));
    if let Some(o) = &d.outcome {
        let stop = o.get("stop").map_or("?", String::as_str);
        let code = o.get("exit_code").map_or("?", String::as_str);
        let reason = o.get("reason").filter(|r| !r.is_empty());
        let why = reason.map_or(String::new(), |r| format!(": {r}"));
        return match stop {
            "completed" if scenario == "landing" && last_phase.as_deref() == Some("disarmed") => {
                format!("completed: landed, mission met (exit {code})")
            }
            "completed" => format!("completed: mission met (exit {code}{phase})"),
            "mission_failed" => format!("FAILED: mission not met (exit {code}{phase}){why}"),
            "signal" => format!("stopped by a signal (exit {code}{phase}){why}"),
            "failsafe" => format!("FAILED: failsafe (exit {code}{phase}){why}"),
            "control_law_failure" => format!("FAILED: control-law failure (exit {code}){why}"),
            "config_error" => format!("FAILED: configuration error (exit {code}){why}"),
            "prearm_failed" | "no_heartbeat" | "arm_refused" | "mode_refused"
            | "autopilot_settings" => format!("not flown: {stop} (exit {code}){why}"),
            other => format!("{other} (exit {code}){why}"),
        };
    }
    if d.converted.is_some() {
        return "— (a converted MAVLink log: no quadd run, no outcome)".into();
    }
    if d.messages() == 0 {
        return "— (empty log: no messages)".into();
    }
    let unrecorded = if d.truncated.is_some() {
        "the log was cut short before its run ended"
    } else {
        "this log does not record how its run ended (written before quadd.outcome)"
    };
    if let Some(f) = d.events.iter().find(|e| e.1.starts_with("failsafe")) {
        return format!("failsafe {} at t = {:.2} s{phase} ({unrecorded})", f.1, f.0);
    }
    if let Some(s) = d.events.iter().find(|e| e.1 == "stop_requested") {
        return format!(
            "stopped by signal {} at t = {:.2} s{phase} ({unrecorded})",
            s.2, s.0
        );
    }
    format!("unknown: {unrecorded}{phase}")
}

/// Renders the page of `d`; `source` names the log in the title.
pub fn render(d: &LogData, source: &str) -> String {
    let cfg_text = d.meta.get("config").cloned().unwrap_or_default();
    let cfg: Option<toml::Table> = toml::from_str(&cfg_text).ok();
    let cfg = cfg.as_ref();
    let log_span = d
        .log_span_ns
        .map(|(a, b)| (a as f64 * 1e-9, b as f64 * 1e-9));
    let (t_start, t_end) = d
        .command_span
        .or_else(|| d.estimate.as_ref().and_then(|e| e.last_t).map(|t| (0.0, t)))
        .or(log_span)
        .unwrap_or((0.0, 1.0));
    let t_range = (t_start, t_end.max(t_start + 1e-3));
    let sh = shading(d, t_end);
    let mut body = String::new();

    // ---- header
    let scenario = d.meta.get("scenario").map_or("?", String::as_str);
    let td = d.touchdown;
    let realtime = realtime_of(cfg, scenario);
    let duration = t_end - t_start;
    let misses = d.misses;
    let ticks = d.compute.len();
    let mut rows: Vec<(&str, String)> = vec![
        (
            "scenario",
            if d.converted.is_some() {
                "— (a converted MAVLink log)".into()
            } else {
                scenario.to_string()
            },
        ),
        (
            "seed",
            d.meta.get("seed").cloned().unwrap_or_else(|| "—".into()),
        ),
        (
            "profile",
            d.meta.get("profile").cloned().unwrap_or_else(|| "—".into()),
        ),
        (
            "config digest",
            if cfg_text.is_empty() {
                "— (no configuration in the log)".into()
            } else {
                format!("{:016x} (FNV-1a 64 of the logged TOML)", fnv1a(&cfg_text))
            },
        ),
        ("outcome", outcome_text(d, scenario)),
    ];
    match td {
        Some((t, err, ne, speed)) => {
            rows.push((
                "touchdown",
                format!(
                    "t = {t:.2} s, error {:.1} cm from the pad centre ([{:+.3}, {:+.3}] m N/E), \
                     speed {speed:.2} m/s (from the truth)",
                    err * 100.0,
                    ne[0],
                    ne[1]
                ),
            ));
        }
        None => rows.push((
            "touchdown",
            if d.truth.is_some() {
                "none (the vehicle did not return to the ground after take-off)".into()
            } else {
                "— (no truth in this log)".into()
            },
        )),
    }
    let messages = d.messages();
    rows.push((
        "duration",
        if messages == 0 {
            "— (empty log: no messages)".into()
        } else if d.converted.is_some() || d.command_span.is_none() {
            let (a, b) = log_span.unwrap_or((0.0, 0.0));
            format!(
                "{} s between the first and the last message ({messages} messages{})",
                secs(b - a),
                if d.converted.is_some() {
                    ", a converted MAVLink log: its tlog timestamps"
                } else {
                    ""
                }
            )
        } else {
            format!(
                "{} s, {ticks} ticks, {misses} deadline misses",
                secs(duration)
            )
        },
    ));
    rows.push((
        "wall time",
        match realtime {
            _ if ticks == 0 => "— (no /loop/timing in this log)".into(),
            Some(true) => format!(
                "{} s (real time: ticks paced on the wall clock)",
                secs(duration)
            ),
            Some(false) => format!(
                "not recorded (lockstep run); tick compute alone took {:.2} s — the run \
                 summary JSON has the wall time",
                d.compute_total_s
            ),
            None => "not recorded (the log has no configuration)".into(),
        },
    ));
    if let Some(v) = d.meta.get("version") {
        rows.push(("quadd version", v.clone()));
    }
    if let Some(v) = d.meta.get("device") {
        rows.push(("device", v.clone()));
    }
    if let Some(c) = &d.converted {
        rows.push((
            "converted from",
            c.get("source").cloned().unwrap_or_else(|| "?".into()),
        ));
    }
    if let Some(t) = &d.truncated {
        rows.push(("log", t.clone()));
    }
    if let Some(t) = &d.damage {
        rows.push(("log damage", t.clone()));
    }
    if let Some(u) = undecodable_text(d) {
        rows.push(("undecodable", u));
    }
    if d.undecoded_chunks > 0 {
        rows.push((
            "chunks not read",
            format!(
                "{} (a compression quadd does not write)",
                d.undecoded_chunks
            ),
        ));
    }
    body.push_str("<table class=\"hdr\">");
    for (k, v) in &rows {
        let _ = write!(body, "<tr><th>{}</th><td>{}</td></tr>", esc(k), esc(v));
    }
    body.push_str("</table>\n");

    // ---- phase / mode key
    if !sh.phases.is_empty() || !sh.modes.is_empty() {
        body.push_str("<p class=\"key\">Shading: ");
        let mut seen = Vec::new();
        for b in &sh.phases {
            if !seen.contains(&b.label) {
                let _ = write!(
                    body,
                    "<span style=\"background:{}\">{}</span> ",
                    b.color,
                    esc(&b.label)
                );
                seen.push(b.label.clone());
            }
        }
        body.push_str(" &nbsp; strip on top: ");
        for (i, c) in MODE_COLORS.iter().enumerate() {
            let _ = write!(
                body,
                "<span style=\"background:{c};color:#fff\">mode {}</span> ",
                i + 1
            );
        }
        body.push_str("</p>\n");
    }

    let pad_half = pad_half_extent_m(cfg);
    let tp = |id: &str, title: &str, y: &str, series: Vec<Series>, hl: Vec<HLine>| {
        plot::time_plot(
            &TimePlot {
                id,
                title,
                y_label: y,
                series,
                hlines: hl,
                marks: vec![],
                t_range,
            },
            &sh,
        )
    };
    let line = |label: &str, s: &Decimated, color: &'static str| {
        let (t, y) = s.points();
        Series::line(label, t, y, color)
    };
    let neg = |label: &str, s: &Decimated, color: &'static str| {
        let (t, y) = s.points();
        Series::line(label, t, y.iter().map(|v| -v).collect(), color)
    };

    // ---- path
    body.push_str("<h2>Path</h2><div class=\"row\">");
    let truth_path = d
        .truth
        .as_ref()
        .map(|tr| [tr.path.column(0), tr.path.column(1), tr.path.column(2)]);
    let est_path = d
        .estimate
        .as_ref()
        .map(|e| [e.path.column(0), e.path.column(1), e.path.column(2)]);
    let mut paths = Vec::new();
    if let Some(p) = &truth_path {
        paths.push((
            "truth",
            PALETTE[1],
            false,
            [&p[0][..], &p[1][..], &p[2][..]],
        ));
    }
    if let Some(p) = &est_path {
        paths.push((
            "estimate",
            PALETTE[0],
            d.truth.is_some(),
            [&p[0][..], &p[1][..], &p[2][..]],
        ));
    }
    body.push_str(&plot::path_3d(
        "fig-path3d",
        "3-D path (NED, pad at the origin; shadow on the ground)",
        &paths,
        pad_half,
    ));
    let mut top = Vec::new();
    if let Some(p) = &truth_path {
        top.push(Series::line(
            "truth",
            p[0].clone(),
            p[1].clone(),
            PALETTE[1],
        ));
    }
    if let Some(p) = &est_path {
        let s = Series::line("estimate", p[0].clone(), p[1].clone(), PALETTE[0]);
        top.push(if d.truth.is_some() { s.dashed() } else { s });
    }
    body.push_str(&plot::top_view(
        "fig-top",
        "Top view (north up), pad shaded",
        &top,
        pad_half,
    ));
    body.push_str("</div>\n");

    // ---- altitude and vertical speed
    body.push_str("<h2>Altitude and vertical speed</h2>");
    let mut alt = Vec::new();
    let mut vs = Vec::new();
    if !d.baro.is_empty() {
        // Drawn first, under the estimate and truth: it is the noisiest.
        alt.push(line("barometer", &d.baro, "#9fd8a0"));
    }
    if let Some(e) = &d.estimate {
        alt.push(neg("h estimate", &e.x[2], PALETTE[0]));
        vs.push(neg("climb rate estimate", &e.x[5], PALETTE[0]));
    }
    if let Some(tr) = &d.truth {
        alt.push(neg("h truth", &tr.x[2], PALETTE[1]).dashed());
        vs.push(neg("climb rate truth", &tr.x[5], PALETTE[1]).dashed());
    }
    body.push_str(&tp("fig-alt", "Altitude h = −z", "h [m]", alt, vec![]));
    body.push_str(&tp(
        "fig-vs",
        "Vertical speed (climb rate −vz)",
        "−vz [m/s]",
        vs,
        vec![],
    ));

    // ---- attitude and rates
    body.push_str(
        "<h2>Attitude and rates</h2><p class=\"note\">Estimate (solid) and truth (dashed, sim \
         only). The log carries no attitude setpoint (the controller computes moments from the \
         state error directly), so no setpoint is drawn.</p>",
    );
    let names = ["φ roll", "θ pitch", "ψ yaw", "p", "q", "r"];
    for (group, (id, title, unit)) in [
        ("fig-att", "Euler angles (ZYX)", "[rad]"),
        ("fig-rates", "Body rates (FRD)", "[rad/s]"),
    ]
    .into_iter()
    .enumerate()
    {
        let mut s = Vec::new();
        for k in 0..3 {
            let i = 6 + group * 3 + k;
            if let Some(e) = &d.estimate {
                s.push(line(names[group * 3 + k], &e.x[i], PALETTE[k]));
            }
            if let Some(tr) = &d.truth {
                s.push(
                    line(
                        &format!("{} truth", names[group * 3 + k]),
                        &tr.x[i],
                        PALETTE[k],
                    )
                    .dashed(),
                );
            }
        }
        body.push_str(&tp(id, title, unit, s, vec![]));
    }

    // ---- estimator error
    body.push_str("<h2>Estimator error</h2>");
    match &d.error {
        Some(err) => {
            body.push_str(
                "<p class=\"note\">Estimate − truth. This log carries no estimator covariance \
                 (no σ topic), so the ±3σ bounds cannot be drawn.</p>",
            );
            let group = |names: [&str; 3], first: usize| -> Vec<Series> {
                (0..3)
                    .map(|k| line(names[k], &err[first + k], PALETTE[k]))
                    .collect()
            };
            body.push_str(&tp(
                "fig-err-pos",
                "Position error",
                "[m]",
                group(["north x", "east y", "down z"], 0),
                vec![],
            ));
            body.push_str(&tp(
                "fig-err-vel",
                "Velocity error",
                "[m/s]",
                group(["vx", "vy", "vz"], 3),
                vec![],
            ));
            body.push_str(&tp(
                "fig-err-att",
                "Attitude error (ψ wrapped to ±π)",
                "[rad]",
                group(["φ", "θ", "ψ"], 6),
                vec![],
            ));
        }
        None => body.push_str(
            "<p class=\"note\">No truth in this log (hardware), so the estimator error cannot \
             be shown; the log carries no estimator covariance either.</p>",
        ),
    }

    // ---- vision
    body.push_str("<h2>Marker visibility and detections</h2>");
    let frames = d.marker[0].len();
    if frames == 0 && d.detection.is_empty() {
        let _ = write!(
            body,
            "<p class=\"note\">{}</p>",
            missing(
                d,
                &[topics::VISION_MARKER.log, topics::VISION_DETECTION.log],
                "camera topics"
            )
        );
    } else {
        let _ = write!(
            body,
            "<p class=\"note\">{frames} camera frames, marker visible in {} ({:.0} %).</p>",
            d.marker_visible,
            100.0 * d.marker_visible as f64 / frames.max(1) as f64
        );
        let mut s = vec![line("marker visible (0/1)", &d.marker[0], PALETTE[2]).step()];
        if !d.detection.is_empty() {
            s.push(line("raw ArUco detections", &d.detection, PALETTE[3]).step());
        }
        body.push_str(&tp(
            "fig-vis",
            "Visibility and detections per frame",
            "[-]",
            s,
            vec![],
        ));
        let rel = (0..3)
            .map(|k| line(["north", "east", "down"][k], &d.marker[1 + k], PALETTE[k]))
            .collect();
        body.push_str(&tp(
            "fig-marker",
            "Marker relative to the vehicle (NED)",
            "[m]",
            rel,
            vec![],
        ));
        body.push_str(&tp(
            "fig-reproj",
            "Marker reprojection error (RMS of the corners)",
            "[px]",
            vec![line("reprojection error", &d.marker[4], PALETTE[4])],
            vec![],
        ));
    }

    // ---- actuators
    body.push_str("<h2>Thrust and rotor speeds</h2>");
    if d.command[0].is_empty() {
        let _ = write!(
            body,
            "<p class=\"note\">{}</p>",
            missing(
                d,
                &[topics::CONTROL_COMMAND.log],
                topics::CONTROL_COMMAND.log
            )
        );
    } else {
        body.push_str(&tp(
            "fig-thrust",
            "Total thrust u",
            "[N]",
            vec![line("u", &d.command[0], PALETTE[0])],
            vec![],
        ));
        let rotors = (0..4)
            .map(|k| line(&format!("Ω{}", k + 1), &d.command[1 + k], PALETTE[k]))
            .collect();
        let mut hl = Vec::new();
        if let Some(v) = cfg_f64(cfg, "vehicle", "rotor_speed_max_rad_s") {
            hl.push(HLine {
                y: v,
                label: format!("max {v:.0}"),
                color: "#c0392b",
            });
        }
        if let Some(v) = cfg_f64(cfg, "vehicle", "rotor_speed_min_rad_s") {
            hl.push(HLine {
                y: v,
                label: format!("min {v:.0}"),
                color: "#c0392b",
            });
        }
        body.push_str(&tp(
            "fig-rotors",
            "Rotor speeds against their limits",
            "[rad/s]",
            rotors,
            hl,
        ));
    }

    // ---- timing
    body.push_str("<h2>Loop timing</h2>");
    if ticks == 0 {
        let _ = write!(
            body,
            "<p class=\"note\">{}</p>",
            missing(d, &[topics::LOOP_TIMING.log], topics::LOOP_TIMING.log)
        );
    } else {
        let rate = cfg_f64(cfg, "loop", "rate_hz").unwrap_or(200.0);
        let period = 1e6 / rate;
        let _ = write!(
            body,
            "<p class=\"note\">{ticks} ticks, {misses} deadline misses; nominal period {period:.0} µs.{}</p><div class=\"row\">",
            if realtime == Some(false) {
                " Lockstep run: the period is simulated, the compute time is wall clock."
            } else {
                ""
            }
        );
        body.push_str(&plot::histogram(
            "fig-period",
            "Tick period",
            "period [µs]",
            &d.period_hist.weighted(),
            60,
            Some((period, "nominal")),
        ));
        body.push_str(&plot::histogram(
            "fig-compute",
            "Tick compute time",
            "compute [µs]",
            &d.compute_hist.weighted(),
            60,
            Some((period, "period")),
        ));
        body.push_str("</div>");
        body.push_str(&plot::time_plot(
            &TimePlot {
                id: "fig-misses",
                title: "Compute time per tick; deadline misses as red ticks on the top edge",
                y_label: "[µs]",
                series: vec![line("compute", &d.compute, PALETTE[0])],
                hlines: vec![HLine {
                    y: period,
                    label: "period".into(),
                    color: "#c0392b",
                }],
                marks: d.miss_marks.column(0),
                t_range,
            },
            &sh,
        ));
    }

    // ---- link
    body.push_str("<h2>Link health</h2>");
    let link_events = d
        .events
        .iter()
        .filter(|e| e.1.contains("link") || e.1 == "armed")
        .count();
    if d.link.is_empty() {
        let _ = write!(
            body,
            "<p class=\"note\">No <code>/link/*</code> topic in this log ({}).{}</p>",
            if scenario == "hardware" {
                "a hardware run of this version logs link events only"
            } else {
                "not a hardware run"
            },
            if link_events == 0 {
                String::new()
            } else {
                format!(" Link events: {link_events}.")
            }
        );
    } else {
        for (i, (topic, fields)) in d.link.iter().enumerate() {
            let s = fields
                .iter()
                .enumerate()
                .map(|(k, (name, v))| line(name, v, PALETTE[k % PALETTE.len()]))
                .collect();
            body.push_str(&tp(&format!("fig-link-{i}"), topic, "[-]", s, vec![]));
        }
    }

    // ---- events
    body.push_str("<h2>Events</h2>");
    if d.events.is_empty() {
        body.push_str("<p class=\"note\">No events.</p>");
    } else {
        body.push_str("<table class=\"ev\"><tr><th>t [s]</th><th>event</th><th>value</th></tr>");
        for (t, kind, v) in &d.events {
            let value = if kind == "mission_phase" {
                phase_name(*v)
            } else if v.is_finite() {
                format!("{v}")
            } else {
                "—".into()
            };
            let _ = write!(
                body,
                "<tr><td>{t:.3}</td><td>{}</td><td>{}</td></tr>",
                esc(kind),
                esc(&value)
            );
        }
        body.push_str("</table>");
        if d.events_dropped > 0 {
            let _ = write!(
                body,
                "<p class=\"note\">… and {} more events (the first {MAX_KEPT_EVENTS} are listed).</p>",
                d.events_dropped
            );
        }
    }

    // ---- topics
    body.push_str(
        "<h2>Topics</h2><table class=\"ev\"><tr><th>topic</th><th>messages</th>\
         <th>undecodable</th></tr>",
    );
    for (t, n) in &d.counts {
        let _ = write!(
            body,
            "<tr><td>{}</td><td>{n}</td><td>{}</td></tr>",
            esc(t),
            d.undecodable.get(t).copied().unwrap_or(0)
        );
    }
    body.push_str("</table>");
    if d.counts.is_empty() {
        body.push_str("<p class=\"note\">The log holds no messages.</p>");
    }

    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width\">\
         <title>quadd flight review: {title}</title><style>{CSS}</style></head><body>\
         <h1>quadd flight review <small>{title}</small></h1>\n{body}\
         <p class=\"foot\">Written by quadd {version} (<code>quadd report</code>). Self-contained: \
         no scripts, no external resources.</p></body></html>\n",
        title = esc(source),
        version = env!("CARGO_PKG_VERSION"),
    )
}

/// The undecodable messages, per topic, when any.
fn undecodable_text(d: &LogData) -> Option<String> {
    let n = d.undecoded();
    (n > 0).then(|| {
        let per: Vec<String> = d
            .undecodable
            .iter()
            .map(|(t, k)| format!("{t}: {k} of {}", d.counts.get(t).copied().unwrap_or(0)))
            .collect();
        format!(
            "{n} messages did not decode as quadd's format ({}): counted, not drawn",
            per.join(", ")
        )
    })
}

/// Why a section has nothing to draw: no message of `topics`, or messages that did not decode.
fn missing(d: &LogData, topics: &[&str], what: &str) -> String {
    let logged: u64 = topics.iter().filter_map(|t| d.counts.get(*t)).sum();
    let bad: u64 = topics.iter().filter_map(|t| d.undecodable.get(*t)).sum();
    if logged == 0 {
        format!("No {what} in this log.")
    } else {
        format!("{logged} {what} messages in this log, {bad} of them undecodable: nothing to draw.")
    }
}

const CSS: &str = "body{font:14px/1.4 system-ui,sans-serif;margin:16px 24px;color:#222;max-width:1000px}\
h1{font-size:22px;margin:0 0 8px}h1 small{color:#777;font-weight:normal;font-size:14px}\
h2{font-size:17px;margin:22px 0 4px;border-bottom:1px solid #ddd}\
table.hdr th{text-align:left;padding:1px 14px 1px 0;color:#555;font-weight:600}\
table.ev{border-collapse:collapse}table.ev td,table.ev th{border:1px solid #ddd;padding:1px 8px;text-align:left}\
figure{margin:6px 0}figcaption{font-weight:600;font-size:13px}\
.row{display:flex;flex-wrap:wrap;gap:12px}.note{color:#555;margin:4px 0}\
.key span{padding:0 5px;margin-right:2px;border-radius:3px;font-size:12px}\
svg .tk{font-size:10px;fill:#555}svg .ax{font-size:11px;fill:#333}svg .lg{font-size:11px;fill:#333}\
svg .bd{font-size:9px;fill:#666}.foot{color:#888;font-size:12px;margin-top:24px}";

/// The default output of `input`: the same path with the extension `.html`.
pub fn default_output(input: &Path) -> PathBuf {
    input.with_extension("html")
}

/// `quadd report`: reads the log, writes the page, prints where and how big.
pub fn command(input: &Path, output: Option<&Path>) -> Result<Outcome, CommandError> {
    let option = if output.is_some() {
        "-o"
    } else {
        "the default output (give -o FILE.html)"
    };
    let output = output.map_or_else(|| default_output(input), Path::to_path_buf);
    // Before anything is read or written: not the input however spelled, a regular input, a
    // creatable output (exit 2).
    quadd_process::paths::check_input_output(input, option, &output)?;
    let t0 = Instant::now();
    let d = read_log(input)?;
    let name = input.file_name().map_or_else(
        || input.display().to_string(),
        |n| n.to_string_lossy().into(),
    );
    let warn =
        |t: &str| quadd_files::output::warn(&format!("quadd report: {}: {t}", input.display()));
    if let Some(t) = &d.truncated {
        warn(t);
    }
    if let Some(t) = &d.damage {
        warn(&format!("the log is damaged: {t}"));
    }
    if let Some(t) = undecodable_text(&d) {
        warn(&t);
    }
    if d.messages() == 0 {
        warn("the log holds no messages: the page says so and draws nothing");
    }
    if d.undecoded() > 0 && d.decoded == 0 {
        return Err(ReportError::Undecodable {
            path: input.to_path_buf(),
            messages: d.undecoded(),
        }
        .into());
    }
    let html = render(&d, &name);
    // Whole or not at all: a temporary file beside the page, renamed when complete; a stop
    // signal before the rename leaves the earlier page (or none).
    let out_err = |source| ReportError::Output {
        path: output.clone(),
        source,
    };
    let mut page = quadd_files::AtomicFile::create(&output).map_err(out_err)?;
    std::io::Write::write_all(&mut page, html.as_bytes()).map_err(out_err)?;
    if let Some(signal) = quadd_process::signals::stop_requested() {
        drop(page);
        quadd_files::output::warn(&format!(
            "quadd report: stopped by signal {signal}; {} left as it was",
            output.display()
        ));
        quadd_process::signals::release().map_err(CommandError::restoring_signals)?;
        // Not reached: release() raised the signal again.
        return Err(CommandError::Usage(format!("stopped by signal {signal}")));
    }
    page.commit().map_err(out_err)?;
    println!(
        "quadd report: {} -> {} ({:.2} MB, {} figures) in {:.3} s",
        input.display(),
        output.display(),
        html.len() as f64 * 1e-6,
        html.matches("<figure").count(),
        t0.elapsed().as_secs_f64()
    );
    Ok(Outcome::Success)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touchdown_of(z: &[f64], vz: &[f64], n: f64, e: f64) -> Option<(f64, f64, [f64; 2], f64)> {
        let mut f = TouchdownFinder::default();
        for (i, (z, vz)) in z.iter().zip(vz).enumerate() {
            let mut x = [0.0; 12];
            x[0] = n;
            x[1] = e;
            x[2] = *z;
            x[5] = *vz;
            f.push(i as f64 * 0.1, &x);
        }
        f.touchdown()
    }

    #[test]
    fn touchdown_is_the_first_return_to_rest_after_take_off() {
        // GIVEN a truth that rests at z = -0.15, climbs to -1.15 and comes down at 0.3 m/s
        let z = [-0.15, -0.15, -0.6, -1.15, -0.8, -0.45, -0.16, -0.15, -0.15];
        let vz = [0.0, 0.0, -1.0, 0.0, 0.3, 0.3, 0.3, 0.0, 0.0];
        // THEN touchdown is at the 8th sample, 5 cm from the pad, at the last descent rate.
        let (t, err, ne, speed) = touchdown_of(&z, &vz, 0.03, -0.04).unwrap();
        assert!((t - 0.7).abs() < 1e-12);
        assert!((err - 0.05).abs() < 1e-12);
        assert_eq!(ne, [0.03, -0.04]);
        assert_eq!(speed, 0.3);
        // and a flight that never came down has none.
        assert!(touchdown_of(&z[..5], &vz[..5], 0.0, 0.0).is_none());
    }

    #[test]
    fn a_file_that_is_not_mcap_is_a_usage_error() {
        let p = std::env::temp_dir().join(format!("quadd-report-{}.mcap", std::process::id()));
        std::fs::write(&p, b"hello, not an mcap file").unwrap();
        let e = read_log(&p).unwrap_err();
        assert!(matches!(e, ReportError::NotMcap { .. }));
        assert_eq!(CommandError::from(e).exit_code(), 2);
        let _ = std::fs::remove_file(p);
    }
}
