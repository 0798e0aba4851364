//! The MCAP recorder: a thread fed by a bounded queue from the tick, writing the pinned topics
//! as JSON with a JSON Schema (`message_encoding = "json"`, schema encoding `jsonschema`) in
//! zstd chunks.
//!
//! * **Never stalls a real-time loop.** The queue is a bounded `sync_channel` of fixed-size
//!   records (no allocation on send). In real time a full queue drops that tick's record and
//!   counts it ([`RecorderStats::dropped`], in the summary). In lockstep simulation the loop
//!   waits for the recorder instead, so the log is complete and deterministic.
//! * **Crash-safe.** Chunks are closed and the file flushed every `log.chunk_size_bytes` of
//!   uncompressed messages (and at least once per second of wall time), so after SIGKILL every
//!   message up to the last flushed chunk is readable by a linear reader; on a normal end or
//!   SIGINT/SIGTERM the file is finished with its summary section.
//! * The effective configuration (TOML), scenario and seed are written first, as MCAP metadata
//!   `quadd`, so `quadd replay` can rebuild the same controller.
//!
//! Topics written: `/truth/state` (sim), `/estimate/state`, `/control/command`,
//! `/vision/marker`, `/imu`, `/loop/timing` (all per tick except the marker, per camera frame),
//! `/pose` (`foxglove.PoseInFrame`, per tick) and `/events` (per event); for the vision
//! scenarios also the stack's other inputs, so `quadd replay` can re-run it: `/baro` (`t`,
//! `altitude_m`, per barometer sample) and `/vision/detection` (per processed frame: `t` of the
//! tick, `t_capture`, `ok`, `markers` `[{id, corners: [[u, v] × 4]}]` — the detector's raw ArUco
//! corners [px]; `overflow` counts markers beyond the record's capacity). Numbers are written in
//! shortest round-trip form, so every f64 reads back bit for bit.
//!
//! **Camera images** (vision scenarios, [`Recorder::start_with_images`]): `/camera/image` as
//! `foxglove.CompressedImage` (`timestamp`, `frame_id` `camera`, `format` `jpeg` or `png`,
//! `data` base64 as Foxglove's JSON schema has it, plus `t`, the capture time). The tick only
//! copies the 8-bit gray frame into a free buffer of a small preallocated pool
//! ([`IMAGE_POOL_FRAMES`]) and queues it; the PNG or JPEG encoder ([`quadd_vision::image_io`]) runs in the recorder thread, which
//! then returns the buffer. In real time a frame finding no free buffer or a full queue is
//! dropped and counted ([`RecorderStats::images_dropped`]); in lockstep the tick waits, as for
//! ticks. [`Recorder::stop_images`] ends image logging for the rest of the run (the
//! deadline-miss failsafe drops this optional work).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use std::cell::Cell;
use std::sync::atomic::AtomicBool;

use quadd_vision::image_io::{self, PngCompression};
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::topics::{
    self, BaroPayload, DetectionSample, Event, PoseSample, StateSample, TickRecord,
};

/// A recorder failure.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// The file could not be created or written.
    #[error("log file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("MCAP writer ({path}): {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
    /// The recorder thread panicked.
    #[error("recorder thread panicked")]
    Panicked,
}

/// An MCAP writer error on `path`; an I/O error underneath (`No space left on device`) is shown
/// as itself, not as the writer's generic "I/O error from writing".
fn mcap_error(path: &Path, source: mcap::McapError) -> RecorderError {
    match source {
        mcap::McapError::Io(source) => RecorderError::Io {
            path: path.to_path_buf(),
            source,
        },
        source => RecorderError::Mcap {
            path: path.to_path_buf(),
            source,
        },
    }
}

/// Recorder settings.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// Output file.
    pub path: PathBuf,
    /// Uncompressed bytes per chunk before it is closed and flushed [B].
    pub chunk_size_bytes: u64,
    /// zstd level.
    pub zstd_level: u32,
    /// Queue capacity [records].
    pub queue_capacity: usize,
    /// Real time: drop on a full queue instead of waiting.
    pub drop_when_full: bool,
    /// Metadata written first (`quadd`): config, scenario, seed, version.
    pub metadata: BTreeMap<String, String>,
}

/// Frame buffers of the image pool: images queued or being encoded at once.
pub const IMAGE_POOL_FRAMES: usize = 4;

/// Camera-image logging (vision scenarios).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageLogConfig {
    /// Frame width [px].
    pub width: u32,
    /// Frame height [px].
    pub height: u32,
    /// Encoding.
    pub format: ImageFormat,
    /// JPEG quality [1..100].
    pub jpeg_quality: u32,
}

/// What went through the recorder.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecorderStats {
    /// Messages written.
    pub messages: u64,
    /// Tick records dropped because the queue was full (real time only).
    pub dropped: u64,
    /// Chunks flushed.
    pub chunks: u64,
    /// Camera images written.
    pub images_written: u64,
    /// Camera images offered but not written: no free pool buffer or a full queue (real time),
    /// a frame of the wrong size, or an encoder failure.
    pub images_dropped: u64,
    /// Encoded image bytes written (before base64) [B].
    pub image_bytes: u64,
    /// Recorder-thread time spent encoding images (PNG/JPEG encoder + base64), total [ns].
    pub image_encode_ns: u64,
    /// The longest single image encode [ns].
    pub image_encode_ns_max: u64,
}

/// A camera frame on its way to the encoder: a pool buffer and its capture time.
#[derive(Debug)]
struct ImageRecord {
    t: f64,
    pixels: Box<[u8]>,
}

/// One queued item. Queue slots are fixed-size and preallocated (images travel as pool
/// buffers), so the tick never allocates.
#[derive(Debug)]
enum Record {
    Tick(TickRecord),
    Event(Event),
    Baro(BaroPayload),
    Detection(DetectionSample),
    Image(ImageRecord),
    /// How the run ended: the log's closing `quadd.outcome` metadata (once, at the end).
    Outcome(Box<LogOutcome>),
}

/// Encoding of the logged camera images (`log.image_format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageFormat {
    /// JPEG (lossy), at `log.image_jpeg_quality`.
    Jpeg,
    /// PNG (lossless).
    Png,
}

impl ImageFormat {
    /// The `format` of `foxglove.CompressedImage`.
    pub fn name(self) -> &'static str {
        match self {
            ImageFormat::Jpeg => "jpeg",
            ImageFormat::Png => "png",
        }
    }
}

/// Name of the MCAP metadata record that closes a quadd log: how its run ended
/// ([`LogOutcome`]; keys `stop`, `exit_code`, `reason`). `quadd report` reads it; a log without
/// it (older quadd, cut short, converted) has no recorded outcome.
pub const OUTCOME_METADATA: &str = "quadd.outcome";

/// How a run ended, as its log records it ([`OUTCOME_METADATA`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogOutcome {
    /// Why it ended: `completed` (mission met), `mission_failed`, `signal`, `failsafe`,
    /// `control_law_failure`, `config_error`, `input_error`, or, on hardware before the
    /// take-off, `no_heartbeat`, `prearm_failed`, `arm_refused`, `mode_refused`,
    /// `autopilot_settings`.
    pub stop: &'static str,
    /// The exit code of the run (0 success, 1 mission failed, 2 bad configuration).
    pub exit_code: u8,
    /// A sentence on it (the failsafe, the error, the signal); may be empty.
    pub reason: String,
}

impl LogOutcome {
    /// The outcome of a run ended by the error `e`.
    pub fn of_error(e: &quadd_sim::SimError) -> Self {
        use quadd_sim::SimError;
        match e {
            SimError::Config(_) | SimError::Flight(quadd_flight::FlightError::Config(_)) => {
                Self::new("config_error", 2, e.to_string())
            }
            SimError::Input(_) => Self::new("input_error", 1, e.to_string()),
            SimError::Interrupted => Self::new("signal", 0, e.to_string()),
            _ => Self::new("control_law_failure", 1, e.to_string()),
        }
    }

    /// A hardware run that ended before the take-off: `stop` names the step, exit 1.
    pub fn not_flown(stop: &'static str, reason: &str) -> Self {
        Self::new(stop, 1, reason.into())
    }

    /// An outcome: `stop` (see [`LogOutcome::stop`]), `exit_code`, `reason`.
    pub fn new(stop: &'static str, exit_code: u8, reason: String) -> Self {
        Self {
            stop,
            exit_code,
            reason,
        }
    }

    /// The metadata record's key-value map.
    pub fn metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("stop".into(), self.stop.into()),
            ("exit_code".into(), self.exit_code.to_string()),
            ("reason".into(), self.reason.clone()),
        ])
    }
}

/// The tick's end of the image pool.
struct ImagePool {
    /// Free buffers, returned by the writer after encoding.
    free: Receiver<Box<[u8]>>,
    /// A buffer the queue refused (real time), reused first.
    spare: Cell<Option<Box<[u8]>>>,
    /// Bytes of one frame.
    len: usize,
    stopped: AtomicBool,
    queued: AtomicU64,
    dropped: Arc<AtomicU64>,
}

impl std::fmt::Debug for ImagePool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImagePool")
            .field("len", &self.len)
            .field("stopped", &self.stopped)
            .field("queued", &self.queued)
            .field("dropped", &self.dropped)
            .finish_non_exhaustive()
    }
}

/// The tick's end of the recorder.
#[derive(Debug)]
pub struct Recorder {
    tx: Option<SyncSender<Record>>,
    drop_when_full: bool,
    dropped: Arc<AtomicU64>,
    images: Option<ImagePool>,
    thread: Option<JoinHandle<(RecorderStats, Option<RecorderError>)>>,
    path: PathBuf,
}

impl Recorder {
    /// Creates the file and starts the writer thread.
    pub fn start(config: &RecorderConfig) -> Result<Self, RecorderError> {
        Self::start_with_images(config, None)
    }

    /// As [`Self::start`], with camera-image logging when `images` is given: the pool's
    /// [`IMAGE_POOL_FRAMES`] frame buffers are allocated here, once.
    pub fn start_with_images(
        config: &RecorderConfig,
        images: Option<ImageLogConfig>,
    ) -> Result<Self, RecorderError> {
        let path = config.path.clone();
        let file = File::create(&path).map_err(|source| RecorderError::Io {
            path: path.clone(),
            source,
        })?;
        let out = BufWriter::with_capacity(256 * 1024, file);
        let writer_config = config.clone();
        let mut encoder = None;
        let pool = images.map(|cfg| {
            let len = cfg.width as usize * cfg.height as usize;
            let (free_tx, free_rx) = sync_channel(IMAGE_POOL_FRAMES);
            for _ in 0..IMAGE_POOL_FRAMES {
                // Cannot fail: the channel holds exactly the pool.
                let _ = free_tx.try_send(vec![0u8; len].into_boxed_slice());
            }
            encoder = Some(ImageEncoder::new(cfg, free_tx));
            ImagePool {
                free: free_rx,
                spare: Cell::new(None),
                len,
                stopped: AtomicBool::new(false),
                queued: AtomicU64::new(0),
                dropped: Arc::new(AtomicU64::new(0)),
            }
        });
        let (tx, rx) = sync_channel(config.queue_capacity);
        let dropped = Arc::new(AtomicU64::new(0));
        let dropped_thread = Arc::clone(&dropped);
        let images_dropped_thread = pool.as_ref().map(|p| Arc::clone(&p.dropped));
        let thread = std::thread::Builder::new()
            .name("quadd-recorder".into())
            .spawn(move || {
                // The header, metadata, schemas and channels are written here, on the
                // recorder thread: a full disk is a recording failure reported with the
                // run's summary (exit 1), while a file that cannot be created at all was
                // refused above (exit 2).
                let (mut stats, error) = match Writer::new(out, &writer_config) {
                    Ok(mut writer) => {
                        writer.images = encoder;
                        writer.run(&rx)
                    }
                    Err(e) => {
                        drop(rx);
                        quadd_files::output::warn(&format!("quadd: error: {e}; recording stopped"));
                        (RecorderStats::default(), Some(e))
                    }
                };
                stats.dropped = dropped_thread.load(Ordering::Relaxed);
                if let Some(d) = images_dropped_thread {
                    stats.images_dropped += d.load(Ordering::Relaxed);
                }
                (stats, error)
            })
            .map_err(|source| RecorderError::Io {
                path: path.clone(),
                source,
            })?;
        Ok(Self {
            tx: Some(tx),
            drop_when_full: config.drop_when_full,
            dropped,
            images: pool,
            thread: Some(thread),
            path,
        })
    }

    /// The log file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Queues `r`; in real time a full queue hands it back.
    #[expect(
        clippy::result_large_err,
        reason = "the refused record goes back to the caller by value: no allocation"
    )]
    fn push(&self, r: Record) -> Result<(), Record> {
        let Some(tx) = &self.tx else { return Ok(()) };
        if self.drop_when_full {
            match tx.try_send(r) {
                Ok(()) | Err(TrySendError::Disconnected(_)) => Ok(()),
                Err(TrySendError::Full(r)) => Err(r),
            }
        } else {
            // An error means the writer stopped (its error is reported by `finish`).
            let _ = tx.send(r);
            Ok(())
        }
    }

    fn push_counted(&self, r: Record) {
        if self.push(r).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Queues one tick (never allocates; in real time never blocks).
    pub fn tick(&self, r: &TickRecord) {
        self.push_counted(Record::Tick(*r));
    }

    /// Queues one event.
    pub fn event(&self, e: &Event) {
        self.push_counted(Record::Event(*e));
    }

    /// Queues one barometer sample (`/baro`).
    pub fn baro(&self, b: &BaroPayload) {
        self.push_counted(Record::Baro(*b));
    }

    /// Queues one frame's raw detection (`/vision/detection`).
    pub fn detection(&self, d: &DetectionSample) {
        self.push_counted(Record::Detection(*d));
    }

    /// Offers camera frame `pixels` (8-bit gray, row-major, the configured size), captured at
    /// `t` [s], for `/camera/image`: copied into a free pool buffer and queued for encoding.
    /// Never allocates. Real time: never blocks — no free buffer or a full queue drops the
    /// frame (counted); lockstep: waits for a buffer. Returns whether the frame was queued;
    /// false as well without image logging or after [`Self::stop_images`].
    pub fn image(&self, t: f64, pixels: &[u8]) -> bool {
        let Some(pool) = &self.images else {
            return false;
        };
        if pool.stopped.load(Ordering::Relaxed) {
            return false;
        }
        let drop = || {
            pool.dropped.fetch_add(1, Ordering::Relaxed);
            false
        };
        if pixels.len() != pool.len {
            return drop();
        }
        let buf = match pool.spare.take() {
            Some(b) => Some(b),
            None if self.drop_when_full => pool.free.try_recv().ok(),
            None => pool.free.recv().ok(),
        };
        let Some(mut buf) = buf else {
            return drop();
        };
        buf.copy_from_slice(pixels);
        match self.push(Record::Image(ImageRecord { t, pixels: buf })) {
            Ok(()) => {
                pool.queued.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(r) => {
                if let Record::Image(img) = r {
                    pool.spare.set(Some(img.pixels));
                }
                drop()
            }
        }
    }

    /// Stops image logging for the rest of the run (optional work dropped by a failsafe).
    /// Returns the number of images queued until now.
    pub fn stop_images(&self) -> u64 {
        self.images.as_ref().map_or(0, |p| {
            p.stopped.store(true, Ordering::Relaxed);
            p.queued.load(Ordering::Relaxed)
        })
    }

    /// Whether camera images are being logged (configured and not stopped).
    pub fn logs_images(&self) -> bool {
        self.images
            .as_ref()
            .is_some_and(|p| !p.stopped.load(Ordering::Relaxed))
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Closes the queue, lets the writer drain it and finish the file.
    pub fn finish(self) -> Result<RecorderStats, RecorderError> {
        match self.finish_partial() {
            (stats, None) => Ok(stats),
            (_, Some(e)) => Err(e),
        }
    }

    /// As [`Self::finish_partial`], closing the log with `outcome` (the `quadd.outcome`
    /// metadata, [`OUTCOME_METADATA`]) after every queued record: how the run ended, for
    /// `quadd report`. Waits for room in the queue (the run is over).
    pub fn finish_with(self, outcome: &LogOutcome) -> (RecorderStats, Option<RecorderError>) {
        if let Some(tx) = &self.tx {
            // An error means the writer stopped (its error comes back below).
            let _ = tx.send(Record::Outcome(Box::new(outcome.clone())));
        }
        self.finish_partial()
    }

    /// As [`Self::finish`], keeping what was recorded when the writer failed (a full disk):
    /// the counts up to the failure and the error. The file then holds the chunks written
    /// before it (a readable prefix), without its summary section.
    pub fn finish_partial(mut self) -> (RecorderStats, Option<RecorderError>) {
        self.tx = None;
        match self.thread.take() {
            Some(t) => t
                .join()
                .unwrap_or((RecorderStats::default(), Some(RecorderError::Panicked))),
            None => (RecorderStats::default(), None),
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Channel ids of the topics.
#[derive(Debug, Clone, Copy)]
struct Channels {
    truth: u16,
    estimate: u16,
    command: u16,
    marker: u16,
    imu: u16,
    timing: u16,
    pose: u16,
    events: u16,
    baro: u16,
    detection: u16,
    image: u16,
}

/// The recorder thread's image encoder: settings, reused buffers, the pool's return path.
struct ImageEncoder {
    cfg: ImageLogConfig,
    encoded: Vec<u8>,
    base64: String,
    free: SyncSender<Box<[u8]>>,
}

impl ImageEncoder {
    fn new(cfg: ImageLogConfig, free: SyncSender<Box<[u8]>>) -> Self {
        Self {
            cfg,
            encoded: Vec::new(),
            base64: String::new(),
            free,
        }
    }

    /// Encodes `pixels` into `self.encoded` and its base64 into `self.base64`.
    fn encode(&mut self, pixels: &[u8]) -> Result<(), quadd_vision::VisionError> {
        let (w, h) = (self.cfg.width, self.cfg.height);
        match self.cfg.format {
            ImageFormat::Jpeg => image_io::encode_jpeg_gray(
                pixels,
                w,
                h,
                u8::try_from(self.cfg.jpeg_quality.clamp(1, 100)).unwrap_or(90),
                &mut self.encoded,
            )?,
            ImageFormat::Png => {
                image_io::encode_png_gray(pixels, w, h, PngCompression::Fast, &mut self.encoded)?;
            }
        }
        base64_into(&self.encoded, &mut self.base64);
        Ok(())
    }
}

/// Standard base64 (RFC 4648 §4, with padding) of `data` into `out`.
fn base64_into(data: &[u8], out: &mut String) {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    out.clear();
    out.reserve(data.len().div_ceil(3) * 4);
    for c in data.chunks(3) {
        let b1 = c.get(1).copied().unwrap_or(0);
        let b2 = c.get(2).copied().unwrap_or(0);
        let n = (u32::from(c[0]) << 16) | (u32::from(b1) << 8) | u32::from(b2);
        let sym = |shift: u32| char::from(ALPHABET[((n >> shift) & 63) as usize]);
        out.push(sym(18));
        out.push(sym(12));
        out.push(if c.len() > 1 { sym(6) } else { '=' });
        out.push(if c.len() > 2 { sym(0) } else { '=' });
    }
}

struct Writer {
    mcap: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    channels: Channels,
    images: Option<ImageEncoder>,
    sequence: u32,
    buf: Vec<u8>,
    since_flush: u64,
    chunk_size: u64,
    last_flush: Instant,
    stats: RecorderStats,
}

fn state_schema(title: &str) -> serde_json::Value {
    let mut props = serde_json::Map::new();
    props.insert(
        "t".into(),
        json!({"type": "number", "description": "time the state is valid for [s] since start"}),
    );
    let docs = [
        "north position [m], NED",
        "east position [m], NED",
        "down position [m], NED (altitude h = -z)",
        "north velocity [m/s], NED",
        "east velocity [m/s], NED",
        "down velocity [m/s], NED",
        "roll angle phi [rad], ZYX Euler (eq. 6)",
        "pitch angle theta [rad], ZYX Euler (eq. 6)",
        "yaw angle psi [rad], ZYX Euler (eq. 6)",
        "roll rate p [rad/s], body FRD",
        "pitch rate q [rad/s], body FRD",
        "yaw rate r [rad/s], body FRD",
    ];
    for (name, doc) in quadd_dynamics::state::NAMES.iter().zip(docs) {
        props.insert(
            (*name).into(),
            json!({"type": "number", "description": doc}),
        );
    }
    json!({"title": title, "type": "object", "properties": props,
           "description": "the 12-state in the pinned order x y z vx vy vz phi theta psi p q r"})
}

/// The JSON Schema of `/pose` (`foxglove.PoseInFrame` plus quadd's `t`), shared with
/// `quadd convert`.
pub fn pose_schema() -> serde_json::Value {
    schemas()
        .into_iter()
        .find(|(topic, _, _)| *topic == topics::POSE.log)
        .map(|(_, _, schema)| schema)
        .unwrap_or_default()
}

/// The channels the recorder registers: (topic, schema name, JSON Schema), in channel order.
/// `docs/log-topics.md` is generated from them.
pub fn schemas() -> [(&'static str, &'static str, serde_json::Value); 11] {
    let vec3 = |doc: &str| {
        json!({"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
               "description": doc})
    };
    let t = json!({"type": "number", "description": "time the data is valid for [s] since start"});
    let stamp = json!({"type": "object", "title": "time",
        "description": "the same time as sec + nsec since start",
        "properties": {
            "sec": {"type": "integer", "minimum": 0, "description": "whole seconds [s]"},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999,
                     "description": "nanoseconds [ns]"}}});
    [
        (
            topics::TRUTH_STATE.log,
            "quadd.State",
            state_schema("quadd.State"),
        ),
        (
            topics::ESTIMATE_STATE.log,
            "quadd.State",
            state_schema("quadd.State"),
        ),
        (
            topics::CONTROL_COMMAND.log,
            "quadd.Command",
            json!({"title": "quadd.Command", "type": "object", "properties": {
                "t": t,
                "mode": {"type": "integer", "description": "control mode: 1 (Lemma 1 + 2) or 2 (linear state feedback)"},
                "u": {"type": "number", "description": "total thrust [N] along -z_b"},
                "mx": {"type": "number", "description": "body moment M_alpha [N m], FRD"},
                "my": {"type": "number", "description": "body moment M_beta [N m], FRD"},
                "mz": {"type": "number", "description": "body moment M_gamma [N m], FRD"},
                "omega": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4,
                          "description": "rotor speeds [rad/s], rotor order of Fig. 2"},
                "saturated": {"type": "boolean", "description": "true when the allocation saturated a rotor"}}}),
        ),
        (
            topics::VISION_MARKER.log,
            "quadd.Marker",
            json!({"title": "quadd.Marker", "type": "object", "properties": {
                "t": {"type": "number", "description": "capture time of the frame [s] since start"},
                "id": {"type": "integer", "description": "ArUco id of the marker (-1: none)"},
                "visible": {"type": "boolean", "description": "true when the marker was detected in this frame"},
                "x": {"type": "number", "description": "north offset of the marker from the vehicle [m], NED (0 when not visible)"},
                "y": {"type": "number", "description": "east offset of the marker from the vehicle [m], NED"},
                "z": {"type": "number", "description": "down offset of the marker from the vehicle [m], NED"},
                "reproj_err_px": {"type": "number", "description": "RMS corner reprojection error [px] (0 when not visible)"}}}),
        ),
        (
            topics::IMU.log,
            "quadd.Imu",
            json!({"title": "quadd.Imu", "type": "object", "properties": {
                "t": t,
                "gyro": vec3("angular rate [rad/s], body FRD"),
                "accel": vec3("specific force [m/s^2], body FRD (about [0, 0, -g] at rest, level)"),
                "mag": vec3("magnetic field [gauss], body FRD")},
                "description": "one IMU sample"}),
        ),
        (
            topics::LOOP_TIMING.log,
            "quadd.LoopTiming",
            json!({"title": "quadd.LoopTiming", "type": "object", "properties": {
                "t": {"type": "number", "description": "the tick's nominal time [s] since start"},
                "tick": {"type": "integer", "description": "tick index since start"},
                "period_us": {"type": "number", "description": "time since the previous tick started [us]: wall clock in real time, the simulated period in lockstep"},
                "compute_us": {"type": "number", "description": "wall-clock time spent in the tick's stages [us]"},
                "deadline_miss": {"type": "boolean", "description": "true when the tick missed its deadline"}}}),
        ),
        (
            topics::POSE.log,
            "foxglove.PoseInFrame",
            json!({"title": "foxglove.PoseInFrame", "type": "object", "properties": {
                "t": t,
                "timestamp": stamp,
                "frame_id": {"type": "string", "description": "the frame the pose is in: ned"},
                "pose": {"type": "object", "properties": {
                    "position": {"type": "object", "properties": {
                        "x": {"type": "number", "description": "north [m], NED"},
                        "y": {"type": "number", "description": "east [m], NED"},
                        "z": {"type": "number", "description": "down [m], NED"}}},
                    "orientation": {"type": "object",
                        "description": "Hamilton quaternion rotating body FRD vectors into NED",
                        "properties": {
                        "x": {"type": "number", "description": "quaternion x [1]"},
                        "y": {"type": "number", "description": "quaternion y [1]"},
                        "z": {"type": "number", "description": "quaternion z [1]"},
                        "w": {"type": "number", "description": "quaternion w [1]"}}}}}}}),
        ),
        (
            topics::EVENTS.log,
            "quadd.Event",
            json!({"title": "quadd.Event", "type": "object", "properties": {
                "t": t,
                "kind": {"type": "string", "description": "what happened: mode_switch, mission_phase, failsafe_*, armed, landed, ..."},
                "value": {"type": ["number", "null"], "description": "a number qualifying the event [unit set by the kind] (null when none)"}}}),
        ),
        (
            topics::BARO.log,
            "quadd.Baro",
            json!({"title": "quadd.Baro", "type": "object", "properties": {
                "t": t,
                "altitude_m": {"type": "number",
                               "description": "pressure altitude above the start [m], h = -z"}}}),
        ),
        (
            topics::VISION_DETECTION.log,
            "quadd.Detection",
            json!({"title": "quadd.Detection", "type": "object",
                "description": "the detector's raw ArUco output of one processed camera frame",
                "properties": {
                "t": {"type": "number", "description": "time of the tick that processed the frame [s] since start"},
                "t_capture": {"type": "number", "description": "capture time of the frame [s] since start"},
                "ok": {"type": "boolean", "description": "false: the detector failed on the frame"},
                "markers": {"type": "array", "description": "the pad-id markers found", "items": {"type": "object", "properties": {
                    "id": {"type": "integer", "description": "ArUco id"},
                    "corners": {"type": "array", "minItems": 4, "maxItems": 4,
                        "description": "the 4 corners as (u, v) [px] in the distorted image (origin top-left pixel), ArUco order: top-left, top-right, bottom-right, bottom-left",
                        "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}}}}},
                "overflow": {"type": "integer", "description": "markers not logged (record full)"}}}),
        ),
        (
            topics::CAMERA_IMAGE.log,
            "foxglove.CompressedImage",
            json!({"title": "foxglove.CompressedImage", "description": "A compressed image",
                "type": "object", "properties": {
                "t": {"type": "number", "description": "capture time of the frame [s] since start"},
                "timestamp": stamp,
                "frame_id": {"type": "string", "description": "camera optical frame: x right, y down, z along the optical axis"},
                "data": {"type": "string", "contentEncoding": "base64", "description": "the compressed image (JPEG or PNG, 8-bit gray), base64"},
                "format": {"type": "string", "description": "image format: jpeg or png"}},
                "required": ["timestamp", "frame_id", "data", "format"]}),
        ),
    ]
}

/// `/truth/state`, `/estimate/state` as JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateJson {
    /// Seconds since start.
    pub t: f64,
    /// North [m].
    pub x: f64,
    /// East [m].
    pub y: f64,
    /// Down [m].
    pub z: f64,
    /// North velocity [m/s].
    pub vx: f64,
    /// East velocity [m/s].
    pub vy: f64,
    /// Down velocity [m/s].
    pub vz: f64,
    /// Roll φ [rad].
    pub phi: f64,
    /// Pitch θ [rad].
    pub theta: f64,
    /// Yaw ψ [rad].
    pub psi: f64,
    /// Roll rate p [rad/s].
    pub p: f64,
    /// Pitch rate q [rad/s].
    pub q: f64,
    /// Yaw rate r [rad/s].
    pub r: f64,
}

impl StateJson {
    /// From a payload.
    pub fn from_sample(s: &StateSample) -> Self {
        let x = &s.state;
        Self {
            t: s.t,
            x: x[0],
            y: x[1],
            z: x[2],
            vx: x[3],
            vy: x[4],
            vz: x[5],
            phi: x[6],
            theta: x[7],
            psi: x[8],
            p: x[9],
            q: x[10],
            r: x[11],
        }
    }

    /// To a payload.
    pub fn to_sample(&self) -> StateSample {
        StateSample {
            t: self.t,
            state: [
                self.x, self.y, self.z, self.vx, self.vy, self.vz, self.phi, self.theta, self.psi,
                self.p, self.q, self.r,
            ],
        }
    }
}

/// `/control/command` as JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CommandJson {
    /// Seconds since start.
    pub t: f64,
    /// Mode 1 or 2.
    pub mode: u32,
    /// Thrust [N].
    pub u: f64,
    /// M_alpha [N·m].
    pub mx: f64,
    /// M_beta [N·m].
    pub my: f64,
    /// M_gamma [N·m].
    pub mz: f64,
    /// Rotor speeds [rad/s].
    pub omega: [f64; 4],
    /// A rotor saturated.
    pub saturated: bool,
}

impl CommandJson {
    /// From a payload.
    pub fn from_sample(c: &topics::CommandSample) -> Self {
        Self {
            t: c.t,
            mode: c.mode,
            u: c.u,
            mx: c.moments[0],
            my: c.moments[1],
            mz: c.moments[2],
            omega: c.omega,
            saturated: c.saturated != 0,
        }
    }
}

#[derive(Serialize)]
struct MarkerJson {
    t: f64,
    id: i32,
    visible: bool,
    x: f64,
    y: f64,
    z: f64,
    reproj_err_px: f64,
}

/// `/imu` as JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuJson {
    /// Sample time [s since start].
    pub t: f64,
    /// Angular rate [rad/s], FRD.
    pub gyro: [f64; 3],
    /// Specific force [m/s²], FRD.
    pub accel: [f64; 3],
    /// Magnetic field [gauss], FRD.
    pub mag: [f64; 3],
}

#[derive(Serialize)]
struct TimingJson {
    t: f64,
    tick: u64,
    period_us: f64,
    compute_us: f64,
    deadline_miss: bool,
}

#[derive(Serialize)]
struct Stamp {
    sec: u64,
    nsec: u32,
}

#[derive(Serialize)]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct Xyzw {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct Pose {
    position: Xyz,
    orientation: Xyzw,
}

#[derive(Serialize)]
struct PoseInFrame {
    t: f64,
    timestamp: Stamp,
    frame_id: &'static str,
    pose: Pose,
}

#[derive(Serialize)]
struct EventJson {
    t: f64,
    kind: &'static str,
    value: f64,
}

/// `/baro` as JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaroJson {
    /// Sample time [s since start].
    pub t: f64,
    /// Pressure altitude above the start [m].
    pub altitude_m: f64,
}

/// One marker of `/vision/detection`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RawMarkerJson {
    /// ArUco id.
    pub id: i32,
    /// Corners [u, v] [px], ArUco order.
    pub corners: [[f64; 2]; 4],
}

/// `/vision/detection` as JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionJson {
    /// The tick that processed the frame [s since start].
    pub t: f64,
    /// Capture time [s since start].
    pub t_capture: f64,
    /// False when the detector failed on the frame.
    pub ok: bool,
    /// The raw markers.
    pub markers: Vec<RawMarkerJson>,
    /// Markers not logged (record full).
    pub overflow: u32,
}

/// `/vision/detection` as written (borrowing the fixed-size record: no allocation).
#[derive(Serialize)]
struct DetectionOut<'a> {
    t: f64,
    t_capture: f64,
    ok: bool,
    markers: &'a [MarkerOut],
    overflow: u32,
}

#[derive(Serialize, Clone, Copy, Default)]
struct MarkerOut {
    id: i32,
    corners: [[f64; 2]; 4],
}

#[derive(Serialize)]
struct CompressedImageJson<'a> {
    t: f64,
    timestamp: Stamp,
    frame_id: &'static str,
    data: &'a str,
    format: &'static str,
}

/// The foxglove `time` of `t` seconds.
fn stamp(t: f64) -> Stamp {
    let ns = ns(t);
    Stamp {
        sec: ns / 1_000_000_000,
        nsec: (ns % 1_000_000_000) as u32,
    }
}

/// Nanoseconds of `t` seconds (log and publish time of a message).
fn ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

impl Writer {
    fn new(out: BufWriter<File>, config: &RecorderConfig) -> Result<Self, RecorderError> {
        let path = config.path.clone();
        let mcap_err = |source| mcap_error(&path, source);
        let mut mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(config.zstd_level)
            .chunk_size(None)
            .profile("")
            .library(concat!("quadd ", env!("CARGO_PKG_VERSION")))
            .create(out)
            .map_err(mcap_err)?;
        mcap.write_metadata(&mcap::records::Metadata {
            name: "quadd".into(),
            metadata: config.metadata.clone(),
        })
        .map_err(mcap_err)?;
        let mut ids = [0u16; 11];
        for (i, (topic, name, schema)) in schemas().into_iter().enumerate() {
            let bytes = serde_json::to_vec(&schema).unwrap_or_default();
            let sid = mcap
                .add_schema(name, "jsonschema", &bytes)
                .map_err(mcap_err)?;
            ids[i] = mcap
                .add_channel(sid, topic, "json", &BTreeMap::new())
                .map_err(mcap_err)?;
        }
        let channels = Channels {
            truth: ids[0],
            estimate: ids[1],
            command: ids[2],
            marker: ids[3],
            imu: ids[4],
            timing: ids[5],
            pose: ids[6],
            events: ids[7],
            baro: ids[8],
            detection: ids[9],
            image: ids[10],
        };
        // Schemas, channels and metadata reach the file before any message: flushed by the
        // writer thread first thing (`run`), so a full disk is a recording failure reported
        // with the run's summary, not a start-up error.
        Ok(Self {
            mcap,
            path,
            channels,
            images: None,
            sequence: 0,
            buf: Vec::with_capacity(1024),
            since_flush: 0,
            chunk_size: config.chunk_size_bytes,
            last_flush: Instant::now(),
            stats: RecorderStats::default(),
        })
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecorderError {
        mcap_error(&self.path, source)
    }

    fn write<T: Serialize>(
        &mut self,
        channel: u16,
        t: f64,
        value: &T,
    ) -> Result<(), RecorderError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, value).map_err(|e| RecorderError::Io {
            path: self.path.clone(),
            source: e.into(),
        })?;
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: ns(t),
            publish_time: ns(t),
        };
        let res = self.mcap.write_to_known_channel(&header, &self.buf);
        res.map_err(|e| self.mcap_err(e))?;
        self.stats.messages += 1;
        self.since_flush += self.buf.len() as u64;
        Ok(())
    }

    fn write_tick(&mut self, r: &TickRecord) -> Result<(), RecorderError> {
        let ch = self.channels;
        if let Some(truth) = &r.truth {
            self.write(ch.truth, truth.t, &StateJson::from_sample(truth))?;
        }
        let e = &r.estimate;
        self.write(ch.estimate, e.t, &StateJson::from_sample(e))?;
        let c = &r.command;
        self.write(ch.command, c.t, &CommandJson::from_sample(c))?;
        if let Some(m) = &r.marker {
            let j = MarkerJson {
                t: m.t,
                id: m.id,
                visible: m.visible != 0,
                x: m.position_ned_m[0],
                y: m.position_ned_m[1],
                z: m.position_ned_m[2],
                reproj_err_px: m.reproj_err_px,
            };
            self.write(ch.marker, m.t, &j)?;
        }
        if let Some(i) = &r.imu {
            let j = ImuJson {
                t: i.t,
                gyro: i.gyro,
                accel: i.accel,
                mag: i.mag,
            };
            self.write(ch.imu, i.t, &j)?;
        }
        let tm = &r.timing;
        let j = TimingJson {
            t: tm.t,
            tick: tm.tick,
            period_us: tm.period_us,
            compute_us: tm.compute_us,
            deadline_miss: tm.deadline_miss != 0,
        };
        self.write(ch.timing, tm.t, &j)?;
        let src = r.truth.unwrap_or(r.estimate);
        let p = PoseSample::from_state(src.t, &src.state);
        let stamp = ns(p.t);
        let j = PoseInFrame {
            t: p.t,
            timestamp: Stamp {
                sec: stamp / 1_000_000_000,
                nsec: (stamp % 1_000_000_000) as u32,
            },
            frame_id: "ned",
            pose: Pose {
                position: Xyz {
                    x: p.position_ned_m[0],
                    y: p.position_ned_m[1],
                    z: p.position_ned_m[2],
                },
                orientation: Xyzw {
                    x: p.orientation_xyzw[0],
                    y: p.orientation_xyzw[1],
                    z: p.orientation_xyzw[2],
                    w: p.orientation_xyzw[3],
                },
            },
        };
        self.write(ch.pose, p.t, &j)
    }

    fn write_detection(&mut self, d: &DetectionSample) -> Result<(), RecorderError> {
        let mut markers = [MarkerOut::default(); topics::MAX_LOGGED_MARKERS];
        let n = d.n.min(topics::MAX_LOGGED_MARKERS);
        for (o, m) in markers.iter_mut().zip(&d.markers[..n]) {
            *o = MarkerOut {
                id: m.id,
                corners: m.corners_px,
            };
        }
        let j = DetectionOut {
            t: d.t,
            t_capture: d.t_capture,
            ok: d.ok,
            markers: &markers[..n],
            overflow: d.overflow,
        };
        self.write(self.channels.detection, d.t, &j)
    }

    fn write_image(&mut self, img: ImageRecord) -> Result<(), RecorderError> {
        let Some(enc) = self.images.as_mut() else {
            return Ok(());
        };
        let t0 = Instant::now();
        let encoded = enc.encode(&img.pixels);
        let dt = u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX);
        // The buffer goes back to the pool (it has room for every buffer: cannot fail).
        let _ = enc.free.try_send(img.pixels);
        if encoded.is_err() {
            self.stats.images_dropped += 1;
            return Ok(());
        }
        self.stats.image_encode_ns += dt;
        self.stats.image_encode_ns_max = self.stats.image_encode_ns_max.max(dt);
        self.stats.image_bytes += enc.encoded.len() as u64;
        let format = enc.cfg.format.name();
        // Take the text out for the write (no copy), then put it back for reuse.
        let data = std::mem::take(&mut enc.base64);
        let j = CompressedImageJson {
            t: img.t,
            timestamp: stamp(img.t),
            frame_id: "camera",
            data: &data,
            format,
        };
        let res = self.write(self.channels.image, img.t, &j);
        if let Some(enc) = self.images.as_mut() {
            enc.base64 = data;
        }
        res?;
        self.stats.images_written += 1;
        Ok(())
    }

    fn maybe_flush(&mut self) -> Result<(), RecorderError> {
        if self.since_flush >= self.chunk_size
            || self.last_flush.elapsed() >= Duration::from_secs(1)
        {
            let res = self.mcap.flush();
            res.map_err(|e| self.mcap_err(e))?;
            self.since_flush = 0;
            self.last_flush = Instant::now();
            self.stats.chunks += 1;
        }
        Ok(())
    }

    /// Writes every queued record until the queue closes, then finishes the file. A write
    /// error (a full disk) stops the recording at once: it is reported on stderr as it
    /// happens (a real-time run goes on, but not silently), the queue is closed (later
    /// records are dropped by the senders) and the error comes back with the counts so far.
    fn run(mut self, rx: &Receiver<Record>) -> (RecorderStats, Option<RecorderError>) {
        let failed = |stats: RecorderStats, e: RecorderError| {
            quadd_files::output::warn(&format!("quadd: error: {e}; recording stopped"));
            (stats, Some(e))
        };
        if let Err(e) = self.drain(rx) {
            return failed(self.stats, e);
        }
        let stats = self.stats;
        let path = self.path.clone();
        if let Err(e) = self.mcap.finish() {
            return failed(stats, mcap_error(&path, e));
        }
        self.stats.chunks += 1;
        let stats = self.stats;
        let mut file = self.mcap.into_inner();
        if let Err(source) = file.flush() {
            return failed(stats, RecorderError::Io { path, source });
        }
        (stats, None)
    }

    fn drain(&mut self, rx: &Receiver<Record>) -> Result<(), RecorderError> {
        self.mcap.flush().map_err(|e| self.mcap_err(e))?;
        while let Ok(r) = rx.recv() {
            match r {
                Record::Tick(t) => self.write_tick(&t)?,
                Record::Event(e) => {
                    let j = EventJson {
                        t: e.t,
                        kind: e.kind.name(),
                        value: e.value,
                    };
                    self.write(self.channels.events, e.t, &j)?;
                }
                Record::Baro(b) => {
                    let j = BaroJson {
                        t: b.t,
                        altitude_m: b.altitude_m,
                    };
                    self.write(self.channels.baro, b.t, &j)?;
                }
                Record::Detection(d) => self.write_detection(&d)?,
                Record::Image(img) => self.write_image(img)?,
                Record::Outcome(o) => {
                    let res = self.mcap.write_metadata(&mcap::records::Metadata {
                        name: OUTCOME_METADATA.into(),
                        metadata: o.metadata(),
                    });
                    res.map_err(|e| self.mcap_err(e))?;
                }
            }
            self.maybe_flush()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{MatTraitConst, MatTraitConstManual, Vector};
    use opencv::imgcodecs;

    #[test]
    fn base64_matches_rfc_4648_test_vectors() {
        let mut s = String::new();
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            base64_into(plain.as_bytes(), &mut s);
            assert_eq!(s, coded);
        }
        base64_into(&[0xfb, 0xff, 0xbf], &mut s);
        assert_eq!(s, "+/+/");
    }

    fn decode_base64(s: &str) -> Vec<u8> {
        let alphabet = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut bits = 0u32;
        let (mut n, mut out) = (0, Vec::new());
        for c in s.bytes().filter(|&c| c != b'=') {
            let v = alphabet.iter().position(|&a| a == c).unwrap();
            bits = (bits << 6) | u32::try_from(v).unwrap();
            n += 6;
            if n >= 8 {
                n -= 8;
                out.push(u8::try_from((bits >> n) & 0xff).unwrap());
            }
        }
        out
    }

    fn start(path: &Path, drop_when_full: bool, format: ImageFormat, size: (u32, u32)) -> Recorder {
        Recorder::start_with_images(
            &RecorderConfig {
                path: path.to_path_buf(),
                chunk_size_bytes: 64 * 1024,
                zstd_level: 3,
                queue_capacity: 64,
                drop_when_full,
                metadata: BTreeMap::new(),
            },
            Some(ImageLogConfig {
                width: size.0,
                height: size.1,
                format,
                jpeg_quality: 90,
            }),
        )
        .unwrap()
    }

    #[test]
    fn png_images_round_trip_bit_exact_through_the_mcap_reader_and_opencv() {
        // GIVEN a recorder logging 64 x 48 PNG frames and three distinct frames
        let path = std::env::temp_dir().join(format!("quadd-rec-png-{}.mcap", std::process::id()));
        let rec = start(&path, false, ImageFormat::Png, (64, 48));
        let frames: Vec<Vec<u8>> = (0..3u32)
            .map(|k| {
                (0..64 * 48u32)
                    .map(|i| u8::try_from((i * 7 + k * 31) % 251).unwrap())
                    .collect()
            })
            .collect();
        for (k, f) in frames.iter().enumerate() {
            assert!(rec.image(0.2 * k as f64, f));
        }
        // a frame of the wrong size is refused and counted, and stop_images ends the logging.
        assert!(!rec.image(0.7, &frames[0][1..]));
        assert_eq!(rec.stop_images(), 3);
        assert!(!rec.image(0.8, &frames[0]));
        let stats = rec.finish().unwrap();
        assert_eq!((stats.images_written, stats.images_dropped), (3, 1));
        // WHEN the log is read with the mcap crate and each image decoded by OpenCV
        let bytes = std::fs::read(&path).unwrap();
        let mut seen = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            if m.channel.topic != topics::CAMERA_IMAGE.log {
                continue;
            }
            assert_eq!(
                m.channel.schema.as_ref().unwrap().name,
                "foxglove.CompressedImage"
            );
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            assert_eq!(v["format"], "png");
            let png = decode_base64(v["data"].as_str().unwrap());
            let img =
                imgcodecs::imdecode(&Vector::<u8>::from_slice(&png), imgcodecs::IMREAD_UNCHANGED)
                    .unwrap();
            // THEN each is the frame that went in, pixel for pixel, at its capture time.
            assert_eq!((img.cols(), img.rows(), img.channels()), (64, 48, 1));
            assert_eq!(img.data_bytes().unwrap(), frames[seen].as_slice());
            assert_eq!(m.log_time, ns(0.2 * seen as f64));
            seen += 1;
        }
        assert_eq!(seen, 3);
        let _ = std::fs::remove_file(path);
    }

    #[test]
    fn in_real_time_a_frame_without_a_free_buffer_is_dropped_and_counted() {
        // GIVEN a real-time recorder and many more frames offered at once than its pool holds
        let path = std::env::temp_dir().join(format!("quadd-rec-rt-{}.mcap", std::process::id()));
        let rec = start(&path, true, ImageFormat::Jpeg, (640, 480));
        let frame: Vec<u8> = (0..640 * 480u32)
            .map(|i| u8::try_from(i % 253).unwrap())
            .collect();
        let offered = 200u32;
        let queued = (0..offered)
            .filter(|k| rec.image(f64::from(*k) * 1e-3, &frame))
            .count() as u64;
        let stats = rec.finish().unwrap();
        // THEN the caller never waited for the encoder (a 640 x 480 encode takes ≈ 1 ms, a copy
        // ≈ 0.03 ms, so most frames found the pool busy and were dropped), and every frame is
        // either written or counted as dropped.
        assert_eq!(stats.images_written, queued);
        assert_eq!(
            stats.images_written + stats.images_dropped,
            u64::from(offered)
        );
        assert!(stats.images_written >= IMAGE_POOL_FRAMES as u64);
        assert!(stats.images_dropped > 0, "{stats:?}");
        let _ = std::fs::remove_file(path);
    }
}
