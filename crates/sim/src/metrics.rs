//! What a run measured; judged by [`crate::verdict`].
//!
//! [`RunMetricsAccumulator`] books every tick of a [`crate::session::Session`] without storing
//! samples: the hover statistics, the estimator's consistency against the truth, the mission's
//! transitions. Truth-based figures are empty for a world without truth (replay, hardware).

use quadd_controller::mission::{Phase, PhaseTransition};
use quadd_dynamics::State;
use quadd_dynamics::plant::{PlantState, Touchdown};
use quadd_dynamics::state;
use quadd_flight::health::EstimatorFault;
use quadd_flight::stack::{FlightStack, StackOutput};

use crate::scenario::VisionScenario;
use crate::verdict::{self, GroundContact, Judged};

/// What a run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct RunMetrics {
    /// Simulated (or flown) time [s].
    pub duration_s: f64,
    /// Start offset (north, east) from the pad [m] (zero where the world does not know it).
    pub start_ne_m: [f64; 2],
    /// The touchdown (truth): the first after lift-off relative to the pad at the time of
    /// contact once [`RunMetrics::relative_to_pad`] was applied (what every front end reports);
    /// before, the plant's last touchdown over the ground.
    pub touchdown: Option<Touchdown>,
    /// Horizontal touchdown error from the pad's origin [m].
    pub touchdown_error_m: Option<f64>,
    /// Landed ([`verdict::landed`]).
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
    /// on any axis (NaN when no tick was checked).
    pub fraction_beyond_3_sigma: f64,
    /// Camera frames processed.
    pub frames: u64,
    /// Frames with an accepted marker.
    pub detections: u64,
    /// The estimator failsafe: when the estimate was declared invalid [s], and why.
    pub estimator_fault: Option<(f64, EstimatorFault)>,
    /// Heading error at touchdown, the vehicle's true heading minus the pad's at contact,
    /// wrapped to [−π, π] [rad] (set by [`RunMetrics::relative_to_pad`]).
    pub touchdown_yaw_error_rad: Option<f64>,
    /// The vehicle rests on the ground at the end of the run (truth; false without truth).
    pub rests_on_ground: bool,
}

impl RunMetrics {
    /// Expresses the touchdown relative to the pad at the time of contact, from the world's
    /// truth: the first touchdown after lift-off ([`VisionWorld::first_touchdown`]; the
    /// simulated ground is still, so after contact a vehicle that landed on a moving pad no
    /// longer moves with it) with its position in NED axes from the pad's origin, velocity and
    /// speed relative to the pad's, the heading error against the pad's heading, and
    /// [`verdict::landed`] re-judged on the pad-relative speed (the pad carries its deck). For a still
    /// pad at the origin with heading 0 the position and speed are the plant's own.
    ///
    /// [`VisionWorld::first_touchdown`]: crate::world::VisionWorld::first_touchdown
    pub fn relative_to_pad(&mut self, world: &crate::world::VisionWorld) {
        let Some((mut td, psi)) = world.first_touchdown() else {
            return;
        };
        let pad = world.pad_motion();
        let pose = pad.pose_at(td.t);
        let w = pad.velocity_at(td.t);
        td.position_ned[0] -= pose.north_m;
        td.position_ned[1] -= pose.east_m;
        td.velocity_ned[0] -= w[0];
        td.velocity_ned[1] -= w[1];
        td.speed = td.velocity_ned.iter().map(|v| v * v).sum::<f64>().sqrt();
        self.touchdown = Some(td);
        self.touchdown_error_m = Some(td.position_ned[0].hypot(td.position_ned[1]));
        self.touchdown_yaw_error_rad =
            Some(quadd_dynamics::kinematics::wrap_angle(psi - pose.yaw_rad));
        self.landed = verdict::landed(
            self.final_phase,
            Some(GroundContact {
                on_ground: self.rests_on_ground,
                touchdown_speed_m_s: Some(td.speed),
            }),
        );
    }

    /// Whether the run met its mission — the one success rule of every front end (daemon exit
    /// code, Python `success`, Monte Carlo): a landing lands on the marker (a failsafe landing,
    /// in place or on a failed estimator, is safe but not the mission); a hover holds.
    pub fn mission_met(&self, scenario: VisionScenario) -> bool {
        verdict::mission_met(
            scenario,
            &Judged {
                landed: self.landed,
                landed_in_place: self.landed_in_place,
                estimator_failed: self.estimator_fault.is_some(),
                hover_measured: self.hover_std_m.is_some(),
                final_phase: self.final_phase,
            },
        )
    }
}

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

/// Books the ticks of a run.
#[derive(Debug, Clone)]
pub struct RunMetricsAccumulator {
    scenario: VisionScenario,
    hover_settle_s: f64,
    hover_since: Option<f64>,
    hover: HoverStats,
    transitions: Vec<PhaseTransition>,
    first_fix: bool,
    max_sigma: [f64; 3],
    beyond: usize,
    checked: usize,
}

impl RunMetricsAccumulator {
    /// For `scenario`, the hover window opening `hover_settle_s` after the hover starts.
    pub fn new(scenario: VisionScenario, hover_settle_s: f64) -> Self {
        Self {
            scenario,
            hover_settle_s,
            hover_since: None,
            hover: HoverStats::default(),
            transitions: Vec::with_capacity(32),
            first_fix: false,
            max_sigma: [0.0; 3],
            beyond: 0,
            checked: 0,
        }
    }

    /// Books the tick at `t` with the truth at that time (if known) and the stack's output.
    pub fn book(&mut self, t: f64, truth: Option<&State>, out: &StackOutput, stack: &FlightStack) {
        if let Some(trn) = out.mission.transition {
            self.transitions.push(trn);
            if trn.to == Phase::Hover && self.hover_since.is_none() {
                self.hover_since = Some(trn.t);
            }
        }
        let est = &out.estimate;
        if est.marker_visible {
            self.first_fix = true;
        }
        let Some(truth) = truth else {
            return;
        };
        // The covariance check covers the healthy estimator (after a declared fault the
        // estimate is the failsafe's fallback).
        if self.first_fix && out.mission.phase.airborne() && stack.estimator_fault().is_none() {
            self.checked += 1;
            let mut out3 = false;
            for i in 0..3 {
                let sigma = est.position_cov[(i, i)].max(1e-12).sqrt();
                let e = (est.state[state::X + i] - truth[state::X + i]).abs() / sigma;
                self.max_sigma[i] = self.max_sigma[i].max(e);
                out3 |= e > 3.0;
            }
            self.beyond += usize::from(out3);
        }
        if self.scenario == VisionScenario::Hover
            && out.mission.phase == Phase::Hover
            && self
                .hover_since
                .is_some_and(|s| t >= s + self.hover_settle_s)
        {
            let sp = out.mission.setpoint.position_ned_m;
            self.hover.push(
                &[truth[state::X], truth[state::Y], truth[state::Z]],
                &sp.into(),
            );
        }
    }

    /// The metrics at the end of a run that lasted until `t_end` [s].
    pub fn finish(
        &self,
        t_end: f64,
        truth: Option<&PlantState>,
        stack: &FlightStack,
    ) -> RunMetrics {
        let touchdown = truth.and_then(|s| s.contact.last_touchdown);
        let final_phase = stack.mission().phase();
        let stats = stack.stats();
        RunMetrics {
            duration_s: t_end,
            start_ne_m: [0.0; 2],
            touchdown,
            touchdown_error_m: touchdown.map(|td| td.position_ned[0].hypot(td.position_ned[1])),
            landed: verdict::landed(
                final_phase,
                truth.map(|s| GroundContact::of_plant(&s.contact)),
            ),
            landed_in_place: stack.mission().landed_in_place(),
            hover_std_m: self.hover.std_m(),
            hover_samples: self.hover.samples(),
            final_phase,
            transitions: self.transitions.clone(),
            max_position_error_sigma: self.max_sigma,
            fraction_beyond_3_sigma: if self.checked > 0 {
                self.beyond as f64 / self.checked as f64
            } else {
                f64::NAN
            },
            frames: stats.frames,
            detections: stats.detections,
            estimator_fault: stack.estimator_fault(),
            touchdown_yaw_error_rad: None,
            rests_on_ground: truth.is_some_and(|s| s.contact.on_ground),
        }
    }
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
}
