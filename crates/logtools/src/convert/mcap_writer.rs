//! The MCAP writer of `quadd convert`: chunked, zstd-compressed, indexed, built for throughput.
//!
//! It writes what `mcap::Writer` writes for the converter — header, schemas and channels (in
//! the chunk of their first message and again in the summary), message records in zstd chunks
//! with their chunk CRC, message indexes after each chunk, a metadata record, the data-end
//! record with the data-section CRC, a summary (schemas, channels, statistics, chunk indexes,
//! metadata index) with summary offsets and its CRC, and the footer — but builds each chunk's
//! records in one reused buffer and compresses a whole chunk with one zstd call, where
//! `mcap::Writer` streams every field of every record through the compressor (≈ 7 stream calls
//! per message, which were a quarter of the conversion's time).
//!
//! **Threads.** The producer (the decoding thread) only queues messages: an item and a byte
//! string each ([`McapOut::message`]), in batches of one chunk's messages. Worker threads
//! (`quadd-convert-K`) turn a batch into its chunk — each message's data from the item by the
//! [`Encode`] implementation (for `quadd convert`, the JSON: the largest cost of a conversion),
//! the records, the message index — and compress it; the output thread (`quadd-convert-out`)
//! writes the chunks in batch order. So decoding, JSON and compression run on every core at
//! once. A chunk holds a fixed number of messages, so the file is the same bytes for any
//! number of workers and any timing (test `the_file_is_the_same_bytes_for_any_number_of_workers`).
//! Batches and chunk buffers go back and forth through bounded channels and are reused, so the
//! writer allocates nothing per message and holds a bounded number of chunks (per worker: one
//! queued, one being built, one finished).
//!
//! Record layouts are the MCAP specification's (<https://mcap.dev/spec>): little-endian
//! integers, `u32`-length-prefixed strings, byte arrays and maps, opcode + `u64` length
//! before each record.

use std::collections::BTreeMap;
use std::io::{self, Write};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

/// The MCAP magic, at both ends of the file.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Finished chunk buffers kept per worker for reuse.
const IN_FLIGHT: usize = 2;

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

fn put_u16(b: &mut Vec<u8>, v: u16) {
    b.extend_from_slice(&v.to_le_bytes());
}
fn put_u32(b: &mut Vec<u8>, v: u32) {
    b.extend_from_slice(&v.to_le_bytes());
}
fn put_u64(b: &mut Vec<u8>, v: u64) {
    b.extend_from_slice(&v.to_le_bytes());
}
fn put_str(b: &mut Vec<u8>, s: &str) {
    put_bytes(b, s.as_bytes());
}
fn put_bytes(b: &mut Vec<u8>, s: &[u8]) {
    put_u32(b, s.len() as u32);
    b.extend_from_slice(s);
}
fn put_map(b: &mut Vec<u8>, m: &BTreeMap<String, String>) {
    let at = b.len();
    put_u32(b, 0);
    for (k, v) in m {
        put_str(b, k);
        put_str(b, v);
    }
    let n = (b.len() - at - 4) as u32;
    b[at..at + 4].copy_from_slice(&n.to_le_bytes());
}

/// Starts a record of opcode `op` in `b`; returns where its length goes ([`end_record`]).
fn begin_record(b: &mut Vec<u8>, op: u8) -> usize {
    b.push(op);
    put_u64(b, 0);
    b.len()
}

/// Fills in the length of the record whose content starts at `content`.
fn end_record(b: &mut [u8], content: usize) {
    let n = (b.len() - content) as u64;
    b[content - 8..content].copy_from_slice(&n.to_le_bytes());
}

fn schema_record(b: &mut Vec<u8>, id: u16, name: &str, encoding: &str, data: &[u8]) {
    let c = begin_record(b, op::SCHEMA);
    put_u16(b, id);
    put_str(b, name);
    put_str(b, encoding);
    put_bytes(b, data);
    end_record(b, c);
}

fn channel_record(b: &mut Vec<u8>, id: u16, schema: u16, topic: &str, encoding: &str) {
    let c = begin_record(b, op::CHANNEL);
    put_u16(b, id);
    put_u16(b, schema);
    put_str(b, topic);
    put_str(b, encoding);
    put_map(b, &BTreeMap::new());
    end_record(b, c);
}

/// A chunk being built on a worker (and back, emptied, for reuse).
#[derive(Debug, Default)]
struct Chunk {
    /// The uncompressed records.
    records: Vec<u8>,
    /// First and last log time [ns].
    bounds: Option<(u64, u64)>,
    /// Per channel id: (log time, offset of the message record in `records`).
    index: Vec<Vec<(u64, u64)>>,
    /// The channel ids with entries in `index`, in order of first use.
    channels: Vec<u16>,
    /// `records` zstd-compressed.
    compressed: Vec<u8>,
    /// CRC-32 of `records`.
    crc: u32,
}

impl Chunk {
    fn clear(&mut self) {
        self.records.clear();
        self.bounds = None;
        for &c in &self.channels {
            self.index[usize::from(c)].clear();
        }
        self.channels.clear();
        self.compressed.clear();
    }

    /// Appends a message record whose data `write` appends.
    fn message(
        &mut self,
        channel: u16,
        sequence: u32,
        time_ns: u64,
        write: impl FnOnce(&mut Vec<u8>),
    ) {
        let offset = self.records.len() as u64;
        let content = begin_record(&mut self.records, op::MESSAGE);
        put_u16(&mut self.records, channel);
        put_u32(&mut self.records, sequence);
        put_u64(&mut self.records, time_ns);
        put_u64(&mut self.records, time_ns);
        write(&mut self.records);
        end_record(&mut self.records, content);
        let ch = usize::from(channel);
        if self.index.len() <= ch {
            self.index.resize_with(ch + 1, Vec::new);
        }
        if self.index[ch].is_empty() {
            self.channels.push(channel);
        }
        self.index[ch].push((time_ns, offset));
        self.bounds = Some(widen(self.bounds, time_ns));
    }
}

/// `bounds` widened to include `t`.
fn widen(bounds: Option<(u64, u64)>, t: u64) -> (u64, u64) {
    bounds.map_or((t, t), |(a, b)| (a.min(t), b.max(t)))
}

/// Turns the messages queued with [`McapOut::message`] into their bytes, on the worker
/// threads: each worker has its own clone (its own scratch buffers).
pub trait Encode: Clone + Send + 'static {
    /// What the producer queues per message (with a byte string, [`McapOut::message`]).
    type Item: Send + 'static;
    /// Appends the data of the message `item`, queued with the bytes `data`, to `out`.
    fn encode(&mut self, item: &Self::Item, data: &[u8], out: &mut Vec<u8>);
}

/// One message queued in a [`Batch`].
struct Queued<T> {
    channel: u16,
    sequence: u32,
    time_ns: u64,
    item: T,
    /// Its bytes in [`Batch::data`].
    data: (usize, usize),
}

/// The messages of one chunk, as the producer queued them, on their way to a worker (and
/// back, emptied, for reuse).
struct Batch<T> {
    messages: Vec<Queued<T>>,
    data: Vec<u8>,
    /// Schema and channel records (serialized) ...
    records: Vec<u8>,
    /// ... each `(before message k, start, end)` in `records`: where it goes in the chunk.
    records_at: Vec<(usize, usize, usize)>,
}

impl<T> Batch<T> {
    fn new(capacity: usize) -> Self {
        Self {
            messages: Vec::with_capacity(capacity),
            data: Vec::new(),
            records: Vec::new(),
            records_at: Vec::new(),
        }
    }

    fn clear(&mut self) {
        self.messages.clear();
        self.data.clear();
        self.records.clear();
        self.records_at.clear();
    }
}

/// A worker: builds each batch's chunk (the encoder's bytes in message records, in order, with
/// the schema and channel records where they were added), compresses it and hands it to the
/// output thread; the emptied batch goes back to the producer.
fn worker<E: Encode>(
    mut encoder: E,
    level: i32,
    batches: &Receiver<Batch<E::Item>>,
    spare_batches: &SyncSender<Batch<E::Item>>,
    done: &SyncSender<io::Result<Chunk>>,
    spare_chunks: &Receiver<Chunk>,
) {
    let mut compressor = match zstd::bulk::Compressor::new(level) {
        Ok(c) => c,
        Err(e) => {
            let _ = done.send(Err(e));
            return;
        }
    };
    for mut batch in batches {
        let mut c = spare_chunks.try_recv().unwrap_or_default();
        let mut raw = batch.records_at.iter().peekable();
        for (k, m) in batch.messages.iter().enumerate() {
            while let Some(&(_, a, b)) = raw.next_if(|r| r.0 == k) {
                c.records.extend_from_slice(&batch.records[a..b]);
            }
            let data = &batch.data[m.data.0..m.data.1];
            c.message(m.channel, m.sequence, m.time_ns, |out| {
                encoder.encode(&m.item, data, out);
            });
        }
        for &(_, a, b) in raw {
            c.records.extend_from_slice(&batch.records[a..b]);
        }
        c.compressed
            .reserve(zstd::zstd_safe::compress_bound(c.records.len()));
        let res = compressor.compress_to_buffer(&c.records, &mut c.compressed);
        c.crc = crc32fast::hash(&c.records);
        batch.clear();
        // The producer may have finished; then the buffer is not needed.
        let _ = spare_batches.try_send(batch);
        if done.send(res.map(|_| c)).is_err() {
            return;
        }
    }
}

/// What the output thread is asked to do, in file order.
enum Job {
    /// The next chunk is the next one worker `k` finishes.
    Chunk(usize),
    /// A metadata record (serialized) and its name, for the metadata index.
    Metadata(Vec<u8>, String),
    /// The summary's schema, channel and statistics records (serialized): write the data end,
    /// the summary and the footer.
    Finish(Vec<u8>, Vec<u8>, Vec<u8>),
}

/// The file side, on the output thread: position, data-section CRC, the indexes for the
/// summary.
struct Sink<W: Write> {
    out: W,
    pos: u64,
    crc: crc32fast::Hasher,
    chunk_indexes: Vec<u8>,
    metadata_indexes: Vec<u8>,
    scratch: Vec<u8>,
}

impl<W: Write> Sink<W> {
    fn write(&mut self, b: &[u8]) -> io::Result<()> {
        self.out.write_all(b)?;
        self.crc.update(b);
        self.pos += b.len() as u64;
        Ok(())
    }

    /// Writes the compressed chunk `c`, its message indexes, and notes its chunk index.
    fn chunk(&mut self, c: &Chunk) -> io::Result<()> {
        let Some((start, end)) = c.bounds else {
            return Ok(());
        };
        let chunk_start = self.pos;
        let mut h = std::mem::take(&mut self.scratch);
        h.clear();
        let content = begin_record(&mut h, op::CHUNK);
        put_u64(&mut h, start);
        put_u64(&mut h, end);
        put_u64(&mut h, c.records.len() as u64);
        put_u32(&mut h, c.crc);
        put_str(&mut h, "zstd");
        put_u64(&mut h, c.compressed.len() as u64);
        let len = (h.len() - content + c.compressed.len()) as u64;
        h[content - 8..content].copy_from_slice(&len.to_le_bytes());
        let res = self.write(&h).and_then(|()| self.write(&c.compressed));
        if res.is_err() {
            self.scratch = h;
            return res;
        }
        let chunk_length = self.pos - chunk_start;
        // Message indexes, one record per channel of the chunk.
        h.clear();
        let index_start = self.pos;
        let mut offsets = Vec::with_capacity(c.channels.len());
        for &ch in &c.channels {
            offsets.push((ch, index_start + h.len() as u64));
            let rc = begin_record(&mut h, op::MESSAGE_INDEX);
            put_u16(&mut h, ch);
            let entries = &c.index[usize::from(ch)];
            put_u32(&mut h, (entries.len() * 16) as u32);
            for &(t, o) in entries {
                put_u64(&mut h, t);
                put_u64(&mut h, o);
            }
            end_record(&mut h, rc);
        }
        let res = self.write(&h);
        self.scratch = h;
        res?;
        let b = &mut self.chunk_indexes;
        let rc = begin_record(b, op::CHUNK_INDEX);
        put_u64(b, start);
        put_u64(b, end);
        put_u64(b, chunk_start);
        put_u64(b, chunk_length);
        put_u32(b, (offsets.len() * 10) as u32);
        for (ch, o) in offsets {
            put_u16(b, ch);
            put_u64(b, o);
        }
        put_u64(b, self.pos - index_start);
        put_str(b, "zstd");
        put_u64(b, c.compressed.len() as u64);
        put_u64(b, c.records.len() as u64);
        end_record(b, rc);
        Ok(())
    }

    fn metadata(&mut self, record: &[u8], name: &str) -> io::Result<()> {
        let offset = self.pos;
        self.write(record)?;
        let b = &mut self.metadata_indexes;
        let rc = begin_record(b, op::METADATA_INDEX);
        put_u64(b, offset);
        put_u64(b, record.len() as u64);
        put_str(b, name);
        end_record(b, rc);
        Ok(())
    }

    fn finish(&mut self, schemas: &[u8], channels: &[u8], statistics: &[u8]) -> io::Result<()> {
        let mut b = Vec::new();
        let rc = begin_record(&mut b, op::DATA_END);
        put_u32(&mut b, self.crc.clone().finalize());
        end_record(&mut b, rc);
        self.write(&b)?;
        // The summary, with its own CRC from here.
        self.crc = crc32fast::Hasher::new();
        let summary_start = self.pos;
        let chunk_indexes = std::mem::take(&mut self.chunk_indexes);
        let metadata_indexes = std::mem::take(&mut self.metadata_indexes);
        let mut groups = Vec::new();
        for (opcode, bytes) in [
            (op::SCHEMA, schemas),
            (op::CHANNEL, channels),
            (op::STATISTICS, statistics),
            (op::CHUNK_INDEX, &chunk_indexes[..]),
            (op::METADATA_INDEX, &metadata_indexes[..]),
        ] {
            if !bytes.is_empty() {
                groups.push((opcode, self.pos, bytes.len() as u64));
                self.write(bytes)?;
            }
        }
        let summary_offset_start = self.pos;
        b.clear();
        for (opcode, start, len) in groups {
            let rc = begin_record(&mut b, op::SUMMARY_OFFSET);
            b.push(opcode);
            put_u64(&mut b, start);
            put_u64(&mut b, len);
            end_record(&mut b, rc);
        }
        b.push(op::FOOTER);
        put_u64(&mut b, 20);
        put_u64(&mut b, summary_start);
        put_u64(&mut b, summary_offset_start);
        self.write(&b)?;
        let summary_crc = self.crc.clone().finalize();
        self.write(&summary_crc.to_le_bytes())?;
        self.write(MAGIC)?;
        self.out.flush()
    }
}

fn output_thread<W: Write>(
    mut sink: Sink<W>,
    jobs: &Receiver<Job>,
    done: &[Receiver<io::Result<Chunk>>],
    spare_chunks: &[SyncSender<Chunk>],
) -> io::Result<W> {
    for job in jobs {
        match job {
            Job::Chunk(k) => {
                let Ok(c) = done[k].recv() else {
                    return Err(io::Error::other("an MCAP chunk worker stopped"));
                };
                let mut c = c?;
                sink.chunk(&c)?;
                c.clear();
                let _ = spare_chunks[k].try_send(c);
            }
            Job::Metadata(record, name) => sink.metadata(&record, &name)?,
            Job::Finish(schemas, channels, statistics) => {
                sink.finish(&schemas, &channels, &statistics)?;
                return Ok(sink.out);
            }
        }
    }
    Err(io::Error::other(
        "the converter stopped before finishing the MCAP file",
    ))
}

/// A chunked MCAP writer (see the [module docs](self)). Channel and schema ids are assigned
/// from 1 in order of creation; a chunk holds `chunk_messages` messages (the last one fewer),
/// so the file is the same bytes for any number of workers.
pub struct McapOut<W: Write + Send + 'static, E: Encode> {
    batch: Batch<E::Item>,
    chunk_messages: usize,
    /// Per worker: its batches.
    batches: Vec<SyncSender<Batch<E::Item>>>,
    spare_batches: Receiver<Batch<E::Item>>,
    /// The worker the next batch goes to.
    next_worker: usize,
    jobs: Option<SyncSender<Job>>,
    workers: Vec<JoinHandle<()>>,
    thread: Option<JoinHandle<io::Result<W>>>,
    schemas: Vec<u8>,
    channels: Vec<u8>,
    schema_count: u16,
    channel_count: u16,
    /// Messages per channel id.
    counts: Vec<u64>,
    messages: u64,
    chunks: u32,
    bounds: Option<(u64, u64)>,
    metadata_count: u32,
}

impl<W: Write + Send + 'static, E: Encode> std::fmt::Debug for McapOut<W, E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapOut")
            .field("messages", &self.messages)
            .field("chunks", &self.chunks)
            .field("workers", &self.workers.len())
            .finish_non_exhaustive()
    }
}

/// Dropped unfinished (an error, a stop signal): the workers and the output thread are told
/// to stop and joined, so the writer `W` (a temporary file that removes itself) is gone when
/// the `McapOut` is.
impl<W: Write + Send + 'static, E: Encode> Drop for McapOut<W, E> {
    fn drop(&mut self) {
        self.stop_threads();
    }
}

impl<W: Write + Send + 'static, E: Encode> McapOut<W, E> {
    /// Starts the file in `out`: magic and header (`profile`, `library`); chunks of
    /// `chunk_messages` messages, encoded by clones of `encoder` on `workers` threads (at
    /// least 1) and compressed at zstd `level` there.
    pub fn new(
        mut out: W,
        profile: &str,
        library: &str,
        encoder: &E,
        workers: usize,
        chunk_messages: usize,
        level: i32,
    ) -> io::Result<Self> {
        let mut b = MAGIC.to_vec();
        let rc = begin_record(&mut b, op::HEADER);
        put_str(&mut b, profile);
        put_str(&mut b, library);
        end_record(&mut b, rc);
        out.write_all(&b)?;
        let mut crc = crc32fast::Hasher::new();
        crc.update(&b);
        let sink = Sink {
            out,
            pos: b.len() as u64,
            crc,
            chunk_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
            scratch: Vec::new(),
        };
        let workers = workers.max(1);
        let chunk_messages = chunk_messages.max(1);
        let (spare_tx, spare_batches) = sync_channel(2 * workers + 1);
        let mut batches = Vec::with_capacity(workers);
        let mut done_rx = Vec::with_capacity(workers);
        let mut spare_chunk_tx = Vec::with_capacity(workers);
        let mut handles = Vec::with_capacity(workers);
        for k in 0..workers {
            let (batch_tx, batch_rx) = sync_channel::<Batch<E::Item>>(1);
            let (done_tx, done) = sync_channel(1);
            let (chunk_tx, chunk_rx) = sync_channel(IN_FLIGHT + 1);
            let enc = encoder.clone();
            let spare = spare_tx.clone();
            let h = std::thread::Builder::new()
                .name(format!("quadd-convert-{k}"))
                .spawn(move || worker(enc, level, &batch_rx, &spare, &done_tx, &chunk_rx))?;
            batches.push(batch_tx);
            done_rx.push(done);
            spare_chunk_tx.push(chunk_tx);
            handles.push(h);
        }
        // Every job is at most one chunk ahead of the workers' results.
        let (jobs, jobs_rx) = sync_channel(4 * workers + 4);
        let thread = std::thread::Builder::new()
            .name("quadd-convert-out".into())
            .spawn(move || output_thread(sink, &jobs_rx, &done_rx, &spare_chunk_tx))?;
        Ok(Self {
            batch: Batch::new(chunk_messages),
            chunk_messages,
            batches,
            spare_batches,
            next_worker: 0,
            jobs: Some(jobs),
            workers: handles,
            thread: Some(thread),
            schemas: Vec::new(),
            channels: Vec::new(),
            schema_count: 0,
            channel_count: 0,
            counts: Vec::new(),
            messages: 0,
            chunks: 0,
            bounds: None,
            metadata_count: 0,
        })
    }

    /// Tells the workers and the output thread to stop and joins them.
    fn stop_threads(&mut self) {
        self.batches.clear();
        self.jobs = None;
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// The output thread's error, once it stopped.
    fn failed(&mut self) -> io::Error {
        self.batches.clear();
        self.jobs = None;
        let res = self.thread.take().map(JoinHandle::join);
        self.stop_threads();
        match res {
            Some(Ok(Err(e))) => e,
            Some(Err(_)) => io::Error::other("the MCAP output thread panicked"),
            _ => io::Error::other("the MCAP output thread stopped"),
        }
    }

    fn send(&mut self, job: Job) -> io::Result<()> {
        let sent = self.jobs.as_ref().is_some_and(|j| j.send(job).is_ok());
        if sent { Ok(()) } else { Err(self.failed()) }
    }

    /// Places the serialized record `r` in the current chunk, before its next message.
    fn chunk_record(&mut self, r: impl FnOnce(&mut Vec<u8>)) {
        let b = &mut self.batch;
        let start = b.records.len();
        r(&mut b.records);
        b.records_at
            .push((b.messages.len(), start, b.records.len()));
    }

    /// Adds a schema; returns its id. Its record goes into the current chunk and the summary.
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        self.schema_count = self
            .schema_count
            .checked_add(1)
            .ok_or_else(|| io::Error::other("more than 65535 schemas"))?;
        let id = self.schema_count;
        self.chunk_record(|b| schema_record(b, id, name, encoding, data));
        schema_record(&mut self.schemas, id, name, encoding, data);
        Ok(id)
    }

    /// Adds a channel on `topic` with `schema` (no metadata); returns its id.
    pub fn add_channel(&mut self, schema: u16, topic: &str, encoding: &str) -> io::Result<u16> {
        self.channel_count = self
            .channel_count
            .checked_add(1)
            .ok_or_else(|| io::Error::other("more than 65535 channels"))?;
        let id = self.channel_count;
        self.chunk_record(|b| channel_record(b, id, schema, topic, encoding));
        channel_record(&mut self.channels, id, schema, topic, encoding);
        self.counts.resize(usize::from(id) + 1, 0);
        Ok(id)
    }

    /// Queues one message on `channel` (an id [`McapOut::add_channel`] returned), log and
    /// publish time `time_ns` [ns], whose data a worker's encoder makes from `item` and a copy
    /// of `data`.
    pub fn message(
        &mut self,
        channel: u16,
        sequence: u32,
        time_ns: u64,
        item: E::Item,
        data: &[u8],
    ) -> io::Result<()> {
        let b = &mut self.batch;
        let start = b.data.len();
        b.data.extend_from_slice(data);
        b.messages.push(Queued {
            channel,
            sequence,
            time_ns,
            item,
            data: (start, b.data.len()),
        });
        self.bounds = Some(widen(self.bounds, time_ns));
        if let Some(n) = self.counts.get_mut(usize::from(channel)) {
            *n += 1;
        }
        self.messages += 1;
        if b.messages.len() >= self.chunk_messages {
            self.ship()?;
        }
        Ok(())
    }

    /// Sends the current batch (if it holds a message) to the next worker, and the output
    /// thread the job of writing its chunk.
    fn ship(&mut self) -> io::Result<()> {
        if self.batch.messages.is_empty() {
            return Ok(());
        }
        let next = self
            .spare_batches
            .try_recv()
            .unwrap_or_else(|_| Batch::new(self.chunk_messages));
        let mut full = std::mem::replace(&mut self.batch, next);
        // Schema and channel records added after the last message start the next chunk.
        let k = full.messages.len();
        let tail: Vec<_> = full
            .records_at
            .iter()
            .filter(|r| r.0 >= k)
            .copied()
            .collect();
        for (_, a, b) in tail {
            let start = self.batch.records.len();
            self.batch.records.extend_from_slice(&full.records[a..b]);
            self.batch
                .records_at
                .push((0, start, self.batch.records.len()));
        }
        full.records_at.retain(|r| r.0 < k);
        let w = self.next_worker;
        self.next_worker = (w + 1) % self.batches.len().max(1);
        let sent = self.batches.get(w).is_some_and(|tx| tx.send(full).is_ok());
        if !sent {
            return Err(self.failed());
        }
        self.chunks += 1;
        self.send(Job::Chunk(w))
    }

    /// Writes a metadata record `name` (after the chunks so far).
    pub fn metadata(&mut self, name: &str, metadata: &BTreeMap<String, String>) -> io::Result<()> {
        self.ship()?;
        let mut b = Vec::new();
        let rc = begin_record(&mut b, op::METADATA);
        put_str(&mut b, name);
        put_map(&mut b, metadata);
        end_record(&mut b, rc);
        self.metadata_count += 1;
        self.send(Job::Metadata(b, name.into()))
    }

    /// Writes the last chunk, the data end, the summary and the footer; returns the output.
    pub fn finish(mut self) -> io::Result<W> {
        self.ship()?;
        // Schema and channel records not yet in a chunk (no message used them) still belong
        // to the data section: they are in the summary only, which readers accept.
        let mut stats = Vec::new();
        let rc = begin_record(&mut stats, op::STATISTICS);
        put_u64(&mut stats, self.messages);
        put_u16(&mut stats, self.schema_count);
        put_u32(&mut stats, u32::from(self.channel_count));
        put_u32(&mut stats, 0);
        put_u32(&mut stats, self.metadata_count);
        put_u32(&mut stats, self.chunks);
        let (start, end) = self.bounds.unwrap_or((0, 0));
        put_u64(&mut stats, start);
        put_u64(&mut stats, end);
        let used: Vec<(u16, u64)> = (1..=self.channel_count)
            .map(|id| (id, self.counts[usize::from(id)]))
            .collect();
        put_u32(&mut stats, (used.len() * 10) as u32);
        for (id, n) in used {
            put_u16(&mut stats, id);
            put_u64(&mut stats, n);
        }
        end_record(&mut stats, rc);
        let schemas = std::mem::take(&mut self.schemas);
        let channels = std::mem::take(&mut self.channels);
        self.send(Job::Finish(schemas, channels, stats))?;
        self.batches.clear();
        self.jobs = None;
        let res = self.thread.take().map(JoinHandle::join);
        self.stop_threads();
        match res {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(io::Error::other("the MCAP output thread panicked")),
            None => Err(io::Error::other("the MCAP output thread stopped")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::borrow::Cow;

    /// An output that fails once it has taken `limit` bytes.
    #[derive(Debug)]
    struct Failing {
        taken: usize,
        limit: usize,
    }

    /// The test encoder: the queued bytes, then the item's decimal digits.
    #[derive(Debug, Clone)]
    struct Raw;

    impl Encode for Raw {
        type Item = u64;
        fn encode(&mut self, item: &u64, data: &[u8], out: &mut Vec<u8>) {
            out.extend_from_slice(data);
            out.extend_from_slice(item.to_string().as_bytes());
        }
    }

    /// 5000 messages on 3 channels (schemas and a channel added mid-stream), in chunks of 64
    /// messages, written with `workers` workers.
    fn write_test_file(workers: usize) -> (Vec<u8>, BTreeMap<String, String>) {
        let mut w = McapOut::new(Vec::new(), "", "test", &Raw, workers, 64, 1).unwrap();
        let s1 = w.add_schema("a", "jsonschema", b"{}").unwrap();
        let s2 = w
            .add_schema("b", "jsonschema", b"{\"type\":\"object\"}")
            .unwrap();
        let mut chans = vec![
            w.add_channel(s1, "/a", "json").unwrap(),
            w.add_channel(s2, "/b", "json").unwrap(),
        ];
        for i in 0..5000u64 {
            if i == 1234 {
                chans.push(w.add_channel(s2, "/c", "json").unwrap());
            }
            let ch = chans[(i % 7 % 3) as usize % chans.len()];
            w.message(ch, i as u32, 1_000 + i * 10, i, b"{\"i\":")
                .unwrap();
        }
        let mut meta = BTreeMap::new();
        meta.insert("k".to_string(), "v".to_string());
        w.metadata("quadd.convert", &meta).unwrap();
        (w.finish().unwrap(), meta)
    }

    #[test]
    fn the_file_is_the_same_bytes_for_any_number_of_workers() {
        let (one, _) = write_test_file(1);
        for workers in [2, 3, 5] {
            assert!(write_test_file(workers).0 == one, "{workers} workers");
        }
    }

    impl Write for Failing {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            if self.taken + b.len() > self.limit {
                return Err(io::Error::other("disk full"));
            }
            self.taken += b.len();
            Ok(b.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn many_chunks_read_back_whole_through_the_summary_and_the_indexes() {
        // GIVEN 3 channels and 5000 messages in chunks of 64, written by 2 workers
        let (bytes, meta) = write_test_file(2);
        // THEN the strict linear reader gets every message in order, with its channel,
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(Result::unwrap)
            .collect();
        assert_eq!(msgs.len(), 5000);
        for (i, m) in msgs.iter().enumerate() {
            let i = i as u64;
            assert_eq!(m.log_time, 1_000 + i * 10);
            assert_eq!(m.sequence, i as u32);
            assert_eq!(m.data, Cow::from(format!("{{\"i\":{i}").into_bytes()));
            let k = (i % 7 % 3) as usize;
            let topic = if i < 1234 {
                ["/a", "/b", "/a"][k]
            } else {
                ["/a", "/b", "/c"][k]
            };
            assert_eq!(m.channel.topic, topic);
        }
        // ... the summary has the statistics, a chunk index per chunk and the metadata index,
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let st = summary.stats.clone().unwrap();
        assert_eq!(
            (st.message_count, st.channel_count, st.schema_count),
            (5000, 3, 2)
        );
        assert_eq!(st.chunk_count as usize, summary.chunk_indexes.len());
        assert_eq!(summary.chunk_indexes.len(), 5000_usize.div_ceil(64));
        assert_eq!(st.channel_message_counts.values().sum::<u64>(), 5000);
        assert_eq!(
            (st.message_start_time, st.message_end_time),
            (1_000, 1_000 + 49_990)
        );
        assert_eq!(summary.metadata_indexes.len(), 1);
        let md = summary.metadata_indexes[0].clone();
        let rec = mcap::read::metadata(&bytes, &md).unwrap();
        assert_eq!(rec.metadata, meta);
        // ... and every message index entry seeks to its message.
        let mut seen = 0;
        for ci in &summary.chunk_indexes {
            for (ch, entries) in summary.read_message_indexes(&bytes, ci).unwrap() {
                for e in entries {
                    let m = summary.seek_message(&bytes, ci, &e).unwrap();
                    assert_eq!(m.channel.id, ch.id);
                    assert_eq!(m.log_time, e.log_time);
                    seen += 1;
                }
            }
        }
        assert_eq!(seen, 5000);
    }

    #[test]
    fn a_failing_output_is_an_error_not_a_hang() {
        let out = Failing {
            taken: 0,
            limit: 10_000,
        };
        let mut w = McapOut::new(out, "", "test", &Raw, 2, 10, 1).unwrap();
        let s = w.add_schema("a", "jsonschema", b"{}").unwrap();
        let c = w.add_channel(s, "/a", "json").unwrap();
        let mut err = None;
        for i in 0..100_000u32 {
            if let Err(e) = w.message(c, i, u64::from(i), 0, &[b'x'; 100]) {
                err = Some(e);
                break;
            }
        }
        let e = match err {
            Some(e) => e,
            None => w.finish().unwrap_err(),
        };
        assert!(e.to_string().contains("disk full"), "{e}");
    }
}
