//! `quadd check --hardware DEVICE [--camera SOURCE] [--config FILE]`: the pre-flight check. It
//! opens the link as `--hardware` would (same ids, profile, budget), never arms, and measures
//! what the flight needs over [`WINDOW_S`]:
//!
//! * **link** — the configuration fits the line (uplink budget of the profile's setpoints) and
//!   the vehicle answers: HEARTBEAT within [`crate::hardware::HEARTBEAT_TIMEOUT_S`], from the
//!   configured system id, the configured autopilot, and its flight mode decoded;
//! * **telemetry** — with `link.request_message_rates` the rates `--hardware` asks for are asked
//!   for first (MAV_CMD_SET_MESSAGE_INTERVAL); then each stream's measured rate against what the
//!   stack needs: the IMU (HIGHRES_IMU, SCALED_IMU(2,3) or RAW_IMU) at ≥
//!   [`crate::hardware::MIN_IMU_HZ`], the barometer (SCALED_PRESSURE, or HIGHRES_IMU's
//!   `abs_pressure` where `fields_updated` marks it) at ≥ [`crate::hardware::MIN_BARO_HZ`], and
//!   the bytes per second received against the line;
//! * **autopilot** — the attitude profile on ArduPilot: GUID_OPTIONS (and the climb speeds) read
//!   with the parameter protocol, and the thrust field's meaning they give;
//! * **camera** (with `--camera`) — frames per second (≥ [`crate::hardware::MIN_CAMERA_HZ`]),
//!   the frame size against the calibration, and the pad: seen or not, and where (the marker's
//!   id, its position in the body frame and its distance).
//!
//! It prints one table, one row per check, and exits 0 when every check passes (ready), 1 when
//! one fails (each failing row says why), 2 on bad arguments or configuration.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::{Duration, Instant};

use quadd_link::autopilot::{Autopilot, mode_name};
use quadd_link::telemetry::{ImuSource, Telemetry};
use quadd_link::{BudgetVerdict, Link, VehicleCommand};

use crate::hardware::{HEARTBEAT_TIMEOUT_S, MIN_BARO_HZ, MIN_CAMERA_HZ, MIN_IMU_HZ};
use crate::run::{DaemonError, Outcome};
use quadd_config::Config;

/// How long the streams are measured [s].
pub const WINDOW_S: f64 = 3.0;

/// One row of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// What is checked.
    pub check: String,
    /// What was measured.
    pub measured: String,
    /// What the flight needs.
    pub needed: String,
    /// Passed.
    pub ok: bool,
}

fn row(check: &str, measured: String, needed: &str, ok: bool) -> Row {
    Row {
        check: check.into(),
        measured,
        needed: needed.into(),
        ok,
    }
}

/// Counts of one measurement window.
#[derive(Debug, Default)]
struct Counts {
    heartbeats: u32,
    imu: BTreeMap<String, u32>,
    scaled_pressure: u32,
    highres_pressure: u32,
    attitude: u32,
    local_position: u32,
    vehicle: Option<(bool, u32, u8)>,
    params: BTreeMap<String, f32>,
}

impl Counts {
    fn drain(&mut self, link: &Link) {
        while let Some(m) = link.try_recv() {
            match m {
                Telemetry::Heartbeat(hb) => {
                    self.heartbeats += 1;
                    self.vehicle = Some((hb.armed, hb.custom_mode, hb.autopilot));
                }
                Telemetry::Imu(i) => {
                    *self.imu.entry(imu_source_name(i.source)).or_default() += 1;
                    self.highres_pressure += u32::from(i.pressure_pa.is_some());
                }
                Telemetry::Pressure(p) => self.scaled_pressure += u32::from(p.instance == 0),
                Telemetry::Attitude(_) => self.attitude += 1,
                Telemetry::LocalPosition(_) => self.local_position += 1,
                Telemetry::Param(p) => {
                    self.params.insert(p.name.clone(), p.value);
                }
                Telemetry::Altitude(_) | Telemetry::SysStatus(_) => {}
            }
        }
    }
}

/// The IMU message's name as the `--hardware` summary spells it (`telemetry.imu_source`:
/// `HIGHRES_IMU (id 0)`, `SCALED_IMU2`, …), not its Rust debug form (`Highres(0)`).
fn imu_source_name(s: ImuSource) -> String {
    match s {
        ImuSource::Highres(i) => format!("HIGHRES_IMU (id {i})"),
        ImuSource::Scaled(0) => "SCALED_IMU".into(),
        ImuSource::Scaled(i) => format!("SCALED_IMU{}", u32::from(i) + 1),
        ImuSource::Raw(i) => format!("RAW_IMU (id {i})"),
    }
}

/// Waits `d`, draining the link; `Err` on a signal.
fn wait(link: &Link, counts: &mut Counts, d: Duration) -> Result<(), DaemonError> {
    let t0 = Instant::now();
    while t0.elapsed() < d {
        std::thread::sleep(Duration::from_millis(10));
        counts.drain(link);
        if let Some(s) = quadd_process::signals::stop_requested() {
            return Err(DaemonError::PreArm(format!(
                "quadd check stopped by signal {s}"
            )));
        }
    }
    Ok(())
}

/// `quadd check` (see the [module docs](self)).
pub fn check(config: &Config, camera_arg: Option<&str>) -> Result<Outcome, DaemonError> {
    let rows = run_checks(config, camera_arg)?;
    quadd_files::output::say(&table(&rows));
    let failed: Vec<&Row> = rows.iter().filter(|r| !r.ok).collect();
    if failed.is_empty() {
        quadd_files::output::say("quadd check: ready\n");
        Ok(Outcome::Success)
    } else {
        for r in &failed {
            quadd_files::output::warn(&format!(
                "not ready: {}: {} (needs {})",
                r.check, r.measured, r.needed
            ));
        }
        Ok(Outcome::MissionFailed)
    }
}

/// The table as text.
pub fn table(rows: &[Row]) -> String {
    let w0 = rows.iter().map(|r| r.check.len()).max().unwrap_or(5).max(5);
    let w1 = rows
        .iter()
        .map(|r| r.measured.len())
        .max()
        .unwrap_or(8)
        .max(8);
    let w2 = rows
        .iter()
        .map(|r| r.needed.len())
        .max()
        .unwrap_or(6)
        .max(6);
    let mut s = format!(
        "{:<w0$}  {:<w1$}  {:<w2$}  result\n",
        "check", "measured", "needed"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<w0$}  {:<w1$}  {:<w2$}  {}",
            r.check,
            r.measured,
            r.needed,
            if r.ok { "ok" } else { "FAIL" }
        );
    }
    s
}

fn run_checks(config: &Config, camera_arg: Option<&str>) -> Result<Vec<Row>, DaemonError> {
    let mut rows = Vec::new();
    // The camera is refused (exit 2) before the vehicle is touched, as --hardware does.
    let vision = quadd_config::vision::sim_config(config).stack;
    let mut camera = crate::hardware::open_camera(config, &vision, camera_arg)?;
    crate::hardware::check_serial_device(config)?;
    let link_config = crate::hardware::link_config(config);
    let budget = link_config.budget();
    rows.push(row(
        "link budget (uplink)",
        format!(
            "{:.0} of {:.0} B/s ({:.0} %)",
            budget.required_bytes_per_s,
            budget.available_bytes_per_s,
            budget.utilization * 100.0
        ),
        "fits the line",
        budget.verdict != BudgetVerdict::Refuse,
    ));
    let link = Link::open(link_config, Instant::now())
        .map_err(|e| DaemonError::Usage(format!("link to {}: {e}", config.link.device)))?;
    quadd_process::signals::install().map_err(|source| DaemonError::Io {
        what: "installing the SIGINT/SIGTERM handler".into(),
        source,
    })?;
    if let Some(c) = camera.as_mut() {
        c.start(crate::clock::monotonic_ns());
    }
    let mut counts = Counts::default();
    let t0 = Instant::now();
    while counts.heartbeats == 0 && t0.elapsed().as_secs_f64() < HEARTBEAT_TIMEOUT_S {
        wait(&link, &mut counts, Duration::from_millis(50))?;
    }
    let ap = config.link.autopilot;
    let ids = format!(
        "system {} component {}",
        config.link.vehicle_system_id, config.link.vehicle_component_id
    );
    match counts.vehicle {
        None => {
            let foreign = link.health().foreign_frames;
            rows.push(row(
                "vehicle heartbeat",
                if foreign > 0 {
                    format!("none from {ids}; {foreign} frames from other system ids")
                } else {
                    format!("none within {HEARTBEAT_TIMEOUT_S} s")
                },
                &format!("HEARTBEAT from {ids}"),
                false,
            ));
            if let Some(c) = camera {
                c.finish();
            }
            return Ok(rows);
        }
        Some((armed, cm, mav_autopilot)) => {
            rows.push(row(
                "vehicle heartbeat",
                format!("from {ids}"),
                &format!("HEARTBEAT from {ids}"),
                true,
            ));
            let seen = Autopilot::from_mav_autopilot(mav_autopilot);
            rows.push(row(
                "autopilot",
                seen.map_or_else(
                    || format!("MAV_AUTOPILOT {mav_autopilot}"),
                    |a| a.as_str().to_string(),
                ),
                &format!("link.autopilot = {}", ap.as_str()),
                ap == Autopilot::Generic || seen == Some(ap),
            ));
            rows.push(row(
                "vehicle state",
                format!(
                    "{}, mode {}",
                    if armed { "ARMED" } else { "disarmed" },
                    mode_name(ap, cm)
                ),
                "disarmed",
                !armed,
            ));
        }
    }
    if config.link.request_message_rates {
        for (name, id, hz) in quadd_config::downlink::requested_rates(config) {
            let _ = link.send_command(VehicleCommand::SetMessageInterval {
                message_id: id,
                interval_us: (1e6 / hz) as f32,
            });
            let _ = name;
        }
        // Let the new rates take effect before measuring.
        wait(&link, &mut counts, Duration::from_millis(500))?;
    }
    if config.link.profile == quadd_link::CommandProfile::Attitude && ap == Autopilot::ArduPilot {
        for name in crate::autopilot::ARDUPILOT_PARAMS {
            for _ in 0..3 {
                if counts.params.contains_key(name) {
                    break;
                }
                let _ = link.request_param(name);
                wait(&link, &mut counts, Duration::from_millis(500))?;
            }
        }
        let meaning = crate::autopilot::thrust_field(
            ap,
            config.hover_thrust(),
            config.vehicle.hover_thrust(),
            &counts.params,
        );
        rows.push(match meaning {
            Ok(t) => row(
                "thrust field (GUID_OPTIONS)",
                crate::autopilot::describe(&t),
                "GUID_OPTIONS and WPNAV_SPEED_UP/DN readable",
                true,
            ),
            Err(why) => row(
                "thrust field (GUID_OPTIONS)",
                why,
                "GUID_OPTIONS and WPNAV_SPEED_UP/DN readable",
                false,
            ),
        });
    }
    // The measurement window.
    let before = link.health().decode.bytes;
    let mut window = Counts::default();
    let mut frames = 0u32;
    let mut size_seen = None;
    let mut last_marker = None;
    let mut with_marker = 0u32;
    let w0 = Instant::now();
    while w0.elapsed().as_secs_f64() < WINDOW_S {
        wait(&link, &mut window, Duration::from_millis(20))?;
        if let Some(c) = camera.as_ref() {
            while let Some(f) = c.try_frame() {
                frames += 1;
                if let Some(m) = f.marker {
                    with_marker += 1;
                    last_marker = Some(m);
                }
            }
            size_seen = Some((c.info().width, c.info().height));
        }
    }
    let win = w0.elapsed().as_secs_f64();
    let rx_bytes = link.health().decode.bytes.saturating_sub(before);
    let hz = |n: u32| f64::from(n) / win;
    let (imu_name, imu_n) = window
        .imu
        .iter()
        .max_by_key(|(_, n)| **n)
        .map_or(("none".to_string(), 0), |(k, n)| (k.clone(), *n));
    rows.push(row(
        "IMU telemetry",
        format!("{imu_name} at {:.1} Hz", hz(imu_n)),
        &format!(">= {MIN_IMU_HZ:.0} Hz"),
        hz(imu_n) >= MIN_IMU_HZ,
    ));
    let (baro_name, baro_n) = if window.scaled_pressure > 0 {
        ("SCALED_PRESSURE", window.scaled_pressure)
    } else if window.highres_pressure > 0 {
        ("HIGHRES_IMU abs_pressure", window.highres_pressure)
    } else {
        ("no barometer in the telemetry", 0)
    };
    rows.push(row(
        "barometer telemetry",
        if baro_n > 0 {
            format!("{baro_name} at {:.1} Hz", hz(baro_n))
        } else {
            baro_name.to_string()
        },
        &format!(">= {MIN_BARO_HZ:.0} Hz"),
        hz(baro_n) >= MIN_BARO_HZ,
    ));
    rows.push(row(
        "heartbeat",
        format!("{:.1} Hz", hz(window.heartbeats)),
        ">= 0.5 Hz",
        hz(window.heartbeats) >= 0.5,
    ));
    let line = f64::from(config.link.baud) / 10.0;
    let rx = rx_bytes as f64 / win;
    rows.push(row(
        "link budget (downlink)",
        format!("{rx:.0} of {line:.0} B/s ({:.0} %)", 100.0 * rx / line),
        "< 90 % of the line",
        rx < 0.9 * line,
    ));
    if let Some(c) = camera {
        let fps = hz(frames);
        // A camera that stopped during the window delivers nothing from then on, whatever its
        // average over the window: the rate check fails and says so.
        let stopped = c.stopped().cloned();
        rows.push(row(
            "camera frame rate",
            match &stopped {
                Some(st) => format!(
                    "{fps:.1} frames/s over the window, then none (stopped after {} frames)",
                    st.frames
                ),
                None => format!("{fps:.1} frames/s"),
            },
            &format!(">= {MIN_CAMERA_HZ:.0} frames/s"),
            fps >= MIN_CAMERA_HZ && stopped.is_none(),
        ));
        let want = (
            vision.camera.intrinsics.width,
            vision.camera.intrinsics.height,
        );
        if let Some((w, h)) = size_seen {
            rows.push(row(
                "camera frame size",
                format!("{w}x{h} px"),
                &format!(
                    "{}x{} px ({})",
                    want.0,
                    want.1,
                    config.camera.intrinsics_source()
                ),
                (w, h) == want,
            ));
        }
        rows.push(match last_marker {
            Some(m) => row(
                "pad",
                format!(
                    "marker {} in {with_marker} of {frames} frames, at [{:+.2}, {:+.2}, {:+.2}] m \
                     (body FRD), {:.2} m away",
                    m.id,
                    m.position_body_m.x,
                    m.position_body_m.y,
                    m.position_body_m.z,
                    m.position_body_m.norm()
                ),
                "seen (informative)",
                true,
            ),
            None => row(
                "pad",
                format!("not seen in {frames} frames"),
                "seen (informative: a pad in view before take-off)",
                true,
            ),
        });
        if let Some(st) = stopped {
            rows.push(row(
                "camera",
                format!("stopped: {}", st.reason),
                "streaming",
                false,
            ));
        }
        c.finish();
    }
    Ok(rows)
}
