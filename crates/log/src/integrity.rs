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
//! * **Index or summary damaged**: a message index record disagrees with the messages of the
//!   chunk before it (their log times and offsets), a chunk's recorded message time range with
//!   its messages', or the summary section after the data (schemas, channels, chunk indexes,
//!   statistics repeated) fails its CRC (`summary_crc` of the footer) or does not parse. The
//!   messages are intact and quadd's readers do not use these records: [`Checked::damage`]
//!   names the damage and readers print it. The data section's CRC (`data_section_crc` of the
//!   data end record) must then match, or be explained by the index damage found: a mismatch
//!   nothing explains is a damaged record outside the chunks (the metadata), corruption.
//!
//! A file that ends with its footer and the closing magic is whole: a record in it that runs
//! past the end (a damaged length) is corruption, not truncation.
//!
//! [`Scanner`] does all this while reading the log record by record (a file of any size in
//! bounded memory) and hands out its metadata and messages; [`check`] runs it over bytes.
//!
//! Chunks compressed otherwise than with zstd or not at all (lz4, which quadd never writes) get
//! the size bound but not the CRC check.
//!
//! The top-level framing (8-byte magic, then records of opcode `u8`, length `u64` LE, body) is
//! walked here so that the end of the last whole record is known exactly; each body is parsed by
//! `mcap::read::parse_record`.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Seek, SeekFrom};

use mcap::records::Record;

/// Largest uncompressed chunk a reader accepts [B] (the recorder closes chunks at
/// `log.chunk_size_bytes`, 1 MiB by default).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// Largest record a reader accepts [B]: a chunk of [`MAX_CHUNK_BYTES`] that did not compress,
/// with 1 MiB for its header and zstd's framing. quadd's other records are far smaller.
pub const MAX_RECORD_BYTES: u64 = MAX_CHUNK_BYTES + (1 << 20);

/// Bytes of the end of a whole MCAP file: the footer record (opcode, length 20, its three
/// fields) and the closing magic.
const TAIL_BYTES: u64 = 9 + 20 + 8;

/// Opcodes of the records the scan treats apart.
mod op {
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
}

/// What [`check`] (or a [`Scanner`] read to its end) found in a log that is not corrupted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Checked {
    /// Length [B] of the prefix made of the magic and whole, checked records: the whole file
    /// when it is complete; the end of the data section when the summary after it is
    /// unreadable (so that no reader parses it).
    pub valid_len: usize,
    /// Whether the file ends with its footer and closing magic (not cut short).
    pub complete: bool,
    /// Set when the log's index is damaged — a message index record or a chunk's message
    /// time range disagrees with the chunk's (checked) messages: the first such damage, and
    /// how many records have it. Readers that stream the chunks do not use the index.
    pub index_damage: Option<(String, u64)>,
    /// Set when the summary section (the schemas, channels, chunk indexes and statistics
    /// repeated after the data) is damaged: its CRC differs, or a record does not parse.
    /// Readers that stream the data section do not use it.
    pub summary_damage: Option<String>,
}

impl Checked {
    /// Whether the log was cut short (the writer died or the disk filled).
    #[must_use]
    pub fn truncated(&self) -> bool {
        !self.complete
    }

    /// One sentence on a damaged index or summary (what, and that it was not used), if any.
    #[must_use]
    pub fn damage(&self) -> Option<String> {
        let mut parts = Vec::new();
        if let Some((why, n)) = &self.index_damage {
            parts.push(format!(
                "its message index is damaged ({n} record(s); first: {why})"
            ));
        }
        if let Some(why) = &self.summary_damage {
            parts.push(format!("its summary section is damaged ({why})"));
        }
        (!parts.is_empty()).then(|| {
            format!(
                "{}: not used — every message was read from its chunk, whose CRC was checked",
                parts.join(", and ")
            )
        })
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
        offset: u64,
        /// What is wrong with it.
        why: String,
    },
    /// The file could not be read.
    #[error("reading the log: {0}")]
    Io(String),
}

/// One thing a [`Scanner`] read from a log, in file order.
#[derive(Debug)]
pub enum Entry<'a> {
    /// A metadata record (`quadd`, `quadd.outcome`, `quadd.convert`, ...).
    Metadata(mcap::records::Metadata),
    /// A message of a checked chunk (or outside chunks): its channel's topic, its log time
    /// [ns] and its bytes.
    Message {
        /// Topic of its channel.
        topic: &'a str,
        /// Log time [ns].
        log_time: u64,
        /// The message bytes.
        data: &'a [u8],
    },
    /// A chunk compressed otherwise than with zstd or not at all (lz4, which quadd never
    /// writes): size-checked only, its messages not read.
    UndecodedChunk {
        /// Its compression.
        compression: String,
    },
}

/// What one top-level record gave.
enum Step {
    Nothing,
    Metadata(mcap::records::Metadata),
    /// A message outside chunks: channel, log time, data range in `body`.
    Message(u16, u64, usize),
    Undecoded(String),
}

/// The messages of the last chunk, per channel (log time [ns], offset in the chunk [B]), to
/// check the message index records after it.
#[derive(Debug, Default)]
struct LastChunk {
    /// Offset of the chunk record [B].
    offset: u64,
    messages: BTreeMap<u16, Vec<(u64, u64)>>,
    /// Channels whose index record followed it.
    indexed: BTreeSet<u16>,
    /// Whether its records were decoded (zstd or none).
    decoded: bool,
}

/// Reads a log record by record, checking it as it goes (see the module documentation), and
/// hands out its metadata and messages: only the current record (a chunk: at most
/// [`MAX_CHUNK_BYTES`] decompressed) is held, so a log of any size is read in bounded memory.
/// Every message handed out comes from a whole record whose checks passed; a damaged record
/// ends the scan with [`LogCheckError::Corrupted`]; the end of a cut log ends it as
/// truncation. [`Scanner::finish`] then says what was found.
#[expect(
    clippy::struct_excessive_bools,
    reason = "four independent facts of the scan: the file's shape, its section, the end, the verdict"
)]
pub struct Scanner<R> {
    src: R,
    len: u64,
    /// Offset of the next top-level record [B].
    pos: u64,
    record: usize,
    /// The file ends with a footer and the closing magic: it was not cut short, so a record
    /// that runs past the end is damage.
    whole: bool,
    done: bool,
    in_summary: bool,
    data_crc: crc32fast::Hasher,
    summary_crc: crc32fast::Hasher,
    /// End of the data end record [B].
    data_end: Option<u64>,
    body: Vec<u8>,
    plain: Vec<u8>,
    /// Next inner record of the chunk in `plain` being handed out, while one is.
    cursor: Option<usize>,
    chunk: Option<LastChunk>,
    topics: BTreeMap<u16, String>,
    index_damage: Option<(String, u64)>,
    summary_damage: Option<String>,
    valid_len: u64,
    complete: bool,
    zstd: Option<zstd::bulk::Decompressor<'static>>,
}

impl<R: Read + Seek> Scanner<R> {
    /// A scanner of the log `src` (a file or a cursor), positioned at its start.
    ///
    /// # Errors
    /// [`LogCheckError::NotMcap`] without the MCAP magic, [`LogCheckError::Io`] when it
    /// cannot be read.
    pub fn new(mut src: R) -> Result<Self, LogCheckError> {
        let io = |e: std::io::Error| LogCheckError::Io(e.to_string());
        let len = src.seek(SeekFrom::End(0)).map_err(io)?;
        let magic = mcap::MAGIC;
        let whole = if len >= magic.len() as u64 + TAIL_BYTES {
            let mut tail = [0u8; TAIL_BYTES as usize];
            src.seek(SeekFrom::Start(len - TAIL_BYTES)).map_err(io)?;
            src.read_exact(&mut tail).map_err(io)?;
            tail[0] == op::FOOTER && tail[1..9] == 20u64.to_le_bytes() && &tail[29..] == magic
        } else {
            false
        };
        src.seek(SeekFrom::Start(0)).map_err(io)?;
        let mut head = [0u8; 8];
        if len < 8 || src.read_exact(&mut head).is_err() || head != *magic {
            return Err(LogCheckError::NotMcap);
        }
        let mut data_crc = crc32fast::Hasher::new();
        data_crc.update(&head);
        Ok(Self {
            src,
            len,
            pos: 8,
            record: 0,
            whole,
            done: false,
            in_summary: false,
            data_crc,
            summary_crc: crc32fast::Hasher::new(),
            data_end: None,
            body: Vec::new(),
            plain: Vec::new(),
            cursor: None,
            chunk: None,
            topics: BTreeMap::new(),
            index_damage: None,
            summary_damage: None,
            valid_len: 8,
            complete: false,
            zstd: None,
        })
    }
}

impl<R: Read> Scanner<R> {
    /// Size of the log [B].
    pub fn len(&self) -> u64 {
        self.len
    }

    /// Whether the log is empty (it never is: it starts with the magic).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Bytes read so far [B].
    pub fn position(&self) -> u64 {
        self.pos
    }

    /// The next metadata record or message, `None` at the end of the log.
    ///
    /// # Errors
    /// [`LogCheckError::Corrupted`] at the first damaged record, [`LogCheckError::Io`] when
    /// the file cannot be read.
    pub fn next_entry(&mut self) -> Result<Option<Entry<'_>>, LogCheckError> {
        loop {
            if let Some(at) = self.cursor {
                match self.next_inner(at)? {
                    Some((channel, log_time, start, end)) => {
                        let topic = self.topic(channel)?;
                        return Ok(Some(Entry::Message {
                            topic,
                            log_time,
                            data: &self.plain[start..end],
                        }));
                    }
                    None => self.cursor = None,
                }
                continue;
            }
            if self.done {
                return Ok(None);
            }
            match self.step()? {
                Step::Nothing => {}
                Step::Metadata(m) => return Ok(Some(Entry::Metadata(m))),
                Step::Undecoded(compression) => {
                    return Ok(Some(Entry::UndecodedChunk { compression }));
                }
                Step::Message(channel, log_time, start) => {
                    let topic = self.topic(channel)?;
                    return Ok(Some(Entry::Message {
                        topic,
                        log_time,
                        data: &self.body[start..],
                    }));
                }
            }
        }
    }

    /// Reads the rest of the log and says what was found.
    ///
    /// # Errors
    /// As [`Self::next_entry`].
    pub fn finish(mut self) -> Result<Checked, LogCheckError> {
        self.cursor = None;
        while !self.done {
            self.step()?;
        }
        Ok(Checked {
            valid_len: usize::try_from(self.valid_len).unwrap_or(usize::MAX),
            complete: self.complete,
            index_damage: self.index_damage,
            summary_damage: self.summary_damage,
        })
    }

    fn topic(&self, channel: u16) -> Result<&str, LogCheckError> {
        self.topics
            .get(&channel)
            .map(String::as_str)
            .ok_or_else(|| LogCheckError::Corrupted {
                record: self.record.saturating_sub(1),
                offset: self.chunk.as_ref().map_or(self.pos, |c| c.offset),
                why: format!("a message on channel {channel}, which no channel record defines"),
            })
    }

    fn corrupted(&self, offset: u64, why: String) -> LogCheckError {
        LogCheckError::Corrupted {
            record: self.record,
            offset,
            why,
        }
    }

    /// The scan reached the end of what can be read at `pos`: the end of a cut file, or, in
    /// a whole one, damage (`why`) — in the summary only the summary's.
    fn end_at(&mut self, pos: u64, why: &str) -> Result<Step, LogCheckError> {
        if self.whole {
            if self.in_summary {
                self.damage_summary(format!("record {} at byte {pos}: {why}", self.record));
                return Ok(Step::Nothing);
            }
            return Err(self.corrupted(
                pos,
                format!("{why}, but the file ends with its footer: not cut short"),
            ));
        }
        self.valid_len = pos;
        self.done = true;
        Ok(Step::Nothing)
    }

    /// Notes summary damage that ends the scan: readers get the data section only.
    fn damage_summary(&mut self, why: String) {
        self.summary_damage.get_or_insert(why);
        self.valid_len = self.data_end.unwrap_or(self.pos);
        self.complete = self.whole;
        self.done = true;
    }

    fn damage_index(&mut self, why: String) {
        match &mut self.index_damage {
            Some((_, n)) => *n += 1,
            None => self.index_damage = Some((why, 1)),
        }
    }

    fn read_exact(&mut self, n: usize) -> Result<(), LogCheckError> {
        self.body.clear();
        self.body.resize(n, 0);
        self.src
            .read_exact(&mut self.body)
            .map_err(|e| LogCheckError::Io(e.to_string()))
    }

    /// Reads and checks one top-level record.
    fn step(&mut self) -> Result<Step, LogCheckError> {
        let pos = self.pos;
        let remaining = self.len - pos;
        if remaining < 9 {
            return self.end_at(pos, "the file ends inside a record's header");
        }
        self.read_exact(9)?;
        let mut head = [0u8; 9];
        head.copy_from_slice(&self.body);
        let mut len8 = [0u8; 8];
        len8.copy_from_slice(&head[1..]);
        let len = u64::from_le_bytes(len8);
        if len == u64::MAX {
            // The chunk the writer was filling when it died.
            return self.end_at(pos, "a chunk left unfinished by its writer");
        }
        // A length no quadd record reaches is a damaged length field, wherever the file ends.
        if len > MAX_RECORD_BYTES {
            let why = format!("claims {len} bytes (a record has at most {MAX_RECORD_BYTES})");
            if self.in_summary {
                self.damage_summary(format!("record {} at byte {pos}: {why}", self.record));
                return Ok(Step::Nothing);
            }
            return Err(self.corrupted(pos, why));
        }
        if len > remaining - 9 {
            return self.end_at(pos, "the record runs past the end of the file");
        }
        // len <= remaining: fits in usize.
        self.read_exact(len as usize)?;
        let end = pos + 9 + len;
        self.pos = end;
        let step = if self.in_summary {
            self.summary_record(pos, &head)?
        } else {
            self.data_record(pos, &head)?
        };
        self.record += 1;
        Ok(step)
    }

    /// One record of the data section (before the data end record).
    fn data_record(&mut self, pos: u64, head: &[u8; 9]) -> Result<Step, LogCheckError> {
        let opcode = head[0];
        let is_data_end = opcode == 0x0F;
        if !is_data_end && opcode != op::FOOTER {
            self.data_crc.update(head);
            self.data_crc.update(&self.body);
        }
        if opcode != 0x07 {
            self.close_chunk();
        }
        let parsed = match mcap::read::parse_record(opcode, &self.body) {
            Ok(r) => r,
            Err(e) if opcode == 0x07 => {
                self.damage_index(format!(
                    "the message index at byte {pos} does not parse: {e}"
                ));
                return Ok(Step::Nothing);
            }
            Err(e) => return Err(self.corrupted(pos, format!("opcode {opcode:#04x}: {e}"))),
        };
        match parsed {
            Record::Chunk { header, data } => {
                let compression = header.compression.clone();
                let data = data.into_owned();
                let decoded = self
                    .check_chunk(&header, &data)
                    .map_err(|why| self.corrupted(pos, why))?;
                self.chunk = Some(LastChunk {
                    offset: pos,
                    decoded,
                    ..LastChunk::default()
                });
                if !decoded {
                    return Ok(Step::Undecoded(compression));
                }
                self.index_chunk(pos, &header)?;
                self.cursor = Some(0);
            }
            Record::MessageIndex(index) => self.check_index(pos, &index),
            Record::Channel(c) => {
                self.topics.insert(c.id, c.topic);
            }
            Record::Message { header, .. } => {
                return Ok(Step::Message(header.channel_id, header.log_time, 22));
            }
            Record::Metadata(m) => return Ok(Step::Metadata(m)),
            Record::DataEnd(d) => {
                let crc = self.data_crc.clone().finalize();
                if d.data_section_crc != 0
                    && d.data_section_crc != crc
                    && self.index_damage.is_none()
                {
                    return Err(self.corrupted(
                        pos,
                        "the data section's CRC differs, and no chunk or index explains it: a \
                         record outside the chunks (metadata, schema, channel or header) is \
                         damaged"
                            .into(),
                    ));
                }
                self.in_summary = true;
                self.data_end = Some(self.pos);
                self.valid_len = self.pos;
            }
            Record::Footer(f) => return self.footer(pos, head, &f),
            _ => {}
        }
        self.valid_len = self.pos;
        Ok(Step::Nothing)
    }

    /// One record of the summary section (after the data end record).
    fn summary_record(&mut self, pos: u64, head: &[u8; 9]) -> Result<Step, LogCheckError> {
        let opcode = head[0];
        if opcode != op::FOOTER {
            self.summary_crc.update(head);
            self.summary_crc.update(&self.body);
        }
        let at = |r: usize| format!("record {r} at byte {pos}");
        let summary_ops = [
            op::SCHEMA,
            op::CHANNEL,
            op::CHUNK_INDEX,
            op::ATTACHMENT_INDEX,
            op::STATISTICS,
            op::METADATA_INDEX,
            op::SUMMARY_OFFSET,
            op::FOOTER,
        ];
        if !summary_ops.contains(&opcode) {
            self.damage_summary(format!(
                "{}: opcode {opcode:#04x}, which a summary does not hold",
                at(self.record)
            ));
            return Ok(Step::Nothing);
        }
        match mcap::read::parse_record(opcode, &self.body) {
            Ok(Record::Footer(f)) => self.footer(pos, head, &f),
            Ok(_) => {
                self.valid_len = self.pos;
                Ok(Step::Nothing)
            }
            Err(e) => {
                self.damage_summary(format!("{}: opcode {opcode:#04x}: {e}", at(self.record)));
                Ok(Step::Nothing)
            }
        }
    }

    /// The footer: its summary CRC and offset, then the closing magic.
    fn footer(
        &mut self,
        pos: u64,
        head: &[u8; 9],
        f: &mcap::records::Footer,
    ) -> Result<Step, LogCheckError> {
        self.close_chunk();
        self.summary_crc.update(head);
        self.summary_crc
            .update(&self.body[..16.min(self.body.len())]);
        let rest = self.len - self.pos;
        let magic = mcap::MAGIC;
        let mut tail = Vec::new();
        (&mut self.src)
            .take(9)
            .read_to_end(&mut tail)
            .map_err(|e| LogCheckError::Io(e.to_string()))?;
        if rest == magic.len() as u64 && tail == magic {
            self.done = true;
            self.complete = true;
            self.valid_len = self.len;
            if let Some(data_end) = self.data_end {
                let crc = self.summary_crc.clone().finalize();
                let has_summary = pos > data_end;
                if f.summary_crc != 0 && f.summary_crc != crc {
                    self.summary_damage
                        .get_or_insert_with(|| "its CRC differs".into());
                } else if f.summary_start != if has_summary { data_end } else { 0 } {
                    self.summary_damage.get_or_insert_with(|| {
                        format!(
                            "the footer places it at byte {}, it starts at byte {data_end}",
                            f.summary_start
                        )
                    });
                }
            }
            return Ok(Step::Nothing);
        }
        if rest < magic.len() as u64 && magic.starts_with(&tail) {
            // Cut inside the closing magic.
            self.done = true;
            self.valid_len = self.pos;
            return Ok(Step::Nothing);
        }
        Err(self.corrupted(
            pos,
            format!("{rest} bytes after the footer, not the closing magic"),
        ))
    }

    /// Checks that every channel with messages in the last chunk had its index record, when
    /// the writer wrote any, and forgets the chunk.
    fn close_chunk(&mut self) {
        let Some(c) = self.chunk.take() else { return };
        if !c.decoded || c.indexed.is_empty() {
            return;
        }
        if let Some(ch) = c.messages.keys().find(|ch| !c.indexed.contains(ch)) {
            self.damage_index(format!(
                "the chunk at byte {} has messages on channel {ch} but no index record for them",
                c.offset
            ));
        }
    }

    /// A message index record against the chunk before it.
    fn check_index(&mut self, pos: u64, index: &mcap::records::MessageIndex) {
        let why = match &mut self.chunk {
            None => Some("it follows no chunk".to_string()),
            Some(c) if !c.decoded => None,
            Some(c) => {
                let mut entries: Vec<(u64, u64)> = index
                    .records
                    .iter()
                    .map(|e| (e.log_time, e.offset))
                    .collect();
                entries.sort_unstable();
                let mut actual = c
                    .messages
                    .get(&index.channel_id)
                    .cloned()
                    .unwrap_or_default();
                actual.sort_unstable();
                if !c.indexed.insert(index.channel_id) {
                    Some(format!("a second index of channel {}", index.channel_id))
                } else if entries != actual {
                    Some(format!(
                        "its {} entries of channel {} are not the {} messages of the chunk at \
                         byte {} (times or offsets differ)",
                        entries.len(),
                        index.channel_id,
                        actual.len(),
                        c.offset
                    ))
                } else {
                    None
                }
            }
        };
        if let Some(why) = why {
            self.damage_index(format!("the message index at byte {pos}: {why}"));
        }
    }

    /// The size and CRC checks of one complete chunk, its records decompressed into
    /// `self.plain`. Returns whether it was decoded (zstd or uncompressed).
    fn check_chunk(
        &mut self,
        header: &mcap::records::ChunkHeader,
        data: &[u8],
    ) -> Result<bool, String> {
        if header.uncompressed_size > MAX_CHUNK_BYTES {
            return Err(format!(
                "chunk claims {} uncompressed bytes (at most {MAX_CHUNK_BYTES})",
                header.uncompressed_size
            ));
        }
        // uncompressed_size <= MAX_CHUNK_BYTES: fits in usize
        let size = header.uncompressed_size as usize;
        self.plain.clear();
        match header.compression.as_str() {
            "" => self.plain.extend_from_slice(data),
            "zstd" => {
                if self.zstd.is_none() {
                    self.zstd = Some(
                        zstd::bulk::Decompressor::new().map_err(|e| format!("chunk: zstd: {e}"))?,
                    );
                }
                self.plain.reserve(size);
                let z = self.zstd.as_mut().ok_or("chunk: zstd unavailable")?;
                z.decompress_to_buffer(data, &mut self.plain)
                    .map_err(|e| format!("chunk: zstd: {e}"))?;
            }
            // A compression quadd never writes (lz4, from other tools): not decoded here, so
            // its CRC is not checked nor its messages read.
            _ => return Ok(false),
        }
        if self.plain.len() != size {
            return Err(format!(
                "chunk: {} bytes decompressed, {} recorded",
                self.plain.len(),
                header.uncompressed_size
            ));
        }
        if header.uncompressed_crc != 0 && crc32fast::hash(&self.plain) != header.uncompressed_crc {
            return Err("chunk: CRC mismatch".into());
        }
        Ok(true)
    }

    /// The records of the chunk in `self.plain`: their framing, the channels they define, and
    /// each message's (log time, offset) for the index check; the chunk's recorded message time
    /// range against its messages'.
    fn index_chunk(
        &mut self,
        pos: u64,
        header: &mcap::records::ChunkHeader,
    ) -> Result<(), LogCheckError> {
        let mut at = 0usize;
        let mut range: Option<(u64, u64)> = None;
        let mut messages: BTreeMap<u16, Vec<(u64, u64)>> = BTreeMap::new();
        while at < self.plain.len() {
            let (opcode, start, end) =
                inner_frame(&self.plain, at).map_err(|why| self.corrupted(pos, why))?;
            let body = &self.plain[start..end];
            match opcode {
                op::MESSAGE => {
                    let (channel, log_time) =
                        message_head(body).map_err(|why| self.corrupted(pos, why))?;
                    messages
                        .entry(channel)
                        .or_default()
                        .push((log_time, at as u64));
                    range = Some(range.map_or((log_time, log_time), |(a, b)| {
                        (a.min(log_time), b.max(log_time))
                    }));
                }
                op::CHANNEL => match mcap::read::parse_record(opcode, body) {
                    Ok(Record::Channel(c)) => {
                        self.topics.insert(c.id, c.topic);
                    }
                    Ok(_) => {}
                    Err(e) => return Err(self.corrupted(pos, format!("chunk: a channel: {e}"))),
                },
                _ => {}
            }
            at = end;
        }
        let (first, last) = range.unwrap_or((0, 0));
        if (header.message_start_time, header.message_end_time) != (first, last) {
            self.damage_index(format!(
                "the chunk at byte {pos} records messages from {} to {} ns, they are from \
                 {first} to {last} ns",
                header.message_start_time, header.message_end_time
            ));
        }
        if let Some(c) = &mut self.chunk {
            c.messages = messages;
        }
        Ok(())
    }

    /// The next message of the chunk in `self.plain` from offset `at`: (channel, log time,
    /// data range), `None` after its last record.
    fn next_inner(
        &mut self,
        mut at: usize,
    ) -> Result<Option<(u16, u64, usize, usize)>, LogCheckError> {
        // The framing was checked by `index_chunk`.
        while at < self.plain.len() {
            let (opcode, start, end) =
                inner_frame(&self.plain, at).map_err(|why| self.corrupted(self.pos, why))?;
            at = end;
            if opcode == op::MESSAGE {
                let (channel, log_time) = message_head(&self.plain[start..end])
                    .map_err(|why| self.corrupted(self.pos, why))?;
                self.cursor = Some(at);
                return Ok(Some((channel, log_time, start + 22, end)));
            }
        }
        Ok(None)
    }
}

/// The framing of the inner record at `at` of a chunk's records: (opcode, body start, body
/// end).
fn inner_frame(plain: &[u8], at: usize) -> Result<(u8, usize, usize), String> {
    let head = plain
        .get(at..at + 9)
        .ok_or_else(|| format!("chunk: a record header cut at byte {at} of the chunk"))?;
    let mut len8 = [0u8; 8];
    len8.copy_from_slice(&head[1..]);
    let len = u64::from_le_bytes(len8);
    let start = at + 9;
    let room = (plain.len() - start) as u64;
    if len > room {
        return Err(format!(
            "chunk: the record at byte {at} of the chunk claims {len} bytes, {room} are left"
        ));
    }
    Ok((head[0], start, start + len as usize))
}

/// A message record's channel id and log time [ns].
fn message_head(body: &[u8]) -> Result<(u16, u64), String> {
    if body.len() < 22 {
        return Err(format!("chunk: a message record of {} bytes", body.len()));
    }
    let channel = u16::from_le_bytes([body[0], body[1]]);
    let mut t = [0u8; 8];
    t.copy_from_slice(&body[6..14]);
    Ok((channel, u64::from_le_bytes(t)))
}

/// Checks the log `bytes` (see the module documentation): the readable prefix, or why there is
/// none.
///
/// # Errors
/// [`LogCheckError::NotMcap`] without the MCAP magic; [`LogCheckError::Corrupted`] when a
/// complete record is damaged.
pub fn check(bytes: &[u8]) -> Result<Checked, LogCheckError> {
    Scanner::new(std::io::Cursor::new(bytes))?.finish()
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
                complete: true,
                index_damage: None,
                summary_damage: None,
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
                complete: false,
                index_damage: None,
                summary_damage: None,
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
                        assert_eq!(offset, chunk as u64);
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

    /// A log of two channels with JSON schemas (so the summary repeats them), zstd chunks of
    /// about 40 messages.
    fn two_channel_log() -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new()
                .compression(Some(mcap::Compression::Zstd))
                .chunk_size(Some(2000))
                .create(&mut out)
                .unwrap();
            let schema = br#"{"type":"object","properties":{"t":{"type":"number"}}}"#;
            let mut ch = [0u16; 2];
            for (k, name) in ["/a", "/b"].iter().enumerate() {
                let sid = w
                    .add_schema(&format!("s{k}"), "jsonschema", schema)
                    .unwrap();
                ch[k] = w.add_channel(sid, name, "json", &BTreeMap::new()).unwrap();
            }
            w.write_metadata(&mcap::records::Metadata {
                name: "quadd".into(),
                metadata: BTreeMap::from([("scenario".into(), "x".into())]),
            })
            .unwrap();
            for i in 0..200u64 {
                let data = format!("{{\"t\":{i}}}");
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: ch[(i % 2) as usize],
                        sequence: i as u32,
                        log_time: 1000 + i,
                        publish_time: 1000 + i,
                    },
                    data.as_bytes(),
                )
                .unwrap();
            }
            w.finish().unwrap();
        }
        out.into_inner()
    }

    /// The top-level records of `b`: (opcode, offset of the record, body length).
    fn records(b: &[u8]) -> Vec<(u8, usize, usize)> {
        let mut v = Vec::new();
        let mut pos = 8;
        while pos + 9 <= b.len() - 8 {
            let len = u64::from_le_bytes(b[pos + 1..pos + 9].try_into().unwrap()) as usize;
            v.push((b[pos], pos, len));
            pos += 9 + len;
        }
        v
    }

    #[test]
    fn the_scanner_hands_out_every_message_in_order_and_the_metadata() {
        let b = two_channel_log();
        let mut s = Scanner::new(std::io::Cursor::new(&b[..])).unwrap();
        let (mut got, mut meta) = (Vec::new(), Vec::new());
        while let Some(e) = s.next_entry().unwrap() {
            match e {
                Entry::Message {
                    topic,
                    log_time,
                    data,
                } => got.push((topic.to_string(), log_time, data.to_vec())),
                Entry::Metadata(m) => meta.push(m.name),
                Entry::UndecodedChunk { .. } => panic!("zstd chunks are decoded"),
            }
        }
        let c = s.finish().unwrap();
        assert!(c.complete && c.index_damage.is_none() && c.summary_damage.is_none());
        assert_eq!(meta, ["quadd"]);
        let expected: Vec<_> = mcap::MessageStream::new(&b)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.topic.clone(), m.log_time, m.data.into_owned())
            })
            .collect();
        assert_eq!(got.len(), 200);
        assert_eq!(got, expected);
    }

    #[test]
    fn bit_flips_in_the_index_the_summary_and_chunk_times_are_never_silent() {
        // GIVEN a whole log and the bytes of its message index records, of the schema records
        // of its summary, and of its chunks' message time ranges
        let b = two_channel_log();
        let recs = records(&b);
        let data_end = recs.iter().position(|r| r.0 == 0x0F).unwrap();
        let body = |r: &(u8, usize, usize)| r.1 + 9..r.1 + 9 + r.2;
        let index: Vec<usize> = recs.iter().filter(|r| r.0 == 0x07).flat_map(body).collect();
        let schemas: Vec<usize> = recs[data_end..]
            .iter()
            .filter(|r| r.0 == 0x03)
            .flat_map(body)
            .collect();
        let times: Vec<usize> = recs
            .iter()
            .filter(|r| r.0 == 0x06)
            .flat_map(|r| r.1 + 9..r.1 + 9 + 16)
            .collect();
        assert!(recs.iter().filter(|r| r.0 == 0x06).count() >= 3);
        assert!(!index.is_empty() && !schemas.is_empty());
        // WHEN 40 random bits are flipped in each (one at a time; a seeded LCG)
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = |n: usize| {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (seed >> 33) as usize % n
        };
        let (mut corrupted, mut flagged) = (0, 0);
        for (what, bytes) in [
            ("index", &index),
            ("summary schema", &schemas),
            ("chunk time", &times),
        ] {
            for _ in 0..40 {
                let k = bytes[next(bytes.len())];
                let mut c = b.clone();
                c[k] ^= 1 << next(8);
                // THEN each is either refused as corrupted or read with the damage named
                match check(&c) {
                    Err(LogCheckError::Corrupted { .. }) => corrupted += 1,
                    Ok(ch) if ch.damage().is_some() => {
                        assert!(ch.complete, "{what} flip at {k}: {ch:?}");
                        flagged += 1;
                    }
                    other => panic!("{what} flip at byte {k} went unnoticed: {other:?}"),
                }
            }
        }
        assert_eq!(corrupted + flagged, 120);
        // and most are read (the messages were intact), not refused.
        assert!(flagged > 60, "{flagged} flagged, {corrupted} refused");
    }

    #[test]
    fn a_damaged_index_entry_and_summary_are_named_and_the_messages_still_read() {
        let b = two_channel_log();
        let recs = records(&b);
        let first_index = recs.iter().find(|r| r.0 == 0x07).unwrap();
        // The log time of its first entry (after channel id u16 and the array length u32).
        let mut c = b.clone();
        c[first_index.1 + 9 + 6] ^= 0x04;
        let ch = check(&c).unwrap();
        let (why, n) = ch.index_damage.clone().unwrap();
        assert_eq!(n, 1);
        assert!(why.contains(&format!("byte {}", first_index.1)), "{why}");
        assert!(ch.damage().unwrap().contains("not used"));
        assert_eq!(ch.valid_len, c.len());
        // A flipped byte in the summary's statistics: the CRC says so.
        let stats = recs.iter().find(|r| r.0 == 0x0B).unwrap();
        let mut c = b.clone();
        c[stats.1 + 9] ^= 0x01;
        let ch = check(&c).unwrap();
        assert_eq!(ch.summary_damage.as_deref(), Some("its CRC differs"));
        assert!(ch.index_damage.is_none());
    }
}
