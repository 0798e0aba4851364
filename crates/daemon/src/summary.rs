//! The `--summary` JSON, declared once: every key a run's summary can hold, for which runs, and
//! what it means. `docs/summary.md` is generated from [`FIELDS`] (`make docs`), and
//! [`check`] compares a real summary with the declaration — the end-to-end tests run it on the
//! summaries of `--sim` (paper and vision scenarios), `--hardware` (flown and refused before the
//! take-off) and `quadd emulate`, so a key added to a summary without a line here, or a line
//! here that no summary writes, fails a test.
//!
//! Keys of nested objects are written with dots (`touchdown.x`); the fields of the objects in
//! an array with `[]` (`events[].t`). A key whose value is an object lists the object's keys
//! as its own lines; arrays of numbers and strings are leaves.

/// Which runs write a key (bit set).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Runs(u8);

impl Runs {
    /// `quadd --sim --scenario example1|example2|example3`.
    pub const PAPER: Runs = Runs(1);
    /// `quadd --sim --scenario hover|landing` (the vision scenarios).
    pub const VISION: Runs = Runs(2);
    /// `quadd --hardware` once it flew (armed).
    pub const HARDWARE: Runs = Runs(4);
    /// `quadd --hardware` ended before the take-off (no heartbeat, pre-arm checks, ARM refused,
    /// a signal).
    pub const NOT_FLOWN: Runs = Runs(8);
    /// `quadd emulate` (written when it stops).
    pub const EMULATE: Runs = Runs(16);
    /// Every `--sim` run.
    pub const SIM: Runs = Runs(1 | 2);
    /// Every run of the flight loop (`--sim` and a flown `--hardware`).
    pub const LOOP: Runs = Runs(1 | 2 | 4);
    /// Every `quadd` run of the stack (`--sim`, `--hardware` flown or not).
    pub const RUN: Runs = Runs(1 | 2 | 4 | 8);

    /// `self` or `other`.
    #[must_use]
    pub const fn or(self, other: Runs) -> Runs {
        Runs(self.0 | other.0)
    }

    /// Whether `self` includes every run of `other`.
    pub fn contains(self, other: Runs) -> bool {
        self.0 & other.0 == other.0
    }

    /// The runs' names, for the docs.
    pub fn names(self) -> String {
        let all = [
            (Self::PAPER, "paper"),
            (Self::VISION, "vision"),
            (Self::HARDWARE, "hardware"),
            (Self::NOT_FLOWN, "hardware, not flown"),
            (Self::EMULATE, "emulate"),
        ];
        all.iter()
            .filter(|(r, _)| self.contains(*r))
            .map(|(_, n)| *n)
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// One key of the summary.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    /// The key (dotted for nested objects, `[]` for the objects of an array).
    pub key: &'static str,
    /// The runs whose summary has it.
    pub runs: Runs,
    /// Only some of those runs write it (e.g. only the `landing` scenario, only with
    /// `--camera`): documented, not required.
    pub optional: bool,
    /// What it is, with its unit.
    pub meaning: &'static str,
}

const fn f(key: &'static str, runs: Runs, meaning: &'static str) -> Field {
    Field {
        key,
        runs,
        optional: false,
        meaning,
    }
}

const fn opt(key: &'static str, runs: Runs, meaning: &'static str) -> Field {
    Field {
        key,
        runs,
        optional: true,
        meaning,
    }
}

const V: Runs = Runs::VISION;
const H: Runs = Runs::HARDWARE;
const VH: Runs = Runs::VISION.or(Runs::HARDWARE);
const E: Runs = Runs::EMULATE;

/// Every key of every summary (see the [module docs](self)).
pub const FIELDS: &[Field] = &[
    f(
        "scenario",
        Runs::RUN,
        "the scenario flown (`example1`…`example3`, `hover`, `landing`), `hardware` on a vehicle",
    ),
    f(
        "duration_s",
        Runs::RUN,
        "run time on the loop's clock [s] (0 when nothing was flown)",
    ),
    f("ticks", Runs::RUN, "control ticks run (200 Hz by default)"),
    f(
        "deadline_misses",
        Runs::RUN,
        "ticks whose compute ended after the next release (real time)",
    ),
    f(
        "loop_period_us",
        Runs::RUN,
        "tick-to-tick period percentiles [µs]; null when nothing was flown",
    ),
    f("loop_period_us.p50", Runs::LOOP, "median [µs]"),
    f("loop_period_us.p99", Runs::LOOP, "99th percentile [µs]"),
    f("loop_period_us.max", Runs::LOOP, "largest [µs]"),
    f(
        "final_state",
        Runs::RUN,
        "the last state (12 numbers, pinned order x y z vx vy vz φ θ ψ p q r; NED m, m/s, rad, rad/s \
         FRD): the truth in simulation, the onboard estimate on hardware; null when nothing was \
         flown",
    ),
    f(
        "requested_duration_s",
        Runs::LOOP,
        "`--duration` [s] (0: the scenario's own)",
    ),
    f(
        "compute_us",
        Runs::LOOP,
        "per-tick compute percentiles [µs]",
    ),
    f("compute_us.p50", Runs::LOOP, "median [µs]"),
    f("compute_us.p99", Runs::LOOP, "99th percentile [µs]"),
    f("compute_us.max", Runs::LOOP, "largest [µs]"),
    f(
        "start_latency_us",
        Runs::LOOP,
        "release-to-start latency percentiles in real time [µs]; null in lockstep",
    ),
    opt("start_latency_us.p50", Runs::LOOP, "median [µs]"),
    opt("start_latency_us.p99", Runs::LOOP, "99th percentile [µs]"),
    opt("start_latency_us.max", Runs::LOOP, "largest [µs]"),
    f(
        "realtime",
        Runs::LOOP,
        "paced by the wall clock (`--realtime`, always on hardware)",
    ),
    f(
        "seed",
        Runs::RUN.or(E),
        "the run's seed (`sim.seed` or `--seed`); null on hardware, which draws nothing",
    ),
    f("wall_time_s", Runs::LOOP, "wall-clock time of the loop [s]"),
    f(
        "realtime_factor",
        Runs::LOOP,
        "simulated seconds per wall-clock second",
    ),
    f(
        "stop",
        Runs::RUN,
        "what ended the run: `completed`, `signal N`, a failsafe event's name (e.g. \
         `failsafe_link_lost`), `failed` (the control law or the simulation failed mid-run: \
         `reason`); before the take-off `no_heartbeat`, `prearm_failed`, `arm_refused` or \
         `signal`",
    ),
    f("mode_switches", Runs::LOOP, "the controller's mode changes"),
    opt("mode_switches[].t", Runs::LOOP, "when [s]"),
    opt(
        "mode_switches[].mode",
        Runs::LOOP,
        "the mode entered (`mode1` attitude/altitude, `mode2` linear position)",
    ),
    f("events", Runs::LOOP, "the run's events (`/events` topic)"),
    opt("events[].t", Runs::LOOP, "when [s]"),
    opt("events[].kind", Runs::LOOP, "the event's name"),
    opt(
        "events[].value",
        Runs::LOOP,
        "its value (unit by kind; null if not finite)",
    ),
    f("log", Runs::LOOP, "the MCAP log"),
    f("log.path", Runs::LOOP, "its path"),
    f("log.messages", Runs::LOOP, "messages written"),
    f(
        "log.dropped_ticks",
        Runs::LOOP,
        "ticks whose messages were dropped because the recorder fell behind (real time only)",
    ),
    f("log.chunks", Runs::LOOP, "zstd chunks written"),
    f(
        "log.images_written",
        Runs::LOOP,
        "camera images written to `/camera/image`",
    ),
    f(
        "log.images_dropped",
        Runs::LOOP,
        "camera images not logged because the recorder fell behind",
    ),
    f(
        "log.image_bytes",
        Runs::LOOP,
        "bytes of the logged images [B]",
    ),
    f(
        "log.image_encode_ms_mean",
        Runs::LOOP,
        "mean image encoding time [ms]",
    ),
    f(
        "log.image_encode_ms_max",
        Runs::LOOP,
        "longest image encoding time [ms]",
    ),
    opt(
        "log_error",
        Runs::LOOP,
        "why the log is incomplete (a full disk); the run then exits 1",
    ),
    f(
        "ipc_send_errors",
        Runs::LOOP,
        "iceoryx2 samples that could not be published",
    ),
    f(
        "regulated",
        Runs::PAPER,
        "the example converged: |attitude| < 1e-3 rad and |z − z_d| < 1 cm (and x, y within 1 cm \
         after mode 2)",
    ),
    f(
        "start_offset_m",
        VH.or(E).or(Runs::NOT_FLOWN),
        "start position (north, east) relative to the pad [m]; null on hardware",
    ),
    f(
        "final_phase",
        VH,
        "the mission's last phase (`disarmed`, `hover`, `land_in_place`, …)",
    ),
    f("camera_frames", VH, "camera frames the stack processed"),
    f(
        "marker_detections",
        VH,
        "frames with an accepted marker fix",
    ),
    f(
        "landed_in_place",
        VH,
        "the mission landed where it was (marker not found or lost too long)",
    ),
    f(
        "estimator_fault",
        VH,
        "the estimator failsafe, null if none",
    ),
    opt(
        "estimator_fault.t",
        VH,
        "when the estimate was declared invalid [s]",
    ),
    opt(
        "estimator_fault.reason",
        VH,
        "why (`imu_stale`, `attitude_diverged`, …)",
    ),
    opt("gcs", VH, "what `--gcs` streamed (only with `--gcs`)"),
    opt("gcs.sent", VH, "MAVLink messages sent"),
    opt("gcs.dropped", VH, "messages dropped on a full socket"),
    opt("gcs.errors", VH, "send errors"),
    opt(
        "gcs.forwarded",
        H,
        "vehicle frames forwarded to the ground station",
    ),
    opt(
        "gcs.forward_dropped",
        H,
        "vehicle frames not forwarded (full socket)",
    ),
    opt("gcs.forward_errors", H, "forwarding errors"),
    opt(
        "touchdown",
        VH.or(Runs::NOT_FLOWN).or(E),
        "the touchdown relative to the pad at that moment (`landing`; on hardware also a landed \
         `hover`), null if none",
    ),
    opt("touchdown.x", VH.or(E), "north of the pad [m]"),
    opt("touchdown.y", VH.or(E), "east of the pad [m]"),
    opt(
        "touchdown.speed",
        VH.or(E),
        "speed relative to the pad [m/s]",
    ),
    opt(
        "touchdown.error_m",
        VH.or(E),
        "horizontal distance from the pad [m]",
    ),
    opt(
        "touchdown.yaw_error_rad",
        VH.or(E),
        "heading minus the pad's heading, in [−π, π] [rad] (null before a pad heading fix)",
    ),
    opt("touchdown.t", E, "plant time of the contact [s]"),
    opt(
        "touchdown.velocity_ned",
        E,
        "velocity relative to the pad at contact, NED [m/s]",
    ),
    opt(
        "touchdown_source",
        VH.or(Runs::NOT_FLOWN),
        "`truth` (simulation: the plant's ground contact) or `estimate` (hardware: the onboard \
         estimate when the mission declared the touchdown)",
    ),
    opt(
        "landed",
        VH.or(Runs::NOT_FLOWN).or(E),
        "landed: the mission touched down and disarmed (and, in simulation and the emulator, the \
         vehicle rests on the ground after a contact under 1 m/s)",
    ),
    opt(
        "hover_std_m",
        VH,
        "`hover`: std of the true position error about the setpoint [m]; null on hardware (no \
         truth)",
    ),
    opt("hover_std_m.x", V, "north [m]"),
    opt("hover_std_m.y", V, "east [m]"),
    opt("hover_std_m.z", V, "down [m]"),
    f("mode", H.or(Runs::NOT_FLOWN), "`hardware`"),
    f(
        "mission",
        H.or(Runs::NOT_FLOWN),
        "the mission flown on the vehicle: `landing` or `hover`",
    ),
    f(
        "mission_met",
        H.or(Runs::NOT_FLOWN),
        "the mission succeeded (exit 0): `landing` landed on the marker on its own, `hover` held \
         and landed on the land request",
    ),
    f("land_requested", H, "a signal asked the vehicle to land"),
    f(
        "autopilot",
        H,
        "the autopilot and how quadd commanded it (docs/hardware.md)",
    ),
    f(
        "autopilot.name",
        H,
        "`link.autopilot`: `px4`, `ardupilot` or `generic`",
    ),
    f(
        "autopilot.profile",
        H,
        "`link.profile`: `torque`, `attitude` or `landing-target`",
    ),
    f(
        "autopilot.thrust_field",
        H,
        "attitude profile: what SET_ATTITUDE_TARGET's thrust meant (collective thrust, or \
         ArduPilot's climb rate with its speeds); null otherwise",
    ),
    f(
        "autopilot.modes",
        H,
        "the vehicle's flight modes from its HEARTBEAT, in order (the first before the flight)",
    ),
    opt(
        "autopilot.modes[].t",
        H,
        "when it was first seen, on the flight's clock (negative: before the take-off) [s]",
    ),
    opt(
        "autopilot.modes[].custom_mode",
        H,
        "HEARTBEAT `custom_mode`",
    ),
    opt(
        "autopilot.modes[].mode",
        H,
        "its name (`OFFBOARD`, `AUTO.LAND`, `GUIDED_NOGPS`, …)",
    ),
    f(
        "autopilot.handed_over_t",
        H,
        "when the land request handed the vehicle to the autopilot's own LAND [s]; null if not",
    ),
    f(
        "autopilot.landed_by_autopilot",
        H,
        "after the hand-over (or the landing-target profile's precision landing), the autopilot \
         landed and disarmed the vehicle",
    ),
    f(
        "autopilot.took_over",
        H,
        "the mode the vehicle left quadd's for on its own (its failsafe, the pilot); null if not",
    ),
    f(
        "autopilot.landing_targets_sent",
        H,
        "LANDING_TARGET messages sent (the landing-target profile; 0 otherwise)",
    ),
    f(
        "autopilot.companion",
        H,
        "the landing-target profile's last step: `taking_off`, `holding`, `precision_landing`, \
         `aborted`; null in the other profiles",
    ),
    f(
        "autopilot.failsafe",
        H,
        "after a lost link or a take-over: what flies the vehicle now; null otherwise",
    ),
    f("telemetry", H, "the vehicle's telemetry streams"),
    f(
        "telemetry.imu_source",
        H,
        "the IMU message used (`HIGHRES_IMU (id 0)`, `SCALED_IMU2`, …)",
    ),
    f(
        "telemetry.imu_hz_prearm",
        H,
        "its rate measured before arming [Hz]",
    ),
    f(
        "telemetry.barometer_source",
        H,
        "the barometer used (`SCALED_PRESSURE`, `HIGHRES_IMU abs_pressure`)",
    ),
    f(
        "telemetry.barometer_hz_prearm",
        H,
        "its rate measured before arming [Hz]",
    ),
    f("telemetry.imu_ticks", H, "ticks that had a new IMU sample"),
    f(
        "telemetry.baro_samples",
        H,
        "barometer samples given to the stack",
    ),
    f(
        "telemetry.setpoints_dropped",
        H,
        "setpoints the link could not queue",
    ),
    f(
        "telemetry.vehicle_estimates_ignored",
        H,
        "ATTITUDE / LOCAL_POSITION_NED messages received and not used",
    ),
    opt(
        "camera",
        H.or(E),
        "the camera (with `--camera`; the emulator with `--camera-port`)",
    ),
    opt("camera.source", H, "device, file or URL"),
    opt("camera.kind", H, "`device`, `file` or `url`"),
    opt("camera.backend", H, "OpenCV's capture backend"),
    opt("camera.width", H, "frame width [px]"),
    opt("camera.height", H, "frame height [px]"),
    opt(
        "camera.rate_hz",
        H,
        "the source's nominal frame rate [Hz] (0 when it reports none)",
    ),
    opt(
        "camera.measured_rate_hz",
        H,
        "the frame rate it delivered: frames after the first over the first-to-last capture time \
         [Hz]",
    ),
    opt("camera.file_frames", H, "frames in a file (0 otherwise)"),
    opt(
        "camera.frames",
        H.or(E),
        "frames processed (the emulator: rendered and served)",
    ),
    opt("camera.frames_used", H, "frames the stack used"),
    opt(
        "camera.frames_dropped",
        H,
        "frames replaced by a newer one before the stack took them",
    ),
    opt(
        "camera.frames_with_marker",
        H,
        "frames with an accepted marker",
    ),
    opt("camera.detect_errors", H, "frames the detector failed on"),
    opt(
        "camera.process_us",
        H,
        "grab-to-result percentiles {p50, p99, max} [µs]",
    ),
    opt("camera.process_us.p50", H, "median [µs]"),
    opt("camera.process_us.p99", H, "99th percentile [µs]"),
    opt("camera.process_us.max", H, "largest [µs]"),
    opt("camera.detect_us", H, "detection-time percentiles [µs]"),
    opt("camera.detect_us.p50", H, "median [µs]"),
    opt("camera.detect_us.p99", H, "99th percentile [µs]"),
    opt("camera.detect_us.max", H, "largest [µs]"),
    opt(
        "camera.capture_to_tick_us",
        H,
        "capture-to-tick percentiles of the frames used [µs]",
    ),
    opt("camera.capture_to_tick_us.p50", H, "median [µs]"),
    opt("camera.capture_to_tick_us.p99", H, "99th percentile [µs]"),
    opt("camera.capture_to_tick_us.max", H, "largest [µs]"),
    opt("camera.stopped", H, "the capture ended during the flight"),
    opt(
        "camera.stop_reason",
        H,
        "why (end of file, device gone), else null",
    ),
    opt("camera.url", E, "the MJPEG stream's URL"),
    opt(
        "camera.ground_frames",
        E,
        "frames served as bare ground (camera at or below the pad plane)",
    ),
    opt(
        "camera.late_frames",
        E,
        "frame times skipped because rendering fell behind",
    ),
    opt("camera.clients", E, "stream clients that connected"),
    f(
        "tlog",
        H,
        "the raw MAVLink stream (both directions) beside the log",
    ),
    f("tlog.path", H, "its path"),
    opt("tlog.frames_rx", H, "frames received"),
    opt("tlog.frames_tx", H, "frames sent"),
    opt("tlog.bytes", H, "bytes written [B]"),
    opt(
        "tlog.skipped_rx_bytes",
        H,
        "received bytes that were not part of a valid frame",
    ),
    f("tlog.error", H, "why it is incomplete, else null"),
    f("device", Runs::NOT_FLOWN, "the serial device"),
    f(
        "reason",
        Runs::NOT_FLOWN,
        "why it did not fly (the message printed on stderr)",
    ),
    opt(
        "reason",
        Runs::LOOP,
        "how the run failed when `stop` is `failed` (the control law or the simulation, and when)",
    ),
    f(
        "prearm_failures",
        Runs::NOT_FLOWN,
        "each failed pre-arm check (empty unless `stop` is `prearm_failed`)",
    ),
    f(
        "armed",
        Runs::NOT_FLOWN.or(E),
        "armed when the run ended (never, before the take-off)",
    ),
    f("touchdowns", E, "the plant's touchdowns (bounces count)"),
    f("on_ground", E, "resting on the ground at the end"),
    f("t_s", E, "plant time at the end [s]"),
    f(
        "setpoints_received",
        E,
        "torque and attitude setpoints received",
    ),
    f(
        "command_timeouts",
        E,
        "times the vehicle idled its motors for want of setpoints",
    ),
    f(
        "overrun_steps",
        E,
        "plant steps skipped because the emulator fell behind real time",
    ),
    f("plant_error", E, "why the plant was held, else null"),
    f(
        "final_state",
        E,
        "the true state at the end, by name (NED m, m/s, rad, rad/s FRD)",
    ),
    f("final_state.x", E, "north [m]"),
    f("final_state.y", E, "east [m]"),
    f("final_state.z", E, "down [m]"),
    f("final_state.vx", E, "north velocity [m/s]"),
    f("final_state.vy", E, "east velocity [m/s]"),
    f("final_state.vz", E, "down velocity [m/s]"),
    f("final_state.phi", E, "roll [rad]"),
    f("final_state.theta", E, "pitch [rad]"),
    f("final_state.psi", E, "yaw [rad]"),
    f("final_state.p", E, "roll rate [rad/s]"),
    f("final_state.q", E, "pitch rate [rad/s]"),
    f("final_state.r", E, "yaw rate [rad/s]"),
    f("autopilot", E, "the emulated autopilot (`--autopilot`)"),
    f("autopilot.name", E, "`px4`, `ardupilot` or `generic`"),
    f("autopilot.mode", E, "its flight mode at the end"),
    f("autopilot.modes", E, "its flight modes in order"),
    opt("autopilot.modes[].t", E, "plant time of the change [s]"),
    opt("autopilot.modes[].mode", E, "the mode's name"),
    f(
        "autopilot.unsupported_setpoints",
        E,
        "setpoints it ignored (PX4 and ArduPilot take no SET_ACTUATOR_CONTROL_TARGET)",
    ),
    f(
        "autopilot.landing_targets_used",
        E,
        "LANDING_TARGETs its precision landing used",
    ),
    f(
        "autopilot.failsafe",
        E,
        "the failsafe it flew (e.g. offboard setpoints lost), else null",
    ),
];

/// The leaf and object keys of `v`, in the notation of [`FIELDS`].
pub fn keys(v: &serde_json::Value) -> Vec<String> {
    keys_and_objects(v).0
}

/// [`keys`], and the keys whose value is a JSON object.
fn keys_and_objects(v: &serde_json::Value) -> (Vec<String>, Vec<String>) {
    fn walk(prefix: &str, v: &serde_json::Value, out: &mut Vec<String>, objects: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, val) in m {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    out.push(key.clone());
                    if val.is_object() {
                        objects.push(key.clone());
                    }
                    walk(&key, val, out, objects);
                }
            }
            serde_json::Value::Array(a) => {
                for item in a.iter().filter(|i| i.is_object()) {
                    walk(&format!("{prefix}[]"), item, out, objects);
                }
            }
            _ => {}
        }
    }
    let (mut out, mut objects) = (Vec::new(), Vec::new());
    walk("", v, &mut out, &mut objects);
    out.sort();
    out.dedup();
    objects.sort();
    objects.dedup();
    (out, objects)
}

/// What differs between a real summary of `run` and [`FIELDS`]: keys it writes that are not
/// declared for that run, and required keys declared for it that it does not write. Both empty
/// when they agree.
pub fn check(summary: &serde_json::Value, run: Runs) -> (Vec<String>, Vec<String>) {
    let (present, objects) = keys_and_objects(summary);
    let undeclared = present
        .iter()
        .filter(|k| {
            !FIELDS
                .iter()
                .any(|fd| fd.key == k.as_str() && fd.runs.contains(run))
        })
        .cloned()
        .collect();
    let missing = FIELDS
        .iter()
        .filter(|fd| fd.runs.contains(run) && !fd.optional)
        // A nested required key is required only where its parent is an object (not null).
        .filter(|fd| parent(fd.key).is_none_or(|p| objects.iter().any(|k| k == p)))
        .filter(|fd| !present.iter().any(|k| k == fd.key))
        .map(|fd| fd.key.to_string())
        .collect();
    (undeclared, missing)
}

fn parent(key: &str) -> Option<&str> {
    key.rfind('.').map(|i| &key[..i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_declared_once_per_run() {
        for (i, a) in FIELDS.iter().enumerate() {
            for b in &FIELDS[i + 1..] {
                assert!(
                    !(a.key == b.key && (a.runs.0 & b.runs.0) != 0),
                    "{} declared twice",
                    a.key
                );
            }
        }
    }

    /// A summary with exactly the required keys of `runs`, built from the declaration.
    fn required_summary(runs: Runs) -> serde_json::Value {
        let mut v = serde_json::json!({});
        // Leaves are 0; a key with keys below it is an object.
        for fd in FIELDS
            .iter()
            .filter(|fd| fd.runs.contains(runs) && !fd.optional)
        {
            let parts: Vec<&str> = fd.key.split('.').collect();
            let mut at = &mut v;
            for (k, part) in parts.iter().enumerate() {
                let map = at.as_object_mut().unwrap();
                let e = map.entry(*part).or_insert(serde_json::json!(0));
                if k + 1 < parts.len() && !e.is_object() {
                    *e = serde_json::json!({});
                }
                at = e;
            }
        }
        v
    }

    #[test]
    fn check_names_the_undeclared_and_the_missing_keys() {
        for runs in [
            Runs::PAPER,
            Runs::VISION,
            Runs::HARDWARE,
            Runs::NOT_FLOWN,
            Runs::EMULATE,
        ] {
            let v = required_summary(runs);
            assert_eq!(check(&v, runs), (vec![], vec![]), "{}: {v:#}", runs.names());
        }
        let mut v = required_summary(Runs::EMULATE);
        v.as_object_mut()
            .unwrap()
            .insert("surprise".into(), serde_json::json!(1));
        let (undeclared, missing) = check(&v, Runs::EMULATE);
        assert_eq!(undeclared, vec!["surprise".to_string()]);
        assert!(missing.is_empty(), "{missing:?}");
        v.as_object_mut().unwrap().remove("surprise");
        v.as_object_mut().unwrap().remove("t_s");
        assert_eq!(check(&v, Runs::EMULATE), (vec![], vec!["t_s".to_string()]));
        // Nested keys of an object that is there are required; of a null one, not.
        assert_eq!(
            keys(&serde_json::json!({"a": {"b": 1}, "e": [{"t": 1}], "n": null})),
            vec!["a", "a.b", "e", "e[].t", "n"]
        );
    }
}
