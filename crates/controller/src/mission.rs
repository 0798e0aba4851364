//! The vision-landing mission of §6.3 as a pure state machine: take off, climb to the hover
//! height, find the marker, level in mode 1, slide over the marker in mode 2 (the paper's
//! two-mode strategy), hold, descend on marker-relative feedback, detect touchdown, disarm.
//!
//! ```text
//! Idle ─arm→ Arming ─→ TakeOff ─→ Climb ─→ Acquire ─(marker)→ Align ─(align_time_s)─→ Slide
//!                                            │ (not seen: climb higher)  ↑ │ (lost)       │
//!                                            └→ Search ─(marker)─────────┘ ↓       (centred)
//!                                                  ↑─────────────────── Search            ↓
//!   Disarmed ←─ Touchdown ←─ Descend ←─(hold done, landing enabled)──────────────── Hover
//!                  ↑            │ marker lost
//!                  │            └→ LostHold ─(re-acquired)→ back ; ─(timeout)→ LandInPlace
//!                  └────────────────────────────────────────────────────────────────┘
//! ```
//!
//! Frames: the estimate and every setpoint are in the marker-centred NED frame (marker at the
//! origin, z = 0 on the ground, altitude h = −z). Before the first marker fix the horizontal
//! estimate is dead reckoning, so the mission keeps mode 2 (position control) off until the
//! marker is seen; searching, it climbs level in mode 1 to widen the camera's footprint and
//! turns its heading to sweep the footprint round (which also averages out the drift from the
//! attitude-estimate bias), and after losing the marker it holds level in mode 1 while it
//! climbs. The heading where the marker was found is kept until the vehicle is over the pad;
//! with [`MissionConfig::align_yaw`] (default) the heading setpoint then turns to the pad's
//! measured heading ([`MissionInput::pad_heading_rad`]) during the slide, hover and descent —
//! the shortest way, at most [`MissionConfig::align_yaw_rate_rad_s`] — and the descent starts
//! only once the vehicle's heading is within [`MissionConfig::align_yaw_tolerance_rad`] of it,
//! so it touches down on the pad's heading. The frame is the pad's (see [`MissionInput`]): for
//! a moving pad the estimate is pad-relative, so every setpoint moves with the pad.
//!
//! A moving pad (docs/landing.md, "Moving pad"): the vehicle waits at the hover height only
//! `acquire_timeout_s` (0 by default) before the search climb widens the view, since a pad that
//! drives past does not come back. Until the supervisor has taken mode 2 over a visible marker
//! (Align, Slide), and on the pad's predicted position after losing it (LostHold, Search, while
//! the last fix is younger than `blind_steer_s`), mode 1 follows the pad through its attitude
//! reference ([`follow_acceleration`] in [`Setpoint::acceleration_ned_m_s2`]), so a pad found at
//! the edge of the view does not drive out of it while mode 1 levels and brakes the climb. A pad
//! lost in Align — glimpsed, never flown over — sends the vehicle back to the search, not to a
//! lost hold.
//!
//! From any airborne phase, an estimator failure ([`MissionInput::estimate_valid`] false)
//! latches `FailsafeDescent`: mode 1, level, descending on the fallback altitude to
//! touchdown and disarm. While arming on the ground it refuses the take-off (disarms).
//!
//! An operator's "land now" ([`Mission::request_land`], the daemon's first SIGINT on a real
//! vehicle) is handled at the next update: airborne, the mission enters `LandInPlace` (level in
//! mode 1, the final descent rate, the same touchdown rule) unless it is already descending
//! over the marker (`Descend`, which keeps going and, should it lose the marker, lands in place
//! instead of holding) or already in a failsafe descent; on the ground it disarms. A request is
//! never undone.
//!
//! Inputs come in through [`MissionInput`] with the time as an argument; the machine allocates
//! nothing and reads no clock. Every transition is reported once in
//! [`MissionOutput::transition`] so the daemon can log it.

use nalgebra::Vector3;
use quadd_dynamics::kinematics::wrap_angle;
use quadd_dynamics::state::{self, State};

use crate::ControllerError;
use crate::controller::Setpoint;

/// Natural frequency ω of the pad-following loop that mode 1 flies over a visible marker
/// until the supervisor takes mode 2 [rad/s] (see [`follow_acceleration`]). Mode 1's Lemma 1
/// attitude loop settles in a fraction of a second, so a translational loop at 1 rad/s sits
/// well below it (the cascade's inner loop is at least 5× faster), and it matches a 1 m/s pad's
/// velocity within ≈ 1 s (τ = 1/(2ζω) = 0.5 s on the velocity error).
pub const FOLLOW_NATURAL_FREQUENCY_RAD_S: f64 = 1.0;
/// Damping ratio ζ of the pad-following loop (critically damped: no overshoot that would carry
/// the marker out of the other side of the view).
pub const FOLLOW_DAMPING: f64 = 1.0;
/// Largest horizontal acceleration of the pad-following loop [m/s²]: a tilt of about
/// a/g = 0.2 rad (11.5°), half of the camera's smaller half-angle of view (24.5° for 49°), so
/// the tilt that accelerates the vehicle after the pad does not itself swing the optical axis
/// off a marker found at the edge of the image.
pub const FOLLOW_MAX_ACCEL_M_S2: f64 = 2.0;

/// The horizontal acceleration [m/s², NED x y] with which mode 1 follows the pad while the
/// supervisor has not yet taken mode 2 over a visible marker: a critically damped PD on the
/// pad-relative estimate, a = −ω² (p − p_d) − 2ζω v_rel, its norm limited to
/// [`FOLLOW_MAX_ACCEL_M_S2`]. `position_error_m` is p − p_d and `relative_velocity_m_s` the
/// vehicle's velocity relative to the pad (the estimator's v − w): for a moving pad the
/// velocity term is the feed-forward of the pad's velocity (v_rel = 0 means flying with the
/// pad), so a pad found at the edge of the view stays in it while mode 1 levels and brakes the
/// climb — in the paper's mode 1 (ξ_d level) it would drive out of the view before the
/// supervisor's convergence test passes. Mode 1 turns it into its attitude reference
/// (`Controller::law`: θ_d = −a′_x/g, φ_d = a′_y/g in the heading frame).
pub fn follow_acceleration(
    position_error_m: [f64; 2],
    relative_velocity_m_s: [f64; 2],
) -> [f64; 2] {
    let w = FOLLOW_NATURAL_FREQUENCY_RAD_S;
    let kp = w * w;
    let kv = 2.0 * FOLLOW_DAMPING * w;
    let a = [
        -kp * position_error_m[0] - kv * relative_velocity_m_s[0],
        -kp * position_error_m[1] - kv * relative_velocity_m_s[1],
    ];
    let n = a[0].hypot(a[1]);
    if n > FOLLOW_MAX_ACCEL_M_S2 {
        let s = FOLLOW_MAX_ACCEL_M_S2 / n;
        [a[0] * s, a[1] * s]
    } else {
        a
    }
}

/// Mission phases.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// On the ground, motors off.
    Idle,
    /// Motors armed, spinning up on the ground for `arm_time_s`.
    Arming,
    /// Leaving the ground: the altitude setpoint starts to rise.
    TakeOff,
    /// Climbing to the hover height (mode 1: attitude + altitude).
    Climb,
    /// At hover height, looking for the marker.
    Acquire,
    /// Marker not in view: climbing, level, to widen the camera's footprint (after a glimpse
    /// of the pad, following its predicted position while the fix is recent).
    Search,
    /// Marker seen: the climb is braked and the altitude held; mode 2 is allowed, and the
    /// supervisor takes it once attitude, rates and altitude are in its entry region (a moving
    /// pad does not wait: in mode 1 it would drive out of the camera's view).
    Align,
    /// Mode 2 slides the vehicle over the marker.
    Slide,
    /// Holding over the marker.
    Hover,
    /// Descending over the marker with a rate that slows near the ground.
    Descend,
    /// Marker lost: hold position (dead reckoning) and climb to re-acquire.
    LostHold,
    /// Marker lost for too long: descend where we are.
    LandInPlace,
    /// Ground contact detected: motors to idle.
    Touchdown,
    /// Motors off, mission over.
    Disarmed,
    /// The estimator failed (see [`MissionInput::estimate_valid`]): level attitude in mode 1
    /// and a controlled descent on the fallback altitude, to touchdown. Latched.
    FailsafeDescent,
}

impl Phase {
    /// Every phase, in the order of their numbers (`Phase as u8`: the logged phase index).
    pub const ALL: [Phase; 15] = [
        Phase::Idle,
        Phase::Arming,
        Phase::TakeOff,
        Phase::Climb,
        Phase::Acquire,
        Phase::Search,
        Phase::Align,
        Phase::Slide,
        Phase::Hover,
        Phase::Descend,
        Phase::LostHold,
        Phase::LandInPlace,
        Phase::Touchdown,
        Phase::Disarmed,
        Phase::FailsafeDescent,
    ];

    /// The name used in logs and summaries.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Idle => "idle",
            Phase::Arming => "arming",
            Phase::TakeOff => "takeoff",
            Phase::Climb => "climb",
            Phase::Acquire => "acquire",
            Phase::Search => "search",
            Phase::Align => "align",
            Phase::Slide => "slide",
            Phase::Hover => "hover",
            Phase::Descend => "descend",
            Phase::LostHold => "lost_hold",
            Phase::LandInPlace => "land_in_place",
            Phase::Touchdown => "touchdown",
            Phase::Disarmed => "disarmed",
            Phase::FailsafeDescent => "failsafe_descent",
        }
    }

    /// Phases in which the vehicle is flying under control.
    pub fn airborne(self) -> bool {
        !matches!(
            self,
            Phase::Idle | Phase::Arming | Phase::Touchdown | Phase::Disarmed
        )
    }
}

/// Mission settings. Units in the names; defaults as in §6.3 where the paper gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionConfig {
    /// Hover height above the marker [m] (§6.3: 1.5 m).
    pub hover_height_m: f64,
    /// Height of the centre of mass above the ground when resting on the landing gear [m];
    /// touchdown and the final descent are judged relative to it.
    pub landed_height_m: f64,
    /// Spin-up time on the ground before take-off [s].
    pub arm_time_s: f64,
    /// Climb rate of the altitude setpoint [m/s].
    pub climb_rate_m_s: f64,
    /// Height above which the take-off counts as airborne [m].
    pub takeoff_height_m: f64,
    /// Altitude error within which the climb is complete [m].
    pub altitude_tolerance_m: f64,
    /// Time to wait at hover height for the marker before searching [s].
    pub acquire_timeout_s: f64,
    /// Height of the search climb [m]: the camera's footprint grows with height (at 3 m a
    /// 62.7° × 49° camera sees 3.7 m × 2.7 m of ground).
    pub search_height_m: f64,
    /// Climb rate of the search climb [m/s] (fast: the drift without a fix grows with the
    /// square of the time).
    pub search_climb_rate_m_s: f64,
    /// Time searching without a marker before landing in place [s].
    pub search_timeout_s: f64,
    /// Yaw rate of the heading setpoint while searching [rad/s] (0: no turn). The camera's
    /// footprint is a rectangle (62.7° × 49°): turning sweeps its long side around, and it
    /// also stops the drift — the attitude-estimate bias is fixed in the body, so the tilt it
    /// leaves (and the horizontal acceleration) turns with the vehicle and averages out
    /// instead of pushing one way (a bias b gives a circle of radius b/ω² instead of a drift
    /// growing with t²).
    pub search_yaw_rate_rad_s: f64,
    /// Gear height during the climb above which a visible marker starts the alignment at
    /// once, without waiting for the hover height [m].
    pub early_acquire_height_m: f64,
    /// Time in Align before the slide (the centring check) starts [s]; mode 2 may take over
    /// earlier, as soon as the supervisor sees convergence.
    pub align_time_s: f64,
    /// Horizontal error within which the vehicle counts as over the marker [m].
    pub centred_tolerance_m: f64,
    /// Horizontal speed below which the vehicle counts as settled [m/s].
    pub settled_speed_m_s: f64,
    /// Hold time over the marker before the descent [s].
    pub hover_hold_s: f64,
    /// Whether to land after the hover hold (false: hover until the run ends).
    pub land: bool,
    /// Descent rate above `slow_height_m` [m/s].
    pub descent_rate_m_s: f64,
    /// Descent rate below `slow_height_m` [m/s].
    pub final_descent_rate_m_s: f64,
    /// Height below which the descent slows [m].
    pub slow_height_m: f64,
    /// Gear height below which the descent commits to the touchdown [m]: the altitude
    /// setpoint then runs down at `commit_descent_rate_m_s`, so the push that overcomes the
    /// ground-effect cushion builds in a second instead of hanging the vehicle a few
    /// centimetres up (where the camera no longer sees the marker and a gust drifts it).
    pub commit_height_m: f64,
    /// Setpoint descent rate below `commit_height_m` [m/s].
    pub commit_descent_rate_m_s: f64,
    /// Height below which the pad's small marker is preferred [m].
    pub small_marker_height_m: f64,
    /// Horizontal error beyond which the descent pauses to re-centre [m].
    pub descent_max_error_m: f64,
    /// Altitude-setpoint depth below the resting height at the end of the descent [m]. It
    /// keeps pushing down until contact, and must be deep enough that the proportional
    /// altitude loop overcomes ground effect (up to +33 % thrust near the ground: with
    /// α m = 3.2 N/m, 1 m of error takes away more than the 2.6 N cushion).
    pub ground_push_m: f64,
    /// Estimated gear height below which touchdown may be declared [m].
    pub touchdown_height_m: f64,
    /// How far the altitude setpoint must be below the vehicle, which no longer descends, to
    /// declare ground contact [m] (less than `ground_push_m`; large enough that ground effect
    /// cannot hold the vehicle up against it, see `ground_push_m`).
    pub contact_margin_m: f64,
    /// Vertical speed below which touchdown may be declared [m/s].
    pub touchdown_speed_m_s: f64,
    /// Time the touchdown conditions must hold [s].
    pub touchdown_dwell_s: f64,
    /// Time after touchdown until disarm [s].
    pub disarm_delay_s: f64,
    /// Time without a marker fix after which it counts as lost [s].
    pub marker_lost_after_s: f64,
    /// Climb while the marker is lost [m].
    pub reacquire_climb_m: f64,
    /// After losing the marker, mode 2 keeps steering towards it on the dead-reckoned
    /// estimate for this long [s] (the Kalman filter's velocity was vision-corrected until
    /// the loss); after that the vehicle holds level in mode 1.
    pub blind_steer_s: f64,
    /// Time lost after which the vehicle lands in place [s].
    pub land_in_place_after_s: f64,
    /// Descent rate of the estimator failsafe [m/s].
    pub failsafe_descent_rate_m_s: f64,
    /// Turn to the pad's heading over the pad and touch down on it.
    pub align_yaw: bool,
    /// Largest rate of the heading setpoint while turning to the pad's heading [rad/s].
    pub align_yaw_rate_rad_s: f64,
    /// Heading error to the pad within which the descent may start [rad].
    pub align_yaw_tolerance_rad: f64,
}

impl MissionConfig {
    /// The defaults (§6.3 where the paper gives them), as a constant for other crates' defaults.
    pub const DEFAULT: Self = Self {
        hover_height_m: 1.5,
        landed_height_m: 0.0,
        arm_time_s: 0.5,
        climb_rate_m_s: 0.5,
        takeoff_height_m: 0.1,
        altitude_tolerance_m: 0.1,
        // No wait at the hover height: the camera watched the ground under the vehicle all
        // through the climb, so waiting there shows nothing new except a pad that drives past
        // — which the search climb's wider view catches sooner (docs/landing.md, moving pad).
        acquire_timeout_s: 0.0,
        search_height_m: 3.0,
        // PX4's default largest climb speed (MPC_Z_VEL_MAX_UP): the view's short side grows by
        // 2 · 0.456 · 3 = 2.7 m/s, faster than a pad driving out of it at 1 m/s.
        search_climb_rate_m_s: 3.0,
        search_timeout_s: 20.0,
        search_yaw_rate_rad_s: 0.5,
        early_acquire_height_m: 0.5,
        align_time_s: 1.0,
        centred_tolerance_m: 0.05,
        settled_speed_m_s: 0.1,
        hover_hold_s: 2.0,
        land: true,
        descent_rate_m_s: 0.4,
        final_descent_rate_m_s: 0.15,
        slow_height_m: 0.5,
        commit_height_m: 0.1,
        commit_descent_rate_m_s: 0.3,
        small_marker_height_m: 0.6,
        descent_max_error_m: 0.15,
        ground_push_m: 1.0,
        touchdown_height_m: 0.15,
        contact_margin_m: 0.9,
        touchdown_speed_m_s: 0.1,
        touchdown_dwell_s: 0.3,
        disarm_delay_s: 0.5,
        marker_lost_after_s: 0.5,
        reacquire_climb_m: 0.5,
        blind_steer_s: 3.0,
        land_in_place_after_s: 5.0,
        failsafe_descent_rate_m_s: 0.3,
        align_yaw: true,
        align_yaw_rate_rad_s: 0.6,
        align_yaw_tolerance_rad: 0.03,
    };
}

impl Default for MissionConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl MissionConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ControllerError> {
        let positive: [(&'static str, f64); 22] = [
            ("mission.align_yaw_rate_rad_s", self.align_yaw_rate_rad_s),
            (
                "mission.align_yaw_tolerance_rad",
                self.align_yaw_tolerance_rad,
            ),
            ("mission.hover_height_m", self.hover_height_m),
            ("mission.climb_rate_m_s", self.climb_rate_m_s),
            ("mission.takeoff_height_m", self.takeoff_height_m),
            ("mission.altitude_tolerance_m", self.altitude_tolerance_m),
            ("mission.search_height_m", self.search_height_m),
            ("mission.search_timeout_s", self.search_timeout_s),
            ("mission.search_climb_rate_m_s", self.search_climb_rate_m_s),
            ("mission.centred_tolerance_m", self.centred_tolerance_m),
            ("mission.settled_speed_m_s", self.settled_speed_m_s),
            ("mission.descent_rate_m_s", self.descent_rate_m_s),
            (
                "mission.final_descent_rate_m_s",
                self.final_descent_rate_m_s,
            ),
            ("mission.descent_max_error_m", self.descent_max_error_m),
            ("mission.commit_height_m", self.commit_height_m),
            (
                "mission.commit_descent_rate_m_s",
                self.commit_descent_rate_m_s,
            ),
            ("mission.touchdown_height_m", self.touchdown_height_m),
            ("mission.contact_margin_m", self.contact_margin_m),
            ("mission.touchdown_speed_m_s", self.touchdown_speed_m_s),
            ("mission.marker_lost_after_s", self.marker_lost_after_s),
            ("mission.land_in_place_after_s", self.land_in_place_after_s),
            (
                "mission.failsafe_descent_rate_m_s",
                self.failsafe_descent_rate_m_s,
            ),
        ];
        for (what, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(ControllerError::Invalid {
                    what,
                    why: "must be finite and > 0",
                });
            }
        }
        let nonneg: [(&'static str, f64); 13] = [
            ("mission.landed_height_m", self.landed_height_m),
            ("mission.arm_time_s", self.arm_time_s),
            ("mission.acquire_timeout_s", self.acquire_timeout_s),
            (
                "mission.early_acquire_height_m",
                self.early_acquire_height_m,
            ),
            ("mission.align_time_s", self.align_time_s),
            ("mission.hover_hold_s", self.hover_hold_s),
            ("mission.slow_height_m", self.slow_height_m),
            ("mission.small_marker_height_m", self.small_marker_height_m),
            ("mission.ground_push_m", self.ground_push_m),
            ("mission.touchdown_dwell_s", self.touchdown_dwell_s),
            ("mission.reacquire_climb_m", self.reacquire_climb_m),
            ("mission.blind_steer_s", self.blind_steer_s),
            ("mission.search_yaw_rate_rad_s", self.search_yaw_rate_rad_s),
        ];
        for (what, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ControllerError::Invalid {
                    what,
                    why: "must be finite and >= 0",
                });
            }
        }
        if !(self.disarm_delay_s.is_finite() && self.disarm_delay_s >= 0.0) {
            return Err(ControllerError::Invalid {
                what: "mission.disarm_delay_s",
                why: "must be finite and >= 0",
            });
        }
        if self.contact_margin_m >= self.ground_push_m {
            return Err(ControllerError::Invalid {
                what: "mission.contact_margin_m",
                why: "must be below mission.ground_push_m (the setpoint must get that far down)",
            });
        }
        if self.landed_height_m + self.takeoff_height_m >= self.hover_height_m {
            return Err(ControllerError::Invalid {
                what: "mission.takeoff_height_m",
                why: "plus mission.landed_height_m must be below mission.hover_height_m",
            });
        }
        Ok(())
    }
}

/// What the mission sees each tick (all from the estimator, never truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionInput {
    /// Time [s].
    pub t: f64,
    /// The 12-state estimate, marker-centred NED.
    pub estimate: State,
    /// A marker fix arrived recently enough to trust the horizontal estimate.
    pub marker_visible: bool,
    /// Time since the last marker fix [s] (∞ if never).
    pub time_since_fix_s: f64,
    /// Whether the controller is in mode 2 now.
    pub in_mode2: bool,
    /// The estimator is healthy. False means its translational estimate cannot be trusted
    /// (non-finite, no IMU, or its altitude rejected by the barometer's innovation gate for
    /// too long); `estimate` then holds the fallback: attitude and rates from the attitude
    /// filter, altitude and climb rate from the barometer alone, no horizontal information.
    /// While airborne this latches [`Phase::FailsafeDescent`].
    pub estimate_valid: bool,
    /// The pad's heading measured on board (its north axis in NED, rad), once known.
    pub pad_heading_rad: Option<f64>,
}

/// A transition, reported once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseTransition {
    /// Time [s].
    pub t: f64,
    /// Phase left.
    pub from: Phase,
    /// Phase entered.
    pub to: Phase,
}

/// What the mission asks for this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionOutput {
    /// The current phase.
    pub phase: Phase,
    /// Regulation target, marker-centred NED.
    pub setpoint: Setpoint,
    /// Motors armed (false: rotors at idle / off).
    pub armed: bool,
    /// Whether the supervisor may be in mode 2 (false forces mode 1).
    pub mode2_allowed: bool,
    /// Prefer the pad's small marker (close to the ground).
    pub prefer_small_marker: bool,
    /// Set on the tick a phase changed.
    pub transition: Option<PhaseTransition>,
}

/// The mission state machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mission {
    config: MissionConfig,
    phase: Phase,
    since: f64,
    /// Altitude setpoint z_d [m] (ramped).
    z_d: f64,
    /// Horizontal setpoint [m].
    xy_d: [f64; 2],
    /// Heading setpoint ψ_d [rad]: 0 until a search turns it; kept from then on, turned to the
    /// pad's heading over the pad with `align_yaw` (mode 2 regulates in the heading frame, see
    /// `mode2::LinearFeedback::error`).
    yaw_d: f64,
    /// Where the search or the lost hold began (dead-reckoned) [m].
    anchor: [f64; 2],
    /// Phase to return to after a lost hold.
    resume: Phase,
    /// Time the current "condition holds" streak began.
    streak: Option<f64>,
    last_t: Option<f64>,
    land_in_place_reason: bool,
    land_requested: bool,
}

impl Mission {
    /// A mission in `Idle`.
    pub fn new(config: MissionConfig) -> Result<Self, ControllerError> {
        config.validate()?;
        Ok(Self {
            config,
            phase: Phase::Idle,
            since: 0.0,
            z_d: 0.0,
            xy_d: [0.0; 2],
            yaw_d: 0.0,
            anchor: [0.0; 2],
            resume: Phase::Slide,
            streak: None,
            last_t: None,
            land_in_place_reason: false,
            land_requested: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MissionConfig {
        &self.config
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// True if the mission ended by landing in place after losing the marker.
    pub fn landed_in_place(&self) -> bool {
        self.land_in_place_reason
    }

    /// Asks the mission to land now (see the module docs); takes effect at the next
    /// [`Self::update`]. Idempotent.
    pub fn request_land(&mut self) {
        self.land_requested = true;
    }

    /// Whether a landing was requested ([`Self::request_land`]).
    pub fn land_requested(&self) -> bool {
        self.land_requested
    }

    /// Starts the mission (Idle → Arming) at time `t`.
    pub fn arm(&mut self, t: f64) {
        if self.phase == Phase::Idle {
            self.phase = Phase::Arming;
            self.since = t;
        }
    }

    fn go(&mut self, t: f64, to: Phase) -> PhaseTransition {
        let from = self.phase;
        self.phase = to;
        self.since = t;
        self.streak = None;
        PhaseTransition { t, from, to }
    }

    /// True once `cond` has held continuously for `dwell` seconds.
    fn held(&mut self, t: f64, cond: bool, dwell: f64) -> bool {
        if cond {
            let s = *self.streak.get_or_insert(t);
            t - s >= dwell
        } else {
            self.streak = None;
            false
        }
    }

    fn ramp(&mut self, target: f64, rate: f64, dt: f64) {
        let step = rate * dt;
        self.z_d += (target - self.z_d).clamp(-step, step);
    }

    /// One tick. Errors on a non-finite input (the mission state is then unchanged).
    pub fn update(&mut self, input: &MissionInput) -> Result<MissionOutput, ControllerError> {
        if !(input.t.is_finite() && input.estimate.iter().all(|v| v.is_finite())) {
            return Err(ControllerError::NonFinite {
                what: "mission input",
            });
        }
        let c = self.config;
        let t = input.t;
        let dt = self.last_t.map_or(0.0, |l| (t - l).max(0.0));
        self.last_t = Some(t);
        let x = &input.estimate;
        let pos = Vector3::new(x[state::X], x[state::Y], x[state::Z]);
        let vel = Vector3::new(x[state::VX], x[state::VY], x[state::VZ]);
        let height = -pos.z;
        // Height of the landing gear above the ground.
        let gear = height - c.landed_height_m;
        let hover_z = -c.hover_height_m;
        let horiz_err = (pos.x - self.xy_d[0]).hypot(pos.y - self.xy_d[1]);
        let horiz_speed = vel.x.hypot(vel.y);
        let lost = input.time_since_fix_s > c.marker_lost_after_s;
        let mut tr = None;
        if !input.estimate_valid && self.phase.airborne() && self.phase != Phase::FailsafeDescent {
            // Estimator failsafe: whatever the phase, descend level where we are (PX4 and
            // ArduPilot land on an EKF failure too). The setpoint starts at the fallback
            // altitude so the switch does not jump.
            self.z_d = pos.z;
            self.xy_d = [pos.x, pos.y];
            tr = Some(self.go(t, Phase::FailsafeDescent));
        }
        if self.land_requested && tr.is_none() {
            match self.phase {
                Phase::Idle | Phase::Arming => tr = Some(self.go(t, Phase::Disarmed)),
                Phase::TakeOff
                | Phase::Climb
                | Phase::Acquire
                | Phase::Search
                | Phase::Align
                | Phase::Slide
                | Phase::Hover
                | Phase::LostHold => {
                    // Descend level from the altitude setpoint flown now (no jump).
                    tr = Some(self.go(t, Phase::LandInPlace));
                }
                Phase::Descend
                | Phase::LandInPlace
                | Phase::FailsafeDescent
                | Phase::Touchdown
                | Phase::Disarmed => {}
            }
        }

        match self.phase {
            Phase::Idle | Phase::Disarmed => {}
            Phase::Arming => {
                self.z_d = pos.z;
                self.xy_d = [pos.x, pos.y];
                if !input.estimate_valid {
                    // Pre-arm check: never take off on a failed estimator.
                    tr = Some(self.go(t, Phase::Disarmed));
                } else if t - self.since >= c.arm_time_s {
                    tr = Some(self.go(t, Phase::TakeOff));
                }
            }
            Phase::TakeOff | Phase::Climb => {
                self.ramp(hover_z, c.climb_rate_m_s, dt);
                if self.phase == Phase::TakeOff && gear > c.takeoff_height_m {
                    tr = Some(self.go(t, Phase::Climb));
                } else if self.phase == Phase::Climb
                    && input.marker_visible
                    && gear > c.early_acquire_height_m
                {
                    // Seen on the way up: start the two-mode alignment now (the climb to
                    // the hover height goes on in Align and Slide).
                    tr = Some(self.go(t, Phase::Align));
                } else if self.phase == Phase::Climb
                    && (pos.z - hover_z).abs() < c.altitude_tolerance_m
                    && (self.z_d - hover_z).abs() < 1e-9
                {
                    tr = Some(self.go(t, Phase::Acquire));
                }
            }
            Phase::Acquire => {
                if input.marker_visible {
                    tr = Some(self.go(t, Phase::Align));
                } else if t - self.since >= c.acquire_timeout_s {
                    tr = Some(self.go(t, Phase::Search));
                }
            }
            Phase::Search => {
                // Climb, level in mode 1, to widen the camera's footprint. No dead-reckoned
                // pattern: without the marker the horizontal estimate drifts with the
                // attitude-estimate bias, so a pattern would be flown in the wrong place (a
                // pad glimpsed within `blind_steer_s` is followed on its prediction, below).
                self.ramp(-c.search_height_m, c.search_climb_rate_m_s, dt);
                // Sweep the footprint round; ψ_d stops where the marker is found.
                self.yaw_d = wrap_angle(self.yaw_d + c.search_yaw_rate_rad_s * dt);
                if input.marker_visible {
                    tr = Some(self.go(t, Phase::Align));
                } else if t - self.since >= c.search_timeout_s {
                    self.land_in_place_reason = true;
                    tr = Some(self.go(t, Phase::LandInPlace));
                }
            }
            Phase::Align => {
                // Hold the altitude the marker was found at: descending now would shrink the
                // camera's footprint before mode 2 has centred the vehicle, and a moving z_d
                // keeps the supervisor from seeing convergence. Found while climbing (the
                // search climb, the climb to the hover height): brake first, as PX4's position
                // hold does on entry — the set-point follows the vehicle until its climb rate
                // is below `settled_speed_m_s`, so the altitude loop damps the climb to a stop
                // instead of overshooting a set-point left behind and flying back to it.
                if vel.z.abs() > c.settled_speed_m_s {
                    self.z_d = pos.z;
                }
                self.xy_d = [0.0, 0.0];
                if lost {
                    // Lost before the vehicle was ever over the pad (a moving pad glimpsed at
                    // the edge of the view, or a blip): search on — climbing widens the view
                    // and the search follows the pad's predicted position while the last fix
                    // is recent — rather than hold where it is.
                    tr = Some(self.go(t, Phase::Search));
                } else if t - self.since >= c.align_time_s {
                    tr = Some(self.go(t, Phase::Slide));
                }
            }
            Phase::Slide => {
                // No heading turn yet: the supervisor enters mode 2 only on a settled heading
                // (its convergence region includes |ψ − ψ_d|).
                self.xy_d = [0.0, 0.0];
                if lost {
                    tr = Some(self.lose(t, pos));
                } else if self.held(
                    t,
                    input.in_mode2
                        && horiz_err < c.centred_tolerance_m
                        && horiz_speed < c.settled_speed_m_s,
                    0.5,
                ) {
                    tr = Some(self.go(t, Phase::Hover));
                }
            }
            Phase::Hover => {
                // Centred: go to the hover height (mode 2 keeps centring), then hold there.
                self.xy_d = [0.0, 0.0];
                let aligned = self.turn_to_pad(input, dt);
                // The hold counts from the end of the climb to the hover height and of the
                // turn to the pad's heading: the descent starts settled after both.
                if (self.z_d - hover_z).abs() > 1e-9 || !aligned {
                    if (self.z_d - hover_z).abs() > 1e-9 {
                        self.ramp(hover_z, c.climb_rate_m_s.min(c.descent_rate_m_s), dt);
                    }
                    self.since = t;
                }
                if lost {
                    tr = Some(self.lose(t, pos));
                } else if c.land && t - self.since >= c.hover_hold_s && aligned {
                    tr = Some(self.go(t, Phase::Descend));
                }
            }
            Phase::Descend => {
                self.xy_d = [0.0, 0.0];
                self.turn_to_pad(input, dt);
                if lost && gear > c.touchdown_height_m * 2.0 && self.land_requested {
                    tr = Some(self.go(t, Phase::LandInPlace));
                } else if lost && gear > c.touchdown_height_m * 2.0 {
                    tr = Some(self.lose(t, pos));
                } else {
                    // Pause the descent while off-centre; slow down near the ground.
                    let rate = if gear > c.slow_height_m {
                        c.descent_rate_m_s
                    } else if gear > c.commit_height_m {
                        c.final_descent_rate_m_s
                    } else {
                        c.commit_descent_rate_m_s
                    };
                    if horiz_err < c.descent_max_error_m {
                        self.ramp(c.ground_push_m - c.landed_height_m, rate, dt);
                    }
                    if self.touched_down(t, gear, pos.z, vel.z) {
                        tr = Some(self.go(t, Phase::Touchdown));
                    }
                }
            }
            Phase::LostHold => {
                self.ramp(
                    -(c.hover_height_m.max(height) + c.reacquire_climb_m)
                        .min(c.hover_height_m + c.reacquire_climb_m),
                    c.climb_rate_m_s,
                    dt,
                );
                if !lost {
                    let back = self.resume;
                    tr = Some(self.go(t, back));
                } else if t - self.since >= c.land_in_place_after_s {
                    self.land_in_place_reason = true;
                    tr = Some(self.go(t, Phase::LandInPlace));
                }
            }
            Phase::LandInPlace => {
                self.ramp(
                    c.ground_push_m - c.landed_height_m,
                    c.final_descent_rate_m_s,
                    dt,
                );
                if self.touched_down(t, gear, pos.z, vel.z) {
                    tr = Some(self.go(t, Phase::Touchdown));
                }
            }
            Phase::FailsafeDescent => {
                if tr.is_none() {
                    self.ramp(
                        c.ground_push_m - c.landed_height_m,
                        c.failsafe_descent_rate_m_s,
                        dt,
                    );
                    if self.touched_down(t, gear, pos.z, vel.z) {
                        tr = Some(self.go(t, Phase::Touchdown));
                    }
                }
            }
            Phase::Touchdown => {
                if t - self.since >= c.disarm_delay_s {
                    tr = Some(self.go(t, Phase::Disarmed));
                }
            }
        }

        let phase = self.phase;
        // Over a visible marker, before the supervisor has taken mode 2: follow the pad in
        // mode 1 (see `follow_acceleration`).
        // After losing it, keep following its predicted position (the estimate is
        // pad-relative and dead-reckons with the pad's estimated velocity) while that is recent
        // enough to steer on, as mode 2 does in LostHold.
        let follow = !input.in_mode2
            && match phase {
                Phase::Align | Phase::Slide => input.marker_visible && !lost,
                Phase::LostHold | Phase::Search => input.time_since_fix_s < c.blind_steer_s,
                _ => false,
            };
        let acceleration = if follow {
            let a =
                follow_acceleration([pos.x - self.xy_d[0], pos.y - self.xy_d[1]], [vel.x, vel.y]);
            Vector3::new(a[0], a[1], 0.0)
        } else {
            Vector3::zeros()
        };
        // Mode 2 needs a position fix over the marker. Without one (Search, LandInPlace, and
        // LostHold after `blind_steer_s`) the vehicle stays level in mode 1 rather than chase
        // a dead-reckoned position that drifts with the attitude-estimate bias.
        let mode2_allowed = matches!(
            phase,
            Phase::Align | Phase::Slide | Phase::Hover | Phase::Descend
        ) || (phase == Phase::LostHold
            && input.time_since_fix_s < c.blind_steer_s);
        Ok(MissionOutput {
            phase,
            setpoint: Setpoint {
                position_ned_m: Vector3::new(self.xy_d[0], self.xy_d[1], self.z_d),
                yaw_rad: self.yaw_d,
                acceleration_ned_m_s2: acceleration,
            },
            armed: !matches!(phase, Phase::Idle | Phase::Disarmed),
            mode2_allowed,
            prefer_small_marker: gear < c.small_marker_height_m,
            transition: tr,
        })
    }

    /// With `align_yaw` and a known pad heading: moves ψ_d towards it the shortest way at most
    /// `align_yaw_rate_rad_s`. Returns whether the vehicle's heading estimate is within
    /// `align_yaw_tolerance_rad` of the pad's (true when there is nothing to align to).
    fn turn_to_pad(&mut self, input: &MissionInput, dt: f64) -> bool {
        let c = self.config;
        let Some(target) = input
            .pad_heading_rad
            .filter(|h| c.align_yaw && h.is_finite())
        else {
            return true;
        };
        let step = c.align_yaw_rate_rad_s * dt;
        self.yaw_d = wrap_angle(self.yaw_d + wrap_angle(target - self.yaw_d).clamp(-step, step));
        let psi = input.estimate[state::PSI];
        (wrap_angle(target - self.yaw_d)).abs() < 1e-9
            && wrap_angle(target - psi).abs() < c.align_yaw_tolerance_rad
    }

    fn lose(&mut self, t: f64, pos: Vector3<f64>) -> PhaseTransition {
        self.resume = match self.phase {
            Phase::Descend | Phase::Hover => Phase::Hover,
            _ => Phase::Slide,
        };
        // Keep aiming at the marker: the estimate was vision-corrected until now.
        self.anchor = [pos.x, pos.y];
        self.xy_d = [0.0, 0.0];
        self.go(t, Phase::LostHold)
    }

    /// Ground contact: low, not moving vertically, although the altitude setpoint is already
    /// `contact_margin_m` below the vehicle (the ground holds it up). Height alone is not
    /// enough: a few centimetres of estimate error would cut the motors in the air.
    fn touched_down(&mut self, t: f64, gear: f64, z: f64, vz: f64) -> bool {
        let c = self.config;
        self.held(
            t,
            gear < c.touchdown_height_m
                && vz.abs() < c.touchdown_speed_m_s
                && self.z_d - z > c.contact_margin_m,
            c.touchdown_dwell_s,
        )
    }
}

#[cfg(test)]
#[allow(
    clippy::float_cmp,
    reason = "search corners are exact sums of whole steps"
)]
mod tests {
    use super::*;

    fn input(t: f64, z: f64, visible: bool) -> MissionInput {
        let mut x = State::zeros();
        x[state::Z] = z;
        MissionInput {
            t,
            estimate: x,
            marker_visible: visible,
            time_since_fix_s: if visible { 0.0 } else { f64::INFINITY },
            in_mode2: true,
            estimate_valid: true,
            pad_heading_rad: None,
        }
    }

    /// Drives the mission with an "ideal vehicle" that sits exactly at the setpoint.
    fn fly(m: &mut Mission, t0: f64, t1: f64, visible: bool, trace: &mut Vec<Phase>) -> f64 {
        let dt = 0.005;
        let mut t = t0;
        let mut z = -m.z_d;
        let mut xy = m.xy_d;
        while t < t1 {
            let mut i = input(t, -z, visible);
            i.estimate[state::X] = xy[0];
            i.estimate[state::Y] = xy[1];
            let out = m.update(&i).unwrap();
            if let Some(tr) = out.transition {
                trace.push(tr.to);
            }
            // Ideal tracking, but the ground stops the descent at 0.
            z = (-out.setpoint.position_ned_m.z).max(0.0);
            xy = [out.setpoint.position_ned_m.x, out.setpoint.position_ned_m.y];
            t += dt;
        }
        t
    }

    /// GIVEN a pad turned to `pad` rad seen from the start, an ideal vehicle whose heading
    /// follows ψ_d; WHEN flown to the hover; THEN ψ_d turns the shortest way at the rate
    /// limit, the descent waits until the heading is aligned, and touchdown is on the pad's
    /// heading.
    fn align_to(pad: f64, yaw0: f64) -> (f64, f64, f64, f64) {
        let cfg = MissionConfig::default();
        let mut m = Mission::new(cfg).unwrap();
        m.yaw_d = yaw0;
        m.arm(0.0);
        let dt = 0.005;
        let (mut t, mut z, mut psi) = (0.0, 0.0, yaw0);
        let mut max_step: f64 = 0.0;
        let mut turned = 0.0;
        let mut descent_at = None;
        while t < 30.0 && m.phase() != Phase::Disarmed {
            let mut i = input(t, -z, true);
            i.estimate[state::PSI] = psi;
            i.pad_heading_rad = Some(pad);
            let out = m.update(&i).unwrap();
            if out.transition.is_some_and(|tr| tr.to == Phase::Descend) {
                descent_at = Some(wrap_angle(psi - pad));
            }
            max_step = max_step.max(wrap_angle(out.setpoint.yaw_rad - psi).abs());
            turned += wrap_angle(out.setpoint.yaw_rad - psi).abs();
            psi = out.setpoint.yaw_rad;
            z = (-out.setpoint.position_ned_m.z).max(0.0);
            t += dt;
        }
        assert_eq!(m.phase(), Phase::Disarmed);
        (wrap_angle(psi - pad), max_step, descent_at.unwrap(), turned)
    }

    #[test]
    fn with_align_yaw_the_heading_turns_the_shortest_way_rate_limited_and_lands_on_the_pad() {
        let rate_step = MissionConfig::DEFAULT.align_yaw_rate_rad_s * 0.005;
        for (pad, yaw0) in [(0.7, 0.0), (-3.0, 3.0), (3.1, -2.9)] {
            let (err, step, at_descent, turned) = align_to(pad, yaw0);
            let shortest = wrap_angle(pad - yaw0).abs();
            assert!(
                turned < shortest + 1e-6,
                "turned {turned} rad, shortest {shortest}"
            );
            assert!(err.abs() < 1e-9, "touchdown heading error {err}");
            assert!(
                at_descent.abs() < MissionConfig::DEFAULT.align_yaw_tolerance_rad,
                "descent began {at_descent} rad off"
            );
            // Never more than one rate-limited step per tick, across ±π too.
            assert!(step <= rate_step + 1e-12, "{step} > {rate_step}");
        }
    }

    #[test]
    fn without_align_yaw_the_heading_is_kept() {
        let mut m = Mission::new(MissionConfig {
            align_yaw: false,
            ..MissionConfig::default()
        })
        .unwrap();
        m.arm(0.0);
        let mut t = 0.0;
        while t < 30.0 && m.phase() != Phase::Disarmed {
            let mut i = input(t, 1.0, true);
            i.pad_heading_rad = Some(0.7);
            let out = m.update(&i).unwrap();
            assert_eq!(out.setpoint.yaw_rad, 0.0);
            t += 0.005;
        }
    }

    #[test]
    fn given_a_visible_marker_when_flown_then_the_phases_follow_the_paper_strategy() {
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        fly(&mut m, 0.0, 30.0, true, &mut phases);
        assert_eq!(
            phases,
            vec![
                Phase::TakeOff,
                Phase::Climb,
                // Seen on the way up: no wait at the hover height.
                Phase::Align,
                Phase::Slide,
                Phase::Hover,
                Phase::Descend,
                Phase::Touchdown,
                Phase::Disarmed
            ]
        );
        assert!(!m.landed_in_place());
    }

    #[test]
    fn mode2_is_forbidden_until_the_marker_is_seen() {
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Acquire {
            let out = m.update(&input(t, m.z_d, false)).unwrap();
            assert!(!out.mode2_allowed, "{:?}", out.phase);
            t += 0.005;
        }
        let out = m.update(&input(t, m.z_d, true)).unwrap();
        assert_eq!(out.phase, Phase::Align);
        // From the first fix on, mode 2 may take over (the supervisor decides when).
        assert!(out.mode2_allowed);
        let t_align = t;
        while m.phase() == Phase::Align {
            t += 0.005;
            assert!(m.update(&input(t, m.z_d, true)).unwrap().mode2_allowed);
        }
        assert!(
            (t - t_align - 1.0).abs() < 0.01,
            "align lasted {}",
            t - t_align
        );
        assert!(m.update(&input(t, m.z_d, true)).unwrap().mode2_allowed);
    }

    #[test]
    fn climb_setpoint_ramps_at_the_climb_rate() {
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        m.arm(0.0);
        let mut t = 0.0;
        let mut out = m.update(&input(t, 0.0, false)).unwrap();
        while out.phase != Phase::TakeOff {
            t += 0.005;
            out = m.update(&input(t, 0.0, false)).unwrap();
        }
        let z0 = out.setpoint.position_ned_m.z;
        for _ in 0..100 {
            t += 0.005;
            out = m.update(&input(t, 0.0, false)).unwrap();
        }
        // 0.5 s at 0.5 m/s: 0.25 m up (z more negative).
        assert!((out.setpoint.position_ned_m.z - (z0 - 0.25)).abs() < 1e-9);
    }

    #[test]
    fn given_no_marker_at_hover_height_then_it_climbs_to_search_and_lands_in_place_at_timeout() {
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let t = fly(&mut m, 0.0, 15.0, false, &mut phases);
        assert_eq!(phases.last(), Some(&Phase::Search));
        let out = m.update(&input(t, m.z_d, false)).unwrap();
        assert!(
            (out.setpoint.position_ned_m.z + 3.0).abs() < 1e-9,
            "{out:?}"
        );
        assert!(!out.mode2_allowed);
        fly(&mut m, t, 60.0, false, &mut phases);
        assert!(phases.contains(&Phase::LandInPlace));
        assert!(m.landed_in_place());
        assert_eq!(m.phase(), Phase::Disarmed);
    }

    #[test]
    fn given_a_search_when_the_marker_appears_then_the_heading_stops_where_it_was_found() {
        let c = MissionConfig::default();
        let mut m = Mission::new(c).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Search {
            t = fly(&mut m, t, t + 0.005, false, &mut phases);
        }
        // Before the search the heading setpoint is the pad's north.
        assert_eq!(m.yaw_d, 0.0);
        // The sweep turns ψ_d at the configured rate: 400 updates 5 ms apart turn it by 2 s
        // of the rate.
        let z = m.z_d;
        m.update(&input(t, z, false)).unwrap();
        let y0 = m.yaw_d;
        for _ in 0..400 {
            t += 0.005;
            m.update(&input(t, z, false)).unwrap();
        }
        let expect = y0 + c.search_yaw_rate_rad_s * 2.0;
        assert!((m.yaw_d - expect).abs() < 1e-9, "{} vs {expect}", m.yaw_d);
        let found = m.yaw_d;
        t = fly(&mut m, t, t + 3.0, true, &mut phases);
        assert!(phases.contains(&Phase::Align) && phases.contains(&Phase::Slide));
        let out = m.update(&input(t, m.z_d, true)).unwrap();
        assert_eq!(out.setpoint.yaw_rad, found, "kept after the search");
        // A full turn wraps into (−π, π].
        let mut m2 = Mission::new(MissionConfig {
            search_timeout_s: 60.0,
            ..c
        })
        .unwrap();
        m2.arm(0.0);
        fly(&mut m2, 0.0, 30.0, false, &mut phases);
        assert_eq!(m2.phase(), Phase::Search);
        assert!(m2.yaw_d.abs() <= std::f64::consts::PI);
    }

    #[test]
    fn given_an_estimator_failure_in_flight_then_it_descends_level_and_disarms_and_stays_latched() {
        let c = MissionConfig::default();
        let mut m = Mission::new(c).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Hover {
            t = fly(&mut m, t, t + 0.005, true, &mut phases);
        }
        // WHEN the estimator fails at 1.5 m, 3 cm off the marker
        let mut i = input(t, -1.5, true);
        i.estimate[state::X] = 0.03;
        i.estimate_valid = false;
        let out = m.update(&i).unwrap();
        // THEN the failsafe starts where the vehicle is, in mode 1
        let tr = out.transition.unwrap();
        assert_eq!((tr.from, tr.to), (Phase::Hover, Phase::FailsafeDescent));
        assert!(!out.mode2_allowed);
        assert!((out.setpoint.position_ned_m.z + 1.5).abs() < 1e-12);
        // and the altitude setpoint descends at the failsafe rate, even with the marker seen
        // and the estimate declared valid again (latched).
        let z0 = m.z_d;
        let mut t1 = t;
        for _ in 0..200 {
            t1 += 0.005;
            let mut j = input(t1, -1.5, true);
            j.estimate_valid = true;
            let o = m.update(&j).unwrap();
            assert_eq!(o.phase, Phase::FailsafeDescent);
            assert!(!o.mode2_allowed);
        }
        assert!(
            (m.z_d - z0 - c.failsafe_descent_rate_m_s * 1.0).abs() < 1e-9,
            "{} vs {z0}",
            m.z_d
        );
        // On the ground it touches down and disarms.
        fly(&mut m, t1, t1 + 20.0, true, &mut phases);
        assert_eq!(m.phase(), Phase::Disarmed, "{phases:?}");
        assert!(phases.contains(&Phase::Touchdown));
        // Before arming an invalid estimate changes nothing; while arming it refuses the
        // take-off (disarms).
        let mut m2 = Mission::new(c).unwrap();
        let mut j = input(0.0, 0.0, false);
        j.estimate_valid = false;
        assert_eq!(m2.update(&j).unwrap().phase, Phase::Idle);
        m2.arm(0.0);
        assert_eq!(
            m2.update(&input(0.1, 0.0, false)).unwrap().phase,
            Phase::Arming
        );
        j.t = 0.2;
        let o = m2.update(&j).unwrap();
        assert_eq!(o.phase, Phase::Disarmed);
        assert!(!o.armed);
    }

    #[test]
    fn the_descent_setpoint_runs_at_the_rate_of_its_height_band() {
        let c = MissionConfig::default();
        let mut m = Mission::new(c).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Descend {
            t = fly(&mut m, t, t + 0.005, true, &mut phases);
        }
        // A vehicle held at a fixed gear height (ground effect): 1 s of updates moves z_d by
        // the band's rate.
        for (gear, rate) in [
            (1.0, c.descent_rate_m_s),
            (0.3, c.final_descent_rate_m_s),
            (0.05, c.commit_descent_rate_m_s),
        ] {
            m.update(&input(t, -(gear + c.landed_height_m), true))
                .unwrap();
            let z0 = m.z_d;
            for _ in 0..200 {
                t += 0.005;
                m.update(&input(t, -(gear + c.landed_height_m), true))
                    .unwrap();
            }
            assert!(
                (m.z_d - z0 - rate).abs() < 1e-9,
                "gear {gear}: {}",
                m.z_d - z0
            );
        }
    }

    #[test]
    fn a_marker_seen_during_the_climb_starts_the_alignment_early() {
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Climb {
            t = fly(&mut m, t, t + 0.005, false, &mut phases);
        }
        // Below the early-acquire height a sighting is ignored.
        t = fly(&mut m, t, t + 0.2, true, &mut phases);
        assert_eq!(m.phase(), Phase::Climb);
        t = fly(&mut m, t, t + 1.5, true, &mut phases);
        assert_eq!(phases.last(), Some(&Phase::Align), "{phases:?}");
        assert!(-m.z_d < 1.4, "aligned before the hover height");
        let _ = t;
    }

    #[test]
    fn given_a_short_occlusion_in_the_descent_then_it_holds_climbs_and_resumes() {
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Descend {
            t = fly(&mut m, t, t + 0.005, true, &mut phases);
        }
        t = fly(&mut m, t, t + 1.0, true, &mut phases);
        let z_before = m.z_d;
        t = fly(&mut m, t, t + 1.0, false, &mut phases);
        assert_eq!(m.phase(), Phase::LostHold);
        assert!(
            m.z_d < z_before,
            "climbs while lost: {} vs {z_before}",
            m.z_d
        );
        fly(&mut m, t, t + 30.0, true, &mut phases);
        assert_eq!(m.phase(), Phase::Disarmed);
        assert!(!m.landed_in_place());
        assert!(phases.contains(&Phase::LostHold));
    }

    #[test]
    fn given_a_long_occlusion_then_it_lands_in_place_and_says_so() {
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Hover {
            t = fly(&mut m, t, t + 0.005, true, &mut phases);
        }
        fly(&mut m, t, t + 40.0, false, &mut phases);
        assert_eq!(m.phase(), Phase::Disarmed);
        assert!(m.landed_in_place());
        assert!(phases.contains(&Phase::LandInPlace));
    }

    #[test]
    fn hover_only_mission_never_descends() {
        let cfg = MissionConfig {
            land: false,
            ..MissionConfig::default()
        };
        let mut m = Mission::new(cfg).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        fly(&mut m, 0.0, 60.0, true, &mut phases);
        assert_eq!(m.phase(), Phase::Hover);
    }

    #[test]
    fn descent_pauses_while_off_centre() {
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Descend {
            t = fly(&mut m, t, t + 0.005, true, &mut phases);
        }
        let z0 = m.z_d;
        let mut i = input(t, z0, true);
        i.estimate[state::X] = 0.3;
        for _ in 0..200 {
            i.t += 0.005;
            m.update(&i).unwrap();
        }
        assert!(
            (m.z_d - z0).abs() < 1e-12,
            "descended while 0.3 m off-centre"
        );
    }

    /// The follow law in closed form: with the vehicle at the pad-relative set-point and a pad
    /// driving away at w, a = 2ζω w (the reference leads the pad by its velocity); its norm is
    /// limited without turning it.
    #[test]
    fn the_follow_acceleration_leads_the_pad_by_its_velocity_and_is_limited() {
        let kv = 2.0 * FOLLOW_DAMPING * FOLLOW_NATURAL_FREQUENCY_RAD_S;
        // Pad at 0.6 m/s east, vehicle still over it: v_rel = −0.6 east.
        let a = follow_acceleration([0.0, 0.0], [0.0, -0.6]);
        assert!(
            a[0].abs() < 1e-15 && (a[1] - kv * 0.6).abs() < 1e-12,
            "{a:?}"
        );
        assert_eq!(follow_acceleration([0.0; 2], [0.0; 2]), [0.0; 2]);
        // Far off and fast: the norm is the limit, the direction the unlimited law's.
        let (e, v) = ([3.0, -1.0], [0.5, 2.0]);
        let a = follow_acceleration(e, v);
        let w2 = FOLLOW_NATURAL_FREQUENCY_RAD_S.powi(2);
        let raw = [-w2 * e[0] - kv * v[0], -w2 * e[1] - kv * v[1]];
        assert!((a[0].hypot(a[1]) - FOLLOW_MAX_ACCEL_M_S2).abs() < 1e-12);
        assert!(
            (a[0] * raw[1] - a[1] * raw[0]).abs() < 1e-12,
            "turned: {a:?} vs {raw:?}"
        );
    }

    /// GIVEN a vehicle (an ideal double integrator: the tilt gives the acceleration asked for)
    /// at rest 1 m behind a pad that drives away at 1 m/s; WHEN it flies the follow law for
    /// 8 s; THEN it is over the pad and moving with it: critically damped, the unlimited error
    /// would be (e₀ + (v₀ + ω e₀) t) e^(−ωt) = 17 e^(−8) m ≈ 6 mm, and the limit only delays it.
    #[test]
    fn a_vehicle_following_a_1_m_s_pad_catches_it_and_flies_with_it() {
        let dt = 0.005;
        let w = [0.0, 1.0];
        let (mut p, mut v) = ([0.0, -1.0], [0.0, 0.0]);
        let mut max_a: f64 = 0.0;
        for _ in 0..1600 {
            let rel_v = [v[0] - w[0], v[1] - w[1]];
            let a = follow_acceleration(p, rel_v);
            max_a = max_a.max(a[0].hypot(a[1]));
            for i in 0..2 {
                p[i] += rel_v[i] * dt + 0.5 * a[i] * dt * dt;
                v[i] += a[i] * dt;
            }
        }
        assert!(p[0].hypot(p[1]) < 0.02, "position error {p:?}");
        assert!(
            (v[1] - 1.0).abs() < 0.02 && v[0].abs() < 1e-9,
            "velocity {v:?}"
        );
        assert!(max_a <= FOLLOW_MAX_ACCEL_M_S2 + 1e-12, "{max_a}");
    }

    /// In mode 1 over a visible marker the set-point carries the follow acceleration; once the
    /// supervisor is in mode 2 (the LQR on the pad-relative state) it carries none.
    #[test]
    fn mode_1_follows_the_pad_in_align_and_mode_2_does_not() {
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Climb {
            t = fly(&mut m, t, t + 0.005, false, &mut phases);
        }
        while m.phase() != Phase::Align {
            t = fly(&mut m, t, t + 0.005, true, &mut phases);
        }
        let mut i = input(t, m.z_d, true);
        i.in_mode2 = false;
        i.estimate[state::X] = 0.4;
        i.estimate[state::VY] = -0.5;
        let out = m.update(&i).unwrap();
        let a = follow_acceleration([0.4, 0.0], [0.0, -0.5]);
        assert_eq!(
            out.setpoint.acceleration_ned_m_s2,
            Vector3::new(a[0], a[1], 0.0)
        );
        i.t += 0.005;
        i.in_mode2 = true;
        let out = m.update(&i).unwrap();
        assert_eq!(out.setpoint.acceleration_ned_m_s2, Vector3::zeros());
    }

    /// GIVEN a marker glimpsed during the search (a pad at the edge of the view); WHEN it is
    /// lost before the vehicle was over it; THEN the mission searches on (climbing), following
    /// the predicted pad position while the fix is recent and level after `blind_steer_s`.
    #[test]
    fn a_pad_lost_in_align_sends_the_vehicle_back_to_the_search_following_its_prediction() {
        let c = MissionConfig::default();
        let mut m = Mission::new(c).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Search {
            t = fly(&mut m, t, t + 0.005, false, &mut phases);
        }
        t = fly(&mut m, t, t + 0.1, true, &mut phases);
        assert_eq!(m.phase(), Phase::Align);
        // Lost: the last fix ages past marker_lost_after_s.
        let z = m.z_d;
        let t_fix = t;
        let mut last = None;
        while t - t_fix < c.marker_lost_after_s + 0.1 {
            t += 0.005;
            let mut i = input(t, z, false);
            i.time_since_fix_s = t - t_fix;
            i.in_mode2 = false;
            i.estimate[state::Y] = -0.8;
            last = Some(m.update(&i).unwrap());
        }
        assert_eq!(m.phase(), Phase::Search, "{phases:?}");
        let out = last.unwrap();
        let a = follow_acceleration([0.0, -0.8], [0.0, 0.0]);
        assert_eq!(
            out.setpoint.acceleration_ned_m_s2,
            Vector3::new(a[0], a[1], 0.0)
        );
        // Climbing again, and level once the fix is too old to steer on.
        let mut i = input(t + 1.0, z, false);
        i.time_since_fix_s = c.blind_steer_s + 0.1;
        let out = m.update(&i).unwrap();
        assert!(m.z_d < z, "the search climbs: {} vs {z}", m.z_d);
        assert_eq!(out.setpoint.acceleration_ned_m_s2, Vector3::zeros());
        assert!(!phases.contains(&Phase::LostHold));
    }

    #[test]
    fn bad_config_and_input_are_errors() {
        let bad = MissionConfig {
            hover_height_m: -1.0,
            ..MissionConfig::default()
        };
        assert!(
            Mission::new(bad)
                .unwrap_err()
                .to_string()
                .contains("hover_height_m")
        );
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        let before = m;
        let mut i = input(0.0, 0.0, true);
        i.estimate[state::VX] = f64::NAN;
        assert!(m.update(&i).is_err());
        assert_eq!(m, before);
    }

    #[test]
    fn a_land_request_in_a_hold_lands_in_place_and_on_the_ground_disarms() {
        // GIVEN a hover-only mission (no landing) holding over the marker
        let mut m = Mission::new(MissionConfig {
            land: false,
            ..MissionConfig::default()
        })
        .unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let t = fly(&mut m, 0.0, 40.0, true, &mut phases);
        assert_eq!(m.phase(), Phase::Hover, "{phases:?}");
        assert!(!m.land_requested());
        // WHEN the operator asks to land
        m.request_land();
        let z_hover = m.z_d;
        phases.clear();
        let out = m.update(&input(t, -z_hover, true)).unwrap();
        // THEN it enters LandInPlace at once, from the altitude it holds (no setpoint jump),
        // in mode 1, descends at the final descent rate and touches down and disarms; the
        // marker-lost reason is not claimed.
        let tr = out.transition.unwrap();
        assert_eq!((tr.from, tr.to), (Phase::Hover, Phase::LandInPlace));
        assert!(!out.mode2_allowed);
        assert!((out.setpoint.position_ned_m.z - z_hover).abs() < 0.01);
        let c = *m.config();
        let dt = 0.5;
        fly(&mut m, t + 0.005, t + 0.005 + dt, true, &mut phases);
        let rate = (m.z_d - z_hover) / dt;
        assert!((rate - c.final_descent_rate_m_s).abs() < 0.05 * c.final_descent_rate_m_s);
        fly(&mut m, t + dt, t + 60.0, true, &mut phases);
        assert_eq!(phases, vec![Phase::Touchdown, Phase::Disarmed]);
        assert!(!m.landed_in_place());
        assert!(m.land_requested());
    }

    #[test]
    fn a_land_request_while_arming_disarms_and_a_descent_over_the_marker_goes_on() {
        // On the ground: no take-off.
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        m.arm(0.0);
        assert!(
            m.update(&input(0.0, 0.0, false))
                .unwrap()
                .transition
                .is_none()
        );
        m.request_land();
        let tr = m
            .update(&input(0.005, 0.0, false))
            .unwrap()
            .transition
            .unwrap();
        assert_eq!((tr.from, tr.to), (Phase::Arming, Phase::Disarmed));
        // Descending over the marker: the request changes nothing while it is seen ...
        let mut m = Mission::new(MissionConfig::default()).unwrap();
        let mut phases = vec![];
        m.arm(0.0);
        let mut t = 0.0;
        while m.phase() != Phase::Descend {
            t = fly(&mut m, t, t + 0.005, true, &mut phases);
        }
        m.request_land();
        t = fly(&mut m, t, t + 0.2, true, &mut phases);
        assert_eq!(m.phase(), Phase::Descend);
        // ... and losing the marker then lands in place instead of holding to re-acquire it.
        let c = *m.config();
        fly(
            &mut m,
            t,
            t + c.marker_lost_after_s + 0.1,
            false,
            &mut phases,
        );
        assert_eq!(m.phase(), Phase::LandInPlace, "{phases:?}");
    }
}
