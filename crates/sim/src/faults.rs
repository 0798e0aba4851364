//! The fault schedule: what goes wrong in a simulated run, and when.
//!
//! Faults are triggered the way a test pilot triggers them, by the mission's progress: "cover
//! the marker 2 s into the descent", "break the accelerometer 1 s into the hover". Each fault
//! names the mission phase whose *first* start arms it and a delay after that. The one schedule
//! is built from the daemon's TOML (`sim.occlusion_*`, `sim.accel_fault_*`) and from Python's
//! overrides with the same meaning, and the one stepper ([`crate::session::Session`]) applies
//! it before every tick, so a fault hits the same tick whoever runs the scenario.

use quadd_controller::mission::{Phase, PhaseTransition};

/// A marker occlusion: the marker is covered for `duration_s`, starting `after_phase_s` after
/// the mission first enters `phase`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Occlusion {
    /// The phase whose start triggers the occlusion.
    pub phase: Phase,
    /// Delay after that phase starts [s].
    pub after_phase_s: f64,
    /// How long the marker stays covered [s].
    pub duration_s: f64,
}

/// An injected accelerometer failure: from `after_phase_s` after the mission first enters
/// `phase`, every accelerometer reading is off by `offset_body_m_s2` (body FRD) for the rest
/// of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelFault {
    /// The phase whose start triggers the fault.
    pub phase: Phase,
    /// Delay after that phase starts [s].
    pub after_phase_s: f64,
    /// Offset added to the specific force, body FRD [m/s²].
    pub offset_body_m_s2: [f64; 3],
}

/// The faults of one run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FaultSchedule {
    /// Marker occlusion, if any.
    pub occlusion: Option<Occlusion>,
    /// Accelerometer failure, if any (exercises the estimator failsafe).
    pub accel_fault: Option<AccelFault>,
}

/// What the world must do this tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActiveFaults {
    /// The marker is covered (frames show bare ground).
    pub occluded: bool,
    /// Offset on the accelerometer, body FRD [m/s²] (zero: healthy).
    pub accel_offset_body_m_s2: [f64; 3],
}

/// A schedule being applied: the start times of the trigger phases seen so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultTimeline {
    schedule: FaultSchedule,
    occlusion_armed_at: Option<f64>,
    accel_armed_at: Option<f64>,
}

impl FaultTimeline {
    /// Starts applying `schedule`.
    pub fn new(schedule: FaultSchedule) -> Self {
        Self {
            schedule,
            occlusion_armed_at: None,
            accel_armed_at: None,
        }
    }

    /// The schedule.
    pub fn schedule(&self) -> &FaultSchedule {
        &self.schedule
    }

    /// Books a mission transition (arms the faults triggered by its phase, once).
    pub fn on_transition(&mut self, tr: &PhaseTransition) {
        if let Some(o) = self.schedule.occlusion
            && tr.to == o.phase
            && self.occlusion_armed_at.is_none()
        {
            self.occlusion_armed_at = Some(tr.t);
        }
        if let Some(f) = self.schedule.accel_fault
            && tr.to == f.phase
            && self.accel_armed_at.is_none()
        {
            self.accel_armed_at = Some(tr.t);
        }
    }

    /// The faults in force at time `t` [s].
    pub fn active(&self, t: f64) -> ActiveFaults {
        let occluded = self.schedule.occlusion.is_some_and(|o| {
            self.occlusion_armed_at
                .is_some_and(|s| t >= s + o.after_phase_s && t < s + o.after_phase_s + o.duration_s)
        });
        let accel_offset_body_m_s2 = self
            .schedule
            .accel_fault
            .filter(|f| {
                self.accel_armed_at
                    .is_some_and(|s| t >= s + f.after_phase_s)
            })
            .map_or([0.0; 3], |f| f.offset_body_m_s2);
        ActiveFaults {
            occluded,
            accel_offset_body_m_s2,
        }
    }
}

#[cfg(test)]
#[allow(
    clippy::float_cmp,
    reason = "the offsets are copied, so exact equality is the check"
)]
mod tests {
    use super::*;

    fn entered(phase: Phase, t: f64) -> PhaseTransition {
        PhaseTransition {
            t,
            from: Phase::Slide,
            to: phase,
        }
    }

    #[test]
    fn faults_start_after_the_first_entry_of_their_phase_and_occlusions_end() {
        // GIVEN an occlusion 2 s into the descent for 1 s and an accelerometer fault 1 s into
        // the hover,
        let mut tl = FaultTimeline::new(FaultSchedule {
            occlusion: Some(Occlusion {
                phase: Phase::Descend,
                after_phase_s: 2.0,
                duration_s: 1.0,
            }),
            accel_fault: Some(AccelFault {
                phase: Phase::Hover,
                after_phase_s: 1.0,
                offset_body_m_s2: [0.0, 0.0, 3.0],
            }),
        });
        // THEN nothing is active before the phases start,
        assert_eq!(tl.active(100.0), ActiveFaults::default());
        // WHEN the hover starts at 10 s and the descent at 20 s (and the hover again at 21 s),
        tl.on_transition(&entered(Phase::Hover, 10.0));
        tl.on_transition(&entered(Phase::Descend, 20.0));
        tl.on_transition(&entered(Phase::Hover, 21.0));
        // THEN the accelerometer fault holds from 11 s on (the first hover counts), and the
        // marker is covered over [22, 23) s only.
        assert_eq!(tl.active(10.999).accel_offset_body_m_s2, [0.0; 3]);
        assert_eq!(tl.active(11.0).accel_offset_body_m_s2, [0.0, 0.0, 3.0]);
        assert!(!tl.active(21.999).occluded);
        assert!(tl.active(22.0).occluded);
        assert!(tl.active(22.999).occluded);
        assert!(!tl.active(23.0).occluded);
        assert_eq!(tl.active(60.0).accel_offset_body_m_s2, [0.0, 0.0, 3.0]);
    }
}
