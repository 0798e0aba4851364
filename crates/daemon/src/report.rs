//! `quadd report FILE.mcap [-o FILE.html]`: the flight review of one quadd log (sim, hardware,
//! any scenario) as one self-contained HTML page — no script, no style sheet, no font or image
//! is fetched: styles and figures are inline, so the page opens offline and can be mailed.
//!
//! What it shows, from what the log carries (`docs/log-topics.md`, the `quadd` MCAP metadata):
//! * **Header**: scenario, seed, profile, version, a digest of the configuration (FNV-1a 64 of
//!   the TOML in the metadata), the outcome (the last mission phase and any failsafe event),
//!   touchdown error and speed (sim: from `/truth/state` — the first return to the resting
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
//! gives a page well under 3 MB. A file that is not MCAP is a usage error (exit 2). The log is
//! checked first ([`crate::log_integrity`], as replay and `quadrs.read_log` do): a corrupted
//! log (a damaged chunk: one flipped byte) is an error (exit 2); a log cut short (SIGKILL, disk
//! full) is drawn from its whole records, and both stderr and the page's header say so.

pub mod plot;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Deserialize;

use crate::recorder::{CommandJson, StateJson};
use crate::run::{DaemonError, Outcome};
use crate::topics;
use plot::{Band, HLine, PALETTE, Series, Shading, TimePlot, esc};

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
    /// The page cannot be written (exit 1).
    #[error("{path}: {source}")]
    Output {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl From<ReportError> for DaemonError {
    fn from(e: ReportError) -> Self {
        match e {
            ReportError::Input { .. }
            | ReportError::NotMcap { .. }
            | ReportError::Corrupted { .. } => DaemonError::Usage(e.to_string()),
            ReportError::Output { path, source } => crate::paths::output_error(&path, source),
        }
    }
}

/// Columns of a state topic, pinned order.
#[derive(Debug, Default, Clone)]
pub struct States {
    /// Time [s].
    pub t: Vec<f64>,
    /// The 12 states, one column each.
    pub x: [Vec<f64>; 12],
}

impl States {
    fn push(&mut self, s: &StateJson) {
        self.t.push(s.t);
        let v = s.to_sample().state;
        for (c, v) in self.x.iter_mut().zip(v) {
            c.push(v);
        }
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
    ok: bool,
    markers: Vec<serde::de::IgnoredAny>,
}

/// A `/link/*` topic: sample times [s] and numeric field columns (NaN where a sample lacks
/// the field).
pub type LinkTopic = (Vec<f64>, BTreeMap<String, Vec<f64>>);

/// Everything the report reads from a log.
#[derive(Debug, Default)]
pub struct LogData {
    /// The `quadd` metadata (scenario, seed, config, ...).
    pub meta: BTreeMap<String, String>,
    /// `/truth/state` (sim).
    pub truth: Option<States>,
    /// `/estimate/state`.
    pub estimate: Option<States>,
    /// `/control/command`: t, mode, u, Ω₁..Ω₄.
    pub command: Vec<[f64; 7]>,
    /// `/vision/marker`: t, visible, x, y, z, reprojection error.
    pub marker: Vec<[f64; 6]>,
    /// `/vision/detection`: t, ok, markers found.
    pub detection: Vec<[f64; 3]>,
    /// `/loop/timing`: t, period [µs], compute [µs], miss.
    pub timing: Vec<[f64; 4]>,
    /// `/baro`: t, altitude [m].
    pub baro: Vec<[f64; 2]>,
    /// `/events`: t, kind, value.
    pub events: Vec<(f64, String, f64)>,
    /// Numeric fields of `/link/*` topics: topic → (t, field → values).
    pub link: BTreeMap<String, LinkTopic>,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Set when the message stream ended in an error (a log cut by a crash): its text.
    pub truncated: Option<String>,
}

/// Reads `path` into [`LogData`].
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
    let bytes = std::fs::read(path).map_err(in_err)?;
    // The integrity check replay and Python run too: a corrupted log is an error, a cut one is
    // read up to its last whole record and the page says so.
    let checked = match crate::log_integrity::check(&bytes) {
        Ok(c) => c,
        Err(crate::log_integrity::LogCheckError::NotMcap) => {
            return Err(ReportError::NotMcap {
                path: path.to_path_buf(),
                reason: "no MCAP magic at the start".into(),
            });
        }
        Err(e) => {
            return Err(ReportError::Corrupted {
                path: path.to_path_buf(),
                reason: e.to_string(),
            });
        }
    };
    let mut d = LogData::default();
    if checked.truncated() {
        d.truncated = Some(format!(
            "the log was cut short (the writer was killed or the disk filled): its first {} of {} \
             bytes, the whole records, are shown",
            checked.valid_len,
            bytes.len()
        ));
    }
    let bytes = &bytes[..checked.valid_len];
    let opts = mcap::read::Options::IgnoreEndMagic.into();
    let not_mcap = |e: mcap::McapError| ReportError::NotMcap {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    // Metadata records (linear scan: works on logs without a summary section too).
    for rec in mcap::read::LinearReader::new_with_options(bytes, opts).map_err(not_mcap)? {
        match rec {
            Ok(mcap::records::Record::Metadata(m)) if m.name == "quadd" => d.meta = m.metadata,
            Ok(_) => {}
            Err(_) => break,
        }
    }
    let mut truth = States::default();
    let mut estimate = States::default();
    for m in mcap::MessageStream::new_with_options(bytes, opts).map_err(not_mcap)? {
        let m = match m {
            Ok(m) => m,
            // The prefix holds only whole, checked records: an error here is damage the chunk
            // checks cannot see (a record that does not parse inside a chunk whose CRC is 0).
            Err(e) => {
                return Err(ReportError::Corrupted {
                    path: path.to_path_buf(),
                    reason: format!("the log is corrupted: {e}"),
                });
            }
        };
        let topic = m.channel.topic.as_str();
        *d.counts.entry(topic.to_string()).or_default() += 1;
        let data = &m.data[..];
        match topic {
            t if t == topics::TRUTH_STATE.log => {
                if let Ok(s) = serde_json::from_slice::<StateJson>(data) {
                    truth.push(&s);
                }
            }
            t if t == topics::ESTIMATE_STATE.log => {
                if let Ok(s) = serde_json::from_slice::<StateJson>(data) {
                    estimate.push(&s);
                }
            }
            t if t == topics::CONTROL_COMMAND.log => {
                if let Ok(c) = serde_json::from_slice::<CommandJson>(data) {
                    let o = c.omega;
                    d.command
                        .push([c.t, f64::from(c.mode), c.u, o[0], o[1], o[2], o[3]]);
                }
            }
            t if t == topics::VISION_MARKER.log => {
                if let Ok(k) = serde_json::from_slice::<MarkerIn>(data) {
                    let nan = f64::NAN;
                    let vis = k.visible;
                    let g = |v: Option<f64>| if vis { v.unwrap_or(nan) } else { nan };
                    d.marker.push([
                        k.t,
                        f64::from(u8::from(vis)),
                        g(k.x),
                        g(k.y),
                        g(k.z),
                        g(k.reproj_err_px),
                    ]);
                }
            }
            t if t == topics::VISION_DETECTION.log => {
                if let Ok(k) = serde_json::from_slice::<DetectionIn>(data) {
                    d.detection
                        .push([k.t, f64::from(u8::from(k.ok)), k.markers.len() as f64]);
                }
            }
            t if t == topics::LOOP_TIMING.log => {
                if let Ok(k) = serde_json::from_slice::<TimingIn>(data) {
                    d.timing.push([
                        k.t,
                        k.period_us,
                        k.compute_us,
                        f64::from(u8::from(k.deadline_miss)),
                    ]);
                }
            }
            t if t == topics::BARO.log => {
                if let Ok(v) = serde_json::from_slice::<serde_json::Value>(data)
                    && let (Some(t), Some(a)) = (v["t"].as_f64(), v["altitude_m"].as_f64())
                {
                    d.baro.push([t, a]);
                }
            }
            t if t == topics::EVENTS.log => {
                if let Ok(e) = serde_json::from_slice::<EventIn>(data) {
                    d.events.push((e.t, e.kind, e.value.unwrap_or(f64::NAN)));
                }
            }
            t if t.starts_with("/link/") => {
                if let Ok(serde_json::Value::Object(o)) = serde_json::from_slice(data) {
                    let entry = d.link.entry(t.to_string()).or_default();
                    let time = o
                        .get("t")
                        .and_then(serde_json::Value::as_f64)
                        .unwrap_or(m.log_time as f64 * 1e-9);
                    entry.0.push(time);
                    let n = entry.0.len();
                    for (k, v) in &o {
                        if k == "t" {
                            continue;
                        }
                        let x = match v {
                            serde_json::Value::Number(x) => x.as_f64(),
                            serde_json::Value::Bool(b) => Some(f64::from(u8::from(*b))),
                            _ => None,
                        };
                        if let Some(x) = x {
                            let col = entry.1.entry(k.clone()).or_default();
                            col.resize(n - 1, f64::NAN);
                            col.push(x);
                        }
                    }
                }
            }
            _ => {}
        }
    }
    d.truth = (!truth.t.is_empty()).then_some(truth);
    d.estimate = (!estimate.t.is_empty()).then_some(estimate);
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

/// The touchdown measured from the truth: (time [s], horizontal error from the pad [m],
/// [north, east] [m], descent speed [m/s]).
pub fn touchdown(truth: &States) -> Option<(f64, f64, [f64; 2], f64)> {
    let z = &truth.x[2];
    let z0 = *z.first()?;
    let airborne = z.iter().position(|v| *v < z0 - 0.1)?;
    let i = (airborne..z.len()).find(|&i| z[i] >= z0 - 0.002)?;
    let speed = truth.x[5][i.saturating_sub(1)].max(0.0);
    let (n, e) = (truth.x[0][i], truth.x[1][i]);
    Some((truth.t[i], n.hypot(e), [n, e], speed))
}

fn col<const N: usize>(rows: &[[f64; N]], k: usize) -> Vec<f64> {
    rows.iter().map(|r| r[k]).collect()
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
        let t0 = d.command.first().map_or(0.0, |c| c[0]);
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
    let mut start: Option<(f64, f64)> = None;
    for c in &d.command {
        match start {
            // Modes are small integers, exact in f64.
            Some((_, m)) if (m - c[1]).abs() < 0.5 => {}
            Some((t, m)) => {
                sh.modes.push(mode_band(t, c[0], m));
                start = Some((c[0], c[1]));
            }
            None => start = Some((c[0], c[1])),
        }
    }
    if let Some((t, m)) = start {
        sh.modes.push(mode_band(t, t_end, m));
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

/// Renders the page of `d`; `source` names the log in the title.
pub fn render(d: &LogData, source: &str) -> String {
    let cfg_text = d.meta.get("config").cloned().unwrap_or_default();
    let cfg: Option<toml::Table> = toml::from_str(&cfg_text).ok();
    let cfg = cfg.as_ref();
    let t_end = d
        .command
        .last()
        .map(|c| c[0])
        .or_else(|| d.estimate.as_ref().and_then(|e| e.t.last().copied()))
        .unwrap_or(1.0);
    let t_start = d.command.first().map_or(0.0, |c| c[0]);
    let t_range = (t_start, t_end.max(t_start + 1e-3));
    let sh = shading(d, t_end);
    let mut body = String::new();

    // ---- header
    let scenario = d.meta.get("scenario").map_or("?", String::as_str);
    let failsafes: Vec<&(f64, String, f64)> = d
        .events
        .iter()
        .filter(|e| e.1.starts_with("failsafe"))
        .collect();
    let last_phase = d
        .events
        .iter()
        .rev()
        .find(|e| e.1 == "mission_phase")
        .map(|e| phase_name(e.2));
    let td = d.truth.as_ref().and_then(touchdown);
    let outcome = if let Some(f) = failsafes.first() {
        format!("FAILED: {} at t = {:.2} s", f.1, f.0)
    } else {
        match (&last_phase, scenario) {
            (Some(p), "landing") if p == "disarmed" && td.is_some() => "landed".into(),
            (Some(p), "landing") if p == "disarmed" => "landed (disarmed)".into(),
            (Some(p), "landing") => format!("did not land (last phase {p})"),
            (Some(p), _) => format!("completed (last phase {p})"),
            (None, _) => "completed".into(),
        }
    };
    let realtime = cfg
        .and_then(|c| c.get("loop")?.get("realtime")?.as_bool())
        .unwrap_or(scenario == "hardware");
    let duration = t_end - t_start;
    let misses = d.timing.iter().filter(|r| r[3] > 0.0).count();
    let mut rows: Vec<(&str, String)> = vec![
        ("scenario", scenario.to_string()),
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
        ("outcome", outcome),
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
    rows.push((
        "duration",
        format!(
            "{duration:.2} s, {} ticks, {misses} deadline misses",
            d.timing.len()
        ),
    ));
    rows.push((
        "wall time",
        if realtime {
            format!("{duration:.2} s (real time: ticks paced on the wall clock)")
        } else {
            let compute: f64 = d.timing.iter().map(|r| r[2]).sum::<f64>() * 1e-6;
            format!(
                "not recorded (lockstep run); tick compute alone took {compute:.2} s — the run \
                 summary JSON has the wall time"
            )
        },
    ));
    if let Some(v) = d.meta.get("version") {
        rows.push(("quadd version", v.clone()));
    }
    if let Some(v) = d.meta.get("device") {
        rows.push(("device", v.clone()));
    }
    if let Some(t) = &d.truncated {
        rows.push(("log", t.clone()));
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

    // ---- path
    body.push_str("<h2>Path</h2><div class=\"row\">");
    let mut paths = Vec::new();
    if let Some(tr) = &d.truth {
        paths.push((
            "truth",
            PALETTE[1],
            false,
            [&tr.x[0][..], &tr.x[1][..], &tr.x[2][..]],
        ));
    }
    if let Some(e) = &d.estimate {
        paths.push((
            "estimate",
            PALETTE[0],
            d.truth.is_some(),
            [&e.x[0][..], &e.x[1][..], &e.x[2][..]],
        ));
    }
    body.push_str(&plot::path_3d(
        "fig-path3d",
        "3-D path (NED, pad at the origin; shadow on the ground)",
        &paths,
        pad_half,
    ));
    let mut top = Vec::new();
    if let Some(tr) = &d.truth {
        top.push(Series::line(
            "truth",
            tr.x[0].clone(),
            tr.x[1].clone(),
            PALETTE[1],
        ));
    }
    if let Some(e) = &d.estimate {
        let s = Series::line("estimate", e.x[0].clone(), e.x[1].clone(), PALETTE[0]);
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
    let neg = |v: &[f64]| v.iter().map(|x| -x).collect::<Vec<_>>();
    let mut alt = Vec::new();
    let mut vs = Vec::new();
    if !d.baro.is_empty() {
        // Drawn first, under the estimate and truth: it is the noisiest.
        alt.push(Series::line(
            "barometer",
            col(&d.baro, 0),
            col(&d.baro, 1),
            "#9fd8a0",
        ));
    }
    if let Some(e) = &d.estimate {
        alt.push(Series::line(
            "h estimate",
            e.t.clone(),
            neg(&e.x[2]),
            PALETTE[0],
        ));
        vs.push(Series::line(
            "climb rate estimate",
            e.t.clone(),
            neg(&e.x[5]),
            PALETTE[0],
        ));
    }
    if let Some(tr) = &d.truth {
        alt.push(Series::line("h truth", tr.t.clone(), neg(&tr.x[2]), PALETTE[1]).dashed());
        vs.push(Series::line("climb rate truth", tr.t.clone(), neg(&tr.x[5]), PALETTE[1]).dashed());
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
                s.push(Series::line(
                    names[group * 3 + k],
                    e.t.clone(),
                    e.x[i].clone(),
                    PALETTE[k],
                ));
            }
            if let Some(tr) = &d.truth {
                s.push(
                    Series::line(
                        &format!("{} truth", names[group * 3 + k]),
                        tr.t.clone(),
                        tr.x[i].clone(),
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
    match (&d.estimate, &d.truth) {
        (Some(e), Some(tr)) if e.t.len() == tr.t.len() => {
            body.push_str(
                "<p class=\"note\">Estimate − truth. This log carries no estimator covariance \
                 (no σ topic), so the ±3σ bounds cannot be drawn.</p>",
            );
            let diff = |i: usize| -> Vec<f64> {
                e.x[i].iter().zip(&tr.x[i]).map(|(a, b)| a - b).collect()
            };
            let pos = (0..3)
                .map(|k| {
                    Series::line(
                        ["north x", "east y", "down z"][k],
                        e.t.clone(),
                        diff(k),
                        PALETTE[k],
                    )
                })
                .collect();
            body.push_str(&tp("fig-err-pos", "Position error", "[m]", pos, vec![]));
            let vel = (0..3)
                .map(|k| Series::line(["vx", "vy", "vz"][k], e.t.clone(), diff(3 + k), PALETTE[k]))
                .collect();
            body.push_str(&tp("fig-err-vel", "Velocity error", "[m/s]", vel, vec![]));
            let att = (0..3)
                .map(|k| {
                    let mut v = diff(6 + k);
                    if k == 2 {
                        for x in &mut v {
                            *x = (*x + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                                - std::f64::consts::PI;
                        }
                    }
                    Series::line(["φ", "θ", "ψ"][k], e.t.clone(), v, PALETTE[k])
                })
                .collect();
            body.push_str(&tp(
                "fig-err-att",
                "Attitude error (ψ wrapped to ±π)",
                "[rad]",
                att,
                vec![],
            ));
        }
        _ => body.push_str(
            "<p class=\"note\">No truth in this log (hardware), so the estimator error cannot \
             be shown; the log carries no estimator covariance either.</p>",
        ),
    }

    // ---- vision
    body.push_str("<h2>Marker visibility and detections</h2>");
    if d.marker.is_empty() && d.detection.is_empty() {
        body.push_str("<p class=\"note\">No camera topics in this log.</p>");
    } else {
        let n_vis = d.marker.iter().filter(|m| m[1] > 0.0).count();
        let _ = write!(
            body,
            "<p class=\"note\">{} camera frames, marker visible in {} ({:.0} %).</p>",
            d.marker.len(),
            n_vis,
            100.0 * n_vis as f64 / d.marker.len().max(1) as f64
        );
        let mut s = vec![
            Series::line(
                "marker visible (0/1)",
                col(&d.marker, 0),
                col(&d.marker, 1),
                PALETTE[2],
            )
            .step(),
        ];
        if !d.detection.is_empty() {
            s.push(
                Series::line(
                    "raw ArUco detections",
                    col(&d.detection, 0),
                    col(&d.detection, 2),
                    PALETTE[3],
                )
                .step(),
            );
        }
        body.push_str(&tp(
            "fig-vis",
            "Visibility and detections per frame",
            "[-]",
            s,
            vec![],
        ));
        let rel = (0..3)
            .map(|k| {
                Series::line(
                    ["north", "east", "down"][k],
                    col(&d.marker, 0),
                    col(&d.marker, 2 + k),
                    PALETTE[k],
                )
            })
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
            vec![Series::line(
                "reprojection error",
                col(&d.marker, 0),
                col(&d.marker, 5),
                PALETTE[4],
            )],
            vec![],
        ));
    }

    // ---- actuators
    body.push_str("<h2>Thrust and rotor speeds</h2>");
    if d.command.is_empty() {
        body.push_str("<p class=\"note\">No /control/command in this log.</p>");
    } else {
        let t = col(&d.command, 0);
        body.push_str(&tp(
            "fig-thrust",
            "Total thrust u",
            "[N]",
            vec![Series::line("u", t.clone(), col(&d.command, 2), PALETTE[0])],
            vec![],
        ));
        let rotors = (0..4)
            .map(|k| {
                Series::line(
                    &format!("Ω{}", k + 1),
                    t.clone(),
                    col(&d.command, 3 + k),
                    PALETTE[k],
                )
            })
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
    if d.timing.is_empty() {
        body.push_str("<p class=\"note\">No /loop/timing in this log.</p>");
    } else {
        let rate = cfg_f64(cfg, "loop", "rate_hz").unwrap_or(200.0);
        let period = 1e6 / rate;
        let _ = write!(
            body,
            "<p class=\"note\">{} ticks, {misses} deadline misses; nominal period {period:.0} µs.{}</p><div class=\"row\">",
            d.timing.len(),
            if realtime {
                ""
            } else {
                " Lockstep run: the period is simulated, the compute time is wall clock."
            }
        );
        body.push_str(&plot::histogram(
            "fig-period",
            "Tick period",
            "period [µs]",
            &col(&d.timing, 1),
            60,
            Some((period, "nominal")),
        ));
        body.push_str(&plot::histogram(
            "fig-compute",
            "Tick compute time",
            "compute [µs]",
            &col(&d.timing, 2),
            60,
            Some((period, "period")),
        ));
        body.push_str("</div>");
        let marks = d
            .timing
            .iter()
            .filter(|r| r[3] > 0.0)
            .map(|r| r[0])
            .collect();
        body.push_str(&plot::time_plot(
            &TimePlot {
                id: "fig-misses",
                title: "Compute time per tick; deadline misses as red ticks on the top edge",
                y_label: "[µs]",
                series: vec![Series::line(
                    "compute",
                    col(&d.timing, 0),
                    col(&d.timing, 2),
                    PALETTE[0],
                )],
                hlines: vec![HLine {
                    y: period,
                    label: "period".into(),
                    color: "#c0392b",
                }],
                marks,
                t_range,
            },
            &sh,
        ));
    }

    // ---- link
    body.push_str("<h2>Link health</h2>");
    let link_events: Vec<_> = d
        .events
        .iter()
        .filter(|e| e.1.contains("link") || e.1 == "armed")
        .collect();
    if d.link.is_empty() {
        let _ = write!(
            body,
            "<p class=\"note\">No <code>/link/*</code> topic in this log ({}).{}</p>",
            if scenario == "hardware" {
                "a hardware run of this version logs link events only"
            } else {
                "not a hardware run"
            },
            if link_events.is_empty() {
                String::new()
            } else {
                format!(" Link events: {}.", link_events.len())
            }
        );
    } else {
        for (i, (topic, (t, fields))) in d.link.iter().enumerate() {
            let s = fields
                .iter()
                .enumerate()
                .map(|(k, (name, v))| {
                    let mut v = v.clone();
                    v.resize(t.len(), f64::NAN);
                    Series::line(name, t.clone(), v, PALETTE[k % PALETTE.len()])
                })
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
    }

    // ---- topics
    body.push_str("<h2>Topics</h2><table class=\"ev\"><tr><th>topic</th><th>messages</th></tr>");
    for (t, n) in &d.counts {
        let _ = write!(body, "<tr><td>{}</td><td>{n}</td></tr>", esc(t));
    }
    body.push_str("</table>");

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
pub fn command(input: &Path, output: Option<&Path>) -> Result<Outcome, DaemonError> {
    let option = if output.is_some() {
        "-o"
    } else {
        "the default output (give -o FILE.html)"
    };
    let output = output.map_or_else(|| default_output(input), Path::to_path_buf);
    // Before anything is read or written: not the input however spelled, a regular input, a
    // creatable output (exit 2).
    crate::paths::check_input_output(input, option, &output)?;
    let t0 = Instant::now();
    let d = read_log(input)?;
    let name = input.file_name().map_or_else(
        || input.display().to_string(),
        |n| n.to_string_lossy().into(),
    );
    if let Some(t) = &d.truncated {
        crate::output::warn(&format!("quadd report: {}: {t}", input.display()));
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
    if let Some(signal) = crate::signals::stop_requested() {
        drop(page);
        crate::output::warn(&format!(
            "quadd report: stopped by signal {signal}; {} left as it was",
            output.display()
        ));
        crate::signals::release().map_err(|source| DaemonError::Io {
            what: "restoring the default signal action".into(),
            source,
        })?;
        // Not reached: release() raised the signal again.
        return Err(DaemonError::Usage(format!("stopped by signal {signal}")));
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

    fn states(z: &[f64], vz: &[f64], n: f64, e: f64) -> States {
        let mut s = States::default();
        for (i, (z, vz)) in z.iter().zip(vz).enumerate() {
            s.t.push(i as f64 * 0.1);
            let mut x = [0.0; 12];
            x[0] = n;
            x[1] = e;
            x[2] = *z;
            x[5] = *vz;
            for (c, v) in s.x.iter_mut().zip(x) {
                c.push(v);
            }
        }
        s
    }

    #[test]
    fn touchdown_is_the_first_return_to_rest_after_take_off() {
        // GIVEN a truth that rests at z = -0.15, climbs to -1.15 and comes down at 0.3 m/s
        let z = [-0.15, -0.15, -0.6, -1.15, -0.8, -0.45, -0.16, -0.15, -0.15];
        let vz = [0.0, 0.0, -1.0, 0.0, 0.3, 0.3, 0.3, 0.0, 0.0];
        let tr = states(&z, &vz, 0.03, -0.04);
        // THEN touchdown is at the 8th sample, 5 cm from the pad, at the last descent rate.
        let (t, err, ne, speed) = touchdown(&tr).unwrap();
        assert!((t - 0.7).abs() < 1e-12);
        assert!((err - 0.05).abs() < 1e-12);
        assert_eq!(ne, [0.03, -0.04]);
        assert_eq!(speed, 0.3);
        // and a flight that never came down has none.
        assert!(touchdown(&states(&z[..5], &vz[..5], 0.0, 0.0)).is_none());
    }

    #[test]
    fn a_file_that_is_not_mcap_is_a_usage_error() {
        let p = std::env::temp_dir().join(format!("quadd-report-{}.mcap", std::process::id()));
        std::fs::write(&p, b"hello, not an mcap file").unwrap();
        let e = read_log(&p).unwrap_err();
        assert!(matches!(e, ReportError::NotMcap { .. }));
        assert_eq!(DaemonError::from(e).exit_code(), 2);
        let _ = std::fs::remove_file(p);
    }
}
