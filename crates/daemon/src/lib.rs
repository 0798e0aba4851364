//! `quadd`, the quadrotor control daemon of Zohar, Ailon & Guterman's two-mode controller
//! (`docs/paper.md`), as a library with a thin binary (`src/main.rs`): the runs and the command
//! line. The configuration is `quadd_config`, the topics and the recorder `quadd_log`, `report`,
//! `convert` and `replay` `quadd_logtools`, paths, signals and exit codes `quadd_process`.
//!
//! * [`cli`] — the pinned command line (clap definitions only).
//! * [`executor`] — the tick's fixed stage order, the loop statistics and outcome of a run,
//!   and the paper examples' run (quadd-sim's paper world on the one stepper).
//! * [`observer`] — the daemon's observer of the one stepper: clock, signals, iceoryx2, MCAP,
//!   status line, `--gcs` and failsafes, for the flight stack and the paper controller alike.
//! * [`clock`] — lockstep and absolute-deadline real-time clocks; SCHED_FIFO, `mlockall`,
//!   CPU affinity.
//! * [`ipc`] — iceoryx2 services `quadd/<instance>/<topic>`, stale-node cleanup.
//! * [`vision_run`] — the `hover` and `landing` scenarios (quadd-sim's world and flight stack).
//! * [`hardware`] — `quadd --hardware`: the flight stack on a vehicle world (link telemetry
//!   and camera in, MAVLink commands out) driven by the one stepper.
//! * [`emulate`] — `quadd emulate --pty`: the emulated landing vehicle behind a pty, its
//!   synthetic camera served as MJPEG over HTTP, and the true touchdown in `--summary`.
//! * [`camera`] — `--hardware --camera`: OpenCV capture and marker detection on their own
//!   thread, handed to the tick through a non-blocking newest-wins mailbox.
//! * [`docs`] — shell completions, the man page and the generated pages of `docs/`.
//! * [`status`] — the live status line of a real-time run on a terminal.
//! * [`run`] — what each command line does, and the run summary.
//! * [`gcs`] — `--gcs udp:HOST:PORT`: MAVLink to a ground station, non-blocking (`--sim --realtime`, `--hardware`).
//!
//! Architecture invariant: the tick (one [`quadd_sim::session::Session::tick`] with the
//! [`observer::DaemonObserver`] around it) does
//! not allocate (except iceoryx2 0.10's own 48-byte `Rc` per loaned sample, see [`executor`]),
//! does no blocking I/O and returns failures as values; all I/O (shared memory, files, the wall
//! clock) lives in this crate, never in `dynamics` or `controller`.

#![cfg_attr(
    test,
    allow(clippy::float_cmp, reason = "tests assert exact values on purpose")
)]

pub mod autopilot;
pub mod camera;
pub mod capture;
pub mod check;
pub mod cli;
pub mod clock;
pub mod docs;
pub mod emulate;
pub mod executor;
pub mod gcs;
pub mod hardware;
pub mod ipc;
pub mod observer;
pub mod run;
pub mod stats;
pub mod status;
pub mod summary;
pub mod vision_run;

pub use run::{DaemonError, Outcome, run};
