//! The integrity check every reader of a quadd MCAP log runs before decoding it: `quadd
//! replay`, `quadd report` and Python's `quadrs.read_log` (through `_quadrs._check_log`).
//!
//! A log can be damaged in two ways that must not be confused:
//!
//! * **Cut short** (truncated): the writer died (SIGKILL, power loss) or the disk filled. The
//!   file ends inside a record, or in the chunk the writer was filling — the mcap writer leaves
//!   that chunk's record length at its placeholder, `u64::MAX`, until the chunk is closed. Every
//!   record before that point is whole and readable: [`check`] returns the length of that
//!   prefix ([`Checked::valid_len`]), and readers decode it and say it was truncated.
//! * **Corrupted**: a byte changed inside a complete record (one flipped bit on disk or in a
//!   copy). A chunk whose uncompressed size is absurd ([`MAX_CHUNK_BYTES`]: a flipped size byte
//!   would otherwise make a reader allocate exabytes and abort), whose zstd stream does not
//!   decode, whose size does not match or whose CRC-32 (`uncompressed_crc`, over the
//!   decompressed records; the mcap streaming readers check only uncompressed chunks) differs,
//!   or a record that does not parse: [`LogCheckError::Corrupted`], which readers report as an
//!   error (the CLI's exit 2), never as a truncation.
//!
//! Chunks compressed otherwise than with zstd or not at all (lz4, which quadd never writes) get
//! the size bound but not the CRC check.
//!
//! The top-level framing (8-byte magic, then records of opcode `u8`, length `u64` LE, body) is
//! walked here so that the end of the last whole record is known exactly; each body is parsed by
//! `mcap::read::parse_record`.

use mcap::records::Record;

/// Largest uncompressed chunk a reader accepts [B] (the recorder closes chunks at
/// `log.chunk_size_bytes`, 1 MiB by default).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// Largest record a reader accepts [B]: a chunk of [`MAX_CHUNK_BYTES`] that did not compress,
/// with 1 MiB for its header and zstd's framing. quadd's other records are far smaller.
pub const MAX_RECORD_BYTES: u64 = MAX_CHUNK_BYTES + (1 << 20);

/// What [`check`] found in a log that is not corrupted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Checked {
    /// Length [B] of the prefix made of the magic and whole, checked records: the whole file
    /// when it is complete.
    pub valid_len: usize,
    /// Whether the file ends with its footer and closing magic (not cut short).
    pub complete: bool,
}

impl Checked {
    /// Whether the log was cut short (the writer died or the disk filled).
    #[must_use]
    pub fn truncated(&self) -> bool {
        !self.complete
    }
}

/// Why a log cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LogCheckError {
    /// The file does not start with the MCAP magic.
    #[error("not an MCAP file (no MCAP magic at the start)")]
    NotMcap,
    /// A complete record is damaged: the log is corrupted, not merely cut short.
    #[error("the log is corrupted (not merely cut short): record {record} at byte {offset}: {why}")]
    Corrupted {
        /// Index of the damaged top-level record (0: the first after the magic).
        record: usize,
        /// Its offset in the file [B].
        offset: usize,
        /// What is wrong with it.
        why: String,
    },
}

/// Checks the log `bytes` (see the module documentation): the readable prefix, or why there is
/// none.
///
/// # Errors
/// [`LogCheckError::NotMcap`] without the MCAP magic; [`LogCheckError::Corrupted`] when a
/// complete record is damaged.
pub fn check(bytes: &[u8]) -> Result<Checked, LogCheckError> {
    let magic = mcap::MAGIC;
    if !bytes.starts_with(magic) {
        return Err(LogCheckError::NotMcap);
    }
    let mut pos = magic.len();
    let cut = |pos: usize| -> Result<Checked, LogCheckError> {
        Ok(Checked {
            valid_len: pos,
            complete: false,
        })
    };
    let mut record = 0;
    loop {
        let corrupted = |why: String| LogCheckError::Corrupted {
            record,
            offset: pos,
            why,
        };
        let Some(head) = bytes.get(pos..pos + 9) else {
            return cut(pos); // the file ends between records or inside a record's header
        };
        let op = head[0];
        let mut len8 = [0u8; 8];
        len8.copy_from_slice(&head[1..]);
        let len = u64::from_le_bytes(len8);
        if len == u64::MAX {
            return cut(pos); // the chunk the writer was filling when it died
        }
        // A length no quadd record reaches is a damaged length field, wherever the file ends.
        if len > MAX_RECORD_BYTES {
            return Err(corrupted(format!(
                "claims {len} bytes (a record has at most {MAX_RECORD_BYTES})"
            )));
        }
        let body_start = pos + 9;
        let remaining = (bytes.len() - body_start) as u64;
        if len > remaining {
            return cut(pos); // the file ends inside this record
        }
        let body_end = body_start + len as usize; // len <= remaining: fits in usize
        let body = &bytes[body_start..body_end];
        let parsed = mcap::read::parse_record(op, body)
            .map_err(|e| corrupted(format!("opcode {op:#04x}: {e}")))?;
        match parsed {
            Record::Chunk { header, data } => check_chunk(&header, &data).map_err(corrupted)?,
            Record::Footer(_) => {
                let rest = &bytes[body_end..];
                if rest == magic {
                    return Ok(Checked {
                        valid_len: bytes.len(),
                        complete: true,
                    });
                }
                if magic.starts_with(rest) {
                    return cut(body_end); // cut inside the closing magic
                }
                return Err(corrupted(format!(
                    "{} bytes after the footer, not the closing magic",
                    rest.len()
                )));
            }
            _ => {}
        }
        pos = body_end;
        record += 1;
    }
}

/// The size and CRC checks of one complete chunk.
fn check_chunk(header: &mcap::records::ChunkHeader, data: &[u8]) -> Result<(), String> {
    if header.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(format!(
            "chunk claims {} uncompressed bytes (at most {MAX_CHUNK_BYTES})",
            header.uncompressed_size
        ));
    }
    let plain = match header.compression.as_str() {
        "" => std::borrow::Cow::Borrowed(data),
        "zstd" => std::borrow::Cow::Owned(
            // uncompressed_size <= MAX_CHUNK_BYTES: fits in usize
            zstd::bulk::decompress(data, header.uncompressed_size as usize)
                .map_err(|e| format!("chunk: zstd: {e}"))?,
        ),
        // A compression quadd never writes (lz4, from other tools): not decoded here, so its
        // CRC is not checked; the reader's own decompression still reports damage.
        _ => return Ok(()),
    };
    if plain.len() as u64 != header.uncompressed_size {
        return Err(format!(
            "chunk: {} bytes decompressed, {} recorded",
            plain.len(),
            header.uncompressed_size
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&plain) != header.uncompressed_crc {
        return Err("chunk: CRC mismatch".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small log written by the mcap crate: 3 chunks of 40 messages, zstd.
    fn log() -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new()
                .compression(Some(mcap::Compression::Zstd))
                .chunk_size(Some(1000))
                .create(&mut out)
                .unwrap();
            let ch = w
                .add_channel(0, "/x", "json", &std::collections::BTreeMap::new())
                .unwrap();
            for i in 0..120u64 {
                let data = format!("{{\"t\":{i},\"pad\":\"{}\"}}", "ab".repeat(i as usize % 7));
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: ch,
                        sequence: i as u32,
                        log_time: i,
                        publish_time: i,
                    },
                    data.as_bytes(),
                )
                .unwrap();
            }
            w.finish().unwrap();
        }
        out.into_inner()
    }

    fn messages(prefix: &[u8]) -> usize {
        mcap::MessageStream::new_with_options(prefix, mcap::read::Options::IgnoreEndMagic.into())
            .unwrap()
            .take_while(Result::is_ok)
            .count()
    }

    #[test]
    fn a_complete_log_is_complete() {
        let b = log();
        assert_eq!(
            check(&b),
            Ok(Checked {
                valid_len: b.len(),
                complete: true
            })
        );
    }

    #[test]
    fn every_cut_is_truncation_and_its_prefix_reads_without_error() {
        let b = log();
        let mut last = 0;
        for cut in 8..b.len() {
            let c = check(&b[..cut]).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
            assert!(c.truncated(), "cut at {cut}");
            assert!(
                c.valid_len <= cut && c.valid_len >= last,
                "cut at {cut}: {c:?}"
            );
            last = c.valid_len;
            let prefix = &b[..c.valid_len];
            let n = mcap::MessageStream::new_with_options(
                prefix,
                mcap::read::Options::IgnoreEndMagic.into(),
            )
            .unwrap()
            .filter(Result::is_err)
            .count();
            assert_eq!(n, 0, "cut at {cut}: the prefix has a damaged record");
        }
        // A cut before the data end keeps fewer than all messages, a cut after keeps all.
        assert!(messages(&b[..check(&b[..b.len() / 2]).unwrap().valid_len]) < 120);
        assert_eq!(
            messages(&b[..check(&b[..b.len() - 1]).unwrap().valid_len]),
            120
        );
    }

    #[test]
    fn the_chunk_a_dead_writer_was_filling_is_truncation() {
        let b = log();
        // The first chunk record starts right after the header record; give it the writer's
        // placeholder length and cut the file inside it.
        let header_len = u64::from_le_bytes(b[9..17].try_into().unwrap()) as usize;
        let chunk = 8 + 9 + header_len;
        assert_eq!(b[chunk], 0x06, "a chunk record");
        let mut c = b[..chunk + 200].to_vec();
        c[chunk + 1..chunk + 9].copy_from_slice(&u64::MAX.to_le_bytes());
        assert_eq!(
            check(&c),
            Ok(Checked {
                valid_len: chunk,
                complete: false
            })
        );
    }

    #[test]
    fn a_flipped_byte_inside_a_chunk_is_corruption() {
        let b = log();
        let header_len = u64::from_le_bytes(b[9..17].try_into().unwrap()) as usize;
        let chunk = 8 + 9 + header_len;
        let chunk_len = u64::from_le_bytes(b[chunk + 1..chunk + 9].try_into().unwrap()) as usize;
        // Every byte of the compressed records (the chunk's last 100 bytes), whole file or cut.
        for k in chunk + 9 + chunk_len - 100..chunk + 9 + chunk_len {
            let mut c = b.clone();
            c[k] ^= 0x10;
            for end in [c.len(), c.len() - 300] {
                match check(&c[..end]) {
                    Err(LogCheckError::Corrupted {
                        record: 1, offset, ..
                    }) => {
                        assert_eq!(offset, chunk);
                    }
                    other => panic!("flip at {k}, length {end}: {other:?}"),
                }
            }
        }
    }

    #[test]
    fn an_absurd_chunk_size_or_length_is_corruption_and_no_mcap_is_not_mcap() {
        let b = log();
        let header_len = u64::from_le_bytes(b[9..17].try_into().unwrap()) as usize;
        let chunk = 8 + 9 + header_len;
        // uncompressed_size: after message_start_time and message_end_time.
        let mut c = b.clone();
        c[chunk + 9 + 16 + 7] = 0x7f;
        assert!(
            matches!(check(&c), Err(LogCheckError::Corrupted { .. })),
            "{:?}",
            check(&c)
        );
        let mut c = b.clone();
        c[chunk + 8] = 0x40; // the record length: 2^62 bytes
        assert!(
            matches!(check(&c), Err(LogCheckError::Corrupted { .. })),
            "{:?}",
            check(&c)
        );
        assert_eq!(check(b"hello"), Err(LogCheckError::NotMcap));
        assert_eq!(check(b""), Err(LogCheckError::NotMcap));
    }
}
