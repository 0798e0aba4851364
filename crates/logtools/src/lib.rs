//! quadd's log tools, each a command of `quadd` and a library function the tests and quadrs
//! call:
//!
//! * [`report`] — `quadd report`: the flight review of a log as one self-contained HTML page;
//! * [`convert`] — `quadd convert`: a MAVLink `.tlog` to MCAP, one JSON topic per message;
//! * [`replay`] — `quadd replay`: re-running a log's inputs through the controller and checking
//!   its commands bit for bit.
//!
//! Every reader checks the log first ([`quadd_log::integrity`]): a log cut short is read up to
//! its last whole record, a corrupted one is an error.

#![cfg_attr(
    test,
    allow(clippy::float_cmp, reason = "tests assert exact values on purpose")
)]

pub mod convert;
pub mod replay;
pub mod report;
