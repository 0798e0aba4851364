//! Camera capture of `quadd --hardware DEVICE --camera DEVICE|FILE|URL`: OpenCV `videoio` in the
//! capture process `quadd-capture` ([`crate::capture`]: why a process, and its pipe protocol),
//! read by a capture thread here that runs ArUco detection, and a non-blocking hand-over to the
//! 200 Hz tick (the camera input of [`crate::hardware::HardwareWorld`]).
//!
//! # Sources
//!
//! * A **V4L2 device** (a character device such as `/dev/video0`): opened with `CAP_V4L2`,
//!   asked for the calibrated frame size and a one-frame driver queue (so a grab returns the
//!   newest exposure, not a stale one). Frames arrive at the device's own rate.
//! * A **video file** (anything FFmpeg reads; `CAP_FFMPEG`, then `CAP_ANY`): played in real
//!   time as a camera would deliver it — frame k is grabbed at `start + k / fps`, with the
//!   file's `CAP_PROP_FPS` (or `camera.rate_hz` when the file has none).
//! * A **network stream** (`scheme://...`: `http://`, `https://`, `rtsp://`, ... — an IP
//!   camera, or `quadd emulate --camera-port`'s MJPEG): opened with `CAP_FFMPEG` (then
//!   `CAP_ANY`) with an open timeout of [`STREAM_OPEN_TIMEOUT_MS`] and a read timeout of
//!   [`STREAM_READ_TIMEOUT_MS`]; frames are taken as they arrive. A grab that fails (end of
//!   the stream, or nothing for the read timeout) stops the camera.
//!
//! # Streams: latency and FFmpeg options
//!
//! Measured on this machine (2 loaded cores, release build) over `quadd emulate`'s MJPEG
//! stream on 127.0.0.1 (640×480 gray JPEG, ≈ 30 kB, 30 Hz):
//!
//! * publish → end of `grab()`: median 0.4 ms, p90 0.5 ms, max ≈ 5 ms, with or without
//!   `OPENCV_FFMPEG_CAPTURE_OPTIONS=fflags;nobuffer|flags;low_delay` (median 0.4 vs 0.5 ms):
//!   FFmpeg's MJPEG demuxer hands each part over as it completes and the server sends only the
//!   newest frame, so no queue builds up (frames carry their number in their pixels:
//!   `cargo test --release -p quadd-daemon --test e2e mjpeg_stream -- --nocapture`);
//! * grab → result posted (decode, gray, detection) in the capture thread: median 1.0–1.1 ms,
//!   p90 2.8–3.3 ms, detection alone median 0.3 ms (real renderings of the pad from a 1.65 m
//!   hover: `cargo test --release -p quadd-daemon --test e2e emulate::hil -- --nocapture`).
//!
//! So the grab time is the capture time for that stream (a 0.4 ms error, far below the 33 ms
//! frame period) and no latency estimate is subtracted, and quadd does not set
//! [`FFMPEG_OPTIONS_ENV`]: it did not help, and setting it would drop OpenCV's own default
//! (`rtsp_transport;tcp`). A real IP camera adds its own encoder and network delay (often
//! 50–200 ms), which this grab time does not see; for RTSP cameras that buffer, set
//! `OPENCV_FFMPEG_CAPTURE_OPTIONS` yourself (e.g. `rtsp_transport;udp|fflags;nobuffer`).
//!
//! The first frame is read when the camera is opened, so a source that opens but yields no
//! frame, or whose frame size differs from the calibration, is refused before the vehicle is
//! armed.
//!
//! # Per frame (capture thread)
//!
//! (capture process) grab → timestamp → retrieve (decode) → 8-bit gray (`cvtColor` from
//! BGR/BGRA; gray passes through) → the pipe → (capture thread) one copy into the detector's
//! input → `quadd_vision::detect::MarkerDetector::detect` with the attitude (body → NED,
//! eq. 6) nearest the capture time, taken from a [`SampleRing`] the tick fills → post a
//! [`ProcessedFrame`] into the single-slot [`Mailbox`].
//!
//! **Timestamps.** `t_capture_s` is `CLOCK_MONOTONIC` read right after `grab()` returned (in the
//! capture process: the clock is the machine's, the same in every process),
//! in seconds since the run's epoch (the release time of tick 0), i.e. the same time base as
//! the tick's `t` (for streams see "Streams" above). For files `file_pos_s` is the frame's own position in the file
//! (`CAP_PROP_POS_MSEC` / 1000).
//!
//! **Why detection runs here and not in the tick.** Measured on this machine (release build,
//! 640×480 frames of a 32 cm marker seen from 1.5 m, MJPG file, two cores shared with other
//! builds): read + decode ≈ 0.9 ms, gray conversion ≈ 0.14 ms, detection ≈ 0.6 ms with ROI
//! tracking and ≈ 1.7 ms on a full frame (≈ 2.5 ms in an earlier measurement). A full-frame search in the tick
//! would take a third to half of the 5 ms period on every camera tick, more under load, and a
//! decode must run off the tick anyway. So the tick only takes a finished result: its vision
//! stage costs a `try_lock` and a copy. The price is that detection uses the attitude the tick
//! last shared (at most one tick plus the telemetry latency old) rather than an interpolated
//! one.
//!
//! # Hand-over
//!
//! [`Mailbox`] holds one value. The producer replaces it (counting the replaced value as
//! dropped); the tick's [`Mailbox::try_take`] uses `try_lock` and never waits — if the
//! producer holds the lock at that instant the result is taken on the next tick. Nothing here
//! allocates per frame on the tick's side.
//!
//! # Stopping
//!
//! End of file, a device that stops delivering frames (three failed grabs in a row, or its
//! node disappears), or a capture process that dies (its exit status is the reason) ends the
//! capture thread: it records a [`CameraStop`] that the tick reads
//! without blocking ([`Camera::stopped`]) and reports as the `camera_stopped` event. The loop
//! carries on; the mission's marker-lost rules take over (see [`crate::hardware`]).
//!
//! The capture thread must be spawned before the loop thread asks for SCHED_FIFO and a CPU
//! (threads inherit both): [`Camera::open`] is called before `realtime_setup`.

use std::os::unix::fs::FileTypeExt as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex, OnceLock, PoisonError, TryLockError};
use std::thread::JoinHandle;
use std::time::Duration;

use nalgebra::{Matrix3, Vector3};
use opencv::core::Mat;
use opencv::prelude::*;
use quadd_dynamics::kinematics::rotation_matrix;
use quadd_vision::camera::{CameraConfig, Intrinsics};
use quadd_vision::detect::{DetectorConfig, MarkerDetector, RawMarker};
use quadd_vision::pad::PadConfig;

use crate::capture::{self, CaptureProcess, SourceKind};
use crate::clock::monotonic_ns;
use crate::stats::Histogram;

/// A single-slot, newest-wins mailbox between one producer and one consumer.
///
/// [`Mailbox::post`] replaces the held value (the replaced one counts as dropped);
/// [`Mailbox::try_take`] never blocks.
#[derive(Debug)]
pub struct Mailbox<T> {
    slot: Mutex<Option<T>>,
    posted: AtomicU64,
    dropped: AtomicU64,
}

impl<T> Default for Mailbox<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T> Mailbox<T> {
    /// An empty mailbox.
    pub fn new() -> Self {
        Self {
            slot: Mutex::new(None),
            posted: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        }
    }

    /// Puts `value` in the slot (producer side; holds the lock only for the swap). Returns
    /// whether an untaken older value was replaced, which is counted as dropped.
    pub fn post(&self, value: T) -> bool {
        let old = self
            .slot
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .replace(value);
        self.posted.fetch_add(1, Ordering::Relaxed);
        let replaced = old.is_some();
        if replaced {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        replaced
    }

    /// Takes the newest value, if any, without waiting: `None` when the slot is empty or the
    /// producer holds the lock at this instant.
    pub fn try_take(&self) -> Option<T> {
        match self.slot.try_lock() {
            Ok(mut g) => g.take(),
            Err(TryLockError::Poisoned(p)) => p.into_inner().take(),
            Err(TryLockError::WouldBlock) => None,
        }
    }

    /// Values posted so far.
    pub fn posted(&self) -> u64 {
        self.posted.load(Ordering::Relaxed)
    }

    /// Values replaced before they were taken.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// Samples kept by a [`SampleRing`] (64 ticks = 0.32 s at 200 Hz).
const SAMPLE_RING_LEN: usize = 64;

/// The last 64 timestamped 3-vectors — the vehicle's attitudes (Euler angles [φ, θ, ψ] [rad],
/// eq. 6) or positions (NED [m]) — for looking them up at a frame's capture time. Fixed size,
/// no allocation.
#[derive(Debug, Clone)]
pub struct SampleRing {
    /// (t [s since the run epoch], value).
    samples: [(f64, [f64; 3]); SAMPLE_RING_LEN],
    len: usize,
    next: usize,
}

impl Default for SampleRing {
    fn default() -> Self {
        Self {
            samples: [(0.0, [0.0; 3]); SAMPLE_RING_LEN],
            len: 0,
            next: 0,
        }
    }
}

impl SampleRing {
    /// Adds `value` valid at `t` [s] (overwrites the oldest).
    pub fn push(&mut self, t: f64, value: [f64; 3]) {
        self.samples[self.next] = (t, value);
        self.next = (self.next + 1) % SAMPLE_RING_LEN;
        self.len = (self.len + 1).min(SAMPLE_RING_LEN);
    }

    /// The value of the sample nearest `t` [s], if one lies within `max_gap_s` [s].
    pub fn nearest(&self, t: f64, max_gap_s: f64) -> Option<[f64; 3]> {
        self.samples[..self.len]
            .iter()
            .filter(|(ts, e)| ts.is_finite() && e.iter().all(|v| v.is_finite()))
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .filter(|(ts, _)| (ts - t).abs() <= max_gap_s)
            .map(|(_, e)| *e)
    }
}

/// Where the frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSource {
    /// A V4L2 capture device (character device), e.g. `/dev/video0`.
    Device(PathBuf),
    /// A video file, played in real time.
    File(PathBuf),
    /// A network stream (`scheme://...`: `http://`, `https://`, `rtsp://`, `udp://`, ...), e.g.
    /// an IP camera's MJPEG or the emulator's `http://127.0.0.1:PORT/stream.mjpg`: opened with
    /// FFmpeg, frames taken as they arrive.
    Stream(String),
}

impl CameraSource {
    /// Classifies `--camera` `arg`: `scheme://...` is a network stream, a character device a
    /// V4L2 device, a regular file a video file; anything else is refused.
    pub fn parse(arg: &str) -> Result<Self, CameraError> {
        if let Some((scheme, rest)) = arg.split_once("://") {
            let ok = !scheme.is_empty()
                && scheme
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '+' | '-' | '.'))
                && !rest.is_empty();
            if ok {
                return Ok(Self::Stream(arg.into()));
            }
            return Err(CameraError::NotFound {
                camera: arg.into(),
                reason: "not a URL of the form scheme://host/path".into(),
            });
        }
        let path = PathBuf::from(arg);
        match std::fs::metadata(&path) {
            Ok(m) if m.file_type().is_char_device() => Ok(Self::Device(path)),
            Ok(m) if m.is_file() => Ok(Self::File(path)),
            Ok(_) => Err(CameraError::NotFound {
                camera: arg.into(),
                reason: "neither a V4L2 device (character device), a video file nor a \
                         scheme:// URL"
                    .into(),
            }),
            Err(e) => Err(CameraError::NotFound {
                camera: arg.into(),
                reason: e.to_string(),
            }),
        }
    }

    /// The path (for a stream, its URL as a path, for display).
    pub fn path(&self) -> &Path {
        match self {
            Self::Device(p) | Self::File(p) => p,
            Self::Stream(u) => Path::new(u),
        }
    }

    /// The capture process's source kind.
    pub fn kind_of_capture(&self) -> SourceKind {
        match self {
            Self::Device(_) => SourceKind::Device,
            Self::File(_) => SourceKind::File,
            Self::Stream(_) => SourceKind::Stream,
        }
    }

    /// `"device"`, `"file"` or `"stream"`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Device(_) => "device",
            Self::File(_) => "file",
            Self::Stream(_) => "stream",
        }
    }
}

/// Why a camera could not be used. All of these are refusals before the flight (exit 2).
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The path does not exist or is neither a device nor a file.
    #[error("--camera {camera}: {reason}")]
    NotFound {
        /// The `--camera` argument.
        camera: String,
        /// What is wrong with it.
        reason: String,
    },
    /// OpenCV could not open the source.
    #[error("--camera {camera}: OpenCV cannot open it ({reason})")]
    Open {
        /// The `--camera` argument.
        camera: String,
        /// What OpenCV said, with the backends tried.
        reason: String,
    },
    /// The source opened but delivered no usable first frame.
    #[error("--camera {camera}: no frame could be read ({reason})")]
    NoFrame {
        /// The `--camera` argument.
        camera: String,
        /// Why.
        reason: String,
    },
    /// The frames do not have the calibrated size.
    #[error(
        "--camera {camera}: frames are {width}x{height} px but {calibration} is for \
         {cal_width}x{cal_height} px"
    )]
    Size {
        /// The `--camera` argument.
        camera: String,
        /// Frame width [px].
        width: i32,
        /// Frame height [px].
        height: i32,
        /// The calibration file.
        calibration: String,
        /// Calibrated width [px].
        cal_width: i32,
        /// Calibrated height [px].
        cal_height: i32,
    },
    /// The detector could not be built (bad marker or camera parameters).
    #[error("--camera {camera}: marker detector: {reason}")]
    Detector {
        /// The `--camera` argument.
        camera: String,
        /// Why.
        reason: String,
    },
    /// The source opened no stream and delivered no first frame in time (a stream that
    /// stalls after its headers, a device that never answers).
    #[error("--camera {camera}: {reason}")]
    Silent {
        /// The `--camera` argument.
        camera: String,
        /// What was waited for, and for how long.
        reason: String,
    },
    /// The capture thread could not be started.
    #[error("--camera {camera}: capture thread: {reason}")]
    Thread {
        /// The `--camera` argument.
        camera: String,
        /// Why.
        reason: String,
    },
}

/// What the camera and detector need.
#[derive(Debug, Clone)]
pub struct CameraOptions {
    /// Calibrated intrinsics (their size must match the frames).
    pub intrinsics: Intrinsics,
    /// Where they came from, for messages (`camera.calibration_file` or the `[camera]` keys).
    pub intrinsics_source: String,
    /// Frame rate to play a file at when it does not state one [Hz].
    pub fallback_rate_hz: f64,
    /// The landing pad whose markers the detector looks for (`[pad]`): the flight stack's, so
    /// that the raw corners of [`ProcessedFrame::raw`] are the ones its pose stage expects.
    pub pad: PadConfig,
}

/// What was opened.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// The source.
    pub source: CameraSource,
    /// OpenCV backend name (`V4L2`, `FFMPEG`, ...).
    pub backend: String,
    /// Frame width [px].
    pub width: i32,
    /// Frame height [px].
    pub height: i32,
    /// Frame rate [Hz]: the file's (or the fallback) for files, the device's reported rate
    /// (0 when it reports none) for devices.
    pub rate_hz: f64,
    /// Frames in the file (0 for devices or when unknown).
    pub frame_count: u64,
}

/// A detected marker of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerFix {
    /// ArUco id.
    pub id: i32,
    /// Marker centre relative to the vehicle (body origin), body frame FRD [m].
    pub position_body_m: Vector3<f64>,
    /// The same, rotated into NED with the attitude at capture [m] (the `/vision/marker`
    /// `x y z`); `None` when no attitude near the capture time was known.
    pub position_ned_m: Option<Vector3<f64>>,
    /// RMS corner reprojection error [px].
    pub reprojection_error_px: f64,
}

/// One processed frame, as handed to the tick.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessedFrame {
    /// Frame counter since the start (0-based).
    pub index: u64,
    /// Capture time: `CLOCK_MONOTONIC` right after the grab, seconds since the run epoch.
    pub t_capture_s: f64,
    /// Position of the frame in a file [s] (`None` for devices).
    pub file_pos_s: Option<f64>,
    /// The marker, when one was detected and passed the detector's checks.
    pub marker: Option<MarkerFix>,
    /// The detector returned an error for this frame (counted; the frame has no marker).
    pub detect_error: bool,
    /// The detector's raw ArUco corners of the pad's markers in this frame
    /// (`quadd_vision::detect::FrameDetections::raw`), what the flight stack's pose stage
    /// (`FlightStack::vision_recorded`) takes; `None` when the detector failed.
    pub raw: Option<Vec<RawMarker>>,
    /// Time from the grab to posting the result (decode, gray, detect) [µs].
    pub process_us: f64,
}

/// Why the capture thread ended.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraStop {
    /// When it noticed [s since the run epoch].
    pub t_s: f64,
    /// Frames delivered before it stopped.
    pub frames: u64,
    /// What happened (end of file, device gone, ...).
    pub reason: String,
}

/// Counters and timings of a capture thread (returned by [`Camera::finish`]).
#[derive(Debug, Clone, Default)]
pub struct CaptureStats {
    /// Frames processed.
    pub frames: u64,
    /// Frames with an accepted marker.
    pub with_marker: u64,
    /// Frames the detector failed on.
    pub detect_errors: u64,
    /// Grab to result posted, per frame [µs].
    pub process_us: Histogram,
    /// Detection alone, per frame [µs].
    pub detect_us: Histogram,
    /// Capture time of the first and the last frame processed [s since the run epoch].
    pub capture_span_s: Option<(f64, f64)>,
}

impl CaptureStats {
    /// The frame rate the source really delivered [Hz]: frames after the first over the time
    /// from the first capture to the last (`None` with fewer than two frames). A stream's
    /// nominal rate ([`CameraInfo::rate_hz`]) can differ from it.
    pub fn measured_rate_hz(&self) -> Option<f64> {
        let (t0, t1) = self.capture_span_s?;
        (self.frames >= 2 && t1 > t0).then(|| (self.frames - 1) as f64 / (t1 - t0))
    }
}

/// A running camera: the capture thread and the tick's side of the hand-over.
pub struct Camera {
    info: CameraInfo,
    mailbox: Arc<Mailbox<ProcessedFrame>>,
    attitude: Arc<Mutex<SampleRing>>,
    stopped: Arc<OnceLock<CameraStop>>,
    quit: Arc<AtomicBool>,
    child: Arc<Mutex<Option<u32>>>,
    start_tx: Option<Sender<u64>>,
    stats_rx: Receiver<CaptureStats>,
    thread: Option<JoinHandle<()>>,
}

/// How long [`Camera::open`] waits for the capture thread to open the source.
const OPEN_TIMEOUT: Duration = Duration::from_secs(15);
/// Attitude samples further than this from a frame's capture time are not used [s].
const ATTITUDE_MAX_GAP_S: f64 = 0.1;
/// Consecutive failed grabs after which a device counts as stopped.
const DEVICE_MAX_FAILED_GRABS: u32 = 3;
/// A stream that has not opened after this long is refused [ms] (`CAP_PROP_OPEN_TIMEOUT_MSEC`).
pub const STREAM_OPEN_TIMEOUT_MS: i32 = 10_000;
/// A grab on a stream that delivers nothing for this long fails, and the stream counts as
/// stopped [ms] (`CAP_PROP_READ_TIMEOUT_MSEC`).
pub const STREAM_READ_TIMEOUT_MS: i32 = 2_000;
/// The environment variable OpenCV's FFmpeg backend reads its demuxer options from at each
/// open (`key;value` pairs separated by `|`, e.g. `rtsp_transport;udp|fflags;nobuffer`). quadd
/// leaves it as the user set it; see the module docs ("Streams").
pub const FFMPEG_OPTIONS_ENV: &str = "OPENCV_FFMPEG_CAPTURE_OPTIONS";

impl Camera {
    /// Opens `source` on a new capture thread, reads the first frame, checks its size against
    /// `opts.intrinsics` and builds the detector. The thread then waits for
    /// [`Camera::start`].
    pub fn open(source: &CameraSource, opts: &CameraOptions) -> Result<Self, CameraError> {
        let name = source.path().display().to_string();
        let mailbox = Arc::new(Mailbox::new());
        let attitude = Arc::new(Mutex::new(SampleRing::default()));
        let stopped = Arc::new(OnceLock::new());
        let quit = Arc::new(AtomicBool::new(false));
        let child = Arc::new(Mutex::new(None));
        let (open_tx, open_rx) = mpsc::channel::<Result<CameraInfo, CameraError>>();
        let (start_tx, start_rx) = mpsc::channel::<u64>();
        let (stats_tx, stats_rx) = mpsc::channel::<CaptureStats>();
        let shared = Shared {
            mailbox: Arc::clone(&mailbox),
            attitude: Arc::clone(&attitude),
            stopped: Arc::clone(&stopped),
            quit: Arc::clone(&quit),
            child: Arc::clone(&child),
        };
        let (src, o) = (source.clone(), opts.clone());
        let thread = std::thread::Builder::new()
            .name("quadd-camera".into())
            .spawn(move || capture_thread(&src, &o, &shared, &open_tx, &start_rx, &stats_tx))
            .map_err(|e| CameraError::Thread {
                camera: name.clone(),
                reason: e.to_string(),
            })?;
        let info = match open_rx.recv_timeout(OPEN_TIMEOUT) {
            Ok(Ok(info)) => info,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(with_http_status(e, source));
            }
            Err(_) => {
                quit.store(true, Ordering::Relaxed);
                kill_capture(&child);
                let e = CameraError::Silent {
                    camera: name,
                    reason: format!(
                        "no first frame within {} s (the source opened nothing, or stalled \
                         before its first frame)",
                        OPEN_TIMEOUT.as_secs()
                    ),
                };
                return Err(with_http_status(e, source));
            }
        };
        Ok(Self {
            info,
            mailbox,
            attitude,
            stopped,
            quit,
            child,
            start_tx: Some(start_tx),
            stats_rx,
            thread: Some(thread),
        })
    }

    /// What was opened.
    pub fn info(&self) -> &CameraInfo {
        &self.info
    }

    /// Starts delivering frames; `epoch_ns` is the monotonic time [ns] of t = 0 (the release
    /// of tick 0). Files start playing from their first frame now.
    pub fn start(&mut self, epoch_ns: u64) {
        if let Some(tx) = self.start_tx.take() {
            let _ = tx.send(epoch_ns);
        }
    }

    /// The newest processed frame, if one arrived since the last call. Never blocks.
    pub fn try_frame(&self) -> Option<ProcessedFrame> {
        self.mailbox.try_take()
    }

    /// Whether (and why) the capture thread stopped. Never blocks.
    pub fn stopped(&self) -> Option<&CameraStop> {
        self.stopped.get()
    }

    /// Shares the vehicle attitude `euler_rad` [φ, θ, ψ] [rad] valid at `t` [s since the
    /// epoch] with the detector. Never blocks: skipped if the capture thread holds the lock.
    pub fn share_attitude(&self, t: f64, euler_rad: [f64; 3]) {
        match self.attitude.try_lock() {
            Ok(mut g) => g.push(t, euler_rad),
            Err(TryLockError::Poisoned(p)) => p.into_inner().push(t, euler_rad),
            Err(TryLockError::WouldBlock) => {}
        }
    }

    /// Results replaced in the mailbox before the tick took them.
    pub fn dropped(&self) -> u64 {
        self.mailbox.dropped()
    }

    /// Stops the capture thread and returns its statistics. A grab blocked in the capture
    /// process is ended by killing the process (waits up to 2 s for the thread's last frame
    /// to be processed).
    pub fn finish(mut self) -> CaptureStats {
        self.quit.store(true, Ordering::Relaxed);
        kill_capture(&self.child);
        self.start_tx = None;
        let stats = self
            .stats_rx
            .recv_timeout(Duration::from_secs(2))
            .unwrap_or_default();
        if let Some(t) = self.thread.take()
            && t.is_finished()
        {
            let _ = t.join();
        }
        stats
    }
}

impl Drop for Camera {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
        kill_capture(&self.child);
    }
}

/// `e` with the HTTP status of an `http://` stream added to its reason: OpenCV's FFmpeg
/// backend says only "not opened" for a 404 and nothing for a server that answered 200 and
/// then sent no frame, so the camera's own answer is asked for with a plain GET
/// ([`http_status`]). Other sources and errors are returned as they are.
fn with_http_status(e: CameraError, source: &CameraSource) -> CameraError {
    let CameraSource::Stream(url) = source else {
        return e;
    };
    let Some(status) = http_status(url, Duration::from_secs(2)) else {
        return e;
    };
    let add = |reason: String| format!("{reason}; the server answers {status}");
    match e {
        CameraError::Open { camera, reason } => CameraError::Open {
            camera,
            reason: add(reason),
        },
        CameraError::NoFrame { camera, reason } => CameraError::NoFrame {
            camera,
            reason: add(reason),
        },
        CameraError::Silent { camera, reason } => CameraError::Silent {
            camera,
            reason: add(reason),
        },
        other => other,
    }
}

/// The status line of an `http://` URL (`"HTTP 404 Not Found"`), from a plain HTTP/1.0 GET
/// with `timeout` for the connection and for the answer; `None` for other schemes (https
/// needs TLS) or when the server does not answer with a status line in time.
pub fn http_status(url: &str, timeout: Duration) -> Option<String> {
    use std::io::{BufRead as _, Read as _, Write as _};
    use std::net::ToSocketAddrs as _;
    let rest = url.strip_prefix("http://")?;
    let (authority, path) = rest.find('/').map_or((rest, "/"), |i| rest.split_at(i));
    let authority = authority.rsplit('@').next()?;
    let addr_text = if authority.contains(':') && !authority.ends_with(']') {
        authority.to_string()
    } else {
        format!("{authority}:80")
    };
    let addr = addr_text.to_socket_addrs().ok()?.next()?;
    let mut stream = std::net::TcpStream::connect_timeout(&addr, timeout).ok()?;
    stream.set_read_timeout(Some(timeout)).ok()?;
    stream.set_write_timeout(Some(timeout)).ok()?;
    write!(stream, "GET {path} HTTP/1.0\r\nHost: {authority}\r\n\r\n").ok()?;
    let mut line = String::new();
    std::io::BufReader::new(stream.take(1024))
        .read_line(&mut line)
        .ok()?;
    let mut parts = line.trim_end().splitn(3, ' ');
    let version = parts.next()?;
    let code = parts.next()?;
    if !version.starts_with("HTTP/") || code.len() != 3 || !code.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let text = parts.next().unwrap_or("");
    Some(format!("HTTP {code} {text}").trim_end().to_string())
}

/// The capture thread's handles on the shared state.
struct Shared {
    mailbox: Arc<Mailbox<ProcessedFrame>>,
    attitude: Arc<Mutex<SampleRing>>,
    stopped: Arc<OnceLock<CameraStop>>,
    quit: Arc<AtomicBool>,
    /// The capture process's id while it runs (see [`kill_capture`]).
    child: Arc<Mutex<Option<u32>>>,
}

/// Kills the capture process whose id `child` holds, if it still runs: a grab or an open
/// blocked in a driver or a demuxer ends at once (the capture thread then sees its pipe
/// close). The capture thread clears the id under the same lock before it reaps the process,
/// so a reused process id is never signalled.
fn kill_capture(child: &Mutex<Option<u32>>) {
    let guard = child.lock().unwrap_or_else(PoisonError::into_inner);
    if let Some(pid) = *guard
        && let Ok(pid) = libc::pid_t::try_from(pid)
    {
        // SAFETY: kill(2) with a process id we spawned and have not reaped (see above).
        unsafe {
            libc::kill(pid, libc::SIGKILL);
        }
    }
}

fn seconds_since(epoch_ns: u64, ns: u64) -> f64 {
    (i128::from(ns) - i128::from(epoch_ns)) as f64 * 1e-9
}

/// Sleeps until monotonic time `ns` or until `quit` is set (checked every 50 ms).
fn sleep_until(ns: u64, quit: &AtomicBool) {
    loop {
        let now = monotonic_ns();
        if now >= ns || quit.load(Ordering::Relaxed) {
            return;
        }
        std::thread::sleep(Duration::from_nanos((ns - now).min(50_000_000)));
    }
}

/// The capture thread: start the capture process, report, wait for the start, then grab →
/// detect → post until the source ends or `quit`.
fn capture_thread(
    source: &CameraSource,
    opts: &CameraOptions,
    shared: &Shared,
    open_tx: &Sender<Result<CameraInfo, CameraError>>,
    start_rx: &Receiver<u64>,
    stats_tx: &Sender<CaptureStats>,
) {
    let name = source.path().display().to_string();
    let mut pixels = Vec::new();
    let spawned = capture::default_program()
        .map_err(|e| capture::SpawnError::Start(e.to_string()))
        .and_then(|program| {
            CaptureProcess::spawn(
                &program,
                source.kind_of_capture(),
                &source.path().to_string_lossy(),
                (opts.intrinsics.width, opts.intrinsics.height),
                &mut pixels,
                |pid| *shared.child.lock().unwrap_or_else(PoisonError::into_inner) = Some(pid),
            )
        });
    let (mut cap, opened, first) = match spawned {
        Ok(s) => s,
        Err(e) => {
            let _ = open_tx.send(Err(spawn_error(&name, e)));
            return;
        }
    };
    let (width, height) = match first {
        capture::Grab::Frame { width, height, .. } => (width as i32, height as i32),
        capture::Grab::Failed { .. } => (0, 0),
    };
    let intr = opts.intrinsics;
    if width != intr.width || height != intr.height {
        let _ = open_tx.send(Err(CameraError::Size {
            camera: name,
            width,
            height,
            calibration: opts.intrinsics_source.clone(),
            cal_width: intr.width,
            cal_height: intr.height,
        }));
        return;
    }
    let camera = CameraConfig {
        intrinsics: intr,
        ..CameraConfig::default()
    };
    let mut detector = match MarkerDetector::new(&camera, &opts.pad, DetectorConfig::default()) {
        Ok(d) => d,
        Err(e) => {
            let _ = open_tx.send(Err(CameraError::Detector {
                camera: name,
                reason: e.to_string(),
            }));
            return;
        }
    };
    let is_file = matches!(source, CameraSource::File(_));
    let is_stream = matches!(source, CameraSource::Stream(_));
    let reported = opened.rate_hz;
    let reported = if reported.is_finite() && reported > 0.0 && reported <= 1000.0 {
        reported
    } else {
        0.0
    };
    let rate_hz = if is_file && reported == 0.0 {
        opts.fallback_rate_hz
    } else {
        reported
    };
    let count = opened.frame_count;
    let info = CameraInfo {
        source: source.clone(),
        backend: opened.backend,
        width,
        height,
        rate_hz,
        frame_count: if is_file && count.is_finite() && count > 0.0 {
            count as u64
        } else {
            0
        },
    };
    if open_tx.send(Ok(info)).is_err() {
        return;
    }
    let mut stats = CaptureStats::default();
    let Ok(epoch_ns) = start_rx.recv() else {
        let _ = stats_tx.send(stats);
        return;
    };
    // A file's first frame (already read) is frame 0, grabbed now; a device's is stale.
    let mut pending_first = match first {
        capture::Grab::Frame { pos_ms, .. } if is_file => Some(pos_ms),
        _ => None,
    };
    let mut gray = match Mat::new_rows_cols_with_default(
        height,
        width,
        opencv::core::CV_8UC1,
        opencv::core::Scalar::all(0.0),
    ) {
        Ok(m) => m,
        Err(e) => {
            let _ = stats_tx.send(stats);
            let _ = shared.stopped.set(CameraStop {
                t_s: 0.0,
                frames: 0,
                reason: format!("no frame buffer: {}", e.message),
            });
            return;
        }
    };
    let mut index: u64 = 0;
    let mut failed_grabs = 0u32;
    let stop = |t_ns: u64, frames: u64, reason: String| {
        let _ = shared.stopped.set(CameraStop {
            t_s: seconds_since(epoch_ns, t_ns),
            frames,
            reason,
        });
    };
    while !shared.quit.load(Ordering::Relaxed) {
        if is_file {
            sleep_until(
                epoch_ns + (index as f64 / rate_hz * 1e9).round() as u64,
                &shared.quit,
            );
            if shared.quit.load(Ordering::Relaxed) {
                break;
            }
        }
        let (grab_ns, pos_ms) = if let Some(pos_ms) = pending_first.take() {
            (monotonic_ns(), pos_ms)
        } else {
            match cap.grab(&mut pixels) {
                Ok(capture::Grab::Frame {
                    grab_ns,
                    pos_ms,
                    width: w,
                    height: h,
                }) if (w as i32, h as i32) == (width, height) => {
                    failed_grabs = 0;
                    (grab_ns, pos_ms)
                }
                Ok(grab) => {
                    let grab_ns = grab.grab_ns();
                    if is_file {
                        stop(
                            grab_ns,
                            index,
                            format!(
                                "end of the video file after {index} frames ({:.2} s)",
                                index as f64 / rate_hz
                            ),
                        );
                        break;
                    }
                    failed_grabs += 1;
                    if is_stream {
                        // FFmpeg gives up on a stream only at its end or after the read timeout.
                        stop(
                            grab_ns,
                            index,
                            format!(
                                "the stream ended or delivered no frame within {STREAM_READ_TIMEOUT_MS} ms"
                            ),
                        );
                        break;
                    }
                    let gone = !source.path().exists();
                    if gone || failed_grabs >= DEVICE_MAX_FAILED_GRABS {
                        stop(
                            grab_ns,
                            index,
                            if gone {
                                format!("the device {name} disappeared")
                            } else {
                                format!(
                                    "the device delivered no frame in {failed_grabs} grabs in a row"
                                )
                            },
                        );
                        break;
                    }
                    continue;
                }
                Err(reason) => {
                    if !shared.quit.load(Ordering::Relaxed) {
                        stop(monotonic_ns(), index, reason);
                    }
                    break;
                }
            }
        };
        // One copy (≈ 30 µs for 640×480) into the detector's input, allocated once.
        let copied = gray
            .data_bytes_mut()
            .map(|d| d.copy_from_slice(&pixels[..d.len()]));
        if copied.is_err() {
            stop(
                grab_ns,
                index,
                "a frame could not be copied for OpenCV".into(),
            );
            break;
        }
        let t_capture = seconds_since(epoch_ns, grab_ns);
        let euler = shared
            .attitude
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .nearest(t_capture, ATTITUDE_MAX_GAP_S);
        let r_nb: Option<Matrix3<f64>> =
            euler.map(|[phi, theta, psi]| rotation_matrix(phi, theta, psi));
        let d0 = monotonic_ns();
        let detected = detector.detect(&gray, r_nb.as_ref(), None);
        let d1 = monotonic_ns();
        let (marker, detect_error) = match &detected {
            Ok(det) => (
                det.best_marker().map(|m| MarkerFix {
                    id: m.id,
                    position_body_m: m.position_body_m,
                    position_ned_m: r_nb.as_ref().map(|r| m.position_ned_m(r)),
                    reprojection_error_px: m.reprojection_error_px,
                }),
                false,
            ),
            Err(_) => (None, true),
        };
        let raw = detected.ok().map(|d| d.raw);
        let file_pos_s = is_file.then_some(pos_ms * 1e-3);
        let process_us = (monotonic_ns() - grab_ns) as f64 * 1e-3;
        stats.frames += 1;
        stats.capture_span_s = Some(match stats.capture_span_s {
            Some((t0, _)) => (t0, t_capture),
            None => (t_capture, t_capture),
        });
        stats.with_marker += u64::from(marker.is_some());
        stats.detect_errors += u64::from(detect_error);
        stats.process_us.add(process_us);
        stats.detect_us.add((d1 - d0) as f64 * 1e-3);
        shared.mailbox.post(ProcessedFrame {
            index,
            t_capture_s: t_capture,
            file_pos_s,
            marker,
            detect_error,
            raw,
            process_us,
        });
        index += 1;
    }
    // The process goes with `cap`; clear its id first, so no one signals a reused one.
    shared
        .child
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .take();
    drop(cap);
    let _ = stats_tx.send(stats);
}

/// The camera error of a capture process that did not deliver its first frame.
fn spawn_error(camera: &str, e: capture::SpawnError) -> CameraError {
    let camera = camera.to_string();
    match e {
        capture::SpawnError::Start(reason) => CameraError::Thread {
            camera,
            reason: format!("cannot start the capture process {reason}"),
        },
        capture::SpawnError::Refused(capture::Refusal::Open, reason) => {
            CameraError::Open { camera, reason }
        }
        capture::SpawnError::Refused(capture::Refusal::FirstFrame, reason)
        | capture::SpawnError::Broken(reason) => CameraError::NoFrame { camera, reason },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mailbox_newest_value_wins_and_replaced_values_are_counted_as_dropped() {
        let m = Mailbox::new();
        assert_eq!(m.try_take(), None::<u32>);
        assert!(!m.post(1));
        assert!(m.post(2));
        assert!(m.post(3));
        assert_eq!(m.try_take(), Some(3));
        assert_eq!(m.try_take(), None);
        assert_eq!((m.posted(), m.dropped()), (3, 2));
        assert!(!m.post(4));
        assert_eq!(m.try_take(), Some(4));
        assert_eq!((m.posted(), m.dropped()), (4, 2));
    }

    #[test]
    fn mailbox_take_does_not_wait_for_a_producer_holding_the_lock() {
        let m = Mailbox::new();
        m.post(7u32);
        let guard = m.slot.lock().unwrap();
        // The consumer returns at once (nothing) instead of blocking on the held lock ...
        assert_eq!(m.try_take(), None);
        drop(guard);
        // ... and takes the value on its next try.
        assert_eq!(m.try_take(), Some(7));
    }

    #[test]
    fn mailbox_across_threads_delivers_a_newest_value_and_accounts_for_every_post() {
        let m = Arc::new(Mailbox::new());
        let p = Arc::clone(&m);
        let producer = std::thread::spawn(move || {
            for i in 0..20_000u64 {
                p.post(i);
            }
        });
        let mut taken = Vec::new();
        while !producer.is_finished() {
            if let Some(v) = m.try_take() {
                taken.push(v);
            }
        }
        producer.join().unwrap();
        if let Some(v) = m.try_take() {
            taken.push(v);
        }
        // Values arrive in order, the last one posted is always delivered, and every post is
        // either taken or counted as dropped.
        assert!(taken.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(taken.last(), Some(&19_999));
        assert_eq!(taken.len() as u64 + m.dropped(), 20_000);
    }

    #[test]
    fn sample_ring_returns_the_nearest_sample_within_the_gap() {
        let mut r = SampleRing::default();
        assert_eq!(r.nearest(0.0, 1.0), None);
        for k in 0..100 {
            let t = f64::from(k) * 0.005;
            r.push(t, [t, 0.0, 0.0]);
        }
        // The ring keeps the last 64 samples: t = 0.180 .. 0.495 s.
        assert_eq!(r.nearest(0.2512, 0.1), Some([0.25, 0.0, 0.0]));
        assert_eq!(r.nearest(0.6, 0.2), Some([0.495, 0.0, 0.0]));
        assert_eq!(r.nearest(0.6, 0.1), None);
        assert_eq!(r.nearest(0.0, 0.1), None, "overwritten samples are gone");
    }

    #[test]
    fn sources_are_classified_and_missing_ones_refused() {
        let e = CameraSource::parse("/nonexistent/video0").unwrap_err();
        assert!(
            e.to_string().contains("/nonexistent/video0") && e.to_string().contains("No such"),
            "{e}"
        );
        assert_eq!(
            CameraSource::parse("/dev/null").unwrap(),
            CameraSource::Device("/dev/null".into())
        );
        let dir = std::env::temp_dir();
        assert!(CameraSource::parse(&dir.display().to_string()).is_err());
        let f = dir.join(format!("quadd-camera-src-{}.avi", std::process::id()));
        std::fs::write(&f, b"x").unwrap();
        assert_eq!(
            CameraSource::parse(&f.display().to_string()).unwrap(),
            CameraSource::File(f.clone())
        );
        std::fs::remove_file(&f).ok();
        // Anything of the form scheme://rest is a stream, whether or not it exists.
        for url in [
            "http://127.0.0.1:8080/stream.mjpg",
            "https://cam.local/video",
            "rtsp://192.0.2.1:554/live",
        ] {
            let s = CameraSource::parse(url).unwrap();
            assert_eq!(s, CameraSource::Stream(url.into()));
            assert_eq!(s.kind(), "stream");
            assert_eq!(s.path().display().to_string(), url);
        }
        for bad in ["://x", "http://", "ht tp://x"] {
            assert!(CameraSource::parse(bad).is_err(), "{bad}");
        }
    }
}
