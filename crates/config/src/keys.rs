//! Every key's documentation, in print order (`--print-config`, docs/configuration.md).

use crate::TRUTH_CAMERA_LATENCY;

/// Every key with its documentation (unit included), in print order. `--print-config` prints
/// these as comments; a test checks that it covers exactly the serialized keys.
pub const KEYS: &[(&str, &str, &str)] = &[
    ("vehicle", "m", "mass [kg] (Table 1: 0.8)"),
    (
        "vehicle",
        "l",
        "arm length, rotor to centre of mass [m] (Table 1: 0.27)",
    ),
    (
        "vehicle",
        "jx",
        "roll inertia J_alpha [kg m^2] (Table 1: 0.0078)",
    ),
    (
        "vehicle",
        "jy",
        "pitch inertia J_beta [kg m^2] (Table 1: 0.0080)",
    ),
    (
        "vehicle",
        "jz",
        "yaw inertia J_gamma [kg m^2] (Table 1: 0.034)",
    ),
    (
        "vehicle",
        "b",
        "thrust factor, T = b Omega^2 [N s^2] (Table 1: 2.88e-7)",
    ),
    (
        "vehicle",
        "d",
        "rotor drag torque factor [N m s^2] (Table 1: 8.64e-9)",
    ),
    ("vehicle", "g", "gravity [m/s^2]"),
    (
        "vehicle",
        "rotor_speed_min_rad_s",
        "idle rotor speed [rad/s]",
    ),
    (
        "vehicle",
        "rotor_speed_max_rad_s",
        "maximum rotor speed [rad/s]",
    ),
    (
        "vehicle",
        "motor_time_constant_s",
        "first-order motor lag [s] (0: ideal rotors)",
    ),
    (
        "vehicle",
        "linear_drag_n_s_per_m",
        "linear drag per NED axis [N s/m] (paper: 0)",
    ),
    (
        "vehicle",
        "ground_effect",
        "Cheeseman-Bennett ground effect on/off",
    ),
    (
        "vehicle",
        "rotor_radius_m",
        "rotor radius for the ground effect [m]",
    ),
    (
        "vehicle",
        "frame",
        "rotor layout: \"plus\" (eq. 12 as printed: rotor 1 left, 2 back, 3 right, 4 front) or \"x\" (rotors at 45 deg, arm l: 1 front-right, 2 back-right, 3 back-left, 4 front-left)",
    ),
    (
        "truth",
        "<vehicle key>",
        "sim only: any vehicle key, for the simulated vehicle where it differs from the designed-for one [as the vehicle key]",
    ),
    (
        "truth",
        TRUTH_CAMERA_LATENCY,
        "sim only: the true camera latency [s] where it differs from camera.latency_s",
    ),
    ("camera", "width_px", "image width [px]"),
    ("camera", "height_px", "image height [px]"),
    ("camera", "fx_px", "focal length along image x [px]"),
    ("camera", "fy_px", "focal length along image y [px]"),
    ("camera", "cx_px", "principal point x [px]"),
    ("camera", "cy_px", "principal point y [px]"),
    (
        "camera",
        "distortion",
        "OpenCV distortion [k1, k2, p1, p2, k3]",
    ),
    (
        "camera",
        "calibration_file",
        "OpenCV calibration YAML (quadd calibrate; --calibration sets it), replaces the intrinsics; \"\" = none",
    ),
    (
        "camera",
        "mount_position_m",
        "optical centre in the body frame FRD [m]",
    ),
    (
        "camera",
        "mount_rpy_rad",
        "R_bc = R(rpy) R_down about the body axes [rad]; 0 = straight down, image top to the nose",
    ),
    (
        "camera",
        "rate_hz",
        "frame rate [Hz]; /vision/marker per frame",
    ),
    (
        "camera",
        "latency_s",
        "capture-to-delivery latency the estimator compensates [s] (at most 0.3)",
    ),
    (
        "pad",
        "dictionary",
        "OpenCV predefined ArUco/AprilTag dictionary, e.g. \"DICT_4X4_50\", \"DICT_APRILTAG_36h11\"",
    ),
    (
        "pad",
        "markers",
        "array of tables: id, size_m (the black square's side), north_m, east_m (its centre from the touchdown point, pad frame) [m]",
    ),
    (
        "controller",
        "attitude_k_nm_per_rad",
        "Lemma 1 gain K = diag(..) [N m/rad] (eq. 15)",
    ),
    (
        "controller",
        "attitude_b_nm_s_per_rad",
        "Lemma 1 gain B = diag(..) [N m s/rad] (eq. 15)",
    ),
    (
        "controller",
        "altitude_alpha_per_s2",
        "Lemma 2 gain alpha [1/s^2] (eq. 19)",
    ),
    (
        "controller",
        "altitude_beta_per_s",
        "Lemma 2 gain beta [1/s] (eq. 19)",
    ),
    (
        "controller",
        "lqr_q_diag",
        "mode-2 LQR state weights Q = diag(..), pinned state order",
    ),
    (
        "controller",
        "lqr_r_diag",
        "mode-2 LQR input weights R = diag(..) for [u1, Ma, Mb, Mg]",
    ),
    (
        "controller",
        "mode2_switch_time_s",
        "example3: switch to mode 2 at this time [s]",
    ),
    (
        "controller",
        "blend_s",
        "bumpless blend after a mode switch [s] (0: hard switch)",
    ),
    (
        "controller",
        "gust_feedforward_time_constant_s",
        "vision flight: gust feed-forward observer time constant [s]",
    ),
    (
        "controller",
        "gust_feedforward_deadband_m_s2",
        "vision flight: gust feed-forward dead band [m/s²]",
    ),
    (
        "controller",
        "gust_feedforward_limit_m_s2",
        "vision flight: largest disturbance the gust feed-forward cancels [m/s²] (0: off)",
    ),
    ("loop", "rate_hz", "tick rate [Hz]"),
    (
        "loop",
        "physics_step_s",
        "physics sub-step [s]; the period must be a whole number of them",
    ),
    (
        "loop",
        "realtime",
        "pace ticks on the wall clock (--realtime sets it)",
    ),
    (
        "loop",
        "realtime_priority",
        "SCHED_FIFO priority in real time [1..99]",
    ),
    (
        "loop",
        "cpu",
        "CPU for the loop thread in real time (-1: last online CPU, -2: no pinning)",
    ),
    ("loop", "lock_memory", "mlockall in real time"),
    (
        "loop",
        "instance",
        "iceoryx2 services are quadd/<instance>/<topic> (--instance sets it)",
    ),
    (
        "sim",
        "scenario",
        "scenario when --scenario is not given: landing, hover, example1..3",
    ),
    (
        "sim",
        "duration_s",
        "simulated duration [s], at most 86400 (one day); 0 = the scenario's own (10, 20, 30 or 60 s)",
    ),
    (
        "sim",
        "seed",
        "seed of every random stream (--seed sets it)",
    ),
    (
        "sim",
        "integrator",
        "paper profile's integrator: radau5 (implicit Radau IIA, order 5; lands on the ticks, sub-steps from its collocation polynomial) or dopri5 (explicit Dormand-Prince 5(4); lands on every physics step)",
    ),
    (
        "sim",
        "rtol",
        "paper profile's integrator: relative tolerance [-]",
    ),
    (
        "sim",
        "atol",
        "paper profile's integrator: absolute tolerance [state units]",
    ),
    (
        "sim",
        "h_max_s",
        "paper profile's integrator: largest step [s] (the landings on ticks or physics steps bound it too)",
    ),
    (
        "sim",
        "imu_gyro_noise_density",
        "gyro white noise [rad/s/sqrt(Hz)]",
    ),
    (
        "sim",
        "imu_gyro_bias_random_walk",
        "gyro bias random walk [rad/s^2/sqrt(Hz)]",
    ),
    (
        "sim",
        "imu_gyro_initial_bias_std",
        "gyro initial bias std [rad/s]",
    ),
    (
        "sim",
        "imu_accel_noise_density",
        "accelerometer white noise [m/s^2/sqrt(Hz)]",
    ),
    (
        "sim",
        "imu_accel_bias_random_walk",
        "accelerometer bias random walk [m/s^3/sqrt(Hz)]",
    ),
    (
        "sim",
        "imu_accel_initial_bias_std",
        "accelerometer initial bias std [m/s^2]",
    ),
    (
        "sim",
        "imu_mag_field_ned_gauss",
        "Earth magnetic field, NED [gauss]",
    ),
    (
        "sim",
        "imu_mag_noise_std_gauss",
        "magnetometer white noise per sample [gauss]",
    ),
    (
        "sim",
        "baro_noise_std_m",
        "hover/landing: barometer white noise [m]",
    ),
    (
        "sim",
        "baro_resolution_m",
        "hover/landing: barometer quantization [m] (0 = none)",
    ),
    (
        "sim",
        "gusts",
        "hover/landing: seeded 1-cos wind gusts on/off",
    ),
    (
        "sim",
        "gust_interval_s",
        "hover/landing: mean time between gusts [s]",
    ),
    (
        "sim",
        "gust_peak_m_s",
        "hover/landing: largest gust peak [m/s] (each draws 50-100 %)",
    ),
    ("sim", "gust_duration_s", "hover/landing: gust duration [s]"),
    (
        "sim",
        "accel_fault_body_m_s2",
        "hover/landing fault injection: accelerometer offset, body FRD [m/s^2] (0 = none)",
    ),
    (
        "sim",
        "accel_fault_after_hover_s",
        "hover/landing fault injection: delay after entering the hover hold [s]",
    ),
    (
        "sim",
        "occlusion_duration_s",
        "hover/landing fault injection: the marker is covered this long in the descent [s] (0 = never)",
    ),
    (
        "sim",
        "occlusion_after_descent_s",
        "hover/landing fault injection: delay after the descent starts before the occlusion [s]",
    ),
    (
        "sim",
        "start_offset_max_m",
        "landing: largest start offset from the marker [m] (uniform over the disc, seeded)",
    ),
    (
        "sim",
        "hover_settle_s",
        "hover: time after entering the hover before the statistics window opens [s]",
    ),
    (
        "sim",
        "pad_yaw_rad",
        "hover/landing: the pad's true heading at t = 0 [rad] (truth; the stack measures it)",
    ),
    (
        "sim",
        "pad_velocity_m_s",
        "hover/landing: the pad's true velocity [north, east] [m/s] (0 = still)",
    ),
    (
        "sim",
        "pad_yaw_rate_rad_s",
        "hover/landing: the pad's true turn rate [rad/s] (its velocity turns with it)",
    ),
    (
        "sim",
        "pad_pass_time_s",
        "hover/landing: time a moving pad passes the NED origin, where the vehicle starts [s]",
    ),
    (
        "sim",
        "camera",
        "hover/landing: simulated camera, \"rendered\" (ArUco on rendered frames, the reference) or \"projected\" (fitted corner model, docs/projected-camera.md)",
    ),
    (
        "sim",
        "hidden_marker_ids",
        "hover/landing partial occlusion: ids of pad markers covered (e.g. [0])",
    ),
    (
        "sim",
        "hidden_marker_below_m",
        "hover/landing partial occlusion: cover them only below this camera height [m] (0 = whole run)",
    ),
    (
        "link",
        "device",
        "serial device of --hardware (--hardware sets it)",
    ),
    ("link", "baud", "baud rate [bit/s] (--baud sets it)"),
    (
        "link",
        "thrust_max_n",
        "torque profile: thrust at throttle 1 [N]; unset = 4 b Omega_max^2",
    ),
    (
        "link",
        "moment_max_nm",
        "torque profile: moments at controls +-1 [N m]; unset = from [vehicle] (docs/vehicle.md)",
    ),
    (
        "link",
        "profile",
        "what quadd sends: \"torque\" (SET_ACTUATOR_CONTROL_TARGET), \"attitude\" (SET_ATTITUDE_TARGET, the autopilot's inner loop) or \"landing-target\" (LANDING_TARGET, the autopilot's own precision landing) (docs/hardware.md)",
    ),
    (
        "link",
        "autopilot",
        "the vehicle's autopilot: \"px4\", \"ardupilot\" or \"generic\" (modes, command meanings, LANDING_TARGET frame)",
    ),
    ("link", "system_id", "our MAVLink system id"),
    (
        "link",
        "component_id",
        "our MAVLink component id (191 = onboard computer)",
    ),
    (
        "link",
        "vehicle_system_id",
        "the vehicle's system id (frames of other systems are ignored)",
    ),
    (
        "link",
        "vehicle_component_id",
        "the autopilot's component id (the target of setpoints and commands)",
    ),
    (
        "link",
        "hover_thrust",
        "attitude profile: normalized hover thrust (PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER); unset = m g / (4 b Omega_max^2)",
    ),
    (
        "link",
        "inner_loop_time_constant_s",
        "attitude profile: the autopilot's roll/pitch attitude-loop time constant the outer loop is designed for [s]; unset = its default gains' (px4 0.194, ardupilot 0.262, generic 0.2)",
    ),
    (
        "link",
        "request_message_rates",
        "ask the vehicle for the telemetry rates the stack needs (MAV_CMD_SET_MESSAGE_INTERVAL) at start-up",
    ),
    ("link", "imu_rate_hz", "HIGHRES_IMU rate to ask for [Hz]"),
    (
        "link",
        "baro_rate_hz",
        "SCALED_PRESSURE rate to ask for [Hz]",
    ),
    (
        "mission",
        "hover_height_m",
        "hover height [m]: above the marker (hover, landing), above the start (--hardware)",
    ),
    (
        "mission",
        "climb_rate_m_s",
        "climb rate of the take-off [m/s]",
    ),
    (
        "mission",
        "acquire_timeout_s",
        "wait at hover height for the marker before searching [s]",
    ),
    (
        "mission",
        "search_height_m",
        "height of the search climb [m]",
    ),
    (
        "mission",
        "search_yaw_rate_rad_s",
        "yaw rate of the search turn [rad/s] (0: no turn)",
    ),
    (
        "mission",
        "search_timeout_s",
        "search this long without a marker = land in place [s]",
    ),
    (
        "mission",
        "centred_tolerance_m",
        "horizontal error within which the vehicle is over the marker [m]",
    ),
    (
        "mission",
        "hover_hold_s",
        "hold over the marker this long before the descent [s]",
    ),
    (
        "mission",
        "descent_rate_m_s",
        "descent rate above slow_height_m (and of a Ctrl-C landing) [m/s]",
    ),
    (
        "mission",
        "final_descent_rate_m_s",
        "descent rate below slow_height_m [m/s]",
    ),
    (
        "mission",
        "slow_height_m",
        "height above the pad below which the descent slows [m]",
    ),
    (
        "mission",
        "descent_max_error_m",
        "horizontal error beyond which the descent pauses to re-centre [m]",
    ),
    (
        "mission",
        "marker_lost_after_s",
        "no marker fix this long = lost: hold and re-acquire [s]",
    ),
    (
        "mission",
        "land_in_place_after_s",
        "lost this long = land in place (exit 1) [s]",
    ),
    (
        "mission",
        "example1_attitude_rad",
        "Example 1 initial attitude [phi, theta, psi] [rad]",
    ),
    (
        "mission",
        "example1_z_m",
        "Example 1 initial and desired z, NED [m]",
    ),
    (
        "mission",
        "example2_torque_nm",
        "Examples 2-3 disturbance torque, body FRD [N m]",
    ),
    (
        "mission",
        "example2_torque_start_s",
        "Examples 2-3 disturbance start [s]",
    ),
    (
        "mission",
        "example2_torque_end_s",
        "Examples 2-3 disturbance end, exclusive [s]",
    ),
    (
        "mission",
        "align_yaw",
        "turn to the pad's measured heading over the pad and touch down on it",
    ),
    (
        "mission",
        "align_yaw_rate_rad_s",
        "largest heading-setpoint rate turning to the pad's heading [rad/s]",
    ),
    (
        "mission",
        "align_yaw_tolerance_rad",
        "with align_yaw the descent starts only with the heading within this of the pad's [rad]",
    ),
    (
        "mission",
        "landed_height_m",
        "centre of mass above the ground resting on the landing gear [m]: the barometer's start \
         altitude, the touchdown height, the simulated gear",
    ),
    (
        "failsafe",
        "max_tilt_rad",
        "abort the run (exit 1) when |phi| or |theta| exceeds this [rad]",
    ),
    (
        "failsafe",
        "link_lost_after_s",
        "--hardware: no telemetry this long = link lost [s]",
    ),
    (
        "failsafe",
        "imu_timeout_s",
        "no IMU sample this long = estimator invalid, failsafe descent [s]",
    ),
    (
        "failsafe",
        "max_consecutive_deadline_misses",
        "report after this many misses in a row",
    ),
    (
        "failsafe",
        "abort_on_deadline_misses",
        "abort (exit 1) instead of only reporting",
    ),
    (
        "failsafe",
        "land_timeout_s",
        "--hardware: no disarm this long after the first Ctrl-C = forced disarm, exit 1 [s]",
    ),
    (
        "log",
        "path",
        "MCAP file (--log sets it); empty = quadd-<scenario>.mcap",
    ),
    (
        "log",
        "chunk_size_bytes",
        "uncompressed bytes per zstd chunk, flushed per chunk [B]",
    ),
    ("log", "zstd_level", "zstd level [1..19]"),
    (
        "log",
        "queue_capacity_ticks",
        "recorder queue [ticks]; real time drops when full",
    ),
    (
        "log",
        "image_every_n_frames",
        "hover/landing: log every n-th camera frame on /camera/image [frames]; 0 = none",
    ),
    (
        "log",
        "image_format",
        "encoding of the logged images: \"jpeg\" or \"png\"",
    ),
    (
        "log",
        "image_jpeg_quality",
        "JPEG quality of the logged images [1..100]",
    ),
];

/// The section order of the file.
pub const SECTIONS: [&str; 11] = [
    "vehicle",
    "truth",
    "camera",
    "pad",
    "controller",
    "loop",
    "sim",
    "link",
    "mission",
    "failsafe",
    "log",
];
