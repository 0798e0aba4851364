//! `quadd --hardware DEVICE [--camera SOURCE] [--scenario hover|landing]`: the flight stack of
//! `--sim` (estimator, mission, two-mode controller, health monitor and failsafes —
//! `quadd_flight::FlightStack`) flying a real vehicle over MAVLink. What differs from the
//! simulation is only the world: [`HardwareWorld`] takes the stack's inputs from the link's
//! telemetry and the camera thread and sends its commands to the link; the one stepper
//! (`quadd_sim::session::Session::run`) drives it with the daemon's observer
//! ([`crate::vision_run::DaemonObserver`]: absolute-deadline pacing on a
//! [`RealtimeClock`], iceoryx2, MCAP, tilt and deadline failsafes).
//!
//! # One tick ([`HardwareWorld`])
//!
//! * **sense** — drain the link's telemetry queue (never blocks). The IMU sample of the tick is
//!   the newest HIGHRES_IMU / SCALED_IMU(2,3) / RAW_IMU received since the last tick (the
//!   first IMU message kind and instance seen is the one used for the whole run, so two
//!   sensors are never mixed), stamped with the tick time; a tick without a new one has none
//!   (`SensorFrame::imu` `None`): the estimator extrapolates, and an IMU that goes silent is
//!   declared `imu_stale` by the stack's health monitor after `health.imu_timeout_s` (0.1 s),
//!   which starts the failsafe descent — no sample is repeated or invented. The barometer is
//!   SCALED_PRESSURE (the lowest instance seen before arming) or, when the vehicle sends
//!   none, HIGHRES_IMU's `abs_pressure`; each new pressure sample, once, becomes the
//!   altitude above the start point by the ISA formula ([`BaroReference`]) against a
//!   reference pressure averaged on the ground before arming, plus the landing-gear height
//!   (`mission.landed_height_m`: the stack's altitude is the centre of mass above the pad).
//!   LOCAL_POSITION_NED and ATTITUDE are not used (they are counted): the vehicle's own
//!   estimates never reach the stack, and a vehicle without a position fix flies the same.
//! * **camera** (with `--camera`) — the newest result of the camera thread
//!   ([`crate::camera`]: capture and ArUco search off the tick, newest-wins mailbox) as the
//!   detector's raw corners, `CameraInput::Recorded`, with its capture time on the tick's
//!   time base; the stack's pose stage (`FlightStack::vision_recorded`) with the stack's
//!   camera (`[camera]`, with `camera.calibration_file` when set — the default is — the emulator's
//!   synthetic one) turns them into the marker fix.
//! * **actuate** — the stack's realizable wrench (u, M after allocation) as a torque setpoint
//!   (SET_ACTUATOR_CONTROL_TARGET, queued without blocking); zero thrust (motors at idle)
//!   while the mission is on the ground; COMMAND_LONG disarm when the mission disarms.
//!
//! # Before the take-off
//!
//! The configuration and the camera are checked first (exit 2). Then the link opens and
//! quadd waits up to [`HEARTBEAT_TIMEOUT_S`] for the vehicle's HEARTBEAT, then runs the
//! **pre-arm checks** over one-second windows for up to [`PREARM_TIMEOUT_S`]: IMU telemetry at
//! ≥ [`MIN_IMU_HZ`] Hz, plausible and at rest (|specific force| within
//! [`REST_ACCEL_TOLERANCE_M_S2`] of g, |ω| below [`REST_RATE_MAX_RAD_S`]), barometer at
//! ≥ [`MIN_BARO_HZ`] Hz with plausible pressures (its mean over the window is the reference),
//! and with `--camera` frames at ≥ [`MIN_CAMERA_HZ`] Hz. A failed check is refused with the
//! check named; SIGINT/SIGTERM interrupt every wait at once. Both end the run with **exit 1**:
//! the arguments were fine (those are refused with exit 2 before the link opens), the vehicle
//! was not fit to fly or the operator stopped it — the same code as a run that failed its
//! mission. Then ARM (COMMAND_LONG with ACK and retries; a refusal is exit 1) and the mission
//! starts: its `Arming` phase is the estimator's ground alignment (2 s at idle), and an
//! estimator declared unhealthy in it refuses the take-off (`Arming → Disarmed`, exit 1,
//! "take-off refused: estimator unhealthy during the ground alignment").
//!
//! # The flight, and how it ends
//!
//! The mission flies take-off, climb, search, align, hover and — `landing` — descent,
//! touchdown and disarm: exit 0 when it landed on the marker
//! (`quadd_sim::metrics::RunMetrics::mission_met`). `hover` holds over the marker until
//! Ctrl-C. The **first SIGINT/SIGTERM** asks the mission to land
//! (`FlightStack::request_land`: land in place, level; a descent over the marker goes on); a
//! hover that reached its hold and landed on that request exits 0; a vehicle that has not
//! disarmed `failsafe.land_timeout_s` (default [`LAND_TIMEOUT_S`]) after that request is
//! force-disarmed (`failsafe_land_timeout`,
//! exit 1). The **second** stops at once: zero thrust and a forced disarm, exit 1. Without `--camera` the mission never sees
//! the marker: it searches, then lands in place (exit 1, the failsafe landing) — or lands on
//! Ctrl-C. **Link lost** (no telemetry for `failsafe.link_lost_after_s`): commanding stops
//! (the vehicle's own command timeout takes over), `failsafe_link_lost`, exit 1. The tilt and
//! deadline failsafes of the observer stop the run like a second signal.
//!
//! # What it writes besides the MCAP
//!
//! * **`.tlog`** — every run writes the raw MAVLink stream, both directions, beside its log
//!   (`--log run.mcap` → `run.tlog`, [`quadd_link::tlog::tlog_path`]), from the link's I/O
//!   thread ([`quadd_link::Taps`]): the tick never touches the file. The summary's `tlog` key
//!   has its path and counts.
//! * **`--gcs udp:HOST:PORT`** — the ground-station stream of [`crate::gcs`] as an onboard
//!   controller (component 191) of the vehicle's system: HEARTBEAT, SYS_STATUS, ATTITUDE and
//!   LOCAL_POSITION_NED of the onboard estimate and LANDING_TARGET while the marker is seen,
//!   sent by the observer after each tick; and every frame the vehicle sends, forwarded
//!   unchanged by the link's I/O thread ([`crate::gcs::GcsForwarder`]). Neither blocks: a full
//!   socket drops and counts (the summary's `gcs` key).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use quadd_controller::mission::Phase;
use quadd_dynamics::sensors::{BaroSample, ImuSample};
use quadd_flight::stack::{
    CameraInput, FlightStack, RecordedCorners, SensorFrame, StackOutput, imu_plausible,
};
use quadd_link::telemetry::{ImuSource, Telemetry};
use quadd_link::tlog::{TlogWriter, tlog_path};
use quadd_link::{CommandOutcome, VehicleCommand};
use quadd_link::{Link, LinkConfig, LinkState, Taps, TapsReport};
use quadd_sim::SimError;
use quadd_sim::faults::FaultSchedule;
use quadd_sim::scenario::VisionScenario;
use quadd_sim::session::{End, Session, SessionSpec, World};

use crate::autopilot::Commanding;
use crate::camera::{Camera, CameraOptions, CameraSource};
use crate::clock::{Clock, RealtimeClock, monotonic_ns, realtime_setup};
use crate::executor::StopReason;
use crate::ipc::{self, Publishers};
use crate::run::{DaemonError, Outcome};
use crate::stats::{Histogram, Percentiles};
use crate::vision_run::{DaemonObserver, VisionResult};
use quadd_config::Config;
use quadd_config::vision::vision_options;
use quadd_link::autopilot::Autopilot;
use quadd_log::recorder::{LogOutcome, Recorder, RecorderConfig};
use quadd_log::topics::{Event, EventKind};

/// Longest wait for the vehicle's first HEARTBEAT [s].
pub const HEARTBEAT_TIMEOUT_S: f64 = 10.0;
/// Longest time the pre-arm checks may take to pass [s] (in one-second windows).
pub const PREARM_TIMEOUT_S: f64 = 5.0;
/// Slowest IMU stream accepted [Hz]: two samples per `health.imu_timeout_s` (0.1 s), so a
/// single lost message does not trip the stale-IMU failsafe.
pub const MIN_IMU_HZ: f64 = 20.0;
/// Slowest barometer stream accepted [Hz].
pub const MIN_BARO_HZ: f64 = 5.0;
/// Slowest camera accepted [Hz].
pub const MIN_CAMERA_HZ: f64 = 5.0;
/// At rest, the mean specific force must be within this of g [m/s²].
pub const REST_ACCEL_TOLERANCE_M_S2: f64 = 1.0;
/// At rest, the mean body rate must be below this [rad/s] (gyro turn-on biases are ≈ 0.005).
pub const REST_RATE_MAX_RAD_S: f64 = 0.1;
/// Plausible absolute pressures [Pa] (the ISA troposphere from −500 m to 9 km).
pub const PLAUSIBLE_PRESSURE_PA: std::ops::RangeInclusive<f64> = 30_000.0..=110_000.0;
/// Default of `failsafe.land_timeout_s`, the longest time from the first SIGINT/SIGTERM (the
/// land request) to the disarm [s]: a vehicle
/// that does not come down within it (a stuck estimate, a vehicle ignoring the setpoints) is
/// made safe — zero thrust, forced disarm — and the run fails (`failsafe_land_timeout`,
/// exit 1). From 10 m at the mission's descent rate the landing takes well under half of it.
pub const LAND_TIMEOUT_S: f64 = 30.0;
/// Longest wait for the vehicle's answer to ARM [s] (the link retries meanwhile).
const ARM_TIMEOUT_S: f64 = 3.0;

/// ISA pressure altitude [m] of an absolute pressure `p_pa` [Pa] (troposphere; the inverse
/// of `quadd_link::emulator::isa_pressure_pa`).
pub fn isa_altitude_m(p_pa: f64) -> f64 {
    (1.0 - (p_pa / 101_325.0).powf(1.0 / 5.255_88)) / 2.255_77e-5
}

/// The barometer's zero: altitude above the start point from absolute pressure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroReference {
    /// ISA altitude of the reference pressure averaged on the ground [m].
    reference_altitude_m: f64,
    /// Height of the stack's altitude reference at the start [m] (the centre of mass above
    /// the pad when resting on the landing gear).
    start_height_m: f64,
}

impl BaroReference {
    /// A reference pressure `p_ref_pa` [Pa] measured with the vehicle `start_height_m` [m]
    /// above the pad.
    pub fn new(p_ref_pa: f64, start_height_m: f64) -> Self {
        Self {
            reference_altitude_m: isa_altitude_m(p_ref_pa),
            start_height_m,
        }
    }

    /// The stack's barometric altitude [m] (above the pad, up positive) at pressure `p_pa`.
    pub fn altitude_m(&self, p_pa: f64) -> f64 {
        isa_altitude_m(p_pa) - self.reference_altitude_m + self.start_height_m
    }
}

/// Where the barometer comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PressureSource {
    /// SCALED_PRESSURE(2,3) of this instance.
    Scaled(u8),
    /// HIGHRES_IMU's `abs_pressure` of the IMU in use.
    Highres,
}

impl PressureSource {
    fn name(self) -> String {
        match self {
            PressureSource::Scaled(0) => "SCALED_PRESSURE".into(),
            PressureSource::Scaled(i) => format!("SCALED_PRESSURE{}", i + 1),
            PressureSource::Highres => "HIGHRES_IMU abs_pressure".into(),
        }
    }
}

fn imu_source_name(s: ImuSource) -> String {
    match s {
        ImuSource::Highres(i) => format!("HIGHRES_IMU (id {i})"),
        ImuSource::Scaled(0) => "SCALED_IMU".into(),
        ImuSource::Scaled(i) => format!("SCALED_IMU{}", i + 1),
        ImuSource::Raw(i) => format!("RAW_IMU (id {i})"),
    }
}

/// The telemetry the stack uses, drained from the link: the newest unconsumed IMU and
/// pressure samples of the sources in use, and counters.
#[derive(Debug, Clone, Default)]
struct TelemetryIn {
    imu_source: Option<ImuSource>,
    pressure_source: Option<PressureSource>,
    imu: Option<quadd_link::telemetry::ImuSample>,
    scaled_pressure: Option<(u8, f64)>,
    highres_pressure: Option<f64>,
    heartbeats: u64,
    imu_samples: u64,
    pressure_samples: u64,
    ignored_position: u64,
    /// The vehicle's last HEARTBEAT: armed flag, custom mode, MAV_AUTOPILOT.
    vehicle: Option<(bool, u32, u8)>,
    /// Each change of the vehicle's custom mode: (host receive time [s since the link's
    /// epoch], the new custom mode). Reserved before the flight so a change does not allocate.
    mode_changes: Vec<(f64, u32)>,
    /// PARAM_VALUEs received, by name.
    params: BTreeMap<String, f32>,
    /// The vehicle's newest LOCAL_POSITION_NED position, NED [m] (its own local frame).
    local_position_m: Option<nalgebra::Vector3<f64>>,
    /// The vehicle's newest ALTITUDE `altitude_amsl` [m].
    altitude_amsl_m: Option<f64>,
}

impl TelemetryIn {
    fn drain(&mut self, link: &Link) {
        while let Some(m) = link.try_recv() {
            match m {
                Telemetry::Heartbeat(hb) => {
                    self.heartbeats += 1;
                    if self
                        .vehicle
                        .is_none_or(|(_, mode, _)| mode != hb.custom_mode)
                        && self.mode_changes.len() < self.mode_changes.capacity()
                    {
                        self.mode_changes.push((hb.stamp.host_rx_s, hb.custom_mode));
                    }
                    self.vehicle = Some((hb.armed, hb.custom_mode, hb.autopilot));
                }
                Telemetry::Param(p) => {
                    self.params.insert(p.name.clone(), p.value);
                }
                Telemetry::Imu(i) => {
                    let src = *self.imu_source.get_or_insert(i.source);
                    if i.source == src {
                        self.imu_samples += 1;
                        if let Some(p) = i.pressure_pa {
                            self.highres_pressure = Some(p);
                        }
                        self.imu = Some(i);
                    }
                }
                Telemetry::Pressure(p) => {
                    // Before the source is chosen, the lowest instance wins.
                    let keep = match (self.pressure_source, self.scaled_pressure) {
                        (Some(PressureSource::Scaled(i)), _) => p.instance == i,
                        (Some(PressureSource::Highres), _) => false,
                        (None, Some((i, _))) => p.instance <= i,
                        (None, None) => true,
                    };
                    if keep {
                        self.scaled_pressure = Some((p.instance, p.pressure_pa));
                        if matches!(self.pressure_source, Some(PressureSource::Scaled(_))) {
                            self.pressure_samples += 1;
                        }
                    }
                }
                Telemetry::LocalPosition(p) => {
                    self.ignored_position += 1;
                    self.local_position_m = Some(p.position_ned_m);
                }
                Telemetry::Attitude(_) => self.ignored_position += 1,
                Telemetry::Altitude(a) => self.altitude_amsl_m = Some(a.amsl_m),
                Telemetry::SysStatus(_) => {}
            }
        }
    }

    /// The newest IMU sample since the last call.
    fn take_imu(&mut self) -> Option<quadd_link::telemetry::ImuSample> {
        self.imu.take()
    }

    /// The newest pressure [Pa] of the chosen source since the last call.
    fn take_pressure(&mut self) -> Option<f64> {
        match self.pressure_source? {
            PressureSource::Scaled(_) => self.scaled_pressure.take().map(|(_, p)| p),
            PressureSource::Highres => {
                let p = self.highres_pressure.take();
                self.pressure_samples += u64::from(p.is_some());
                p
            }
        }
    }
}

/// Counters of a hardware run, for the summary.
#[derive(Debug, Clone, Default)]
pub struct HardwareStats {
    /// Ticks with a new IMU sample.
    pub imu_ticks: u64,
    /// Barometer samples given to the stack.
    pub baro_samples: u64,
    /// Camera frames given to the stack.
    pub frames_used: u64,
    /// Capture to tick [µs] of the frames used.
    pub capture_to_tick_us: Histogram,
    /// Setpoints the link refused to queue (its queue was full).
    pub setpoints_dropped: u64,
}

/// The vehicle as a [`World`]: link telemetry and camera frames in, link commands out (see
/// the [module docs](self)). It has no truth.
#[expect(
    clippy::struct_excessive_bools,
    reason = "independent flags of one flight: land requested, land timed out, link lost, disarm sent"
)]
pub struct HardwareWorld<'a> {
    link: &'a Link,
    camera: Option<&'a Camera>,
    tel: TelemetryIn,
    baro: BaroReference,
    period_s: f64,
    /// Ticks actuated so far (the time is `k · period_s`, not a running sum).
    k: u64,
    t: f64,
    /// Camera capture time + this = tick time base [s].
    camera_offset_s: f64,
    /// The camera input of the last sense (the camera thread's corners).
    corners: RecordedCorners,
    land: bool,
    /// Tick time of the land request (the first signal) [s].
    land_since_t: Option<f64>,
    /// Longest time from the land request to the disarm [s] (`failsafe.land_timeout_s`).
    land_timeout_s: f64,
    /// The disarm did not come within `land_timeout_s` of the land request.
    land_timed_out: bool,
    link_lost: bool,
    /// The link state as of the last `sense`.
    link_state: &'static str,
    /// What the status line's link field shows: the link state, and the vehicle's mode on an
    /// autopilot with modes; with the (state, custom mode) it was built for.
    status_text: &'static str,
    status_key: (&'static str, Option<u32>),
    disarm_sent: bool,
    stats: HardwareStats,
    /// The onboard estimate when the mission declared the touchdown.
    touchdown: Option<EstimatedTouchdown>,
    /// What is sent and what it means on this autopilot.
    commanding: Commanding,
    /// The vehicle was handed to the autopilot's own LAND on the land request (tick time [s]).
    handed_over_t: Option<f64>,
    /// After the hand-over: the vehicle disarmed (the autopilot landed it).
    autopilot_disarmed: bool,
    /// The vehicle left the profile's flight mode on its own (its failsafe, the pilot): the
    /// custom mode it showed.
    mode_lost: Option<u32>,
    /// The landing-target profile's steps.
    companion: Companion,
    /// The take-off height above the ground [m] (`mission.hover_height_m` − the gear).
    climb_m: f64,
    /// The stack's mission settings the companion steps use: hold over the marker [s], give up
    /// the search [s].
    hold_s: f64,
    search_timeout_s: f64,
    /// LANDING_TARGETs queued for the vehicle.
    landing_targets_sent: u64,
    /// The estimate of the last tick (the touchdown when the autopilot lands the vehicle).
    last_estimate: Option<EstimatedTouchdown>,
    /// The mission has not taken off yet (idle or arming, as of the last tick).
    before_takeoff: bool,
    /// The camera stopped before the take-off (tick time [s]): no camera, no take-off — the
    /// land request then disarms from the arming phase.
    camera_lost_before_takeoff: Option<f64>,
}

/// The landing-target profile's steps: quadd is the vision companion and the autopilot flies
/// (see docs/hardware.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Companion {
    /// Not this profile, or the estimator's ground alignment is not done yet.
    Idle,
    /// MAV_CMD_NAV_TAKEOFF sent at this tick time [s]; climbing.
    TakingOff(f64),
    /// At the hover height since [s]; waiting for the marker; the marker seen since [s].
    Holding(f64, Option<f64>),
    /// The autopilot's precision landing asked for at [s].
    PrecisionLanding(f64),
    /// Gave up (no height, no marker): the autopilot's LAND asked for at [s].
    Aborted(f64),
}

/// `text` as a `&'static str`, each distinct text leaked once: the status line's link field takes
/// static text, and a run sees a handful of (link state, vehicle mode) pairs.
fn interned(text: String) -> &'static str {
    use std::sync::{Mutex, OnceLock};
    static TEXTS: OnceLock<Mutex<BTreeMap<String, &'static str>>> = OnceLock::new();
    let mut texts = TEXTS
        .get_or_init(|| Mutex::new(BTreeMap::new()))
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(s) = texts.get(&text) {
        return s;
    }
    let leaked: &'static str = Box::leak(text.clone().into_boxed_str());
    texts.insert(text, leaked);
    leaked
}

/// The touchdown as the onboard estimate saw it (a vehicle world has no truth): taken on the
/// tick the mission enters its touchdown phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatedTouchdown {
    /// Tick time [s].
    pub t_s: f64,
    /// Estimated position relative to the pad (north, east) [m] (the estimate is pad-centred).
    pub x_m: f64,
    /// See `x_m`.
    pub y_m: f64,
    /// Estimated speed relative to the pad |v| [m/s].
    pub speed_m_s: f64,
    /// Estimated heading minus the pad's estimated heading, in [−π, π] [rad]; `None` before a
    /// pad heading fix.
    pub yaw_error_rad: Option<f64>,
}

impl<'a> HardwareWorld<'a> {
    /// A world at t = 0 on `link` (and `camera`, whose capture times plus `camera_offset_s`
    /// are tick times), ticking every `period_s`, with the barometer zero `baro` and the
    /// telemetry sources chosen before arming, commanding as `commanding` says, the land
    /// time-out `land_timeout_s` and the mission's heights and times from `mission`.
    fn new(
        link: &'a Link,
        camera: Option<&'a Camera>,
        prearm: &PreArm,
        (period_s, camera_offset_s): (f64, f64),
        land_timeout_s: f64,
        commanding: Commanding,
        mission: &quadd_controller::mission::MissionConfig,
    ) -> Self {
        // The landing-target profile climbs to the search height: the autopilot holds where it
        // took off, so the pad must be in view from there (a wider view than the hover's).
        let climb_m = mission.hover_height_m.max(mission.search_height_m) - mission.landed_height_m;
        let mut tel = prearm.tel.clone();
        // Room for the flight's mode changes (a clone keeps only the length).
        tel.mode_changes.reserve(64);
        let (hold_s, search_timeout_s) = (mission.hover_hold_s, mission.search_timeout_s);
        Self {
            commanding,
            handed_over_t: None,
            autopilot_disarmed: false,
            mode_lost: None,
            companion: Companion::Idle,
            climb_m,
            hold_s,
            search_timeout_s,
            landing_targets_sent: 0,
            last_estimate: None,
            before_takeoff: true,
            camera_lost_before_takeoff: None,
            link,
            camera,
            tel,
            baro: prearm.baro,
            period_s,
            k: 0,
            t: 0.0,
            camera_offset_s,
            corners: RecordedCorners::default(),
            land: false,
            land_since_t: None,
            land_timeout_s,
            land_timed_out: false,
            link_lost: false,
            link_state: "connecting",
            status_text: "connecting",
            status_key: ("connecting", None),
            disarm_sent: false,
            stats: HardwareStats::default(),
            touchdown: None,
        }
    }

    /// The link was lost (the world ended because of it).
    pub fn link_lost(&self) -> bool {
        self.link_lost
    }

    /// Whether the landing asked for by a signal did not end in a disarm within
    /// `failsafe.land_timeout_s`.
    pub fn land_timed_out(&self) -> bool {
        self.land_timed_out
    }

    /// The touchdown as the estimate saw it, once the mission declared one.
    pub fn touchdown(&self) -> Option<EstimatedTouchdown> {
        self.touchdown
    }

    /// The run's counters.
    pub fn stats(&self) -> &HardwareStats {
        &self.stats
    }

    /// Makes the vehicle safe at once: zero thrust, forced disarm (also in the air).
    fn make_safe(&mut self) {
        let _ = self
            .link
            .send_setpoint(self.commanding.idle(), self.link.now_s());
        let _ = self.link.send_command(VehicleCommand::ForceDisarm);
        self.disarm_sent = true;
    }

    /// The landing-target profile's step of one tick (see [`Companion`]): take off once the
    /// estimator's ground alignment is done, hold, ask for the precision landing once the marker
    /// has been seen for `mission.hover_hold_s`, and send the pad on every new marker fix.
    fn companion_step(&mut self, out: &StackOutput) {
        use quadd_dynamics::state;
        let t = self.t;
        let est = &out.estimate;
        let height = -est.state[state::Z];
        let send = |w: &Self, cmd: VehicleCommand| {
            let _ = w.link.send_command(cmd);
        };
        let land = quadd_link::autopilot::set_mode_command(
            self.commanding.autopilot,
            quadd_link::autopilot::FlightMode::Land,
        );
        self.companion = match self.companion {
            Companion::Idle if out.mission.phase != Phase::Arming && out.mission.armed => {
                let altitude_m = match self.commanding.autopilot {
                    // PX4's NAV_TAKEOFF altitude is AMSL.
                    Autopilot::Px4 => self
                        .tel
                        .altitude_amsl_m
                        .map_or(f32::NAN, |a| (a + self.climb_m) as f32),
                    _ => self.climb_m as f32,
                };
                send(self, VehicleCommand::Takeoff { altitude_m });
                Companion::TakingOff(t)
            }
            Companion::TakingOff(since) if height >= self.climb_m - 0.25 => {
                let _ = since;
                Companion::Holding(t, None)
            }
            Companion::TakingOff(since) if t - since > 30.0 => {
                if let Some(c) = land {
                    send(self, c);
                }
                Companion::Aborted(t)
            }
            Companion::Holding(since, seen) => {
                let seen = if est.marker_visible {
                    seen.or(Some(t))
                } else {
                    None
                };
                match seen {
                    Some(s) if t - s >= self.hold_s => {
                        let precland = quadd_link::autopilot::set_mode_command(
                            self.commanding.autopilot,
                            quadd_link::autopilot::FlightMode::PrecisionLand,
                        );
                        if let Some(c) = precland {
                            send(self, c);
                        }
                        Companion::PrecisionLanding(t)
                    }
                    _ if t - since > self.search_timeout_s => {
                        if let Some(c) = land {
                            send(self, c);
                        }
                        Companion::Aborted(t)
                    }
                    _ => Companion::Holding(since, seen),
                }
            }
            other => other,
        };
        // The pad on every new marker fix, in the frame the autopilot reads.
        let fresh = out.marker.is_some_and(|m| m.visible) && est.marker_visible;
        if fresh && !matches!(self.companion, Companion::Idle) {
            let rel_ned = -nalgebra::Vector3::new(
                est.state[state::X],
                est.state[state::Y],
                est.state[state::Z],
            );
            let frame = self.commanding.landing_target_frame();
            let position_m = match frame {
                quadd_link::LandingTargetFrame::LocalNed => {
                    self.tel.local_position_m.map(|p| p + rel_ned)
                }
                quadd_link::LandingTargetFrame::BodyFrd => {
                    let r = quadd_dynamics::kinematics::rotation_matrix(
                        est.state[state::PHI],
                        est.state[state::THETA],
                        est.state[state::PSI],
                    );
                    Some(r.transpose() * rel_ned)
                }
            };
            if let Some(position_m) = position_m {
                let target = quadd_link::Setpoint::LandingTarget {
                    position_m,
                    frame,
                    target_num: u8::try_from(est.last_marker_id.unwrap_or(0)).unwrap_or(0),
                    valid: true,
                };
                if self.link.send_setpoint(target, self.link.now_s()).is_ok() {
                    self.landing_targets_sent += 1;
                } else {
                    self.stats.setpoints_dropped += 1;
                }
            }
        }
    }

    /// The landing-target profile's last step.
    pub fn companion(&self) -> Companion {
        self.companion
    }

    /// LANDING_TARGETs sent.
    pub fn landing_targets_sent(&self) -> u64 {
        self.landing_targets_sent
    }

    /// When the vehicle was handed to the autopilot's own LAND [s], if it was.
    pub fn handed_over_t(&self) -> Option<f64> {
        self.handed_over_t
    }

    /// After the hand-over, the autopilot landed and disarmed the vehicle.
    pub fn autopilot_disarmed(&self) -> bool {
        self.autopilot_disarmed
    }

    /// The custom mode the vehicle left the profile's flight mode for, if it did.
    pub fn mode_lost(&self) -> Option<u32> {
        self.mode_lost
    }

    /// When the camera was found stopped before the take-off [s] (the take-off was refused).
    pub fn camera_lost_before_takeoff(&self) -> Option<f64> {
        self.camera_lost_before_takeoff
    }

    /// The vehicle's mode changes: (tick time [s], custom mode).
    pub fn mode_changes(&self, link_to_tick_s: f64) -> Vec<(f64, u32)> {
        self.tel
            .mode_changes
            .iter()
            .map(|&(t, m)| (t + link_to_tick_s, m))
            .collect()
    }
}

impl World for HardwareWorld<'_> {
    fn link_state(&self) -> Option<&'static str> {
        Some(self.status_text)
    }

    fn sense(&mut self) -> Result<Option<SensorFrame>, SimError> {
        if quadd_process::signals::count() >= 1 {
            self.land = true;
            self.land_since_t.get_or_insert(self.t);
            // An autopilot with modes lands itself: hand the vehicle to its LAND.
            if self.handed_over_t.is_none()
                && self.commanding.hands_over()
                && let Some(cmd) = quadd_link::autopilot::set_mode_command(
                    self.commanding.autopilot,
                    quadd_link::autopilot::FlightMode::Land,
                )
            {
                let _ = self.link.send_command(cmd);
                self.handed_over_t = Some(self.t);
            }
        }
        if let Some(t0) = self.land_since_t
            && self.t - t0 > self.land_timeout_s
        {
            self.land_timed_out = true;
            return Ok(None);
        }
        let state = self.link.state();
        self.link_state = match state {
            LinkState::Connecting => "connecting",
            LinkState::Up => "up",
            LinkState::Degraded => "degraded",
            LinkState::Lost => "lost",
        };
        if state == LinkState::Lost {
            self.link_lost = true;
            return Ok(None);
        }
        let t = self.t;
        self.tel.drain(self.link);
        // The status line's link field with the vehicle's mode (built only when either changes).
        let mode = self.tel.vehicle.map(|(_, cm, _)| cm);
        if (self.link_state, mode) != self.status_key {
            self.status_key = (self.link_state, mode);
            self.status_text = match mode {
                Some(cm) if self.commanding.autopilot != Autopilot::Generic => interned(format!(
                    "{} | vehicle {}",
                    self.link_state,
                    quadd_link::autopilot::mode_name(self.commanding.autopilot, cm)
                )),
                _ => self.link_state,
            };
        }
        if let Some((armed, cm, _)) = self.tel.vehicle {
            let autopilot_lands = self.handed_over_t.is_some()
                || matches!(
                    self.companion,
                    Companion::PrecisionLanding(_) | Companion::Aborted(_)
                );
            if autopilot_lands && !armed {
                // The autopilot landed it and disarmed: nothing more to fly.
                self.autopilot_disarmed = true;
                if self.touchdown.is_none() {
                    self.touchdown = self.last_estimate;
                }
                return Ok(None);
            }
            if self.handed_over_t.is_none()
                && armed
                && let Some(mode) = self.commanding.watched_mode()
                && !quadd_link::autopilot::in_mode(self.commanding.autopilot, cm, mode)
            {
                // Its failsafe or the pilot took the vehicle: stop commanding it.
                self.mode_lost = Some(cm);
                return Ok(None);
            }
        }
        let imu = self.tel.take_imu().map(|s| ImuSample {
            t,
            gyro: s.gyro_rad_s,
            accel: s.accel_m_s2,
            mag: s.mag_gauss,
        });
        self.stats.imu_ticks += u64::from(imu.is_some());
        let baro = self.tel.take_pressure().map(|p| BaroSample {
            t,
            altitude_m: self.baro.altitude_m(p),
        });
        self.stats.baro_samples += u64::from(baro.is_some());
        self.corners.clear();
        let mut frame_capture_t = None;
        if let Some(f) = self.camera.and_then(Camera::try_frame) {
            let tc = (f.t_capture_s + self.camera_offset_s).min(t);
            self.corners
                .set(f.raw.as_deref().map(|r| r.iter().copied()));
            self.stats.frames_used += 1;
            self.stats.capture_to_tick_us.add((t - tc) * 1e6);
            frame_capture_t = Some(tc);
        }
        // A camera that stopped before the take-off (end of a file, a stream that ended): the
        // mission is asked to land, which from the arming phase is a disarm — the vehicle
        // never leaves the ground without the camera the landing needs.
        if self.before_takeoff
            && self.camera_lost_before_takeoff.is_none()
            && self.camera.and_then(Camera::stopped).is_some()
        {
            self.camera_lost_before_takeoff = Some(t);
            self.land = true;
        }
        Ok(Some(SensorFrame {
            t,
            imu,
            baro,
            frame_capture_t,
        }))
    }

    fn camera(&self) -> CameraInput<'_> {
        self.corners.input()
    }

    fn actuate(
        &mut self,
        out: &StackOutput,
        _on_step: &mut dyn FnMut(&quadd_dynamics::plant::PlantState),
    ) -> Result<(), SimError> {
        let m = &out.mission;
        self.before_takeoff = matches!(m.phase, Phase::Idle | Phase::Arming);
        let handed_over = self.handed_over_t.is_some();
        if m.phase == Phase::Touchdown && self.touchdown.is_none() {
            use quadd_dynamics::state;
            let x = &out.estimate.state;
            self.touchdown = Some(EstimatedTouchdown {
                t_s: self.t,
                x_m: x[state::X],
                y_m: x[state::Y],
                speed_m_s: state::velocity(x).norm(),
                yaw_error_rad: out
                    .estimate
                    .pad_heading_rad
                    .map(|h| quadd_dynamics::kinematics::wrap_angle(x[state::PSI] - h)),
            });
        }
        // The estimate of the last tick with a marker fix: where the autopilot put the vehicle
        // down, as far as quadd saw it (the camera loses the marker in the last centimetres).
        if out.estimate.marker_visible {
            use quadd_dynamics::state;
            let x = &out.estimate.state;
            self.last_estimate = Some(EstimatedTouchdown {
                t_s: self.t,
                x_m: x[state::X],
                y_m: x[state::Y],
                speed_m_s: state::velocity(x).norm(),
                yaw_error_rad: out
                    .estimate
                    .pad_heading_rad
                    .map(|h| quadd_dynamics::kinematics::wrap_angle(x[state::PSI] - h)),
            });
        }
        if self.commanding.profile == quadd_link::CommandProfile::LandingTarget {
            if !handed_over {
                self.companion_step(out);
            }
        } else if !handed_over
            && self
                .link
                .send_setpoint(
                    self.commanding.setpoint(out, out.attitude_target.as_ref()),
                    self.link.now_s(),
                )
                .is_err()
        {
            self.stats.setpoints_dropped += 1;
        }
        if m.phase == Phase::Disarmed && !self.disarm_sent && !handed_over {
            // On the ground (touchdown, or a take-off refused): an ordinary disarm.
            let _ = self.link.send_command(VehicleCommand::Disarm);
            self.disarm_sent = true;
        }
        if let Some(cam) = self.camera {
            let x = &out.estimate.state;
            cam.share_attitude(
                self.t,
                [
                    x[quadd_dynamics::state::PHI],
                    x[quadd_dynamics::state::THETA],
                    x[quadd_dynamics::state::PSI],
                ],
            );
        }
        self.k += 1;
        self.t = self.k as f64 * self.period_s;
        Ok(())
    }

    fn t(&self) -> f64 {
        self.t
    }

    fn land_requested(&self) -> bool {
        self.land
    }
}

/// Why the vehicle was not armed.
#[derive(Debug, Clone, PartialEq)]
pub enum PreArmError {
    /// No HEARTBEAT within [`HEARTBEAT_TIMEOUT_S`].
    NoHeartbeat,
    /// SIGINT/SIGTERM during the wait.
    Signal(i32),
    /// A check failed for [`PREARM_TIMEOUT_S`]; the failed checks.
    Checks(Vec<String>),
    /// The vehicle refused or did not answer the ARM command.
    Arm(String),
    /// The vehicle refused the profile's flight mode, or did not show it.
    Mode(String),
    /// The autopilot's settings could not be read, or do not fit the profile.
    Autopilot(String),
}

/// What the pre-arm checks found.
#[derive(Debug, Clone)]
struct PreArm {
    tel: TelemetryIn,
    baro: BaroReference,
    imu_hz: f64,
    baro_hz: f64,
    camera_hz: Option<f64>,
}

/// Sleeps `d` unless a signal arrived (returns it), calling `keep` first: the setpoint stream
/// that must run before and through the arming in the attitude profile (PX4 refuses OFFBOARD
/// without one and leaves it when it stops).
fn pause(d: Duration, keep: &mut dyn FnMut()) -> Result<(), PreArmError> {
    keep();
    std::thread::sleep(d);
    quadd_process::signals::stop_requested().map_or(Ok(()), |s| Err(PreArmError::Signal(s)))
}

/// The waits before arming (see the [module docs](self)).
fn prearm(
    link: &Link,
    camera: Option<&Camera>,
    start_height_m: f64,
    tel: TelemetryIn,
    keep: &mut dyn FnMut(),
) -> Result<PreArm, PreArmError> {
    let mut tel = tel;
    let g = quadd_link::telemetry::STANDARD_GRAVITY;
    let t1 = Instant::now();
    loop {
        // One window: count and average.
        let w0 = Instant::now();
        // Samples that arrived (counted) and the newest of each poll (checked).
        let (mut n_imu, mut n_checked, mut n_bad, mut acc, mut rate) = (0u32, 0u32, 0u32, 0.0, 0.0);
        let (mut scaled, mut highres) = (Vec::new(), Vec::new());
        let mut frames = 0u32;
        let mut last_imu_count = tel.imu_samples;
        while w0.elapsed() < Duration::from_secs(1) {
            pause(Duration::from_millis(5), keep)?;
            tel.drain(link);
            // Every sample of the window, not only the newest: count what arrived.
            if let Some(i) = tel.take_imu() {
                let new = tel.imu_samples - last_imu_count;
                last_imu_count = tel.imu_samples;
                let s = ImuSample {
                    t: 0.0,
                    gyro: i.gyro_rad_s,
                    accel: i.accel_m_s2,
                    mag: i.mag_gauss,
                };
                n_imu += u32::try_from(new).unwrap_or(u32::MAX);
                if imu_plausible(&s) {
                    n_checked += 1;
                    acc += s.accel.norm();
                    rate += s.gyro.norm();
                } else {
                    n_bad += 1;
                }
            }
            if let Some((inst, p)) = tel.scaled_pressure.take() {
                scaled.push((inst, p));
            }
            if let Some(p) = tel.highres_pressure.take() {
                highres.push(p);
            }
            if let Some(cam) = camera
                && cam.try_frame().is_some()
            {
                frames += 1;
            }
        }
        let win = w0.elapsed().as_secs_f64();
        // The chosen barometer: SCALED_PRESSURE (lowest instance), else the IMU's pressure.
        let lowest = scaled.iter().map(|(i, _)| *i).min();
        let (source, pressures): (Option<PressureSource>, Vec<f64>) = match lowest {
            Some(i) => (
                Some(PressureSource::Scaled(i)),
                scaled
                    .iter()
                    .filter(|(j, _)| *j == i)
                    .map(|(_, p)| *p)
                    .collect(),
            ),
            None if !highres.is_empty() => (Some(PressureSource::Highres), highres),
            None => (None, Vec::new()),
        };
        let plausible: Vec<f64> = pressures
            .iter()
            .copied()
            .filter(|p| PLAUSIBLE_PRESSURE_PA.contains(p))
            .collect();
        let imu_hz = f64::from(n_imu) / win;
        let baro_hz = pressures.len() as f64 / win;
        let camera_hz = camera.map(|_| f64::from(frames) / win);
        let mut failed = Vec::new();
        if imu_hz < MIN_IMU_HZ {
            failed.push(format!(
                "IMU telemetry (HIGHRES_IMU, SCALED_IMU or RAW_IMU): {imu_hz:.0} Hz, need at \
                 least {MIN_IMU_HZ:.0} Hz"
            ));
        } else if n_bad > 0 {
            failed.push(format!(
                "IMU: {n_bad} implausible samples (non-finite or beyond the sensor's range)"
            ));
        } else {
            let checked = f64::from(n_checked.max(1));
            let (a, w) = (acc / checked, rate / checked);
            if (a - g).abs() > REST_ACCEL_TOLERANCE_M_S2 || w > REST_RATE_MAX_RAD_S {
                failed.push(format!(
                    "IMU not at rest: mean |specific force| {a:.2} m/s² (g = {g:.2}), mean |rate| \
                     {w:.3} rad/s"
                ));
            }
        }
        if pressures.is_empty() {
            failed.push(
                "no barometer in the telemetry: no SCALED_PRESSURE(2,3), and no HIGHRES_IMU \
                 whose fields_updated marks abs_pressure"
                    .to_string(),
            );
        } else if baro_hz < MIN_BARO_HZ {
            failed.push(format!(
                "barometer telemetry (SCALED_PRESSURE or HIGHRES_IMU abs_pressure): \
                 {baro_hz:.0} Hz, need at least {MIN_BARO_HZ:.0} Hz"
            ));
        } else if plausible.len() != pressures.len() {
            failed.push(format!(
                "barometer: {} of {} pressures outside {:.0}..{:.0} Pa",
                pressures.len() - plausible.len(),
                pressures.len(),
                PLAUSIBLE_PRESSURE_PA.start(),
                PLAUSIBLE_PRESSURE_PA.end()
            ));
        }
        if let Some(hz) = camera_hz
            && hz < MIN_CAMERA_HZ
        {
            failed.push(format!(
                "camera: {hz:.1} frames/s delivered, need at least {MIN_CAMERA_HZ:.0}"
            ));
        }
        if failed.is_empty()
            && let Some(src) = source
        {
            let p_ref = plausible.iter().sum::<f64>() / plausible.len() as f64;
            tel.pressure_source = Some(src);
            // Start the run with fresh samples only.
            tel.imu = None;
            tel.scaled_pressure = None;
            tel.highres_pressure = None;
            if let Some(cam) = camera {
                let _ = cam.try_frame();
            }
            return Ok(PreArm {
                tel,
                baro: BaroReference::new(p_ref, start_height_m),
                imu_hz,
                baro_hz,
                camera_hz,
            });
        }
        if t1.elapsed().as_secs_f64() >= PREARM_TIMEOUT_S {
            return Err(PreArmError::Checks(failed));
        }
    }
}

/// Sends `command` and waits up to `timeout_s` for the vehicle's answer (the link retries
/// without an ACK); the ACK's round trip [s], or why not.
fn command_and_wait(
    link: &Link,
    command: VehicleCommand,
    what: &str,
    timeout_s: f64,
    keep: &mut dyn FnMut(),
) -> Result<Result<f64, String>, PreArmError> {
    let id = match link.send_command(command) {
        Ok(id) => id,
        Err(e) => return Ok(Err(format!("cannot send {what}: {e}"))),
    };
    let t0 = Instant::now();
    loop {
        while let Some(o) = link.try_recv_outcome() {
            if o.id() != id {
                continue;
            }
            return Ok(match o {
                CommandOutcome::Accepted { rtt_s, .. } => Ok(rtt_s),
                CommandOutcome::Rejected { result, .. } => {
                    Err(format!("the vehicle refused {what} (MAV_RESULT {result})"))
                }
                CommandOutcome::TimedOut { attempts, .. } => Err(format!(
                    "no answer to {what} after {attempts} transmissions"
                )),
                CommandOutcome::Superseded { .. } => Err(format!("{what} was superseded")),
            });
        }
        if t0.elapsed().as_secs_f64() > timeout_s {
            return Ok(Err(format!("no answer to {what} within {timeout_s} s")));
        }
        pause(Duration::from_millis(5), keep)?;
    }
}

/// Sends ARM and waits for the vehicle's answer.
fn arm(link: &Link, keep: &mut dyn FnMut()) -> Result<f64, PreArmError> {
    command_and_wait(link, VehicleCommand::Arm, "ARM", ARM_TIMEOUT_S, keep)?
        .map_err(PreArmError::Arm)
}

/// Waits for the vehicle's first HEARTBEAT and checks that it is the configured autopilot.
fn wait_heartbeat(
    link: &Link,
    autopilot: Autopilot,
    keep: &mut dyn FnMut(),
) -> Result<TelemetryIn, PreArmError> {
    let mut tel = TelemetryIn {
        mode_changes: Vec::with_capacity(64),
        ..TelemetryIn::default()
    };
    let t0 = Instant::now();
    while tel.heartbeats == 0 {
        if t0.elapsed().as_secs_f64() > HEARTBEAT_TIMEOUT_S {
            return Err(PreArmError::NoHeartbeat);
        }
        pause(Duration::from_millis(10), keep)?;
        tel.drain(link);
    }
    if let Some((_, _, mav_autopilot)) = tel.vehicle {
        let seen = Autopilot::from_mav_autopilot(mav_autopilot);
        if autopilot != Autopilot::Generic && seen.is_some_and(|a| a != autopilot) {
            return Err(PreArmError::Checks(vec![format!(
                "link.autopilot = \"{}\" but the vehicle's HEARTBEAT says {} (MAV_AUTOPILOT {})",
                autopilot.as_str(),
                seen.map_or("another autopilot", Autopilot::as_str),
                mav_autopilot
            )]));
        }
    }
    Ok(tel)
}

/// Asks the vehicle for the telemetry rates the stack needs (MAV_CMD_SET_MESSAGE_INTERVAL,
/// `link.request_message_rates`); the streams it did not accept, as warnings.
fn request_rates(
    link: &Link,
    config: &Config,
    keep: &mut dyn FnMut(),
) -> Result<Vec<String>, PreArmError> {
    let mut warnings = Vec::new();
    if !config.link.request_message_rates {
        return Ok(warnings);
    }
    for (name, id, hz) in quadd_config::downlink::requested_rates(config) {
        let interval_us = (1e6 / hz) as f32;
        let command = VehicleCommand::SetMessageInterval {
            message_id: id,
            interval_us,
        };
        if let Err(why) = command_and_wait(link, command, &format!("{name} at {hz} Hz"), 1.5, keep)?
        {
            warnings.push(why);
        }
    }
    Ok(warnings)
}

/// Reads `names` with the parameter protocol (each asked up to three times, 1 s apart).
fn read_params(
    link: &Link,
    tel: &mut TelemetryIn,
    names: &[&str],
    keep: &mut dyn FnMut(),
) -> Result<(), PreArmError> {
    for name in names {
        for _ in 0..3 {
            if tel.params.contains_key(*name) {
                break;
            }
            let _ = link.request_param(name);
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(1) && !tel.params.contains_key(*name) {
                pause(Duration::from_millis(10), keep)?;
                tel.drain(link);
            }
        }
    }
    Ok(())
}

/// Everything before the take-off (see the [module docs](self)): the vehicle's HEARTBEAT (and
/// that it is the configured autopilot), the telemetry rates, the autopilot's settings the
/// profile needs (ArduPilot's GUID_OPTIONS and climb speeds), the pre-arm checks, the profile's
/// flight mode, ARM. In the attitude profile an idle setpoint (level, no thrust) streams at
/// 50 Hz — on PX4 from the first HEARTBEAT on (it accepts OFFBOARD only with a stream), on
/// ArduPilot once GUIDED_NOGPS shows (it reads attitude targets only there) — and the loop takes
/// the stream over at once.
fn bring_up(
    link: &Link,
    config: &Config,
    camera: Option<&Camera>,
    start_height_m: f64,
) -> Result<(PreArm, f64, Commanding, Vec<String>), PreArmError> {
    let profile = config.link.profile;
    let autopilot = config.link.autopilot;
    let collective = quadd_link::command::ThrustField::Collective {
        hover_thrust: config.hover_thrust(),
        hover_n: config.vehicle.hover_thrust(),
    };
    let mut commanding = Commanding {
        profile,
        autopilot,
        thrust: collective,
    };
    let idle = commanding.idle();
    // PX4 needs the stream before it accepts OFFBOARD; ArduPilot reads SET_ATTITUDE_TARGET only
    // in GUIDED(_NOGPS), so its stream starts once the mode shows.
    let streaming = std::cell::Cell::new(
        commanding.streams_before_arming() && autopilot != Autopilot::ArduPilot,
    );
    let mut last = None::<Instant>;
    let mut keep = || {
        if streaming.get() && last.is_none_or(|l| l.elapsed() >= Duration::from_millis(20)) {
            let _ = link.send_setpoint(idle, link.now_s());
            last = Some(Instant::now());
        }
    };
    let mut tel = wait_heartbeat(link, autopilot, &mut keep)?;
    let warnings = request_rates(link, config, &mut keep)?;
    if profile == quadd_link::CommandProfile::Attitude && autopilot == Autopilot::ArduPilot {
        read_params(
            link,
            &mut tel,
            &crate::autopilot::ARDUPILOT_PARAMS,
            &mut keep,
        )?;
    }
    if profile == quadd_link::CommandProfile::Attitude {
        commanding.thrust = crate::autopilot::thrust_field(
            autopilot,
            config.hover_thrust(),
            config.vehicle.hover_thrust(),
            &tel.params,
        )
        .map_err(PreArmError::Autopilot)?;
    }
    let mut pre = prearm(link, camera, start_height_m, tel, &mut keep)?;
    enter_mode(link, &mut pre.tel, &commanding, &mut keep)?;
    streaming.set(commanding.streams_before_arming());
    let rtt = arm(link, &mut keep)?;
    Ok((pre, rtt, commanding, warnings))
}

/// Asks for the profile's flight mode and waits until the vehicle's HEARTBEAT shows it.
fn enter_mode(
    link: &Link,
    tel: &mut TelemetryIn,
    commanding: &Commanding,
    keep: &mut dyn FnMut(),
) -> Result<(), PreArmError> {
    let Some(mode) = commanding.flight_mode() else {
        return Ok(());
    };
    let Some(command) = quadd_link::autopilot::set_mode_command(commanding.autopilot, mode) else {
        return Ok(());
    };
    let name = crate::autopilot::mode_label(commanding.autopilot, mode);
    command_and_wait(link, command, &format!("the mode {name}"), 3.0, keep)?
        .map_err(PreArmError::Mode)?;
    let t0 = Instant::now();
    loop {
        tel.drain(link);
        if let Some((_, cm, _)) = tel.vehicle
            && quadd_link::autopilot::in_mode(commanding.autopilot, cm, mode)
        {
            return Ok(());
        }
        if t0.elapsed().as_secs_f64() > 3.0 {
            let now = tel.vehicle.map_or_else(
                || "unknown".to_string(),
                |(_, cm, _)| quadd_link::autopilot::mode_name(commanding.autopilot, cm),
            );
            return Err(PreArmError::Mode(format!(
                "the vehicle accepted {name} but its HEARTBEAT still shows {now} after 3 s"
            )));
        }
        pause(Duration::from_millis(10), keep)?;
    }
}

/// Opens `--camera` `camera_arg` (if given) for the stack configured as `stack`: its
/// intrinsics, pad and nominal rate. A camera that cannot deliver its first frame is refused
/// here (exit 2), before the vehicle is touched (`--hardware` and `quadd check`).
pub fn open_camera(
    config: &Config,
    stack: &quadd_flight::FlightConfig,
    camera_arg: Option<&str>,
) -> Result<Option<Camera>, DaemonError> {
    let Some(arg) = camera_arg else {
        return Ok(None);
    };
    Ok(Some(Camera::open(
        &CameraSource::parse(arg)?,
        &CameraOptions {
            intrinsics: stack.camera.intrinsics,
            intrinsics_source: config.camera.intrinsics_source(),
            fallback_rate_hz: stack.camera.frame_rate_hz,
            pad: stack.pad.clone(),
        },
    )?))
}

/// Opens `link.device` once, so a path that is not a serial device (missing, a directory, a
/// regular file, /dev/null) is a bad argument (exit 2) at once instead of "no telemetry" after
/// the heartbeat wait.
pub fn check_serial_device(config: &Config) -> Result<(), DaemonError> {
    quadd_link::serial::open(Path::new(&config.link.device), config.link.baud, false)
        .map(|_| ())
        .map_err(|e| {
            DaemonError::Usage(format!(
                "--hardware {}: cannot open the serial device: {e}",
                config.link.device
            ))
        })
}

/// The scenario `--hardware` flies: `--scenario`, else `landing` with a camera and `hover`
/// without; `landing` needs a camera.
pub fn hardware_scenario(
    requested: Option<VisionScenario>,
    camera: bool,
) -> Result<VisionScenario, DaemonError> {
    match (requested, camera) {
        (Some(VisionScenario::Landing), false) => Err(DaemonError::Usage(
            "--scenario landing needs --camera (the landing is flown on the marker); without a \
             camera fly --scenario hover"
                .into(),
        )),
        (Some(s), _) => Ok(s),
        (None, true) => Ok(VisionScenario::Landing),
        (None, false) => Ok(VisionScenario::Hover),
    }
}

/// The link of `--hardware` and `quadd check` under `config`: the device, baud rate, ids,
/// profile, the torque normalization, the loop rate (for the budget) and the link-loss time.
pub fn link_config(config: &Config) -> LinkConfig {
    let l = &config.link;
    let mut link_config = LinkConfig {
        device: l.device.clone().into(),
        baud: l.baud,
        system_id: l.system_id,
        component_id: l.component_id,
        vehicle_system_id: l.vehicle_system_id,
        vehicle_component_id: l.vehicle_component_id,
        profile: l.profile,
        // LANDING_TARGET goes out once per camera frame, the other setpoints every tick.
        command_rate_hz: if l.profile == quadd_link::CommandProfile::LandingTarget {
            config.camera.rate_hz
        } else {
            f64::from(config.loop_.rate_hz)
        },
        normalization: config.torque_normalization(),
        ..LinkConfig::default()
    };
    link_config.health.lost_after_s = config.failsafe.link_lost_after_s;
    link_config
}

/// `quadd --hardware DEVICE` (see the [module docs](self)).
pub fn hardware(
    config: &Config,
    scenario: Option<VisionScenario>,
    camera_arg: Option<&str>,
    summary_path: Option<&Path>,
    gcs: Option<&str>,
) -> Result<Outcome, DaemonError> {
    // 1. Refuse bad configuration before touching anything.
    let scenario = hardware_scenario(scenario, camera_arg.is_some())?;
    let opts = vision_options(scenario, config, 0.0);
    if let Some(w) = config.touchdown_view_warning() {
        quadd_files::output::warn(&w);
    }
    let stack_cfg = opts.sim_config().stack;
    let stack = FlightStack::new(&stack_cfg)
        .map_err(|e| DaemonError::Usage(format!("flight stack configuration: {e}")))?;
    let instance = config.loop_.instance.as_str();
    ipc::quiet_logs();
    let (_, alive) = ipc::cleanup_and_check(instance)?;
    if alive {
        return Err(DaemonError::Usage(format!(
            "a quadd with instance `{instance}` is already running; pick another with --instance"
        )));
    }
    // The camera next: a bad camera is refused before the vehicle is touched, and its thread
    // is spawned before this thread asks for SCHED_FIFO and a CPU (threads inherit both).
    let mut camera = open_camera(config, &stack_cfg, camera_arg)?;

    // 2. The link, the topics, the log. The device is checked once here; the link's I/O
    // thread then opens it for good (and reopens it after a drop-out).
    check_serial_device(config)?;
    let link_config = link_config(config);
    let mut gcs = match gcs {
        Some(spec) => Some(
            crate::gcs::GcsStream::open(
                spec,
                crate::gcs::GcsConfig {
                    identity: crate::gcs::Identity::OnboardController,
                    system_id: link_config.vehicle_system_id,
                    ..crate::gcs::GcsConfig::default()
                },
            )
            .map_err(|e| DaemonError::Usage(e.to_string()))?,
        ),
        None => None,
    };
    let forwarder = match gcs.as_mut() {
        Some(g) => Some(
            g.forwarder()
                .map_err(|e| DaemonError::Usage(e.to_string()))?,
        ),
        None => None,
    };
    let path = crate::run::log_path(config, "hardware");
    let tlog_file = tlog_path(&path);
    // Known at start-up, so a bad argument (exit 2), like the log.
    let tlog = TlogWriter::create(&tlog_file)
        .map_err(|e| DaemonError::Usage(format!("creating {}: {e}", tlog_file.display())))?;
    let taps = Taps {
        tlog: Some(tlog),
        forward: forwarder.clone().map(|f| {
            let forward: quadd_link::FrameForward = Box::new(move |frame| f.forward(frame));
            forward
        }),
    };
    let link = Link::open_with(link_config, Instant::now(), taps)
        .map_err(|e| DaemonError::Usage(format!("link to {}: {e}", config.link.device)))?;
    let mut publishers = Publishers::new(ipc::create_node(instance)?, instance)?;
    quadd_process::signals::install().map_err(|source| DaemonError::Io {
        what: "installing the SIGINT/SIGTERM handler".into(),
        source,
    })?;
    let mut metadata = BTreeMap::new();
    metadata.insert("version".into(), env!("CARGO_PKG_VERSION").into());
    // `scenario = hardware` keeps `quadd replay` from taking the log for a `--sim` one (its
    // IMU is not on every tick, and the stack's camera may be a calibrated one).
    metadata.insert("scenario".into(), "hardware".into());
    metadata.insert("mission".into(), scenario.name().into());
    metadata.insert("device".into(), config.link.device.clone());
    metadata.insert("profile".into(), "flight".into());
    if let Some(c) = &camera {
        let i = c.info();
        metadata.insert(
            "camera".into(),
            format!(
                "{} {} ({}, {}x{} px, {:.1} Hz)",
                i.source.kind(),
                i.source.path().display(),
                i.backend,
                i.width,
                i.height,
                i.rate_hz
            ),
        );
    }
    metadata.insert("config".into(), config.resolved().to_documented_toml());
    let recorder = Recorder::start(&RecorderConfig {
        path: path.clone(),
        chunk_size_bytes: config.log.chunk_size_bytes,
        zstd_level: config.log.zstd_level,
        queue_capacity: config.log.queue_capacity_ticks as usize,
        drop_when_full: true,
        metadata,
    })
    .map_err(crate::run::log_start_error)?;
    let l = &config.loop_;
    let report = realtime_setup(l.realtime_priority, l.lock_memory, l.cpu);
    if !report.refused.is_empty() {
        eprintln!(
            "quadd: warning: real-time setup refused: {}; running with normal scheduling",
            report.refused.join(", ")
        );
    }

    // 3. Pre-arm checks, then ARM.
    let camera_epoch_ns = monotonic_ns();
    if let Some(c) = camera.as_mut() {
        c.start(camera_epoch_ns);
    }
    let checked = bring_up(
        &link,
        config,
        camera.as_ref(),
        stack_cfg.mission.landed_height_m,
    );
    let (pre, arm_rtt_s, commanding, rate_warnings) = match checked {
        Ok(v) => v,
        Err(e) => {
            if let Some(c) = camera {
                c.finish();
            }
            let device = &config.link.device;
            let (stop, failures) = match &e {
                PreArmError::NoHeartbeat => ("no_heartbeat", Vec::new()),
                PreArmError::Signal(_) => ("signal", Vec::new()),
                PreArmError::Checks(f) => ("prearm_failed", f.clone()),
                PreArmError::Arm(_) => ("arm_refused", Vec::new()),
                PreArmError::Mode(_) => ("mode_refused", Vec::new()),
                PreArmError::Autopilot(_) => ("autopilot_settings", Vec::new()),
            };
            let reason = match e {
                PreArmError::NoHeartbeat => format!(
                    "no HEARTBEAT from the vehicle on {device} within {HEARTBEAT_TIMEOUT_S} s; \
                     not armed"
                ),
                PreArmError::Signal(s) => {
                    format!("stopped by signal {s} before arming; the vehicle was not armed")
                }
                PreArmError::Checks(failed) => format!(
                    "pre-arm checks failed on {device} for {PREARM_TIMEOUT_S} s, not armed: {}",
                    failed.join("; ")
                ),
                PreArmError::Arm(why) => format!("arming {device}: {why}"),
                PreArmError::Mode(why) => format!("flight mode on {device}: {why}; not armed"),
                PreArmError::Autopilot(why) => {
                    format!("the autopilot on {device}: {why}; not armed")
                }
            };
            let _ = recorder.finish_with(&LogOutcome::not_flown(stop, &reason));
            if let Some(p) = summary_path {
                crate::run::write_summary(
                    p,
                    &not_flown_summary(scenario, device, stop, &reason, &failures),
                )?;
            }
            return Err(DaemonError::PreArm(reason));
        }
    };
    for w in &rate_warnings {
        quadd_files::output::warn(&format!("telemetry rate request: {w}"));
    }
    eprintln!(
        "quadd: {} profile on {}{}",
        commanding.profile_name(),
        commanding.autopilot.as_str(),
        if commanding.profile == quadd_link::CommandProfile::Attitude {
            format!(
                "; thrust field: {}",
                crate::autopilot::describe(&commanding.thrust)
            )
        } else {
            String::new()
        }
    );
    eprintln!(
        "quadd: pre-arm checks passed: IMU {} at {:.0} Hz, barometer {} at {:.0} Hz{}; armed \
         (ACK after {:.0} ms); flying `{}`",
        pre.tel.imu_source.map_or_else(String::new, imu_source_name),
        pre.imu_hz,
        pre.tel
            .pressure_source
            .map_or_else(String::new, PressureSource::name),
        pre.baro_hz,
        pre.camera_hz
            .map_or_else(String::new, |hz| format!(", camera at {hz:.0} frames/s")),
        arm_rtt_s * 1e3,
        scenario.name()
    );

    // 4. The flight: the one stepper with the daemon's observer on a real-time clock.
    let period_s = config.loop_.period_s();
    let mut clock = RealtimeClock::new((period_s * 1e9).round() as u64);
    let camera_offset_s = (camera_epoch_ns as f64 - clock.release_ns(0) as f64) * 1e-9;
    let world = HardwareWorld::new(
        &link,
        camera.as_ref(),
        &pre,
        (period_s, camera_offset_s),
        config.failsafe.land_timeout_s,
        commanding,
        &stack_cfg.mission,
    );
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
    let wall0 = monotonic_ns();
    let mut observer = DaemonObserver::new(
        &mut clock,
        Some(&mut publishers),
        Some(&recorder),
        config,
        period_s,
    )
    .land_on_first_signal()
    .with_gcs(gcs);
    observer.event(Event {
        t: 0.0,
        kind: EventKind::Armed,
        value: 1.0,
    });
    let link_t0_s = link.now_s();
    let end = session.run(&mut observer);
    let t_end = session.world().t();
    let modes = session.world().mode_changes(-link_t0_s);
    for &(t, cm) in &modes {
        observer.event(Event {
            t: t.max(0.0),
            kind: EventKind::VehicleMode,
            value: f64::from(cm),
        });
    }
    match &end {
        Ok(End::WorldEnded) if session.world().autopilot_disarmed() => {
            match (session.world().handed_over_t(), session.world().companion()) {
                (Some(t), _) => eprintln!(
                    "quadd: the autopilot landed the vehicle and disarmed (handed over to its LAND \
                     at t = {t:.2} s)"
                ),
                (None, Companion::PrecisionLanding(t)) => eprintln!(
                    "quadd: the autopilot's precision landing (asked for at t = {t:.2} s) put the \
                     vehicle down and disarmed at t = {t_end:.2} s"
                ),
                (None, _) => eprintln!(
                    "quadd: the autopilot landed the vehicle and disarmed at t = {t_end:.2} s"
                ),
            }
        }
        Ok(End::WorldEnded) if session.world().mode_lost().is_some() => {
            let cm = session.world().mode_lost().unwrap_or_default();
            quadd_files::output::warn(&format!(
                "the vehicle left {} for {} at t = {t_end:.2} s: its own failsafe (or the pilot) \
                 flies it; quadd stopped commanding",
                commanding.flight_mode().map_or_else(
                    String::new,
                    |m| crate::autopilot::mode_label(commanding.autopilot, m)
                ),
                quadd_link::autopilot::mode_name(commanding.autopilot, cm)
            ));
            observer.event(Event {
                t: t_end,
                kind: EventKind::AutopilotTookOver,
                value: f64::from(cm),
            });
            observer.set_stop(StopReason::Failsafe(EventKind::AutopilotTookOver));
        }
        Ok(End::WorldEnded) if session.world().link_lost() => {
            // Stop commanding: the vehicle's own command timeout takes over.
            quadd_files::output::warn(&format!(
                "link to {} lost at t = {t_end:.2} s (no telemetry for {} s, \
                 failsafe.link_lost_after_s): stopped commanding; the vehicle's own failsafe \
                 flies it now",
                config.link.device, config.failsafe.link_lost_after_s
            ));
            observer.event(Event {
                t: t_end,
                kind: EventKind::LinkLost,
                value: 0.0,
            });
            observer.set_stop(StopReason::Failsafe(EventKind::LinkLost));
        }
        Ok(End::WorldEnded) if session.world().land_timed_out() => {
            session.world_mut().make_safe();
            let timeout_s = config.failsafe.land_timeout_s;
            eprintln!(
                "quadd: the vehicle did not land within {timeout_s} s of the land request \
                 (failsafe.land_timeout_s); forced disarm"
            );
            observer.event(Event {
                t: t_end,
                kind: EventKind::LandTimeout,
                value: timeout_s,
            });
            observer.set_stop(StopReason::Failsafe(EventKind::LandTimeout));
        }
        Ok(End::Disarmed) => {}
        // A second signal, a failsafe of the observer, or an error: safe at once.
        _ => session.world_mut().make_safe(),
    }
    if let Some(st) = camera.as_ref().and_then(Camera::stopped) {
        // The capture ended during the flight (end of a file, a device gone); the mission's
        // marker-lost rules flew on. Logged with the time it happened.
        eprintln!(
            "quadd: camera stopped at t = {:.2} s: {}",
            st.t_s + camera_offset_s,
            st.reason
        );
        observer.event(Event {
            t: st.t_s + camera_offset_s,
            kind: EventKind::CameraStopped,
            value: st.frames as f64,
        });
    }
    let camera_lost_before_takeoff = session.world().camera_lost_before_takeoff();
    if camera_lost_before_takeoff.is_some() {
        observer.set_stop(StopReason::Failsafe(EventKind::CameraStopped));
    }
    let gcs_stats = observer.gcs_stats();
    if let Some(w) = gcs_stats.as_ref().and_then(crate::gcs::GcsStats::warning) {
        quadd_files::output::warn(&w);
    }
    let outcome = observer.outcome((monotonic_ns() - wall0) as f64 * 1e-9);
    let end_kind = end.as_ref().ok().copied();
    if let Err(e) = end {
        let _ = recorder.finish_with(&LogOutcome::of_error(&e));
        return Err(DaemonError::VisionRun(crate::vision_run::VisionRunError(e)));
    }
    let metrics = session.metrics().ok_or_else(|| {
        DaemonError::VisionRun(crate::vision_run::VisionRunError(
            quadd_sim::SimError::Config("a vision session without metrics".into()),
        ))
    })?;
    let land_requested = session.stack().mission().land_requested();
    let autopilot_landed = session.world().autopilot_disarmed();
    let handed_over_t = session.world().handed_over_t();
    let mode_lost = session.world().mode_lost();
    let link_lost = session.world().link_lost();
    let companion = session.world().companion();
    let landing_targets_sent = session.world().landing_targets_sent();
    let refused_takeoff = metrics
        .transitions
        .iter()
        .any(|tr| tr.from == Phase::Arming && tr.to == Phase::Disarmed);
    let hw_stats = session.world().stats().clone();
    let touchdown = session.world().touchdown();
    let ignored = session.world().tel.ignored_position;
    drop(session);
    // Give the last commands a moment to leave, then close the link.
    std::thread::sleep(Duration::from_millis(100));
    let taps = link.finish();
    let mut result = VisionResult::from_metrics(scenario, &metrics);
    result.set_estimated_touchdown(
        touchdown.map(|td| (td.x_m, td.y_m, td.speed_m_s)),
        touchdown.and_then(|td| td.yaw_error_rad),
    );
    // The landing-target profile: the autopilot's precision landing is the landing, and the
    // vehicle's disarm after it the touchdown.
    let precision_landed = matches!(companion, Companion::PrecisionLanding(_))
        && (autopilot_landed || matches!(end_kind, Some(End::Disarmed)));
    if commanding.profile == quadd_link::CommandProfile::LandingTarget {
        result.landed = precision_landed;
        result.mission_met = precision_landed;
    }
    let reached_hover = metrics.transitions.iter().any(|tr| tr.to == Phase::Hover);
    // A hover landed on request lands as a landing mission would (the one verdict's rule).
    let safe_landing = quadd_sim::verdict::mission_met(
        VisionScenario::Landing,
        &quadd_sim::verdict::Judged {
            landed: result.landed,
            landed_in_place: result.landed_in_place,
            estimator_failed: result.estimator_fault.is_some(),
            hover_measured: false,
            final_phase: metrics.final_phase,
        },
    );
    let met = !matches!(outcome.stop, StopReason::Failsafe(_))
        && match scenario {
            VisionScenario::Landing => result.mission_met && !land_requested,
            VisionScenario::Hover => {
                reached_hover && land_requested && (safe_landing || autopilot_landed)
            }
        };
    if let Some(t) = camera_lost_before_takeoff {
        eprintln!(
            "quadd: take-off refused: the camera stopped before the take-off (seen at t = \
             {t:.2} s); disarmed"
        );
    } else if refused_takeoff && !land_requested {
        eprintln!(
            "quadd: take-off refused: estimator unhealthy during the ground alignment ({}); \
             disarmed",
            result.estimator_fault.map_or("unknown", |(_, why)| why)
        );
    }
    let (mut extra, mut human) = (result.json(scenario), result.human(scenario));
    extra.insert("mode".into(), serde_json::json!("hardware"));
    let ap = commanding.autopilot;
    extra.insert(
        "autopilot".into(),
        serde_json::json!({
            "name": ap.as_str(),
            "profile": commanding.profile_name(),
            "thrust_field": (commanding.profile == quadd_link::CommandProfile::Attitude)
                .then(|| crate::autopilot::describe(&commanding.thrust)),
            "modes": modes
                .iter()
                .map(|&(t, cm)| serde_json::json!({
                    "t": t,
                    "custom_mode": cm,
                    "mode": quadd_link::autopilot::mode_name(ap, cm),
                }))
                .collect::<Vec<_>>(),
            "handed_over_t": handed_over_t,
            "landed_by_autopilot": autopilot_landed,
            "took_over": mode_lost.map(|cm| quadd_link::autopilot::mode_name(ap, cm)),
            "landing_targets_sent": landing_targets_sent,
            "companion": match companion {
                Companion::Idle => None,
                Companion::TakingOff(_) => Some("taking_off"),
                Companion::Holding(..) => Some("holding"),
                Companion::PrecisionLanding(_) => Some("precision_landing"),
                Companion::Aborted(_) => Some("aborted"),
            },
            "failsafe": (link_lost || mode_lost.is_some())
                .then(|| commanding.link_loss_failsafe()),
        }),
    );
    // No truth on a vehicle: the touchdown is the onboard estimate's, and there is no seeded
    // start offset.
    extra.insert("seed".into(), serde_json::Value::Null);
    extra.insert("start_offset_m".into(), serde_json::Value::Null);

    extra.insert("mission".into(), serde_json::json!(scenario.name()));
    extra.insert("mission_met".into(), serde_json::json!(met));
    extra.insert("land_requested".into(), serde_json::json!(land_requested));
    extra.insert(
        "telemetry".into(),
        serde_json::json!({
            "imu_source": pre.tel.imu_source.map(imu_source_name),
            "imu_hz_prearm": pre.imu_hz,
            "barometer_source": pre.tel.pressure_source.map(PressureSource::name),
            "barometer_hz_prearm": pre.baro_hz,
            "imu_ticks": hw_stats.imu_ticks,
            "baro_samples": hw_stats.baro_samples,
            "setpoints_dropped": hw_stats.setpoints_dropped,
            "vehicle_estimates_ignored": ignored,
        }),
    );
    if let Some(c) = camera {
        let (m, h) = camera_summary(c, &hw_stats);
        extra.extend(m);
        human += &h;
    }
    let (m, h) = taps_summary(&tlog_file, taps, gcs_stats, forwarder.as_ref());
    extra.extend(m);
    human += &h;
    let (rec, rec_error) =
        recorder.finish_with(&crate::executor::log_outcome::of_hardware(&outcome, met));
    let mut extra = Some((extra, human));
    crate::run::note_log_error(&mut extra, rec_error.as_ref());
    crate::run::report_run(
        "hardware",
        0.0,
        true,
        0,
        &path,
        &outcome,
        rec,
        summary_path,
        extra,
    )?;
    if let Some(e) = rec_error {
        return Err(DaemonError::Recorder(e));
    }
    Ok(if met {
        Outcome::Success
    } else {
        Outcome::MissionFailed
    })
}

/// The `--summary` of a hardware run that ended before the take-off (no heartbeat, pre-arm
/// checks failed, ARM refused, a signal): the pinned keys with nothing flown, `stop` naming
/// the step that ended it, `reason` the message also printed on stderr, and
/// `prearm_failures` each failed check.
fn not_flown_summary(
    scenario: VisionScenario,
    device: &str,
    stop: &str,
    reason: &str,
    failures: &[String],
) -> serde_json::Value {
    serde_json::json!({
        "scenario": "hardware",
        "mode": "hardware",
        "mission": scenario.name(),
        "device": device,
        "duration_s": 0.0,
        "ticks": 0,
        "deadline_misses": 0,
        "loop_period_us": null,
        "final_state": null,
        "seed": null,
        "start_offset_m": null,
        "stop": stop,
        "reason": reason,
        "prearm_failures": failures,
        "armed": false,
        "landed": false,
        "mission_met": false,
        "touchdown": null,
        "touchdown_source": "estimate",
    })
}

/// The `tlog` and `gcs` keys of the summary and their human lines. A `.tlog` that could not
/// be written completely is a warning on stderr, not a failed mission.
fn taps_summary(
    path: &Path,
    taps: TapsReport,
    gcs: Option<crate::gcs::GcsStats>,
    forwarder: Option<&crate::gcs::GcsForwarder>,
) -> (serde_json::Map<String, serde_json::Value>, String) {
    use serde_json::json;
    use std::fmt::Write as _;
    let mut m = serde_json::Map::new();
    let mut human = String::new();
    match taps.tlog {
        Some(Ok(t)) => {
            m.insert(
                "tlog".into(),
                json!({
                    "path": path.display().to_string(),
                    "frames_rx": t.frames_rx,
                    "frames_tx": t.frames_tx,
                    "bytes": t.bytes,
                    "skipped_rx_bytes": t.skipped_rx_bytes,
                    "error": null,
                }),
            );
            let _ = writeln!(
                human,
                "  tlog            {}: {} frames received, {} sent ({:.1} kB)",
                path.display(),
                t.frames_rx,
                t.frames_tx,
                t.bytes as f64 * 1e-3
            );
        }
        Some(Err(e)) => {
            eprintln!("quadd: warning: the .tlog is incomplete: {e}");
            m.insert(
                "tlog".into(),
                json!({"path": path.display().to_string(), "error": e.to_string()}),
            );
            let _ = writeln!(
                human,
                "  tlog            {}: incomplete: {e}",
                path.display()
            );
        }
        None => {}
    }
    if let Some(mut g) = gcs {
        if let Some(f) = forwarder {
            let fs = f.stats();
            (g.forwarded, g.forward_dropped, g.forward_errors) = (fs.sent, fs.dropped, fs.errors);
        }
        m.insert(
            "gcs".into(),
            json!({
                "sent": g.sent,
                "dropped": g.dropped,
                "errors": g.errors,
                "forwarded": g.forwarded,
                "forward_dropped": g.forward_dropped,
                "forward_errors": g.forward_errors,
            }),
        );
        let _ = writeln!(
            human,
            "  gcs             {} messages sent, {} vehicle frames forwarded, {} dropped, {} \
             errors",
            g.sent,
            g.forwarded,
            g.dropped + g.forward_dropped,
            g.errors + g.forward_errors
        );
    }
    (m, human)
}

/// The `camera` key of the summary and its human lines.
fn camera_summary(
    c: Camera,
    hw: &HardwareStats,
) -> (serde_json::Map<String, serde_json::Value>, String) {
    use serde_json::json;
    let dropped = c.dropped();
    let info = c.info().clone();
    let stop = c.stopped().cloned();
    let cs = c.finish();
    let process = Percentiles::from(&cs.process_us);
    let detect = Percentiles::from(&cs.detect_us);
    let lat = Percentiles::from(&hw.capture_to_tick_us);
    let mut m = serde_json::Map::new();
    m.insert(
        "camera".into(),
        json!({
            "source": info.source.path().display().to_string(),
            "kind": info.source.kind(),
            "backend": info.backend,
            "width": info.width,
            "height": info.height,
            "rate_hz": info.rate_hz,
            "measured_rate_hz": cs.measured_rate_hz(),
            "file_frames": info.frame_count,
            "frames": cs.frames,
            "frames_used": hw.frames_used,
            "frames_dropped": dropped,
            "frames_with_marker": cs.with_marker,
            "detect_errors": cs.detect_errors,
            "process_us": process,
            "detect_us": detect,
            "capture_to_tick_us": lat,
            "stopped": stop.is_some(),
            "stop_reason": stop.as_ref().map(|s| s.reason.clone()),
        }),
    );
    let human = format!(
        "  camera          {} {} ({}, {}x{} px): {} frames at {}, {} with the marker, {} used \
         by the stack, {} dropped{}\n                  capture+detect p50 {:.0} us, p99 {:.0} us \
         (detect p50 {:.0} us); capture to tick p50 {:.0} us\n",
        info.source.kind(),
        info.source.path().display(),
        info.backend,
        info.width,
        info.height,
        cs.frames,
        cs.measured_rate_hz()
            .map_or_else(|| "? Hz".to_string(), |hz| format!("{hz:.1} Hz")),
        cs.with_marker,
        hw.frames_used,
        dropped,
        stop.map_or(String::new(), |s| format!("; stopped: {}", s.reason)),
        process.p50,
        process.p99,
        detect.p50,
        lat.p50,
    );
    (m, human)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isa_altitude_inverts_the_emulators_pressure_and_the_reference_zeroes_the_start() {
        for h in [-200.0, 0.0, 0.15, 1.5, 6.0, 2500.0] {
            let p = quadd_link::emulator::isa_pressure_pa(h);
            assert!((isa_altitude_m(p) - h).abs() < 1e-6, "{h}");
        }
        // A start 400 m above sea level, resting 0.15 m above the pad: the reference pressure
        // reads 0.15 m, 1.5 m of climb reads 1.65 m.
        let r = BaroReference::new(quadd_link::emulator::isa_pressure_pa(400.0), 0.15);
        assert!((r.altitude_m(quadd_link::emulator::isa_pressure_pa(400.0)) - 0.15).abs() < 1e-9);
        assert!((r.altitude_m(quadd_link::emulator::isa_pressure_pa(401.5)) - 1.65).abs() < 1e-6);
    }

    #[test]
    fn the_scenario_defaults_to_landing_with_a_camera_and_hover_without() {
        assert_eq!(
            hardware_scenario(None, true).unwrap(),
            VisionScenario::Landing
        );
        assert_eq!(
            hardware_scenario(None, false).unwrap(),
            VisionScenario::Hover
        );
        assert_eq!(
            hardware_scenario(Some(VisionScenario::Hover), true).unwrap(),
            VisionScenario::Hover
        );
        let e = hardware_scenario(Some(VisionScenario::Landing), false).unwrap_err();
        assert!(e.to_string().contains("needs --camera"), "{e}");
        assert_eq!(e.exit_code(), 2);
    }
}
