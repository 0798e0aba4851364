//! Reading the TOML: size and file-kind checks, parsing, and locating a key's line for errors.

use std::path::Path;

use crate::{Config, ConfigError, MAX_CONFIG_BYTES, file_kind, moved_keys, vehicle_over_defaults};

impl Config {
    /// Parses and validates TOML `text`; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let parsed = text.parse::<toml::Table>().ok();
        if let Some(table) = &parsed {
            moved_keys(table).map_err(|inv| {
                let (section, key) = inv.key.split_once('.').unwrap_or(("", inv.key.as_str()));
                // An empty `[vision]` points at its header.
                let (line, column) = locate(text, section, key)
                    .or_else(|| {
                        locate_section(text, if section.is_empty() { key } else { section })
                    })
                    .unzip();
                ConfigError {
                    file: file.into(),
                    line,
                    column,
                    key: inv.key.clone(),
                    message: inv.message,
                }
            })?;
        }
        let mut config: Config = toml::from_str(text).map_err(|e| toml_error(text, file, &e))?;
        // `Params` fills a `[vehicle]` section's missing keys from Table 1's paper vehicle; the
        // keys the file leaves out are the default vehicle's (the flight profile's), as they
        // are when the section is absent.
        if let Some(toml::Value::Table(given)) = parsed.as_ref().and_then(|t| t.get("vehicle")) {
            config.vehicle = vehicle_over_defaults(given).map_err(|message| ConfigError {
                file: file.into(),
                line: locate_section(text, "vehicle").map(|l| l.0),
                column: None,
                key: "vehicle".into(),
                message,
            })?;
        }
        config
            .validate()
            .and_then(|()| config.camera.read_calibration())
            .map_err(|inv| {
                let (section, key) = inv.key.split_once('.').unwrap_or(("", inv.key.as_str()));
                let key = key.split('[').next().unwrap_or(key);
                // A key the file does not write (a check of several keys) points at its section.
                let (line, column) = locate(text, section, key)
                    .or_else(|| locate_section(text, section))
                    .unzip();
                ConfigError {
                    file: file.into(),
                    line,
                    column,
                    key: inv.key.clone(),
                    message: inv.message,
                }
            })?;
        Ok(config)
    }

    /// Reads, parses and validates the file at `path`.
    ///
    /// Only a regular file of at most [`MAX_CONFIG_BYTES`] is read: a FIFO, a device
    /// (`/dev/zero`), a directory or a larger file is refused before anything is read into
    /// memory, with a message naming the file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        use std::io::Read as _;
        let file = path.display().to_string();
        let fail = |message: String| ConfigError {
            file: file.clone(),
            line: None,
            column: None,
            key: String::new(),
            message,
        };
        let handle = std::fs::File::open(path).map_err(|e| fail(format!("cannot read: {e}")))?;
        // The type and size of the file that was opened (fstat), not of whatever the path
        // names a moment later.
        let meta = handle
            .metadata()
            .map_err(|e| fail(format!("cannot read: {e}")))?;
        if !meta.is_file() {
            return Err(fail(format!(
                "not a regular file ({}): a configuration is a TOML file",
                file_kind(&meta)
            )));
        }
        if meta.len() > MAX_CONFIG_BYTES {
            return Err(fail(format!(
                "{} bytes: a configuration file is at most {MAX_CONFIG_BYTES} bytes (1 MiB)",
                meta.len()
            )));
        }
        // The file may grow between fstat and read: never read more than the bound + 1.
        let mut bytes = Vec::new();
        handle
            .take(MAX_CONFIG_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| fail(format!("cannot read: {e}")))?;
        if bytes.len() as u64 > MAX_CONFIG_BYTES {
            return Err(fail(format!(
                "more than {MAX_CONFIG_BYTES} bytes (1 MiB): a configuration file is at most that"
            )));
        }
        let text = String::from_utf8(bytes).map_err(|e| {
            fail(format!(
                "not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ))
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Validates a configuration built in code or changed by command-line overrides.
    /// Reads the calibration file again (`--calibration` may have set it).
    pub fn check(&mut self, origin: &str) -> Result<(), ConfigError> {
        self.validate()
            .and_then(|()| self.camera.read_calibration())
            .map_err(|inv| ConfigError {
                file: origin.into(),
                line: None,
                column: None,
                key: inv.key,
                message: inv.message,
            })
    }
}

/// 1-based (line, column) of byte `offset` in `text`.
pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |i| offset - i - 1) + 1;
    (line, col)
}

/// A TOML decode error as a [`ConfigError`]: the span gives the line; the key is read from that
/// line (`key = value`) with the section header above it.
pub(crate) fn toml_error(text: &str, file: &str, e: &toml::de::Error) -> ConfigError {
    let message = e.message().trim().to_string();
    let Some(span) = e.span() else {
        return ConfigError {
            file: file.into(),
            line: None,
            column: None,
            key: String::new(),
            message,
        };
    };
    let (line, column) = line_col(text, span.start);
    let mut section = String::new();
    let mut key = String::new();
    for (i, raw) in text.lines().enumerate() {
        if i + 1 > line {
            break;
        }
        let l = raw.trim();
        if l.starts_with('[') {
            section = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            if i + 1 == line {
                key.clone_from(&section);
            }
        } else if i + 1 == line {
            key = l.split('=').next().unwrap_or("").trim().to_string();
            if !section.is_empty() && !key.is_empty() {
                key = format!("{section}.{key}");
            }
        }
    }
    ConfigError {
        file: file.into(),
        line: Some(line),
        column: Some(column),
        key,
        message,
    }
}

/// 1-based (line, column) of the `[section]` header in `text`, if there is one.
pub(crate) fn locate_section(text: &str, section: &str) -> Option<(usize, usize)> {
    text.lines().enumerate().find_map(|(i, raw)| {
        let l = raw.trim();
        (l.starts_with('[') && l.trim_matches(|c| c == '[' || c == ']').trim() == section)
            .then(|| (i + 1, raw.len() - raw.trim_start().len() + 1))
    })
}

/// 1-based (line, column) of `key` in `[section]` of `text`, if written there.
pub(crate) fn locate(text: &str, section: &str, key: &str) -> Option<(usize, usize)> {
    let mut current = String::new();
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim_start();
        if l.starts_with('[') {
            current = l
                .trim_end()
                .trim_matches(|c| c == '[' || c == ']')
                .trim()
                .to_string();
            continue;
        }
        let name = l.split('=').next().unwrap_or("").trim();
        if current == section && name == key && l.contains('=') {
            return Some((i + 1, raw.len() - l.len() + 1));
        }
    }
    // A dotted key at the top level (`loop.rate_hz = ..`).
    let dotted = format!("{section}.{key}");
    text.lines().enumerate().find_map(|(i, raw)| {
        let l = raw.trim_start();
        (l.split('=').next().unwrap_or("").trim() == dotted)
            .then(|| (i + 1, raw.len() - l.len() + 1))
    })
}
