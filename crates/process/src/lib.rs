//! What every quadd command shares as a process: the files of an invocation checked before
//! anything runs ([`paths`]), the stop signals ([`signals`]), the progress line of a long
//! command on a terminal ([`progress`]), and the two ends of a command — an [`Outcome`] or a
//! [`CommandError`] — with their pinned exit codes.

pub mod paths;
pub mod progress;
pub mod signals;

/// How a successful invocation ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Everything went as asked (exit 0).
    Success,
    /// The run finished but failed its mission, or replay found a mismatch (exit 1).
    MissionFailed,
}

/// A command that could not do what it was asked, for a reason every command shares.
#[derive(Debug, thiserror::Error)]
pub enum CommandError {
    /// Bad arguments: an input that cannot be read or is not what the command takes, an output
    /// that may not be written, a stop before the output was complete (exit 2).
    #[error("{0}")]
    Usage(String),
    /// Writing an output failed (exit 1).
    #[error("{what}: {source}")]
    Io {
        /// What was written.
        what: String,
        /// The cause.
        source: std::io::Error,
    },
}

impl CommandError {
    /// The exit code: 2 for bad arguments, 1 for a failed write.
    pub fn exit_code(&self) -> u8 {
        match self {
            CommandError::Usage(_) => 2,
            CommandError::Io { .. } => 1,
        }
    }

    /// The default action of the stop signals could not be given back ([`signals::release`]).
    pub fn restoring_signals(source: std::io::Error) -> Self {
        CommandError::Io {
            what: "restoring the default signal action".into(),
            source,
        }
    }
}
