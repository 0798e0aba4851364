//! quadd's messages and logs, defined once for every writer and reader:
//!
//! * [`topics`] — every message payload (`#[repr(C)]`, zero-copy on iceoryx2 with the
//!   `iceoryx2` feature) and topic name, each with its frame and units;
//! * [`recorder`] — the MCAP recorder thread (JSON + JSON Schema, zstd chunks, crash-safe) and
//!   the outcome record that closes a log;
//! * [`integrity`] — the check every log reader runs first: cut short (readable prefix) or
//!   corrupted (an error).
//!
//! The daemon writes logs with it; `quadd report`, `quadd replay` and `quadrs.read_log` read
//! them with it (quadrs without the `iceoryx2` feature).

#![cfg_attr(
    test,
    allow(clippy::float_cmp, reason = "tests assert exact values on purpose")
)]

pub mod integrity;
pub mod recorder;
pub mod topics;
