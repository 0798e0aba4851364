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
//!   `quadd`, so [`crate::replay`] can rebuild the same controller.
//!
//! Topics written: `/truth/state` (sim), `/estimate/state`, `/control/command`,
//! `/vision/marker`, `/imu`, `/loop/timing` (all per tick except the marker, per camera frame),
//! `/pose` (`foxglove.PoseInFrame`, per tick) and `/events` (per event).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::topics::{self, Event, PoseSample, StateSample, TickRecord};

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

/// What went through the recorder.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecorderStats {
    /// Messages written.
    pub messages: u64,
    /// Tick records dropped because the queue was full (real time only).
    pub dropped: u64,
    /// Chunks flushed.
    pub chunks: u64,
}

/// One queued item.
#[derive(Debug, Clone, Copy)]
#[expect(
    clippy::large_enum_variant,
    reason = "queue slots are fixed-size and preallocated, so the tick never allocates"
)]
enum Record {
    Tick(TickRecord),
    Event(Event),
}

/// The tick's end of the recorder.
#[derive(Debug)]
pub struct Recorder {
    tx: Option<SyncSender<Record>>,
    drop_when_full: bool,
    dropped: Arc<AtomicU64>,
    thread: Option<JoinHandle<Result<RecorderStats, RecorderError>>>,
    path: PathBuf,
}

impl Recorder {
    /// Creates the file and starts the writer thread.
    pub fn start(config: &RecorderConfig) -> Result<Self, RecorderError> {
        let path = config.path.clone();
        let file = File::create(&path).map_err(|source| RecorderError::Io {
            path: path.clone(),
            source,
        })?;
        let writer = Writer::new(BufWriter::with_capacity(256 * 1024, file), config)?;
        let (tx, rx) = sync_channel(config.queue_capacity);
        let dropped = Arc::new(AtomicU64::new(0));
        let dropped_thread = Arc::clone(&dropped);
        let thread = std::thread::Builder::new()
            .name("quadd-recorder".into())
            .spawn(move || {
                let mut stats = writer.run(&rx)?;
                stats.dropped = dropped_thread.load(Ordering::Relaxed);
                Ok(stats)
            })
            .map_err(|source| RecorderError::Io {
                path: path.clone(),
                source,
            })?;
        Ok(Self {
            tx: Some(tx),
            drop_when_full: config.drop_when_full,
            dropped,
            thread: Some(thread),
            path,
        })
    }

    /// The log file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn push(&self, r: &Record) {
        let Some(tx) = &self.tx else { return };
        if self.drop_when_full {
            match tx.try_send(*r) {
                Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                Err(TrySendError::Full(_)) => {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        } else if tx.send(*r).is_err() {
            // The writer stopped (its error is reported by `finish`).
        }
    }

    /// Queues one tick (never allocates; in real time never blocks).
    pub fn tick(&self, r: &TickRecord) {
        self.push(&Record::Tick(*r));
    }

    /// Queues one event.
    pub fn event(&self, e: &Event) {
        self.push(&Record::Event(*e));
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Closes the queue, lets the writer drain it and finish the file.
    pub fn finish(mut self) -> Result<RecorderStats, RecorderError> {
        self.tx = None;
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| RecorderError::Panicked)?,
            None => Ok(RecorderStats::default()),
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
}

struct Writer {
    mcap: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    channels: Channels,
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
        json!({"type": "number", "description": "seconds since start"}),
    );
    let units = [
        "m", "m", "m", "m/s", "m/s", "m/s", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s",
    ];
    for (name, unit) in quadd_dynamics::state::NAMES.iter().zip(units) {
        props.insert(
            (*name).into(),
            json!({"type": "number", "description": format!("[{unit}] NED / ZYX Euler / FRD body rates")}),
        );
    }
    json!({"title": title, "type": "object", "properties": props})
}

fn schemas() -> [(&'static str, &'static str, serde_json::Value); 8] {
    let vec3 = json!({"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3});
    let t = json!({"type": "number", "description": "seconds since start"});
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
                "mode": {"type": "integer", "description": "1: Lemma 1+2, 2: linear state feedback"},
                "u": {"type": "number", "description": "total thrust [N] along -z_b"},
                "mx": {"type": "number", "description": "body moment M_alpha [N m]"},
                "my": {"type": "number", "description": "body moment M_beta [N m]"},
                "mz": {"type": "number", "description": "body moment M_gamma [N m]"},
                "omega": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4,
                          "description": "rotor speeds [rad/s], rotor order of Fig. 2"},
                "saturated": {"type": "boolean"}}}),
        ),
        (
            topics::VISION_MARKER.log,
            "quadd.Marker",
            json!({"title": "quadd.Marker", "type": "object", "properties": {
                "t": t, "id": {"type": "integer"}, "visible": {"type": "boolean"},
                "x": {"type": "number", "description": "marker relative to vehicle, NED [m]"},
                "y": {"type": "number"}, "z": {"type": "number"},
                "reproj_err_px": {"type": "number"}}}),
        ),
        (
            topics::IMU.log,
            "quadd.Imu",
            json!({"title": "quadd.Imu", "type": "object", "properties": {
                "t": t, "gyro": vec3, "accel": vec3, "mag": vec3},
                "description": "body FRD: gyro [rad/s], accel specific force [m/s^2], mag [gauss]"}),
        ),
        (
            topics::LOOP_TIMING.log,
            "quadd.LoopTiming",
            json!({"title": "quadd.LoopTiming", "type": "object", "properties": {
                "t": t, "tick": {"type": "integer"},
                "period_us": {"type": "number"}, "compute_us": {"type": "number"},
                "deadline_miss": {"type": "boolean"}}}),
        ),
        (
            topics::POSE.log,
            "foxglove.PoseInFrame",
            json!({"title": "foxglove.PoseInFrame", "type": "object", "properties": {
                "t": t,
                "timestamp": {"type": "object", "properties": {
                    "sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}}},
                "frame_id": {"type": "string"},
                "pose": {"type": "object", "properties": {
                    "position": {"type": "object", "properties": {
                        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
                    "orientation": {"type": "object", "properties": {
                        "x": {"type": "number"}, "y": {"type": "number"},
                        "z": {"type": "number"}, "w": {"type": "number"}}}}}}}),
        ),
        (
            topics::EVENTS.log,
            "quadd.Event",
            json!({"title": "quadd.Event", "type": "object", "properties": {
                "t": t, "kind": {"type": "string"}, "value": {"type": "number"}}}),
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

#[derive(Serialize)]
struct ImuJson {
    t: f64,
    gyro: [f64; 3],
    accel: [f64; 3],
    mag: [f64; 3],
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

/// Nanoseconds of `t` seconds (log and publish time of a message).
fn ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

impl Writer {
    fn new(out: BufWriter<File>, config: &RecorderConfig) -> Result<Self, RecorderError> {
        let path = config.path.clone();
        let mcap_err = |source| RecorderError::Mcap {
            path: path.clone(),
            source,
        };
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
        let mut ids = [0u16; 8];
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
        };
        // Schemas, channels and metadata reach the file before any message.
        mcap.flush().map_err(mcap_err)?;
        Ok(Self {
            mcap,
            path,
            channels,
            sequence: 0,
            buf: Vec::with_capacity(1024),
            since_flush: 0,
            chunk_size: config.chunk_size_bytes,
            last_flush: Instant::now(),
            stats: RecorderStats::default(),
        })
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecorderError {
        RecorderError::Mcap {
            path: self.path.clone(),
            source,
        }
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
        let i = &r.imu;
        let j = ImuJson {
            t: i.t,
            gyro: i.gyro,
            accel: i.accel,
            mag: i.mag,
        };
        self.write(ch.imu, i.t, &j)?;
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

    fn run(mut self, rx: &Receiver<Record>) -> Result<RecorderStats, RecorderError> {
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
            }
            self.maybe_flush()?;
        }
        let res = self.mcap.finish();
        res.map_err(|e| self.mcap_err(e))?;
        self.stats.chunks += 1;
        let mut file = self.mcap.into_inner();
        file.flush().map_err(|source| RecorderError::Io {
            path: self.path.clone(),
            source,
        })?;
        Ok(self.stats)
    }
}
