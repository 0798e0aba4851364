//! The one verdict of a run — "landed" and "mission met" — that every judge calls: the
//! simulation's metrics (and so `quadd --sim`'s exit code, Python's `success` and Monte Carlo's
//! rows), the emulator's summary, and `quadd --hardware` for what it can see.

use quadd_controller::mission::Phase;
use quadd_dynamics::plant::Contact;

use crate::scenario::VisionScenario;

/// The fastest touchdown that counts as a landing, relative to the pad [m/s] (a harder contact
/// is a crash, whatever the mission says).
pub const MAX_LANDING_SPEED_M_S: f64 = 1.0;

/// What the ground side knows about the vehicle at the end of a run: the truth of a simulated
/// world, or the emulator's plant. A vehicle world has none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundContact {
    /// The vehicle rests on the ground.
    pub on_ground: bool,
    /// Speed of the touchdown it rests after, relative to the pad [m/s]; `None`: it never
    /// touched down.
    pub touchdown_speed_m_s: Option<f64>,
}

impl GroundContact {
    /// The plant's contact over a still ground: its last touchdown's speed as it is.
    pub fn of_plant(contact: &Contact) -> Self {
        Self {
            on_ground: contact.on_ground,
            touchdown_speed_m_s: contact.last_touchdown.map(|td| td.speed),
        }
    }

    /// Resting on the ground after a touchdown slower than [`MAX_LANDING_SPEED_M_S`].
    pub fn rests_after_a_soft_touchdown(&self) -> bool {
        self.on_ground
            && self
                .touchdown_speed_m_s
                .is_some_and(|v| v < MAX_LANDING_SPEED_M_S)
    }
}

/// The mission reached its touchdown (its last phase is `Touchdown` or `Disarmed`).
pub fn mission_touched_down(final_phase: Phase) -> bool {
    matches!(final_phase, Phase::Touchdown | Phase::Disarmed)
}

/// Landed: the mission reached touchdown and, where the ground contact is known, the vehicle
/// rests on the ground after a soft touchdown ([`GroundContact::rests_after_a_soft_touchdown`]).
pub fn landed(final_phase: Phase, contact: Option<GroundContact>) -> bool {
    mission_touched_down(final_phase) && contact.is_none_or(|c| c.rests_after_a_soft_touchdown())
}

/// What the success rule looks at.
#[derive(Debug, Clone, Copy, PartialEq)]
#[expect(
    clippy::struct_excessive_bools,
    reason = "the success rule's inputs are independent yes/no facts of a run"
)]
pub struct Judged {
    /// [`landed`].
    pub landed: bool,
    /// The mission landed in place (the marker not found or lost too long).
    pub landed_in_place: bool,
    /// The estimator was declared invalid.
    pub estimator_failed: bool,
    /// The hover statistics window filled.
    pub hover_measured: bool,
    /// The mission's last phase.
    pub final_phase: Phase,
}

/// Mission met — the one success rule: a landing lands on the marker (a failsafe landing, in
/// place or on a failed estimator, is safe but not the mission); a hover holds to the end.
pub fn mission_met(scenario: VisionScenario, j: &Judged) -> bool {
    match scenario {
        VisionScenario::Landing => j.landed && !j.landed_in_place && !j.estimator_failed,
        VisionScenario::Hover => j.hover_measured && j.final_phase == Phase::Hover,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_dynamics::plant::Touchdown;

    fn contact(on_ground: bool, speed: Option<f64>) -> GroundContact {
        GroundContact {
            on_ground,
            touchdown_speed_m_s: speed,
        }
    }

    #[test]
    fn landed_needs_the_mission_touchdown_and_a_soft_contact() {
        let soft = Some(contact(true, Some(0.3)));
        assert!(landed(Phase::Disarmed, soft));
        assert!(landed(Phase::Touchdown, soft));
        // The mission did not get there.
        assert!(!landed(Phase::Descend, soft));
        assert!(!landed(Phase::Hover, soft));
        // Too hard (the boundary itself is a crash), airborne again, never touched.
        assert!(!landed(Phase::Disarmed, Some(contact(true, Some(1.0)))));
        assert!(landed(Phase::Disarmed, Some(contact(true, Some(0.999)))));
        assert!(!landed(Phase::Disarmed, Some(contact(false, Some(0.3)))));
        assert!(!landed(Phase::Disarmed, Some(contact(true, None))));
        // No ground truth (a vehicle): the mission's word.
        assert!(landed(Phase::Disarmed, None));
    }

    #[test]
    fn the_plant_contact_is_judged_on_its_last_touchdown() {
        let mut c = Contact {
            on_ground: true,
            last_touchdown: Some(Touchdown {
                t: 3.0,
                position_ned: [0.0; 3],
                velocity_ned: [0.0, 0.0, 1.5],
                speed: 1.5,
            }),
            touchdowns: 1,
        };
        assert!(!GroundContact::of_plant(&c).rests_after_a_soft_touchdown());
        c.last_touchdown = c.last_touchdown.map(|td| Touchdown { speed: 0.4, ..td });
        assert!(GroundContact::of_plant(&c).rests_after_a_soft_touchdown());
    }

    #[test]
    fn a_failsafe_landing_is_safe_but_not_the_mission() {
        let good = Judged {
            landed: true,
            landed_in_place: false,
            estimator_failed: false,
            hover_measured: false,
            final_phase: Phase::Disarmed,
        };
        assert!(mission_met(VisionScenario::Landing, &good));
        for bad in [
            Judged {
                landed_in_place: true,
                ..good
            },
            Judged {
                estimator_failed: true,
                ..good
            },
            Judged {
                landed: false,
                ..good
            },
        ] {
            assert!(!mission_met(VisionScenario::Landing, &bad));
        }
        let hover = Judged {
            landed: false,
            hover_measured: true,
            final_phase: Phase::Hover,
            ..good
        };
        assert!(mission_met(VisionScenario::Hover, &hover));
        assert!(!mission_met(
            VisionScenario::Hover,
            &Judged {
                final_phase: Phase::Descend,
                ..hover
            }
        ));
    }
}
