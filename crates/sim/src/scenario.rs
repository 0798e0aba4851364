//! The `hover` and `landing` scenarios of §6.3: world and flight stack in lockstep.
//!
//! * `hover`: take off, find the marker, hold 1.5 m above it; the metric is the standard
//!   deviation of the true position error in x, y, z over the hold (the paper reports 1.81,
//!   1.48 and 8.47 cm on its hardware). The hold window starts `hover_settle_s` after the
//!   mission enters its hover phase.
//! * `landing`: start on the ground at a seeded random offset of up to `start_offset_max_m`
//!   from the marker, take off, find the marker, slide over it, descend and land; the metrics
//!   are the touchdown position (marker-relative) and speed, and whether it landed.
//!
//! The trace is sampled every physics step (1 ms, from t = 0): truth at every sample; the
//! estimate, command, mode, marker flag and phase of the tick that holds over it.

use quadd_controller::mission::{Phase, PhaseTransition};
use quadd_dynamics::plant::{Actuation, PlantState, Touchdown};
use quadd_dynamics::sensors::Rng;
use quadd_dynamics::state;

use crate::SimError;
use crate::health::EstimatorFault;
use crate::profile::SimConfig;
use crate::stack::FlightStack;
use crate::world::VisionWorld;

/// The vision scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VisionScenario {
    /// Hold 1.5 m above the marker.
    Hover,
    /// Land on the marker from a random start.
    Landing,
}

impl VisionScenario {
    /// The scenario's name.
    pub fn name(self) -> &'static str {
        match self {
            VisionScenario::Hover => "hover",
            VisionScenario::Landing => "landing",
        }
    }

    /// Parses `hover` / `landing`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "hover" => Some(Self::Hover),
            "landing" => Some(Self::Landing),
            _ => None,
        }
    }

    /// Default length [s].
    pub fn default_duration_s(self) -> f64 {
        match self {
            VisionScenario::Hover => 30.0,
            // A landing from the search height (5 m) takes up to ≈ 45 s.
            VisionScenario::Landing => 60.0,
        }
    }
}

/// A marker occlusion: the marker is covered for `duration_s`, starting `after_phase_s` after
/// the mission enters `phase`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Occlusion {
    /// The phase whose start triggers the occlusion.
    pub phase: Phase,
    /// Delay after that phase starts [s].
    pub after_phase_s: f64,
    /// How long the marker stays covered [s].
    pub duration_s: f64,
}

/// An injected accelerometer failure: from `after_phase_s` after the mission enters `phase`,
/// every accelerometer reading is off by `offset_body_m_s2` (body FRD) for the rest of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelFault {
    /// The phase whose start triggers the fault.
    pub phase: Phase,
    /// Delay after that phase starts [s].
    pub after_phase_s: f64,
    /// Offset added to the specific force, body FRD [m/s²].
    pub offset_body_m_s2: [f64; 3],
}

/// Options of a vision scenario run.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionOptions {
    /// Which scenario.
    pub scenario: VisionScenario,
    /// Length [s] (`None`: the scenario's default). A landing ends early 1 s after disarm.
    pub duration_s: Option<f64>,
    /// Seed of every random draw (sensor noise, start offset, gusts).
    pub seed: u64,
    /// The simulated loop.
    pub config: SimConfig,
    /// Largest start offset from the marker [m] (landing; hover starts on the marker).
    pub start_offset_max_m: f64,
    /// An explicit start offset (north, east) [m], overriding the random one.
    pub start_ne_m: Option<[f64; 2]>,
    /// Marker occlusion, if any.
    pub occlusion: Option<Occlusion>,
    /// Accelerometer failure, if any (exercises the estimator failsafe).
    pub accel_fault: Option<AccelFault>,
    /// Hover: time after entering the hover phase before the statistics window opens [s].
    pub hover_settle_s: f64,
    /// Record the per-sample trace (Monte Carlo turns it off and keeps the metrics).
    pub record_trace: bool,
}

impl VisionOptions {
    /// The scenario with default options (seed 0).
    pub fn new(scenario: VisionScenario) -> Self {
        Self {
            scenario,
            duration_s: None,
            seed: 0,
            config: SimConfig::default(),
            start_offset_max_m: 1.0,
            start_ne_m: None,
            occlusion: None,
            accel_fault: None,
            hover_settle_s: 3.0,
            record_trace: true,
        }
    }
}

/// What a run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionMetrics {
    /// Simulated time run [s].
    pub duration_s: f64,
    /// Start offset (north, east) [m].
    pub start_ne_m: [f64; 2],
    /// The first touchdown after take-off (truth).
    pub touchdown: Option<Touchdown>,
    /// Horizontal touchdown error from the marker centre [m].
    pub touchdown_error_m: Option<f64>,
    /// Landed: the mission reached touchdown, the vehicle rests on the ground, and it touched
    /// down at under 1 m/s.
    pub landed: bool,
    /// The mission landed in place after losing the marker.
    pub landed_in_place: bool,
    /// Hover: standard deviation of the true position error [m] in x, y, z over the window.
    pub hover_std_m: Option<[f64; 3]>,
    /// Hover: samples in the statistics window.
    pub hover_samples: usize,
    /// The mission's last phase.
    pub final_phase: Phase,
    /// Every mission transition.
    pub transitions: Vec<PhaseTransition>,
    /// Largest |estimate − truth| / σ over the run, per position axis, after the first fix.
    pub max_position_error_sigma: [f64; 3],
    /// Fraction of ticks (after the first fix, while flying) with a position error above 3σ
    /// on any axis.
    pub fraction_beyond_3_sigma: f64,
    /// Camera frames processed and frames with an accepted marker.
    pub frames: u64,
    /// Frames with an accepted marker.
    pub detections: u64,
    /// The estimator failsafe: when the estimate was declared invalid [s], and why.
    pub estimator_fault: Option<(f64, EstimatorFault)>,
}

/// A run's samples (every physics step) and metrics.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VisionTrace {
    /// Time [s].
    pub t: Vec<f64>,
    /// True state.
    pub state: Vec<[f64; 12]>,
    /// Estimated state (held between ticks).
    pub estimate: Vec<[f64; 12]>,
    /// Estimated position 1σ [m] (held).
    pub estimate_std: Vec<[f64; 3]>,
    /// Commanded thrust u [N] of the law (held).
    pub u: Vec<f64>,
    /// Commanded moments [N m] (held).
    pub moments: Vec<[f64; 3]>,
    /// Mode 1 or 2 (held).
    pub mode: Vec<u8>,
    /// Rotor speed commands [rad/s] (held).
    pub omega: Vec<[f64; 4]>,
    /// The estimator's marker-visible flag (held).
    pub marker_visible: Vec<bool>,
    /// Mission phase index (held): `Phase as u8`.
    pub phase: Vec<u8>,
    /// Metrics (also present when the trace was not recorded).
    pub metrics: Option<VisionMetrics>,
}

/// The phase names indexed by `Phase as u8`.
pub const PHASE_NAMES: [&str; 15] = [
    "idle",
    "arming",
    "takeoff",
    "climb",
    "acquire",
    "search",
    "align",
    "slide",
    "hover",
    "descend",
    "lost_hold",
    "land_in_place",
    "touchdown",
    "disarmed",
    "failsafe_descent",
];

/// The hover statistics: the true position error about the setpoint over the hold window,
/// summed per axis so the standard deviation needs no stored samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HoverStats {
    sum: [f64; 3],
    sq: [f64; 3],
    n: usize,
}

impl HoverStats {
    /// Adds one sample: true position and setpoint, NED [m].
    pub fn push(&mut self, truth: &[f64; 3], setpoint: &[f64; 3]) {
        for i in 0..3 {
            let e = truth[i] - setpoint[i];
            self.sum[i] += e;
            self.sq[i] += e * e;
        }
        self.n += 1;
    }

    /// Samples so far.
    pub fn samples(&self) -> usize {
        self.n
    }

    /// Standard deviation per axis [m] (population), once there are two samples.
    pub fn std_m(&self) -> Option<[f64; 3]> {
        (self.n > 1).then(|| {
            let n = self.n as f64;
            std::array::from_fn(|i| {
                let mean = self.sum[i] / n;
                (self.sq[i] / n - mean * mean).max(0.0).sqrt()
            })
        })
    }
}

/// Landed: the mission reached touchdown, and the vehicle rests on the ground after touching
/// down at under 1 m/s.
pub fn landed(final_phase: Phase, truth: &PlantState) -> bool {
    matches!(final_phase, Phase::Touchdown | Phase::Disarmed)
        && truth.contact.on_ground
        && truth
            .contact
            .last_touchdown
            .is_some_and(|td| td.speed < 1.0)
}

/// The start offset of a landing run: uniform over the disc of radius `r_max` (seeded).
pub fn start_offset(seed: u64, r_max: f64) -> [f64; 2] {
    let mut rng = Rng::stream(seed, 0x57A2);
    let r = r_max * rng.uniform().sqrt();
    let a = rng.uniform_range(0.0, std::f64::consts::TAU);
    [r * a.cos(), r * a.sin()]
}

/// Runs a vision scenario.
pub fn run(opts: &VisionOptions) -> Result<VisionTrace, SimError> {
    let cfg = {
        let mut c = opts.config.clone();
        if opts.scenario == VisionScenario::Hover {
            c.mission.land = false;
        }
        c
    };
    let duration = opts
        .duration_s
        .unwrap_or_else(|| opts.scenario.default_duration_s());
    if !(duration.is_finite() && duration > 0.0 && duration <= 3600.0) {
        return Err(SimError::Config(format!(
            "duration must be in (0, 3600] s, got {duration}"
        )));
    }
    let start = opts.start_ne_m.unwrap_or_else(|| match opts.scenario {
        VisionScenario::Hover => [0.0, 0.0],
        VisionScenario::Landing => start_offset(opts.seed, opts.start_offset_max_m),
    });
    let mut world = VisionWorld::new(&cfg, start, duration, opts.seed)?;
    let mut stack = FlightStack::new(&cfg)?;
    stack.arm(0.0);

    let ticks = (duration / cfg.tick_s()).round() as u64;
    let sub = cfg.substeps() as usize;
    let mut tr = VisionTrace::default();
    if opts.record_trace {
        let n = ticks as usize * sub + 1;
        tr.t.reserve(n);
        tr.state.reserve(n);
    }
    let mut transitions = Vec::new();
    let mut phase_start: Option<f64> = None;
    let mut occl_phase_start: Option<f64> = None;
    let mut fault_phase_start: Option<f64> = None;
    let mut hover = HoverStats::default();
    let mut first_fix = false;
    let mut max_sigma = [0.0f64; 3];
    let mut beyond = 0usize;
    let mut checked = 0usize;
    let mut disarmed_at: Option<f64> = None;
    let mut t_end = 0.0;
    let mut first_sample = true;

    for _ in 0..ticks {
        let t = world.t();
        if let Some(o) = opts.occlusion {
            let covered = occl_phase_start.is_some_and(|s| {
                t >= s + o.after_phase_s && t < s + o.after_phase_s + o.duration_s
            });
            world.set_occluded(covered);
        }
        if let Some(f) = opts.accel_fault
            && fault_phase_start.is_some_and(|s| t >= s + f.after_phase_s)
        {
            world.set_accel_fault(f.offset_body_m_s2.into());
        }
        let sensors = world.sense()?;
        let image = sensors.frame_capture_t.map(|_| world.frame_image());
        let out = stack.tick(&sensors, image)?;
        if let Some(trn) = out.mission.transition {
            transitions.push(trn);
            if trn.to == Phase::Hover && phase_start.is_none() {
                phase_start = Some(trn.t);
            }
            if let Some(o) = opts.occlusion
                && trn.to == o.phase
                && occl_phase_start.is_none()
            {
                occl_phase_start = Some(trn.t);
            }
            if let Some(f) = opts.accel_fault
                && trn.to == f.phase
                && fault_phase_start.is_none()
            {
                fault_phase_start = Some(trn.t);
            }
            if trn.to == Phase::Disarmed {
                disarmed_at = Some(trn.t);
            }
        }
        let truth = world.truth().x;
        let est = &out.estimate;
        if est.marker_visible {
            first_fix = true;
        }
        // The covariance check covers the healthy estimator (after a declared fault the
        // estimate is the failsafe's fallback).
        if first_fix && out.mission.phase.airborne() && stack.estimator_fault().is_none() {
            checked += 1;
            let mut out3 = false;
            for i in 0..3 {
                let sigma = est.position_cov[(i, i)].max(1e-12).sqrt();
                let e = (est.state[state::X + i] - truth[state::X + i]).abs() / sigma;
                max_sigma[i] = max_sigma[i].max(e);
                out3 |= e > 3.0;
            }
            beyond += usize::from(out3);
        }
        if opts.scenario == VisionScenario::Hover
            && out.mission.phase == Phase::Hover
            && phase_start.is_some_and(|s| t >= s + opts.hover_settle_s)
        {
            let sp = out.mission.setpoint.position_ned_m;
            hover.push(
                &[truth[state::X], truth[state::Y], truth[state::Z]],
                &sp.into(),
            );
        }

        let std = [
            est.position_cov[(0, 0)].max(0.0).sqrt(),
            est.position_cov[(1, 1)].max(0.0).sqrt(),
            est.position_cov[(2, 2)].max(0.0).sqrt(),
        ];
        let m = out.command.wrench.moments;
        let mut record = |s: &quadd_dynamics::plant::PlantState| {
            // Every physics step: truth as it evolves, the tick's estimate and command held.
            tr.t.push(s.t);
            tr.state.push(s.x.into());
            tr.estimate.push(est.state.into());
            tr.estimate_std.push(std);
            tr.u.push(out.command.wrench.u);
            tr.moments.push([m.x, m.y, m.z]);
            tr.mode.push(out.command.mode.number());
            tr.omega.push(out.rotor_speeds_rad_s);
            tr.marker_visible.push(est.marker_visible);
            tr.phase.push(out.mission.phase as u8);
        };
        let act = Actuation::RotorSpeeds(out.rotor_speeds_rad_s);
        if opts.record_trace {
            if first_sample {
                record(world.truth());
                first_sample = false;
            }
            world.actuate_observed(&act, &mut record)?;
        } else {
            world.actuate(&act)?;
        }
        t_end = world.t();
        if disarmed_at.is_some_and(|d| t_end >= d + 1.0) {
            break;
        }
    }

    let truth = world.truth();
    let touchdown = truth.contact.last_touchdown;
    let final_phase = stack.mission().phase();
    let landed = landed(final_phase, truth);
    let hover_std_m = hover.std_m();
    let stats = stack.stats();
    tr.metrics = Some(VisionMetrics {
        duration_s: t_end,
        start_ne_m: start,
        touchdown,
        touchdown_error_m: touchdown.map(|td| td.position_ned[0].hypot(td.position_ned[1])),
        landed,
        landed_in_place: stack.mission().landed_in_place(),
        hover_std_m,
        hover_samples: hover.samples(),
        final_phase,
        transitions,
        max_position_error_sigma: max_sigma,
        fraction_beyond_3_sigma: if checked > 0 {
            beyond as f64 / checked as f64
        } else {
            0.0
        },
        frames: stats.frames,
        detections: stats.detections,
        estimator_fault: stack.estimator_fault(),
    });
    Ok(tr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_stats_give_the_population_std_about_the_setpoint() {
        let mut h = HoverStats::default();
        h.push(&[1.0, 0.0, -1.5], &[0.0, 0.0, -1.5]);
        assert_eq!(h.std_m(), None, "one sample has no spread");
        // Errors x: +1, −1, +1, −1 (std 1); y: 0, 0, 2, 2 (std 1); z: constant 0.5 (std 0).
        h.push(&[-1.0, 0.0, -1.0], &[0.0, 0.0, -1.5]);
        h.push(&[1.0, 2.0, -1.0], &[0.0, 0.0, -1.5]);
        h.push(&[-1.0, 2.0, -1.0], &[0.0, 0.0, -1.5]);
        let s = h.std_m().unwrap();
        assert_eq!(h.samples(), 4);
        assert!(
            (s[0] - 1.0).abs() < 1e-12 && (s[1] - 1.0).abs() < 1e-12,
            "{s:?}"
        );
        // z: errors 0, 0.5, 0.5, 0.5 → mean 0.375, std √(0.1875 − 0.140625).
        assert!(
            (s[2] - (0.1875f64 - 0.140_625).sqrt()).abs() < 1e-12,
            "{s:?}"
        );
    }

    #[test]
    fn phase_names_are_indexed_by_the_phase_number() {
        assert_eq!(Phase::ALL.len(), PHASE_NAMES.len());
        for (i, p) in Phase::ALL.into_iter().enumerate() {
            assert_eq!(p as usize, i);
            assert_eq!(PHASE_NAMES[i], p.name());
        }
    }
}
