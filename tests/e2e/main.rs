//! End-to-end tests of `quadd` across processes: CLI runs, MCAP content and rates,
//! determinism, replay, signals, iceoryx2 subscribers and configuration errors.
//!
//! Every test runs the real binary (`CARGO_BIN_EXE_quadd`) in its own temporary directory with
//! its own iceoryx2 instance name, so tests run in parallel without sharing services or files.

#![allow(
    clippy::float_cmp,
    reason = "determinism tests compare exact values on purpose"
)]
#![allow(
    clippy::unwrap_used,
    reason = "test helpers: a panic is the failure report (clippy only exempts #[test] bodies)"
)]

mod calibrate;
mod camera;
mod completions;
mod config;
mod convert;
mod determinism;
mod docs;
mod emulate;
mod gcs;
mod hardware;
mod images;
mod landing_target;
mod pad;
mod profiles;
mod python;
mod replay;
mod report;
mod run;
mod signals;
mod status;
mod subscribe;
mod support;
mod tlog;
