//! COMMAND_LONG acknowledgement tracking: a pure state machine over injected time. Each
//! submitted command is sent, retransmitted (with an increasing `confirmation` field) when no
//! COMMAND_ACK arrives within the timeout, and reported as accepted, rejected or timed out.
//!
//! MAVLink matches an ACK to its command by MAV_CMD only, so at most one command per MAV_CMD is
//! outstanding: submitting a second one supersedes the first.

use serde::{Deserialize, Serialize};

use crate::command::VehicleCommand;
use crate::dialect::{COMMAND_ACK_DATA, COMMAND_LONG_DATA, MavResult};

/// Retry policy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AckConfig {
    /// Time to wait for an ACK after each transmission [s]. Default 0.3 s.
    pub timeout_s: f64,
    /// Retransmissions after the first transmission before giving up. Default 3.
    pub retries: u8,
}

impl Default for AckConfig {
    fn default() -> Self {
        Self {
            timeout_s: 0.3,
            retries: 3,
        }
    }
}

/// Identifies one submitted command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct CommandId(pub u64);

/// How a command ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum CommandOutcome {
    /// The vehicle answered MAV_RESULT_ACCEPTED.
    Accepted {
        /// The command.
        id: CommandId,
        /// What it was.
        command: VehicleCommand,
        /// Transmissions made (1 = no retry).
        attempts: u8,
        /// Time from the last transmission to the ACK [s].
        rtt_s: f64,
    },
    /// The vehicle answered with another result.
    Rejected {
        /// The command.
        id: CommandId,
        /// What it was.
        command: VehicleCommand,
        /// The MAV_RESULT value (1 temporarily rejected, 2 denied, 3 unsupported, 4 failed, ...).
        result: u8,
    },
    /// No ACK after all retries.
    TimedOut {
        /// The command.
        id: CommandId,
        /// What it was.
        command: VehicleCommand,
        /// Transmissions made.
        attempts: u8,
    },
    /// A newer command with the same MAV_CMD replaced it before it was acknowledged.
    Superseded {
        /// The command.
        id: CommandId,
        /// What it was.
        command: VehicleCommand,
    },
}

impl CommandOutcome {
    /// The command this outcome belongs to.
    pub fn id(&self) -> CommandId {
        match self {
            Self::Accepted { id, .. }
            | Self::Rejected { id, .. }
            | Self::TimedOut { id, .. }
            | Self::Superseded { id, .. } => *id,
        }
    }
}

#[derive(Debug, Clone)]
struct Pending {
    id: CommandId,
    command: VehicleCommand,
    attempts: u8,
    last_sent_s: f64,
}

/// The tracker. `submit` and `poll` return the COMMAND_LONG frames to transmit now.
#[derive(Debug, Clone)]
pub struct AckTracker {
    config: AckConfig,
    target_system: u8,
    target_component: u8,
    pending: Vec<Pending>,
}

impl AckTracker {
    /// A tracker for commands to (`target_system`, `target_component`).
    pub fn new(config: AckConfig, target_system: u8, target_component: u8) -> Self {
        Self {
            config,
            target_system,
            target_component,
            pending: Vec::new(),
        }
    }

    /// Commands awaiting an ACK.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Starts tracking `command` at time `now_s` [s]; returns the first transmission and the
    /// outcome of a superseded command, if any.
    pub fn submit(
        &mut self,
        id: CommandId,
        command: VehicleCommand,
        now_s: f64,
    ) -> (COMMAND_LONG_DATA, Option<CommandOutcome>) {
        let superseded = self
            .pending
            .iter()
            .position(|p| p.command.mav_cmd() == command.mav_cmd())
            .map(|i| {
                let old = self.pending.swap_remove(i);
                CommandOutcome::Superseded {
                    id: old.id,
                    command: old.command,
                }
            });
        self.pending.push(Pending {
            id,
            command,
            attempts: 1,
            last_sent_s: now_s,
        });
        (
            command.to_command_long(self.target_system, self.target_component, 0),
            superseded,
        )
    }

    /// Advances time to `now_s`: pushes retransmissions into `send` and final timeouts into
    /// `outcomes`.
    pub fn poll(
        &mut self,
        now_s: f64,
        send: &mut Vec<COMMAND_LONG_DATA>,
        outcomes: &mut Vec<CommandOutcome>,
    ) {
        let (ts, tc) = (self.target_system, self.target_component);
        let cfg = self.config;
        self.pending.retain_mut(|p| {
            if now_s - p.last_sent_s < cfg.timeout_s {
                return true;
            }
            if p.attempts > cfg.retries {
                outcomes.push(CommandOutcome::TimedOut {
                    id: p.id,
                    command: p.command,
                    attempts: p.attempts,
                });
                return false;
            }
            send.push(p.command.to_command_long(ts, tc, p.attempts));
            p.attempts += 1;
            p.last_sent_s = now_s;
            true
        });
    }

    /// Earliest time a `poll` has something to do [s], if any command is pending.
    pub fn next_deadline_s(&self) -> Option<f64> {
        self.pending
            .iter()
            .map(|p| p.last_sent_s + self.config.timeout_s)
            .reduce(f64::min)
    }

    /// Handles a COMMAND_ACK received at `now_s` (already filtered to the vehicle's system id).
    /// MAV_RESULT_IN_PROGRESS restarts the wait; other results end the command.
    pub fn on_ack(&mut self, ack: &COMMAND_ACK_DATA, now_s: f64) -> Option<CommandOutcome> {
        let i = self
            .pending
            .iter()
            .position(|p| p.command.mav_cmd() == ack.command)?;
        if ack.result == MavResult::MAV_RESULT_IN_PROGRESS {
            self.pending[i].last_sent_s = now_s;
            return None;
        }
        let p = self.pending.swap_remove(i);
        Some(if ack.result == MavResult::MAV_RESULT_ACCEPTED {
            CommandOutcome::Accepted {
                id: p.id,
                command: p.command,
                attempts: p.attempts,
                rtt_s: now_s - p.last_sent_s,
            }
        } else {
            CommandOutcome::Rejected {
                id: p.id,
                command: p.command,
                result: ack.result as u8,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dialect::MavCmd;

    fn ack(command: MavCmd, result: MavResult) -> COMMAND_ACK_DATA {
        COMMAND_ACK_DATA {
            command,
            result,
            ..Default::default()
        }
    }

    #[test]
    fn retries_with_confirmation_then_times_out() {
        let mut t = AckTracker::new(
            AckConfig {
                timeout_s: 0.3,
                retries: 2,
            },
            1,
            1,
        );
        let (first, sup) = t.submit(CommandId(7), VehicleCommand::Arm, 10.0);
        assert!(sup.is_none());
        assert_eq!(first.confirmation, 0);
        let (mut send, mut out) = (Vec::new(), Vec::new());
        t.poll(10.29, &mut send, &mut out);
        assert!(send.is_empty() && out.is_empty());
        t.poll(10.301, &mut send, &mut out);
        assert_eq!(send.iter().map(|c| c.confirmation).collect::<Vec<_>>(), [1]);
        t.poll(10.602, &mut send, &mut out);
        assert_eq!(
            send.iter().map(|c| c.confirmation).collect::<Vec<_>>(),
            [1, 2]
        );
        assert!(out.is_empty());
        t.poll(10.903, &mut send, &mut out);
        assert_eq!(send.len(), 2);
        assert_eq!(
            out,
            [CommandOutcome::TimedOut {
                id: CommandId(7),
                command: VehicleCommand::Arm,
                attempts: 3
            }]
        );
        assert_eq!(t.pending(), 0);
    }

    #[test]
    fn ack_matches_by_command_and_reports_rtt() {
        let mut t = AckTracker::new(AckConfig::default(), 1, 1);
        t.submit(CommandId(1), VehicleCommand::Arm, 0.0);
        let mode = VehicleCommand::SetMode {
            custom_mode: 4,
            custom_sub_mode: 0,
        };
        t.submit(CommandId(2), mode, 0.0);
        assert!(
            t.on_ack(
                &ack(MavCmd::MAV_CMD_NAV_LAND, MavResult::MAV_RESULT_ACCEPTED),
                0.1
            )
            .is_none()
        );
        assert!(
            t.on_ack(
                &ack(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    MavResult::MAV_RESULT_IN_PROGRESS
                ),
                0.1
            )
            .is_none()
        );
        let o = t
            .on_ack(
                &ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_DENIED),
                0.2,
            )
            .unwrap();
        assert_eq!(
            o,
            CommandOutcome::Rejected {
                id: CommandId(2),
                command: mode,
                result: 2
            }
        );
        match t.on_ack(
            &ack(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_ACCEPTED,
            ),
            0.05,
        ) {
            Some(CommandOutcome::Accepted {
                id,
                attempts,
                rtt_s,
                ..
            }) => {
                assert_eq!((id, attempts), (CommandId(1), 1));
                assert!((rtt_s - 0.05).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn same_mav_cmd_supersedes() {
        let mut t = AckTracker::new(AckConfig::default(), 1, 1);
        t.submit(CommandId(1), VehicleCommand::Arm, 0.0);
        let (_, sup) = t.submit(CommandId(2), VehicleCommand::Disarm, 0.1);
        assert_eq!(
            sup,
            Some(CommandOutcome::Superseded {
                id: CommandId(1),
                command: VehicleCommand::Arm
            })
        );
        assert_eq!(t.pending(), 1);
        assert!((t.next_deadline_s().unwrap() - 0.4).abs() < 1e-12);
    }
}
