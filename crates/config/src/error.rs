//! What a configuration that failed to load says: file, line, column, key, message.

/// A configuration that failed to load. Displays as `file:line:column: key: message`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}{}: `{}`: {}", location(*.line, *.column), clip(key), clip(message))]
pub struct ConfigError {
    /// The file (or `<defaults>` / `<command line>`).
    pub file: String,
    /// 1-based line of the offending key or value, when known.
    pub line: Option<usize>,
    /// 1-based column, when known.
    pub column: Option<usize>,
    /// Dotted key, e.g. `loop.rate_hz`.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

/// The longest simulated run [s] (`sim.duration_s`, `--duration`): quadd-sim's one cap.
pub use quadd_sim::MAX_DURATION_S;

/// The largest configuration file [`Config::load`] reads [bytes]: 1 MiB, a hundred times the
/// documented default configuration.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The longest key or message text a [`ConfigError`] shows [chars]; longer ones (a 50 MB string
/// value echoed by the TOML parser) are cut, saying how long they were.
pub(crate) const MAX_SHOWN_CHARS: usize = 200;

/// `text` cut to [`MAX_SHOWN_CHARS`] characters, with its full length when cut.
pub(crate) fn clip(text: &str) -> std::borrow::Cow<'_, str> {
    match text.char_indices().nth(MAX_SHOWN_CHARS) {
        None => text.into(),
        Some((end, _)) => format!("{}… ({} bytes in all)", &text[..end], text.len()).into(),
    }
}

/// What a non-regular file is, for the refusal message.
pub(crate) fn file_kind(meta: &std::fs::Metadata) -> &'static str {
    use std::os::unix::fs::FileTypeExt as _;
    let t = meta.file_type();
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

pub(crate) fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

/// A range check that failed: dotted key and why.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Invalid {
    pub(crate) key: String,
    pub(crate) message: String,
}

pub(crate) fn invalid(key: &str, message: impl Into<String>) -> Invalid {
    Invalid {
        key: key.into(),
        message: message.into(),
    }
}
