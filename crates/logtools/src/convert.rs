//! `quadd convert FILE.tlog [-o FILE.mcap]`: a MAVLink telemetry log to MCAP.
//!
//! **Input.** A `.tlog` as MAVProxy, QGroundControl, MAVExplorer and pymavlink write it: each
//! packet preceded by an 8-byte big-endian timestamp [µs since the UNIX epoch]; packets are
//! MAVLink 1 or 2 (signed or not) from any system and component ids.
//!
//! **Output.** One MCAP channel per message name, `/mavlink/<NAME>`, JSON messages with a JSON
//! Schema (`jsonschema`) generated from the dialect ([`dialect`]: ArduPilot's, which includes
//! `common`); fields under their MAVLink XML names in wire order, integers as JSON integers,
//! `float`/`double` as numbers (NaN and ±∞, MAVLink's "unknown", as `null`), `char[N]` as a
//! string up to its first NUL, arrays as arrays; MAVLink 2 extension fields a sender truncated
//! are 0, as on the wire. Each message also carries its frame header: `_sysid`, `_compid`,
//! `_seq`, `_mavlink` (1 or 2). Log and publish time are the tlog timestamp [ns]. Frames with a
//! message id the dialect does not know (their checksum cannot be checked) are kept when the
//! next record starts right after them, on `/mavlink/UNKNOWN` (`msgid`, the header, `payload`
//! as hex). Where ATTITUDE and LOCAL_POSITION_NED are present, `/pose` is written too
//! (`foxglove.PoseInFrame`, frame `ned`, quadd's convention: position NED [m] and the ZYX
//! Euler attitude as a body-FRD-to-NED quaternion), one per ATTITUDE once a position is known,
//! for the first system id that sends both. MCAP metadata `quadd.convert` records the source
//! and the counts. The writer follows [`quadd_log::recorder`]: zstd chunks, JSON + JSON Schema.
//!
//! **Nothing dropped.** Every record whose checksum verifies becomes one message; per-name
//! counts in and out are reported and equal. Bytes that do not belong to a valid record
//! (line noise in the file, a damaged record) are skipped and counted as corrupt: the reader
//! re-synchronises byte by byte on the next position where an 8-byte timestamp is followed by
//! a frame with a valid checksum. A tlog has no chunks: each record carries its own MAVLink
//! checksum, so damage costs only the records it touches and the rest is kept. A file cut
//! short inside its last record (the writer was killed, the disk filled) is truncation, not
//! damage: that record's bytes are reported apart (`truncated_bytes`, "truncated" in the
//! summary), and everything before it is converted.
//!
//! A file without a single valid record is not a tlog: exit 2, and no output is left behind.
//! A progress line ([`quadd_process::progress`]) is drawn on stderr when stderr is a terminal.
//!
//! **Throughput.** The calling thread reads, checks and decodes the records and queues one
//! item per message; JSON, chunk building and zstd (level 1) run on worker threads, one per
//! core, and the file output on one more ([`mcap_writer`]). The JSON is written with
//! fixed-size copies ([`json`]) in the bytes `serde_json` writes (shortest round-trip floats,
//! by the `zmij` formatter `serde_json` itself calls). Measured with
//!
//! ```text
//! .venv/bin/python py/bench/bench_convert.py BASE/quadd target/release/quadd --runs 5
//! ```
//!
//! (the pymavlink tlog of `tests/e2e/tlog_check.py write` repeated to 100 MB, the old and the
//! new binary interleaved, medians) on this project's 2-core machine while three other builds
//! ran (load average 5–6): 1.41 s of CPU for the 100 MB (71 MB/s of CPU; the sequential
//! writer before: 1.44 s), of which the decoding thread 0.42 s (0.1 s of it the dynamic
//! loader at start-up, OpenCV's libraries) and the JSON workers 0.95 s, so on two free cores
//! the wall time is bounded by ≈ 0.7 s (≈ 140 MB/s); under that load the wall time is the
//! CPU share the process gets (2.3 s, 44 MB/s, both binaries). What the CPU does now: float
//! formatting (`zmij`, ≈ 15 %), the JSON around it, zstd (≈ 20 %), the checksum (≈ 6 %,
//! `mavlink_crc`, four bytes per step), the start-up (≈ 7 %).

pub mod dialect;
mod json;
pub mod mcap_writer;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};
use std::time::Instant;

use quadd_files::AtomicFile;

use serde_json::{Value, json};

use dialect::{CType, MessageDef};
use json::Json;
use quadd_log::topics::PoseSample;
use quadd_process::progress::{Progress, Unit};
use quadd_process::{CommandError, Outcome};

/// Start-of-frame marker of MAVLink 2.
const STX_V2: u8 = 0xFD;
/// Start-of-frame marker of MAVLink 1.
const STX_V1: u8 = 0xFE;
/// Bytes of the tlog timestamp before each frame.
const TS_LEN: usize = 8;
/// MAVLink 2 header length including the marker [bytes].
const V2_HEADER: usize = 10;
/// MAVLink 1 header length including the marker [bytes].
const V1_HEADER: usize = 6;
/// MAVLink 2 signature trailer [bytes].
const SIGNATURE_LEN: usize = 13;
/// The longest record: timestamp + signed MAVLink 2 frame of 255 payload bytes.
const MAX_RECORD: usize = TS_LEN + V2_HEADER + 255 + 2 + SIGNATURE_LEN;
/// Bytes read from the file at a time.
const READ_BLOCK: usize = 4 << 20;
/// Messages per MCAP chunk (≈ 3–4 MiB of JSON for a flight log's mix).
const CHUNK_MESSAGES: usize = 16_384;
/// zstd level of the output (fast: convert is I/O- and JSON-bound).
const ZSTD_LEVEL: i32 = 1;
/// Latest tlog timestamp converted [µs since the epoch]: MCAP times are u64 nanoseconds, so a
/// later one (2⁶³ µs, 2⁶⁴ − 1 µs: a damaged or uninitialised clock) has no MCAP time. Such
/// records are counted (`bad_timestamps`) and not converted, never saturated.
pub const MAX_TIMESTAMP_US: u64 = u64::MAX / 1000;
/// Topic of frames with an id the dialect does not know.
pub const UNKNOWN_TOPIC: &str = "/mavlink/UNKNOWN";

/// A conversion failure.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    /// The input cannot be read (exit 2).
    #[error("{path}: {source}")]
    Input {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The input holds no valid tlog record (exit 2).
    #[error(
        "{path}: not a MAVLink telemetry log (.tlog): no 8-byte timestamp followed by a valid \
         MAVLink frame in {bytes} bytes"
    )]
    NotTlog {
        /// The file.
        path: PathBuf,
        /// Its size [B].
        bytes: u64,
    },
    /// The output cannot be written (exit 1; exit 2 when it is a device that refuses the
    /// bytes, `/dev/full`: the argument is wrong, not the run).
    #[error("{path}: {source}")]
    Output {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// SIGINT/SIGTERM/SIGHUP stopped the conversion; the output was left as it was.
    #[error(
        "{path}: stopped by signal {signal} before the conversion was complete; left as it was"
    )]
    Stopped {
        /// The output.
        path: PathBuf,
        /// The signal number.
        signal: i32,
    },
}

impl From<ConvertError> for CommandError {
    fn from(e: ConvertError) -> Self {
        match e {
            ConvertError::Input { .. } | ConvertError::NotTlog { .. } => {
                CommandError::Usage(e.to_string())
            }
            ConvertError::Output { path, source } => {
                quadd_process::paths::output_error(&path, source)
            }
            ConvertError::Stopped { .. } => CommandError::Usage(e.to_string()),
        }
    }
}

/// What a conversion read and wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ConvertStats {
    /// Input bytes.
    pub bytes: u64,
    /// Valid records read (known and unknown messages).
    pub records: u64,
    /// Records per message name read from the tlog (`UNKNOWN` for unknown ids).
    pub messages_in: BTreeMap<String, u64>,
    /// Messages per topic written (`/mavlink/<NAME>`, `/pose`).
    pub messages_out: BTreeMap<String, u64>,
    /// Bytes skipped because they belong to no valid record.
    pub corrupt_bytes: u64,
    /// Runs of skipped bytes (each a place where the reader lost and regained sync).
    pub corrupt_runs: u64,
    /// Bytes of an incomplete last record: the file was cut short (the writer was killed, the
    /// disk filled) inside it. Not counted in `corrupt_bytes`: everything before it converted.
    pub truncated_bytes: u64,
    /// MAVLink 1 records.
    pub mavlink1: u64,
    /// MAVLink 2 records.
    pub mavlink2: u64,
    /// Signed MAVLink 2 records (signature kept unverified: no key).
    pub signed: u64,
    /// `/pose` messages written.
    pub poses: u64,
    /// First and last record timestamp [µs since the epoch].
    pub time_range_us: Option<(u64, u64)>,
    /// Valid records whose timestamp is beyond [`MAX_TIMESTAMP_US`]: not converted (their
    /// messages are in neither `messages_in` nor `messages_out`), counted here.
    pub bad_timestamps: u64,
}

impl ConvertStats {
    /// The summary as JSON.
    pub fn json(&self) -> Value {
        json!({
            "bytes": self.bytes,
            "records": self.records,
            "messages_in": self.messages_in,
            "messages_out": self.messages_out,
            "corrupt_bytes": self.corrupt_bytes,
            "corrupt_runs": self.corrupt_runs,
            "truncated_bytes": self.truncated_bytes,
            "mavlink1": self.mavlink1,
            "mavlink2": self.mavlink2,
            "signed": self.signed,
            "poses": self.poses,
            "time_range_us": self.time_range_us.map(|(a, b)| [a, b]),
            "bad_timestamps": self.bad_timestamps,
        })
    }
}

/// One record found in the buffer.
#[derive(Debug, Clone, Copy)]
struct Record {
    /// Tlog timestamp [µs].
    t_us: u64,
    /// Offset of the frame marker in the buffer.
    frame: usize,
    /// Frame length (marker to end of checksum/signature).
    frame_len: usize,
    /// Offset of the payload in the buffer.
    payload: usize,
    /// Payload length on the wire (may be truncated, MAVLink 2).
    payload_len: usize,
    msgid: u32,
    sysid: u8,
    compid: u8,
    seq: u8,
    v2: bool,
    signed: bool,
    /// The dialect knows `msgid` (and the checksum verified).
    known: bool,
}

/// The frame header fields every converted message carries.
#[derive(Debug, Clone, Copy)]
struct FrameHeader {
    sysid: u8,
    compid: u8,
    seq: u8,
    /// MAVLink 2 (else 1).
    v2: bool,
}

impl Record {
    fn header(&self) -> FrameHeader {
        FrameHeader {
            sysid: self.sysid,
            compid: self.compid,
            seq: self.seq,
            v2: self.v2,
        }
    }
}

/// A converted message as the decoding thread queues it for the JSON workers.
#[derive(Debug, Clone, Copy)]
enum Item {
    /// Dialect message `MESSAGES[def]` from a frame with `header`; its wire payload (MAVLink 2
    /// may have truncated trailing zeros) is the queued data.
    Message { def: u16, header: FrameHeader },
    /// A `/pose` ([`write_pose_json`]'s arguments).
    Pose {
        t: f64,
        ns: u64,
        p: [f64; 3],
        q: [f64; 4],
    },
    /// Finished JSON, the queued data itself (`/mavlink/UNKNOWN`).
    Json,
}

/// The JSON of [`Item`]s, on the MCAP writer's workers ([`mcap_writer::Encode`]).
#[derive(Debug, Clone)]
struct JsonEncoder {
    /// The JSON of the message being written (as long as the longest the dialect can need).
    scratch: Vec<u8>,
    /// The payload being decoded, zero-extended to its message's full length.
    payload: [u8; 256],
}

impl JsonEncoder {
    fn new() -> Self {
        let longest = dialect::MESSAGES
            .iter()
            .map(max_message_json)
            .max()
            .unwrap_or(0);
        Self {
            scratch: vec![0; longest.max(MAX_POSE_JSON)],
            payload: [0; 256],
        }
    }
}

impl mcap_writer::Encode for JsonEncoder {
    type Item = Item;

    fn encode(&mut self, item: &Item, data: &[u8], out: &mut Vec<u8>) {
        let mut j = Json::new(&mut self.scratch);
        match *item {
            Item::Message { def, header } => {
                let Some(m) = dialect::MESSAGES.get(usize::from(def)) else {
                    return;
                };
                // The payload zero-extended to the full length.
                let n = data.len().min(m.len);
                self.payload[..n].copy_from_slice(&data[..n]);
                self.payload[n..m.len].fill(0);
                write_message_json(&mut j, m, header, &self.payload[..m.len]);
            }
            Item::Pose { t, ns, p, q } => write_pose_json(&mut j, t, ns, p, q),
            Item::Json => {
                out.extend_from_slice(data);
                return;
            }
        }
        let n = j.len();
        out.extend_from_slice(&self.scratch[..n]);
    }
}

/// What is at a position of the buffer.
enum Probe {
    /// A complete, valid record of this many bytes.
    Valid(Record),
    /// A record of an unknown message id, structurally complete (checksum not checkable).
    Unknown(Record),
    /// More bytes are needed to decide.
    NeedMore,
    /// Not a record.
    Invalid,
}

/// CRC-16/MCRF4XX (X.25 without the final inversion: reflected polynomial 0x8408, initial
/// 0xFFFF) tables for slicing by 4: `CRC_TABLES[k][i]` is the CRC register after byte `i`
/// followed by `k` zero bytes, from a zero register.
const CRC_TABLES: [[u16; 256]; 4] = {
    let mut t = [[0u16; 256]; 4];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u16;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0x8408
            } else {
                c >> 1
            };
            k += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut k = 1;
    while k < 4 {
        let mut i = 0;
        while i < 256 {
            let prev = t[k - 1][i];
            t[k][i] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            i += 1;
        }
        k += 1;
    }
    t
};

/// The MAVLink checksum of `data` (header after the marker, and payload) with the message's
/// `extra` CRC byte: what `mavlink::calculate_crc` computes, four bytes per step (that one,
/// bit by bit, was a tenth of the conversion's time).
fn mavlink_crc(data: &[u8], extra: u8) -> u16 {
    let t = &CRC_TABLES;
    let step = |crc: u16, b: u8| (crc >> 8) ^ t[0][usize::from((crc as u8) ^ b)];
    let mut crc = 0xFFFF_u16;
    let mut words = data.chunks_exact(4);
    for w in &mut words {
        let x = crc ^ u16::from_le_bytes([w[0], w[1]]);
        crc = t[3][usize::from(x as u8)]
            ^ t[2][usize::from(x >> 8)]
            ^ t[1][usize::from(w[2])]
            ^ t[0][usize::from(w[3])];
    }
    let crc = words.remainder().iter().fold(crc, |c, &b| step(c, b));
    step(crc, extra)
}

/// Looks for a record starting at `p` of `b`.
fn probe(b: &[u8], p: usize) -> Probe {
    let Some(&stx) = b.get(p + TS_LEN) else {
        return Probe::NeedMore;
    };
    let h = p + TS_LEN;
    let (hdr, v2) = match stx {
        STX_V2 => (V2_HEADER, true),
        STX_V1 => (V1_HEADER, false),
        _ => return Probe::Invalid,
    };
    if b.len() < h + hdr {
        return Probe::NeedMore;
    }
    let len = usize::from(b[h + 1]);
    let (msgid, sysid, compid, seq, signed) = if v2 {
        let flags = b[h + 2];
        if flags & !0x01 != 0 {
            return Probe::Invalid;
        }
        (
            u32::from_le_bytes([b[h + 7], b[h + 8], b[h + 9], 0]),
            b[h + 5],
            b[h + 6],
            b[h + 4],
            flags & 0x01 != 0,
        )
    } else {
        (u32::from(b[h + 5]), b[h + 3], b[h + 4], b[h + 2], false)
    };
    let body = h + hdr + len;
    let frame_len = hdr + len + 2 + if signed { SIGNATURE_LEN } else { 0 };
    if b.len() < h + frame_len {
        return Probe::NeedMore;
    }
    let mut ts = [0u8; 8];
    ts.copy_from_slice(&b[p..p + 8]);
    let rec = Record {
        t_us: u64::from_be_bytes(ts),
        frame: h,
        frame_len,
        payload: h + hdr,
        payload_len: len,
        msgid,
        sysid,
        compid,
        seq,
        v2,
        signed,
        known: false,
    };
    match dialect::message(msgid) {
        Some(def) => {
            let crc = u16::from_le_bytes([b[body], b[body + 1]]);
            if mavlink_crc(&b[h + 1..body], def.extra_crc) == crc && (v2 || len == def.base_len) {
                Probe::Valid(Record { known: true, ..rec })
            } else {
                Probe::Invalid
            }
        }
        None => Probe::Unknown(rec),
    }
}

/// Longest JSON [`write_message_json`] writes for `m` [bytes]: the header, then per field a
/// comma, its key and the longest value of its type ([`json::MAX_NUMBER`] per number, the
/// escaped string bound for `char[N]`).
fn max_message_json(m: &MessageDef) -> usize {
    let header = br#"{"_sysid":255,"_compid":255,"_seq":255,"_mavlink":2"#.len();
    let fields: usize = m
        .fields
        .iter()
        .map(|f| {
            let value = if f.string {
                json::max_string(f.count)
            } else if f.array {
                2 + f.count * (json::MAX_NUMBER + 1)
            } else {
                json::MAX_NUMBER
            };
            1 + f.key.len() + value
        })
        .sum();
    header + fields + 1
}

/// Longest JSON [`write_pose_json`] writes [bytes]: its fixed text and eight numbers, two
/// integers.
const MAX_POSE_JSON: usize = 160 + 10 * json::MAX_NUMBER;

/// Writes `m`'s payload `p` (zero-extended to the full length) as the JSON object of a
/// converted message into `j` (at least [`max_message_json`] bytes long).
fn write_message_json(j: &mut Json<'_>, m: &MessageDef, r: FrameHeader, p: &[u8]) {
    j.put(b"{\"_sysid\":");
    j.int(r.sysid);
    j.put(b",\"_compid\":");
    j.int(r.compid);
    j.put(b",\"_seq\":");
    j.int(r.seq);
    j.put(if r.v2 {
        b",\"_mavlink\":2"
    } else {
        b",\"_mavlink\":1"
    });
    for field in m.fields {
        j.byte(b',');
        j.put(field.key.as_bytes());
        let bytes = p.get(field.offset..field.offset + field.ty.size() * field.count);
        let Some(bytes) = bytes else {
            // Cannot happen: `p` has the full length.
            j.put(b"null");
            continue;
        };
        if field.string {
            let end = bytes.iter().position(|&c| c == 0).unwrap_or(bytes.len());
            j.string(&String::from_utf8_lossy(&bytes[..end]));
        } else if field.array {
            j.byte(b'[');
            for (i, e) in bytes.chunks_exact(field.ty.size()).enumerate() {
                if i > 0 {
                    j.byte(b',');
                }
                write_scalar(j, field.ty, e);
            }
            j.byte(b']');
        } else {
            write_scalar(j, field.ty, bytes);
        }
    }
    j.byte(b'}');
}

/// One little-endian scalar of type `ty` from `e` (exactly its size) as JSON.
fn write_scalar(j: &mut Json<'_>, ty: CType, e: &[u8]) {
    // Fixed-size reads (a short slice, which cannot happen, reads as 0): no length-dependent
    // copy per field.
    fn le<const N: usize>(e: &[u8]) -> [u8; N] {
        e.first_chunk::<N>().copied().unwrap_or([0; N])
    }
    match ty {
        CType::U8 => j.int(le::<1>(e)[0]),
        CType::I8 => j.int(i8::from_le_bytes(le(e))),
        CType::U16 => j.int(u16::from_le_bytes(le(e))),
        CType::I16 => j.int(i16::from_le_bytes(le(e))),
        CType::U32 => j.int(u32::from_le_bytes(le(e))),
        CType::I32 => j.int(i32::from_le_bytes(le(e))),
        CType::U64 => j.int(u64::from_le_bytes(le(e))),
        CType::I64 => j.int(i64::from_le_bytes(le(e))),
        CType::F32 => j.f32(f32::from_le_bytes(le(e))),
        CType::F64 => j.f64(f64::from_le_bytes(le(e))),
        CType::Char => {
            // A lone `char` (not an array): a one-character string.
            let c = le::<1>(e);
            let end = usize::from(c[0] != 0);
            j.string(&String::from_utf8_lossy(&c[..end]));
        }
    }
}

/// Writes `/pose` as `foxglove.PoseInFrame` (plus quadd's `t` [s]) into `j` (at least
/// [`MAX_POSE_JSON`] bytes long), as [`quadd_log::recorder`] writes it: `timestamp` from `ns` [ns
/// since the epoch], position NED [m], orientation `xyzw`. The bytes are those `serde_json`
/// writes for the same object (test `pose_json_is_serde_json_s`), without its per-key
/// escaping.
fn write_pose_json(j: &mut Json<'_>, t: f64, ns: u64, p: [f64; 3], q: [f64; 4]) {
    j.put(b"{\"t\":");
    j.f64(t);
    j.put(b",\"timestamp\":{\"sec\":");
    j.int(ns / 1_000_000_000);
    j.put(b",\"nsec\":");
    j.int((ns % 1_000_000_000) as u32);
    j.put(b"},\"frame_id\":\"ned\",\"pose\":{\"position\":{\"x\":");
    j.f64(p[0]);
    j.put(b",\"y\":");
    j.f64(p[1]);
    j.put(b",\"z\":");
    j.f64(p[2]);
    j.put(b"},\"orientation\":{\"x\":");
    j.f64(q[0]);
    j.put(b",\"y\":");
    j.f64(q[1]);
    j.put(b",\"z\":");
    j.f64(q[2]);
    j.put(b",\"w\":");
    j.f64(q[3]);
    j.put(b"}}}");
}

/// Message id of ATTITUDE.
const ATTITUDE_ID: u32 = 30;
/// Message id of LOCAL_POSITION_NED.
const LOCAL_POSITION_NED_ID: u32 = 32;

/// The latest attitude/position of the pose system.
#[derive(Debug)]
struct PoseState {
    /// The system `/pose` follows (the first to send both messages).
    system: Option<u8>,
    attitude_seen: [bool; 256],
    position_seen: [bool; 256],
    /// LOCAL_POSITION_NED x, y, z [m] of the pose system.
    position: [f64; 3],
    /// Payload offsets of LOCAL_POSITION_NED x, y, z and ATTITUDE roll, pitch, yaw (`f32`s),
    /// from the dialect table.
    position_at: [Option<usize>; 3],
    attitude_at: [Option<usize>; 3],
}

/// The payload offsets of the `f32` fields `names` of message `id`.
fn f32_offsets(id: u32, names: [&str; 3]) -> [Option<usize>; 3] {
    names.map(|name| {
        dialect::message(id)?
            .fields
            .iter()
            .find(|f| f.name == name && f.ty == CType::F32 && f.count == 1)
            .map(|f| f.offset)
    })
}

/// The MCAP side of a conversion.
struct Output {
    mcap: mcap_writer::McapOut<BufWriter<AtomicFile>, JsonEncoder>,
    path: PathBuf,
    /// Channel id per dialect message index (0: not yet created).
    channels: Vec<u16>,
    unknown_channel: Option<u16>,
    pose_channel: Option<u16>,
    /// Per dialect message index: written.
    counts: Vec<u64>,
    unknown_count: u64,
    sequence: u32,
    t0_us: Option<u64>,
    pose: PoseState,
    poses: u64,
    /// The ATTITUDE or LOCAL_POSITION_NED payload being read for `/pose`, zero-extended.
    payload: [u8; 256],
}

impl Output {
    fn err(&self, source: std::io::Error) -> ConvertError {
        ConvertError::Output {
            path: self.path.clone(),
            source,
        }
    }

    fn channel_for(&mut self, idx: usize, m: &MessageDef) -> Result<u16, ConvertError> {
        if self.channels[idx] != 0 {
            return Ok(self.channels[idx]);
        }
        let schema = serde_json::to_vec(&dialect::schema(m)).unwrap_or_default();
        let res = self
            .mcap
            .add_schema(&format!("mavlink.{}", m.name), "jsonschema", &schema);
        let sid = res.map_err(|e| self.err(e))?;
        let topic = format!("/mavlink/{}", m.name);
        let res = self.mcap.add_channel(sid, &topic, "json");
        let ch = res.map_err(|e| self.err(e))?;
        self.channels[idx] = ch;
        Ok(ch)
    }

    /// Queues one message `item` with `data` on `channel` at `t_us` [µs].
    fn queue(
        &mut self,
        channel: u16,
        t_us: u64,
        item: Item,
        data: &[u8],
    ) -> Result<(), ConvertError> {
        self.sequence = self.sequence.wrapping_add(1);
        let ns = t_us.saturating_mul(1000);
        let res = self.mcap.message(channel, self.sequence, ns, item, data);
        res.map_err(|e| self.err(e))
    }

    fn record(&mut self, b: &[u8], r: &Record) -> Result<(), ConvertError> {
        self.t0_us.get_or_insert(r.t_us);
        let idx = if r.known {
            dialect::message_index(r.msgid)
        } else {
            None
        };
        let Some((idx, m)) = idx.and_then(|i| dialect::MESSAGES.get(i).map(|m| (i, m))) else {
            return self.unknown(b, r);
        };
        let n = r.payload_len.min(m.len);
        let wire = &b[r.payload..r.payload + n];
        let ch = self.channel_for(idx, m)?;
        let item = Item::Message {
            def: idx as u16,
            header: r.header(),
        };
        self.queue(ch, r.t_us, item, wire)?;
        self.counts[idx] += 1;
        if m.id == ATTITUDE_ID || m.id == LOCAL_POSITION_NED_ID {
            // The payload zero-extended to the full length (MAVLink 2 truncates trailing zeros).
            self.payload[..n].copy_from_slice(wire);
            self.payload[n..m.len].fill(0);
            self.update_pose(m, r)?;
        }
        Ok(())
    }

    fn unknown_channel(&mut self) -> Result<u16, ConvertError> {
        if let Some(c) = self.unknown_channel {
            return Ok(c);
        }
        let schema = json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "mavlink.UNKNOWN",
            "description": "a frame whose message id the ardupilotmega dialect does not know (checksum not checked)",
            "type": "object",
            "properties": {
                "_sysid": {"type": "integer", "minimum": 0, "maximum": 255},
                "_compid": {"type": "integer", "minimum": 0, "maximum": 255},
                "_seq": {"type": "integer", "minimum": 0, "maximum": 255},
                "_mavlink": {"type": "integer", "minimum": 1, "maximum": 2},
                "msgid": {"type": "integer", "minimum": 0, "maximum": 16_777_215},
                "payload": {"type": "string", "description": "payload bytes as lower-case hex"}},
            "required": ["_sysid", "_compid", "_seq", "_mavlink", "msgid", "payload"],
            "additionalProperties": false});
        let bytes = serde_json::to_vec(&schema).unwrap_or_default();
        let res = self
            .mcap
            .add_schema("mavlink.UNKNOWN", "jsonschema", &bytes);
        let sid = res.map_err(|e| self.err(e))?;
        let res = self.mcap.add_channel(sid, UNKNOWN_TOPIC, "json");
        let c = res.map_err(|e| self.err(e))?;
        self.unknown_channel = Some(c);
        Ok(c)
    }

    fn unknown(&mut self, b: &[u8], r: &Record) -> Result<(), ConvertError> {
        let ch = self.unknown_channel()?;
        let payload = &b[r.payload..r.payload + r.payload_len];
        let mut hex = String::with_capacity(payload.len() * 2);
        for byte in payload {
            let _ = std::fmt::Write::write_fmt(&mut hex, format_args!("{byte:02x}"));
        }
        let v = json!({"_sysid": r.sysid, "_compid": r.compid, "_seq": r.seq,
                       "_mavlink": if r.v2 { 2 } else { 1 }, "msgid": r.msgid, "payload": hex});
        let text = serde_json::to_vec(&v).unwrap_or_default();
        self.queue(ch, r.t_us, Item::Json, &text)?;
        self.unknown_count += 1;
        Ok(())
    }

    fn pose_channel(&mut self) -> Result<u16, ConvertError> {
        if let Some(c) = self.pose_channel {
            return Ok(c);
        }
        let bytes = serde_json::to_vec(&quadd_log::recorder::pose_schema()).unwrap_or_default();
        let res = self
            .mcap
            .add_schema("foxglove.PoseInFrame", "jsonschema", &bytes);
        let sid = res.map_err(|e| self.err(e))?;
        let res = self
            .mcap
            .add_channel(sid, quadd_log::topics::POSE.log, "json");
        let c = res.map_err(|e| self.err(e))?;
        self.pose_channel = Some(c);
        Ok(c)
    }

    /// Updates the pose state with message `m` (its payload in `self.payload`), and writes a
    /// `/pose` for an ATTITUDE of the pose system once its position is known.
    fn update_pose(&mut self, m: &MessageDef, r: &Record) -> Result<(), ConvertError> {
        let p = &self.payload;
        let f32_at = |at: Option<usize>| -> f64 {
            at.and_then(|o| p.get(o..o + 4)).map_or(f64::NAN, |b| {
                f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            })
        };
        let [px, py, pz] = self.pose.position_at;
        let [roll, pitch, yaw] = self.pose.attitude_at;
        let s = usize::from(r.sysid);
        match m.id {
            LOCAL_POSITION_NED_ID => {
                self.pose.position_seen[s] = true;
                if self.pose.system.is_none() && self.pose.attitude_seen[s] {
                    self.pose.system = Some(r.sysid);
                }
                if self.pose.system == Some(r.sysid) {
                    self.pose.position = [f32_at(px), f32_at(py), f32_at(pz)];
                }
                Ok(())
            }
            ATTITUDE_ID => {
                self.pose.attitude_seen[s] = true;
                if self.pose.system.is_none() && self.pose.position_seen[s] {
                    // The position arrived before this system's first attitude: it is used
                    // from the next LOCAL_POSITION_NED on.
                    self.pose.system = Some(r.sysid);
                    return Ok(());
                }
                if self.pose.system != Some(r.sysid) {
                    return Ok(());
                }
                let [x, y, z] = self.pose.position;
                let state = [
                    x,
                    y,
                    z,
                    0.0,
                    0.0,
                    0.0,
                    f32_at(roll),
                    f32_at(pitch),
                    f32_at(yaw),
                    0.0,
                    0.0,
                    0.0,
                ];
                if state.iter().any(|v| !v.is_finite()) {
                    return Ok(());
                }
                let t0 = self.t0_us.unwrap_or(r.t_us);
                let t = (r.t_us as f64 - t0 as f64) * 1e-6;
                let pose = PoseSample::from_state(t, &state);
                let ch = self.pose_channel()?;
                let ns = r.t_us.saturating_mul(1000);
                let item = Item::Pose {
                    t,
                    ns,
                    p: [x, y, z],
                    q: pose.orientation_xyzw,
                };
                self.queue(ch, r.t_us, item, &[])?;
                self.poses += 1;
                Ok(())
            }
            _ => Ok(()),
        }
    }
}

/// Threads writing JSON and compressing chunks: one per core, at least 2 (so decoding, JSON
/// and compression overlap even on one core), at most 4. The output does not depend on it.
fn json_workers() -> usize {
    std::thread::available_parallelism().map_or(2, |n| n.get().clamp(2, 4))
}

/// Converts `input` (a tlog, a regular file) into the MCAP file `output`, written to a
/// temporary name beside it and renamed when complete: on error, or when a stop signal is
/// seen ([`quadd_process::signals::stop_requested`]), `output` is left as it was (or absent).
pub fn convert(input: &Path, output: &Path) -> Result<ConvertStats, ConvertError> {
    let in_err = |source| ConvertError::Input {
        path: input.to_path_buf(),
        source,
    };
    let mut file = File::open(input).map_err(in_err)?;
    let meta = file.metadata().map_err(in_err)?;
    if meta.is_dir() {
        return Err(in_err(std::io::Error::other("is a directory")));
    }
    if !meta.is_file() {
        return Err(in_err(std::io::Error::other(
            "not a regular file (a device, FIFO or socket)",
        )));
    }
    let total = meta.len();
    convert_stream(&mut file, total, input, output)
}

fn convert_stream(
    file: &mut File,
    total: u64,
    input: &Path,
    output: &Path,
) -> Result<ConvertStats, ConvertError> {
    let out_file = AtomicFile::create(output).map_err(|source| ConvertError::Output {
        path: output.to_path_buf(),
        source,
    })?;
    let mcap = mcap_writer::McapOut::new(
        BufWriter::with_capacity(1 << 20, out_file),
        "",
        concat!("quadd ", env!("CARGO_PKG_VERSION")),
        &JsonEncoder::new(),
        json_workers(),
        CHUNK_MESSAGES,
        ZSTD_LEVEL,
    )
    .map_err(|source| ConvertError::Output {
        path: output.to_path_buf(),
        source,
    })?;
    let n_defs = dialect::MESSAGES.len();
    let mut out = Output {
        mcap,
        path: output.to_path_buf(),
        channels: vec![0; n_defs],
        unknown_channel: None,
        pose_channel: None,
        counts: vec![0; n_defs],
        unknown_count: 0,
        sequence: 0,
        t0_us: None,
        pose: PoseState {
            system: None,
            attitude_seen: [false; 256],
            position_seen: [false; 256],
            position: [0.0; 3],
            position_at: f32_offsets(LOCAL_POSITION_NED_ID, ["x", "y", "z"]),
            attitude_at: f32_offsets(ATTITUDE_ID, ["roll", "pitch", "yaw"]),
        },
        poses: 0,
        payload: [0; 256],
    };
    let mut stats = ConvertStats {
        bytes: total,
        ..ConvertStats::default()
    };
    let mut counts_in = vec![0u64; n_defs];
    let mut unknown_in = 0u64;
    let mut progress = Progress::new("convert", Unit::Bytes, Some(total as f64));
    let mut buf: Vec<u8> = Vec::with_capacity(READ_BLOCK + MAX_RECORD);
    let mut consumed = 0u64;
    let mut eof = false;
    let mut in_corrupt_run = false;
    // The run of skipped bytes going on: its length, and whether it starts like a record (a
    // timestamp, then a MAVLink 1 or 2 start byte, or too short to tell).
    let mut run_len = 0u64;
    let mut run_starts_like_a_record = false;
    let mut read_bytes = 0u64;
    let mut block = vec![0u8; READ_BLOCK];
    loop {
        if let Some(signal) = quadd_process::signals::stop_requested() {
            return Err(ConvertError::Stopped {
                path: output.to_path_buf(),
                signal,
            });
        }
        // Refill: keep the unconsumed tail, append a block.
        if !eof {
            let mut got = 0;
            while got < READ_BLOCK {
                match file.read(&mut block[got..]) {
                    Ok(0) => {
                        eof = true;
                        break;
                    }
                    Ok(n) => got += n,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(source) => {
                        return Err(ConvertError::Input {
                            path: input.to_path_buf(),
                            source,
                        });
                    }
                }
            }
            buf.extend_from_slice(&block[..got]);
            read_bytes += got as u64;
        }
        let mut p = 0usize;
        loop {
            // Near the end of a non-final buffer, wait for more bytes.
            // (Two records: an unknown id is accepted only with a valid record behind it.)
            if !eof && buf.len() - p < 2 * MAX_RECORD {
                break;
            }
            if p >= buf.len() {
                break;
            }
            let found = match probe(&buf, p) {
                Probe::Valid(r) => Some(r),
                Probe::Unknown(r) => {
                    // Accept an unknown id only when a valid record (or the end) follows.
                    let next = r.frame + r.frame_len;
                    let follows = if next == buf.len() {
                        eof
                    } else {
                        matches!(probe(&buf, next), Probe::Valid(_))
                    };
                    follows.then_some(r)
                }
                Probe::NeedMore | Probe::Invalid => None,
            };
            if let Some(r) = found.filter(|r| r.t_us > MAX_TIMESTAMP_US) {
                // A whole record with a timestamp MCAP cannot hold: skipped and counted.
                in_corrupt_run = false;
                stats.bad_timestamps += 1;
                p = r.frame + r.frame_len;
            } else if let Some(r) = found {
                in_corrupt_run = false;
                stats.records += 1;
                if r.v2 {
                    stats.mavlink2 += 1;
                } else {
                    stats.mavlink1 += 1;
                }
                stats.signed += u64::from(r.signed);
                stats.time_range_us = Some(match stats.time_range_us {
                    None => (r.t_us, r.t_us),
                    Some((a, b)) => (a.min(r.t_us), b.max(r.t_us)),
                });
                match r.known.then(|| dialect::message_index(r.msgid)).flatten() {
                    Some(i) => counts_in[i] += 1,
                    None => unknown_in += 1,
                }
                out.record(&buf, &r)?;
                p = r.frame + r.frame_len;
            } else {
                if !in_corrupt_run {
                    stats.corrupt_runs += 1;
                    in_corrupt_run = true;
                    run_len = 0;
                    run_starts_like_a_record = buf
                        .get(p + TS_LEN)
                        .is_none_or(|b| *b == STX_V1 || *b == STX_V2);
                }
                stats.corrupt_bytes += 1;
                run_len += 1;
                p += 1;
            }
        }
        consumed += p as u64;
        buf.drain(..p);
        progress.update(consumed as f64);
        if eof {
            // Whatever is left could not form a record.
            if !buf.is_empty() {
                if !in_corrupt_run {
                    stats.corrupt_runs += 1;
                    in_corrupt_run = true;
                    run_len = 0;
                    run_starts_like_a_record = true;
                }
                stats.corrupt_bytes += buf.len() as u64;
                run_len += buf.len() as u64;
            }
            // A last run that starts like a record and is shorter than one is that record cut
            // short by the end of the file: truncation, not damage.
            if in_corrupt_run && run_starts_like_a_record && run_len < MAX_RECORD as u64 {
                stats.corrupt_bytes -= run_len;
                stats.corrupt_runs -= 1;
                stats.truncated_bytes = run_len;
            }
            break;
        }
    }
    progress.finish();
    stats.bytes = read_bytes;
    if stats.records == 0 {
        return Err(ConvertError::NotTlog {
            path: input.to_path_buf(),
            bytes: read_bytes,
        });
    }
    for (i, m) in dialect::MESSAGES.iter().enumerate() {
        if counts_in[i] > 0 {
            stats.messages_in.insert(m.name.into(), counts_in[i]);
        }
        if out.counts[i] > 0 {
            stats
                .messages_out
                .insert(format!("/mavlink/{}", m.name), out.counts[i]);
        }
    }
    if unknown_in > 0 {
        stats.messages_in.insert("UNKNOWN".into(), unknown_in);
        stats
            .messages_out
            .insert(UNKNOWN_TOPIC.into(), out.unknown_count);
    }
    if out.poses > 0 {
        stats
            .messages_out
            .insert(quadd_log::topics::POSE.log.into(), out.poses);
    }
    stats.poses = out.poses;
    let mut meta = BTreeMap::new();
    meta.insert("source".into(), input.display().to_string());
    meta.insert(
        "dialect".into(),
        "ardupilotmega (mavlink crate 0.21 definitions)".into(),
    );
    meta.insert("stats".into(), stats.json().to_string());
    let res = out.mcap.metadata("quadd.convert", &meta);
    res.map_err(|e| out.err(e))?;
    let Output { mcap, path, .. } = out;
    mcap.finish()
        .and_then(|w| w.into_inner().map_err(std::io::IntoInnerError::into_error))
        .and_then(AtomicFile::commit)
        .map_err(|source| ConvertError::Output { path, source })?;
    Ok(stats)
}

/// The default output of `input`: the same path with the extension `.mcap`.
pub fn default_output(input: &Path) -> PathBuf {
    input.with_extension("mcap")
}

/// `quadd convert`: converts, prints the summary (counts in and out per message, corrupt
/// bytes, throughput).
pub fn command(input: &Path, output: Option<&Path>) -> Result<Outcome, CommandError> {
    let option = if output.is_some() {
        "-o"
    } else {
        "the default output (give -o FILE.mcap)"
    };
    let output = output.map_or_else(|| default_output(input), Path::to_path_buf);
    // Before anything is written: not the input however spelled, a regular input, a
    // creatable output (exit 2).
    quadd_process::paths::check_input_output(input, option, &output)?;
    let t0 = Instant::now();
    let stats = match convert(input, &output) {
        Err(e @ ConvertError::Stopped { .. }) => {
            // The temporary file is gone; end as the signal would have (130/143).
            quadd_files::output::warn(&format!("quadd convert: {e}"));
            quadd_process::signals::release().map_err(CommandError::restoring_signals)?;
            return Err(e.into());
        }
        r => r?,
    };
    let wall = t0.elapsed().as_secs_f64();
    print!("{}", human(&stats, input, &output, wall));
    Ok(Outcome::Success)
}

fn human(s: &ConvertStats, input: &Path, output: &Path, wall_s: f64) -> String {
    use std::fmt::Write as _;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "quadd convert: {} -> {}\n  read            {:.1} MB, {} records (MAVLink 1: {}, MAVLink 2: {}, signed: {}) in {:.3} s ({:.0} MB/s)",
        input.display(),
        output.display(),
        s.bytes as f64 * 1e-6,
        s.records,
        s.mavlink1,
        s.mavlink2,
        s.signed,
        wall_s,
        s.bytes as f64 * 1e-6 / wall_s.max(1e-9)
    );
    let _ = writeln!(
        o,
        "  corrupt         {} bytes skipped in {} run(s)",
        s.corrupt_bytes, s.corrupt_runs
    );
    if s.truncated_bytes > 0 {
        let _ = writeln!(
            o,
            "  truncated       the file was cut short inside its last record ({} bytes, not \
             converted); every record before it was",
            s.truncated_bytes
        );
    }
    if let Some((a, b)) = s.time_range_us {
        let _ = writeln!(o, "  time span       {:.3} s", (b - a) as f64 * 1e-6);
    }
    if s.bad_timestamps > 0 {
        let _ = writeln!(
            o,
            "  bad timestamps  {} records with a timestamp after {MAX_TIMESTAMP_US} µs (MCAP's \
             u64 nanoseconds end there, in 2554): not converted",
            s.bad_timestamps
        );
    }
    let _ = writeln!(o, "  messages        in -> out");
    for (name, n_in) in &s.messages_in {
        let topic = if name == "UNKNOWN" {
            UNKNOWN_TOPIC.to_string()
        } else {
            format!("/mavlink/{name}")
        };
        let n_out = s.messages_out.get(&topic).copied().unwrap_or(0);
        let _ = writeln!(
            o,
            "    {name:<32} {n_in:>9} -> {n_out:<9}{}",
            if n_out == *n_in { "" } else { "  MISMATCH" }
        );
    }
    if s.poses > 0 {
        let _ = writeln!(
            o,
            "  /pose           {} (ATTITUDE + LOCAL_POSITION_NED)",
            s.poses
        );
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_link::dialect::{ATTITUDE_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavType};
    use quadd_link::{Encoder, MavMessage};

    fn tmp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("quadd-convert-{}-{name}", std::process::id()))
    }

    fn record(out: &mut Vec<u8>, t_us: u64, frame: &[u8]) {
        out.extend_from_slice(&t_us.to_be_bytes());
        out.extend_from_slice(frame);
    }

    fn read(path: &Path) -> Vec<(String, u64, Value)> {
        let bytes = std::fs::read(path).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (
                    m.channel.topic.clone(),
                    m.log_time,
                    serde_json::from_slice(&m.data).unwrap(),
                )
            })
            .collect()
    }

    #[test]
    fn records_with_timestamps_mcap_cannot_hold_are_counted_and_not_converted() {
        // GIVEN 20 attitude + position pairs 10 ms apart, and two pairs stamped 2^63 µs and
        // 2^64 - 1 µs in the middle (a clock gone wrong)
        let mut enc = Encoder::new(1, 1, None);
        let mut tlog = Vec::new();
        let t0 = 1_700_000_000_000_000u64;
        for i in 0..22u64 {
            let t = match i {
                7 => 1 << 63,
                15 => u64::MAX,
                _ => t0 + i * 10_000,
            };
            let att = MavMessage::ATTITUDE(ATTITUDE_DATA {
                roll: 0.1,
                ..Default::default()
            });
            record(&mut tlog, t, enc.encode(&att));
            let pos = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                x: 1.0,
                ..Default::default()
            });
            record(&mut tlog, t, enc.encode(&pos));
        }
        let input = tmp("ts.tlog");
        let output = tmp("ts.mcap");
        std::fs::write(&input, &tlog).unwrap();
        let stats = convert(&input, &output).unwrap();
        // THEN the four records are counted apart and not converted, the time span is the real
        // one (210 ms), not saturated, and every /pose's t agrees with its timestamp
        assert_eq!(stats.bad_timestamps, 4);
        assert_eq!(stats.corrupt_bytes, 0);
        assert_eq!(stats.messages_in["ATTITUDE"], 20);
        assert_eq!(stats.messages_out["/mavlink/ATTITUDE"], 20);
        assert_eq!(stats.time_range_us, Some((t0, t0 + 21 * 10_000)));
        let text = human(&stats, &input, &output, 1.0);
        assert!(text.contains("time span       0.210 s"), "{text}");
        assert!(text.contains("bad timestamps  4 records"), "{text}");
        let msgs = read(&output);
        assert!(
            msgs.iter()
                .all(|m| m.1 >= t0 * 1000 && m.1 <= (t0 + 210_000) * 1000)
        );
        for p in msgs.iter().filter(|m| m.0 == "/pose") {
            let stamp = &p.2["timestamp"];
            let ns =
                stamp["sec"].as_u64().unwrap() * 1_000_000_000 + stamp["nsec"].as_u64().unwrap();
            let t = p.2["t"].as_f64().unwrap();
            assert!((t - (ns - t0 * 1000) as f64 * 1e-9).abs() < 1e-6, "{}", p.2);
        }
        let _ = std::fs::remove_file(input);
        let _ = std::fs::remove_file(output);
    }

    #[test]
    fn a_long_log_converts_message_for_message_across_many_chunks() {
        // GIVEN 40 000 attitudes (some NaN) and positions from system 1 and heartbeats from
        // system 9, 1 ms apart: ≈ 5 chunks of JSON written by the parallel workers
        let mut enc1 = Encoder::new(1, 1, None);
        let mut enc9 = Encoder::new(9, 190, None);
        let mut tlog = Vec::new();
        let t0 = 1_700_000_000_000_000u64;
        let mut sent = Vec::new();
        for i in 0..40_000u32 {
            let t = t0 + u64::from(i) * 1000;
            let roll = (i as f32 * 0.37).sin();
            let yaw = if i % 97 == 0 {
                f32::NAN
            } else {
                i as f32 * 1e-4 - 2.0
            };
            let att = MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: i,
                roll,
                yaw,
                ..Default::default()
            });
            record(&mut tlog, t, enc1.encode(&att));
            sent.push(("ATTITUDE", t, f64::from(roll)));
            let z = -(i as f32) * 3.3e-5;
            let pos = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: i,
                z,
                ..Default::default()
            });
            record(&mut tlog, t, enc1.encode(&pos));
            sent.push(("LOCAL_POSITION_NED", t, f64::from(z)));
            if i % 10 == 0 {
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: i,
                    ..Default::default()
                });
                record(&mut tlog, t, enc9.encode(&hb));
                sent.push(("HEARTBEAT", t, f64::from(i)));
            }
        }
        let input = tmp("long.tlog");
        let output = tmp("long.mcap");
        std::fs::write(&input, &tlog).unwrap();
        // WHEN it is converted
        let stats = convert(&input, &output).unwrap();
        // THEN the MCAP reader sees every record as one message in order, with its time, its
        // values (to the f32) and the sequence numbers in file order; and one /pose per
        // attitude with a finite yaw after the first position
        let bytes = std::fs::read(&output).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(
            summary.chunk_indexes.len() >= 5,
            "{}",
            summary.chunk_indexes.len()
        );
        let mut sent = sent.into_iter();
        let mut poses = 0;
        for (k, m) in mcap::MessageStream::new(&bytes).unwrap().enumerate() {
            let m = m.unwrap();
            assert_eq!(m.sequence as usize, k + 1);
            let v: Value = serde_json::from_slice(&m.data).unwrap();
            if m.channel.topic == "/pose" {
                poses += 1;
                continue;
            }
            let (name, t, value) = sent.next().unwrap();
            assert_eq!(m.channel.topic, format!("/mavlink/{name}"));
            assert_eq!(m.log_time, t * 1000);
            let got = match name {
                "ATTITUDE" => &v["roll"],
                "LOCAL_POSITION_NED" => &v["z"],
                _ => &v["custom_mode"],
            };
            assert_eq!(got.as_f64().unwrap() as f32, value as f32, "{k}: {v}");
            if name == "ATTITUDE" {
                assert_eq!(
                    v["yaw"].is_null(),
                    ((t - t0) / 1000).is_multiple_of(97),
                    "{v}"
                );
            }
        }
        assert!(sent.next().is_none());
        let nan_yaws = 40_000_usize.div_ceil(97);
        assert_eq!(poses, 40_000 - 1 - (nan_yaws - 1));
        assert_eq!(stats.poses, poses as u64);
        let _ = std::fs::remove_file(input);
        let _ = std::fs::remove_file(output);
    }

    #[test]
    fn records_convert_and_garbage_is_skipped_and_counted() {
        // GIVEN a tlog of heartbeats, attitudes and positions from two systems, with 37 bytes
        // of garbage between two records and a truncated record at the end
        let mut enc1 = Encoder::new(1, 1, None);
        let mut enc2 = Encoder::new(7, 190, None);
        let mut tlog = Vec::new();
        let mut t = 1_700_000_000_000_000u64;
        for i in 0..100u32 {
            t += 10_000;
            let att = MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: i,
                roll: 0.1,
                pitch: -0.2,
                yaw: 1.5 + i as f32 * 1e-3,
                rollspeed: f32::NAN,
                ..Default::default()
            });
            record(&mut tlog, t, enc1.encode(&att));
            let pos = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: i,
                x: 1.0,
                y: 2.0,
                z: -3.0 - i as f32 * 0.01,
                ..Default::default()
            });
            record(&mut tlog, t + 1, enc1.encode(&pos));
            if i % 10 == 0 {
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    mavtype: MavType::MAV_TYPE_QUADROTOR,
                    custom_mode: 42,
                    ..Default::default()
                });
                record(&mut tlog, t + 2, enc2.encode(&hb));
            }
            if i == 50 {
                tlog.extend((0..37u8).map(|k| k.wrapping_mul(97) | 1));
            }
        }
        let mut last = Vec::new();
        record(
            &mut last,
            t + 5,
            enc1.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())),
        );
        tlog.extend_from_slice(&last[..last.len() - 3]);
        let input = tmp("a.tlog");
        let output = tmp("a.mcap");
        std::fs::write(&input, &tlog).unwrap();
        // WHEN it is converted
        let stats = convert(&input, &output).unwrap();
        // THEN every intact record is a message, the garbage and the torn tail are counted apart
        assert_eq!(stats.messages_in["ATTITUDE"], 100);
        assert_eq!(stats.messages_in["LOCAL_POSITION_NED"], 100);
        assert_eq!(stats.messages_in["HEARTBEAT"], 10);
        // (the garbage is damage, skipped and counted; the torn last record is truncation)
        assert_eq!(stats.corrupt_bytes, 37);
        assert_eq!(stats.corrupt_runs, 1);
        assert_eq!(stats.truncated_bytes, last.len() as u64 - 3);
        assert!(human(&stats, &input, &output, 1.0).contains("cut short"));
        let msgs = read(&output);
        let count = |topic: &str| msgs.iter().filter(|m| m.0 == topic).count() as u64;
        assert_eq!(count("/mavlink/ATTITUDE"), 100);
        assert_eq!(count("/mavlink/HEARTBEAT"), 10);
        // one pose per attitude once the position is known (from the second attitude on)
        assert_eq!(count("/pose"), 99);
        let hb = msgs.iter().find(|m| m.0 == "/mavlink/HEARTBEAT").unwrap();
        assert_eq!(hb.2["type"], 2, "{}", hb.2);
        assert_eq!(hb.2["custom_mode"], 42);
        assert_eq!(
            (hb.2["_sysid"].as_u64(), hb.2["_compid"].as_u64()),
            (Some(7), Some(190))
        );
        let att = msgs.iter().find(|m| m.0 == "/mavlink/ATTITUDE").unwrap();
        assert_eq!(att.1, (1_700_000_000_000_000 + 10_000) * 1000);
        assert_eq!(att.2["roll"].as_f64().unwrap() as f32, 0.1f32);
        assert!(att.2["rollspeed"].is_null());
        let pose = msgs.iter().find(|m| m.0 == "/pose").unwrap();
        let q = &pose.2["pose"]["orientation"];
        let n: f64 = ["x", "y", "z", "w"]
            .iter()
            .map(|k| q[k].as_f64().unwrap().powi(2))
            .sum();
        assert!((n - 1.0).abs() < 1e-12);
        assert_eq!(pose.2["pose"]["position"]["x"], 1.0);
        let _ = std::fs::remove_file(input);
        let _ = std::fs::remove_file(output);
    }

    #[test]
    fn pose_json_is_serde_json_s() {
        #[derive(serde::Serialize)]
        struct StampJson {
            sec: u64,
            nsec: u32,
        }

        #[derive(serde::Serialize)]
        struct XyzJson {
            x: f64,
            y: f64,
            z: f64,
        }

        #[derive(serde::Serialize)]
        struct XyzwJson {
            x: f64,
            y: f64,
            z: f64,
            w: f64,
        }

        #[derive(serde::Serialize)]
        struct PoseBodyJson {
            position: XyzJson,
            orientation: XyzwJson,
        }

        #[derive(serde::Serialize)]
        struct PoseJson {
            t: f64,
            timestamp: StampJson,
            frame_id: &'static str,
            pose: PoseBodyJson,
        }

        for (t, ns, p, q) in [
            (0.0, 0, [0.0; 3], [0.0, 0.0, 0.0, 1.0]),
            (
                12.345_678_9,
                1_734_000_000_123_456_789,
                [1.0e-7, -2.5, 1e21],
                [0.1, -0.2, 0.3, 0.927_361_849_549_570_3],
            ),
        ] {
            let j = PoseJson {
                t,
                timestamp: StampJson {
                    sec: ns / 1_000_000_000,
                    nsec: (ns % 1_000_000_000) as u32,
                },
                frame_id: "ned",
                pose: PoseBodyJson {
                    position: XyzJson {
                        x: p[0],
                        y: p[1],
                        z: p[2],
                    },
                    orientation: XyzwJson {
                        x: q[0],
                        y: q[1],
                        z: q[2],
                        w: q[3],
                    },
                },
            };
            let mut buf = vec![0u8; MAX_POSE_JSON];
            let mut ours = Json::new(&mut buf);
            write_pose_json(&mut ours, t, ns, p, q);
            let n = ours.len();
            assert_eq!(
                String::from_utf8(buf[..n].to_vec()).unwrap(),
                serde_json::to_string(&j).unwrap()
            );
        }
    }

    /// One element of a field, serialized by serde_json itself (non-finite floats as `null`).
    enum Element {
        Int(i128),
        F32(f32),
        F64(f64),
    }

    impl serde::Serialize for Element {
        fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            match *self {
                // Through the narrowest type serde_json would get, as today's writer does.
                Element::Int(v) => match u64::try_from(v) {
                    Ok(u) => s.serialize_u64(u),
                    Err(_) => s.serialize_i64(v as i64),
                },
                Element::F32(v) => s.serialize_f32(v),
                Element::F64(v) => s.serialize_f64(v),
            }
        }
    }

    fn element(ty: CType, e: &[u8]) -> Element {
        let mut b = [0u8; 8];
        b[..e.len()].copy_from_slice(e);
        match ty {
            CType::U8 | CType::Char => Element::Int(b[0].into()),
            CType::I8 => Element::Int((b[0] as i8).into()),
            CType::U16 => Element::Int(u16::from_le_bytes([b[0], b[1]]).into()),
            CType::I16 => Element::Int(i16::from_le_bytes([b[0], b[1]]).into()),
            CType::U32 => Element::Int(u32::from_le_bytes([b[0], b[1], b[2], b[3]]).into()),
            CType::I32 => Element::Int(i32::from_le_bytes([b[0], b[1], b[2], b[3]]).into()),
            CType::U64 => Element::Int(u64::from_le_bytes(b).into()),
            CType::I64 => Element::Int(i64::from_le_bytes(b).into()),
            CType::F32 => Element::F32(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            CType::F64 => Element::F64(f64::from_le_bytes(b)),
        }
    }

    /// The JSON of a converted message built with serde_json's own serializer: the
    /// reference `write_message_json` must equal byte for byte.
    fn reference_message_json(m: &MessageDef, r: FrameHeader, p: &[u8]) -> String {
        use serde::ser::{SerializeMap, Serializer};
        let mut out = Vec::new();
        let mut ser = serde_json::Serializer::new(&mut out);
        let mut map = ser.serialize_map(None).unwrap();
        map.serialize_entry("_sysid", &r.sysid).unwrap();
        map.serialize_entry("_compid", &r.compid).unwrap();
        map.serialize_entry("_seq", &r.seq).unwrap();
        map.serialize_entry("_mavlink", &if r.v2 { 2 } else { 1 })
            .unwrap();
        for f in m.fields {
            let b = &p[f.offset..f.offset + f.ty.size() * f.count];
            if f.string {
                let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
                map.serialize_entry(f.name, &*String::from_utf8_lossy(&b[..end]))
                    .unwrap();
            } else if f.array {
                let v: Vec<Element> = b
                    .chunks_exact(f.ty.size())
                    .map(|e| element(f.ty, e))
                    .collect();
                map.serialize_entry(f.name, &v).unwrap();
            } else {
                map.serialize_entry(f.name, &element(f.ty, b)).unwrap();
            }
        }
        SerializeMap::end(map).unwrap();
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn message_json_is_serde_json_s_for_every_message_of_the_dialect() {
        // GIVEN every message of the dialect with 40 pseudo-random payloads each (every bit
        // pattern: NaN and ±inf floats, negative integers, strings with invalid UTF-8, control
        // characters and quotes), and payloads with the floats' most common byte patterns
        let mut x = 0x9E37_79B9_7F4A_7C15_u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut buf = vec![
            0u8;
            dialect::MESSAGES
                .iter()
                .map(max_message_json)
                .max()
                .unwrap()
        ];
        let mut checked = 0;
        for m in dialect::MESSAGES {
            for k in 0..40 {
                let mut p = vec![0u8; m.len];
                for b in &mut p {
                    let r = next();
                    *b = match k % 4 {
                        // Plain random bytes.
                        0 | 1 => r as u8,
                        // Short ASCII, quotes, backslashes and control characters.
                        2 => b"a\"\\\n\x01\x7f~ 0"[(r % 9) as usize],
                        // Mostly small values: 0x00, 0x3f / 0x40 exponent bytes, 0xff.
                        _ => [0x00, 0x3f, 0x40, 0xbf, 0xc0, 0xff, 0x80, 0x7f][(r % 8) as usize],
                    };
                }
                let r = Record {
                    t_us: 0,
                    frame: 0,
                    frame_len: 0,
                    payload: 0,
                    payload_len: m.len,
                    msgid: m.id,
                    sysid: next() as u8,
                    compid: next() as u8,
                    seq: next() as u8,
                    v2: k % 3 != 0,
                    signed: false,
                    known: true,
                };
                let mut j = Json::new(&mut buf);
                write_message_json(&mut j, m, r.header(), &p);
                let n = j.len();
                // THEN our bytes are serde_json's, and the text is within the bound
                let ours = std::str::from_utf8(&buf[..n]).unwrap();
                assert_eq!(
                    ours,
                    reference_message_json(m, r.header(), &p),
                    "{}",
                    m.name
                );
                assert!(n <= max_message_json(m), "{}", m.name);
                checked += 1;
            }
        }
        assert!(checked > 10_000, "{checked}");
    }

    #[test]
    fn the_table_checksum_is_mavlinks() {
        // Every length 0..300 of a pseudo-random byte stream, with every extra byte value.
        let mut x = 0x1234_5678_u32;
        let data: Vec<u8> = (0..300)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                x as u8
            })
            .collect();
        for n in 0..data.len() {
            let extra = (n * 37) as u8;
            assert_eq!(
                mavlink_crc(&data[..n], extra),
                mavlink::calculate_crc(&data[..n], extra),
                "{n}"
            );
        }
    }

    #[test]
    fn pose_message_ids_are_the_dialect_s() {
        assert_eq!(ATTITUDE_ID, <ATTITUDE_DATA as mavlink::MessageData>::ID);
        assert_eq!(
            LOCAL_POSITION_NED_ID,
            <LOCAL_POSITION_NED_DATA as mavlink::MessageData>::ID
        );
    }

    #[test]
    fn a_file_without_records_is_not_a_tlog_and_leaves_no_output() {
        let input = tmp("b.tlog");
        let output = tmp("b.mcap");
        std::fs::write(&input, b"# this is a text file, not a tlog\n".repeat(100)).unwrap();
        let e = convert(&input, &output).unwrap_err();
        assert!(matches!(e, ConvertError::NotTlog { .. }), "{e}");
        assert_eq!(CommandError::from(e).exit_code(), 2);
        assert!(!output.exists());
        let e = convert(&tmp("missing.tlog"), &output).unwrap_err();
        assert_eq!(CommandError::from(e).exit_code(), 2);
        let _ = std::fs::remove_file(input);
    }

    #[test]
    fn a_mavlink1_frame_and_an_unknown_id_are_kept() {
        // GIVEN a MAVLink 1 HEARTBEAT (hand-built), then a MAVLink 2 frame of id 60000
        // (unknown to the dialect), then an ATTITUDE
        let mut tlog = Vec::new();
        let hb = dialect::message(0).unwrap();
        let mut v1 = vec![STX_V1, hb.base_len as u8, 9, 3, 4, 0];
        let mut payload = vec![0u8; hb.base_len];
        payload[..4].copy_from_slice(&77u32.to_le_bytes());
        payload[4] = 2; // type
        v1.extend_from_slice(&payload);
        let crc = mavlink::calculate_crc(&v1[1..], hb.extra_crc);
        v1.extend_from_slice(&crc.to_le_bytes());
        record(&mut tlog, 10, &v1);
        let unknown = [
            STX_V2, 3, 0, 0, 5, 1, 1, 0x60, 0xEA, 0x00, 0xAA, 0xBB, 0xCC, 0x12, 0x34,
        ];
        record(&mut tlog, 20, &unknown);
        let mut enc = Encoder::new(1, 1, None);
        record(
            &mut tlog,
            30,
            enc.encode(&MavMessage::ATTITUDE(ATTITUDE_DATA::default())),
        );
        let input = tmp("c.tlog");
        let output = tmp("c.mcap");
        std::fs::write(&input, &tlog).unwrap();
        let stats = convert(&input, &output).unwrap();
        assert_eq!(
            (stats.records, stats.mavlink1, stats.corrupt_bytes),
            (3, 1, 0)
        );
        let msgs = read(&output);
        assert_eq!(msgs[0].0, "/mavlink/HEARTBEAT");
        assert_eq!(msgs[0].2["custom_mode"], 77);
        assert_eq!(msgs[0].2["_mavlink"], 1);
        assert_eq!(msgs[0].2["_seq"], 9);
        assert_eq!(msgs[1].0, UNKNOWN_TOPIC);
        assert_eq!(msgs[1].2["msgid"], 60_000);
        assert_eq!(msgs[1].2["payload"], "aabbcc");
        assert_eq!(msgs[2].0, "/mavlink/ATTITUDE");
        let _ = std::fs::remove_file(input);
        let _ = std::fs::remove_file(output);
    }
}
