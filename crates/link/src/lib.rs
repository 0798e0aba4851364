//! `quadd-link`: the MAVLink 2 link between `quadd` and the vehicle over a serial device
//! (Bluetooth RFCOMM, USB, or a pty), and a vehicle emulator that speaks the same protocol.
//!
//! * [`link`] — the [`Link`] handle: an I/O thread owning the device (reopened with backoff
//!   when it vanishes), bounded queues with drop counters both ways, 1 Hz HEARTBEAT as an
//!   onboard controller, TIMESYNC, ACK-tracked COMMAND_LONG, [`LinkHealth`] and [`LinkState`].
//! * [`codec`] — the streaming frame [`Decoder`] (counts CRC, parse, signature and garbage
//!   errors; never panics on bad bytes) and the [`Encoder`].
//! * [`telemetry`] — typed, timestamped samples in SI units; the MAVLink scalings are tabled
//!   in its docs.
//! * [`command`] — setpoints of the three [`CommandProfile`]s (torque, attitude, landing
//!   target), the configured [`Normalization`] of (u [N], M [N·m]), and [`VehicleCommand`]s.
//! * [`autopilot`] — which [`Autopilot`] (PX4, ArduPilot, generic) and its flight modes:
//!   HEARTBEAT `custom_mode` encoding, DO_SET_MODE commands, mode names.
//! * [`ack`], [`health`] — pure state machines over injected time (ACK retries/timeouts; link
//!   state, TIMESYNC offset), unit-tested with fake time.
//! * [`budget`] — bytes per second a configuration needs against the baud rate (8N1: 10 bits
//!   per byte).
//! * [`signing`] — MAVLink 2 signing with a key file that must not be world-accessible.
//! * [`emulator`] — the vehicle side: the `quadd-dynamics` plant at 1 kHz behind the same
//!   protocol, with sensor noise, as a generic vehicle (command timeout) or an emulated PX4 or
//!   ArduCopter ([`emulator::flight`]: modes, position control, failsafes, parameters).
//! * [`serial`] — the thin device layer (open raw 8N1, non-blocking read/write/poll).
//! * [`tlog`] — a `.tlog` tee of the raw stream, both directions, which [`Link::open_with`]'s
//!   I/O thread writes ([`Taps`]).
//!
//! Conventions (docs/README.md): SI units, NED inertial frame, FRD body frame, ZYX Euler angles
//! ξ = [φ, θ, ψ] (paper eq. 6), thrust u along −z_b, moments M = [Mα, Mβ, Mγ].
//!
//! Architecture invariant: only [`link`], [`emulator`] and [`serial`] touch devices or clocks;
//! everything else is pure and takes time as an argument.

pub mod ack;
pub mod autopilot;
pub mod budget;
pub mod codec;
pub mod command;
pub mod emulator;
pub mod health;
pub mod link;
pub mod serial;
pub mod signing;
pub mod telemetry;
pub mod tlog;

/// The MAVLink dialect spoken on the link: ArduPilot's, a superset of `common`.
pub use mavlink::dialects::ardupilotmega as dialect;
/// A message of [`dialect`].
pub type MavMessage = dialect::MavMessage;

pub use ack::{AckConfig, CommandId, CommandOutcome};
pub use autopilot::{Autopilot, FlightMode, in_mode, mode_name, set_mode_command};
pub use budget::{BudgetVerdict, LinkBudget};
pub use codec::{DecodeStats, Decoder, Encoder, Frame};
pub use command::{
    CommandProfile, LandingTargetFrame, Normalization, Setpoint, ThrustField, VehicleCommand,
};
pub use emulator::{Emulator, EmulatorConfig, EmulatorError, EmulatorStatus, TouchdownRecord};
pub use health::{HealthConfig, LinkState};
pub use link::{
    FrameForward, Link, LinkConfig, LinkError, LinkHealth, SendError, Taps, TapsReport,
};
pub use signing::{SigningError, SigningKey, SigningSettings};
pub use telemetry::Telemetry;
