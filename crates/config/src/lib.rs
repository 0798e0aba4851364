//! The configuration: one TOML file with the sections `vehicle`, `truth`, `camera`, `pad`,
//! `controller`, `loop`, `sim`, `link`, `mission`, `failsafe` and `log`
//! (docs/configuration.md, docs/vehicle.md). Every key has a
//! default and its unit in its name or in its documentation ([`KEYS`], which
//! `quadd --print-config` prints as comments). Unknown keys, wrong types and out-of-range values
//! are errors that name the file, the line and the key ("parse, don't validate": a [`Config`]
//! that exists is valid).
//! Command-line flags override the file (`quadd`'s `cli::Overrides`).
//!
//! The crate also holds what the configuration defines for every front end: the paper's
//! Examples 1–3 ([`scenario`]), the vision scenarios' simulated loop ([`vision`]) and the
//! telemetry a vehicle is asked for ([`downlink`]).

#![cfg_attr(
    test,
    allow(clippy::float_cmp, reason = "tests assert exact values on purpose")
)]

mod derived;
mod error;
mod exact_len;
mod keys;
mod load;
mod sections;
mod validate;

pub mod downlink;
pub mod scenario;
pub mod vision;

#[cfg(test)]
mod tests;

pub use error::*;
pub use keys::*;
pub use sections::*;

pub(crate) use validate::{moved_keys, vehicle_over_defaults};
