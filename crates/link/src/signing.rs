//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>): a 32-byte
//! secret key from a file that must not be readable or writable by "other" users, wrapped around
//! `mavlink`'s own SHA-256/48 implementation and replay (timestamp) check.

use std::fs;
use std::io;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use mavlink::{MAVLinkV2MessageRaw, SigningConfig, SigningData};
use serde::{Deserialize, Serialize};

/// Signing settings of a link (or of the emulator).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigningSettings {
    /// File holding the 32-byte secret key, either as 32 raw bytes or as 64 hexadecimal digits
    /// (surrounding whitespace ignored). Must not be world-readable or world-writable.
    pub key_file: PathBuf,
    /// Link id written into outgoing signatures (0–255).
    #[serde(default)]
    pub link_id: u8,
    /// Accept unsigned incoming frames too (migration aid; default false: reject them).
    #[serde(default)]
    pub allow_unsigned: bool,
}

/// Errors loading a signing key.
#[derive(Debug, thiserror::Error)]
pub enum SigningError {
    /// The key file could not be read.
    #[error("cannot read signing key {path}: {source}")]
    Io {
        /// The key file.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// The key file is accessible to other users.
    #[error(
        "signing key {path} has mode {mode:o}: it must not be accessible to other users (chmod o-rwx)"
    )]
    WorldAccessible {
        /// The key file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// The key file does not hold 32 raw bytes or 64 hex digits.
    #[error("signing key {path} must hold 32 raw bytes or 64 hex digits, found {len} bytes")]
    BadFormat {
        /// The key file.
        path: PathBuf,
        /// Length of the file contents [bytes].
        len: usize,
    },
}

/// A 32-byte MAVLink 2 signing secret.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(<redacted>)")
    }
}

impl SigningKey {
    /// A key from its bytes.
    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        Self(bytes)
    }

    /// Loads a key file, refusing one that "other" users may read or write.
    pub fn from_file(path: &Path) -> Result<Self, SigningError> {
        let io_err = |source| SigningError::Io {
            path: path.to_path_buf(),
            source,
        };
        let meta = fs::metadata(path).map_err(io_err)?;
        let mode = meta.permissions().mode() & 0o7777;
        if mode & 0o006 != 0 {
            return Err(SigningError::WorldAccessible {
                path: path.to_path_buf(),
                mode,
            });
        }
        let data = fs::read(path).map_err(io_err)?;
        let bad = || SigningError::BadFormat {
            path: path.to_path_buf(),
            len: data.len(),
        };
        if data.len() == 32 {
            let mut key = [0u8; 32];
            key.copy_from_slice(&data);
            return Ok(Self(key));
        }
        let text = std::str::from_utf8(&data).map_err(|_| bad())?.trim();
        if text.len() != 64 || !text.is_ascii() {
            return Err(bad());
        }
        let mut key = [0u8; 32];
        for (i, k) in key.iter_mut().enumerate() {
            *k = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
        }
        Ok(Self(key))
    }
}

/// Signing state of one connection: signs outgoing frames, verifies incoming ones.
pub struct Signing {
    data: SigningData,
    allow_unsigned: bool,
}

impl std::fmt::Debug for Signing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Signing")
            .field("allow_unsigned", &self.allow_unsigned)
            .finish_non_exhaustive()
    }
}

impl Signing {
    /// Signing with `key`, outgoing frames carrying `link_id`.
    pub fn new(key: &SigningKey, link_id: u8, allow_unsigned: bool) -> Self {
        Self {
            data: SigningData::from_config(SigningConfig::new(
                key.0,
                link_id,
                true,
                allow_unsigned,
            )),
            allow_unsigned,
        }
    }

    /// Loads the key named by `settings`.
    pub fn from_settings(settings: &SigningSettings) -> Result<Self, SigningError> {
        let key = SigningKey::from_file(&settings.key_file)?;
        Ok(Self::new(&key, settings.link_id, settings.allow_unsigned))
    }

    /// Whether unsigned incoming frames are accepted.
    pub fn allows_unsigned(&self) -> bool {
        self.allow_unsigned
    }

    /// Whether outgoing frames are signed (always, for this type).
    pub fn signs_outgoing(&self) -> bool {
        true
    }

    /// Verifies a signed frame: signature and monotonic timestamp per (link, system, component).
    pub fn verify(&self, raw: &MAVLinkV2MessageRaw) -> bool {
        self.data.verify_signature(raw)
    }

    /// Fills the signature trailer of a frame serialized with the signed flag set.
    pub fn sign(&self, raw: &mut MAVLinkV2MessageRaw) {
        self.data.sign_message(raw);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn key_file(dir: &Path, name: &str, contents: &[u8], mode: u32) -> PathBuf {
        let p = dir.join(name);
        let mut f = fs::File::create(&p).unwrap();
        f.write_all(contents).unwrap();
        fs::set_permissions(&p, fs::Permissions::from_mode(mode)).unwrap();
        p
    }

    fn tmp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("quadd-link-sign-{tag}-{}", std::process::id()));
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn key_file_must_not_be_world_readable() {
        let d = tmp_dir("perm");
        let p = key_file(&d, "k", &[7u8; 32], 0o644);
        assert!(matches!(
            SigningKey::from_file(&p),
            Err(SigningError::WorldAccessible { mode: 0o644, .. })
        ));
        fs::set_permissions(&p, fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(
            SigningKey::from_file(&p).unwrap(),
            SigningKey::from_bytes([7u8; 32])
        );
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn key_file_accepts_hex_and_rejects_junk() {
        let d = tmp_dir("fmt");
        let hex: String = (0..32u8)
            .flat_map(|i| {
                [
                    b"0123456789abcdef"[usize::from(i >> 4)],
                    b"0123456789abcdef"[usize::from(i & 15)],
                ]
            })
            .map(char::from)
            .collect();
        let p = key_file(&d, "hex", format!("{hex}\n").as_bytes(), 0o600);
        let want: [u8; 32] = std::array::from_fn(|i| i as u8);
        assert_eq!(
            SigningKey::from_file(&p).unwrap(),
            SigningKey::from_bytes(want)
        );
        let p = key_file(&d, "short", b"abcd", 0o600);
        assert!(matches!(
            SigningKey::from_file(&p),
            Err(SigningError::BadFormat { len: 4, .. })
        ));
        let p = key_file(&d, "nothex", "zz".repeat(32).as_bytes(), 0o600);
        assert!(matches!(
            SigningKey::from_file(&p),
            Err(SigningError::BadFormat { .. })
        ));
        fs::remove_dir_all(&d).unwrap();
    }
}
