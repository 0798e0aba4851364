//! The [`Link`] handle and its I/O thread.
//!
//! Architecture: the caller (the daemon's 200 Hz loop) only ever touches bounded queues and a
//! small shared snapshot; it never waits on the device. One I/O thread owns the device: it opens
//! it (with backoff while it is missing), `poll(2)`s it together with a wake-up socket the
//! handle pokes on every send, encodes and writes queued setpoints and commands, reads and
//! decodes frames, and drives the pure state machines ([`HealthMonitor`], [`AckTracker`],
//! [`TimeSync`]) with the time it reads from its monotonic clock. When the device vanishes
//! (EIO, hang-up, ENOENT on reopen) the link reports [`LinkState::Lost`], drops queued
//! setpoints (they would be stale), and reopens the device when it comes back.
//!
//! **Taps.** [`Link::open_with`] hands the I/O thread [`Taps`]: a `.tlog` of the raw stream in
//! both directions ([`crate::tlog`]: each received chunk cut into valid frames, each frame
//! queued for the device as encoded) and a forward of every valid received frame (e.g. to a
//! ground station). Both run on the I/O thread, next to the device I/O, so the caller's loop
//! never does file or socket I/O for them; the `.tlog` is flushed once a second and closed by
//! [`Link::finish`].

use std::collections::VecDeque;
use std::io::{self, Write};
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use quadd_dynamics::Params;
use serde::{Deserialize, Serialize};

use crate::MavMessage;
use crate::ack::{AckConfig, AckTracker, CommandId, CommandOutcome};
use crate::budget::{self, BudgetVerdict, LinkBudget, UplinkLoad};
use crate::codec::{DecodeStats, Decoder, Encoder, Frame};
use crate::command::{CommandProfile, Normalization, Setpoint, VehicleCommand, encode_setpoint};
use crate::dialect::{
    HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavParamType, MavState, MavType,
    PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, TIMESYNC_DATA,
};
use crate::health::{HealthConfig, HealthMonitor, LinkState, TimeSync};
use crate::serial;
use crate::signing::{Signing, SigningError, SigningSettings};
use crate::telemetry::{self, RawImuScale, Telemetry};
use crate::tlog::{FrameSplitter, TlogError, TlogStats, TlogWriter, unix_time_us};

/// MAV_COMP_ID_ONBOARD_COMPUTER.
pub const COMP_ID_ONBOARD_COMPUTER: u8 = 191;
/// MAV_COMP_ID_AUTOPILOT1.
pub const COMP_ID_AUTOPILOT: u8 = 1;

/// Configuration of a [`Link`] (TOML section `link`). Every field has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Serial device (a Bluetooth RFCOMM port, a USB adapter, a pty). Default `/dev/rfcomm0`.
    pub device: PathBuf,
    /// Line rate [baud], raw 8N1. Default 115200.
    pub baud: u32,
    /// Take the device exclusively (TIOCEXCL + flock). Default true.
    pub exclusive: bool,
    /// Our MAVLink system id. Default 1 (same system as the vehicle, as an onboard computer).
    pub system_id: u8,
    /// Our MAVLink component id. Default 191 (MAV_COMP_ID_ONBOARD_COMPUTER).
    pub component_id: u8,
    /// The vehicle's system id; frames from any other system are ignored. Default 1.
    pub vehicle_system_id: u8,
    /// The autopilot's component id, the target of setpoints and commands. Default 1.
    pub vehicle_component_id: u8,
    /// Which setpoint message is sent. Default `torque`.
    pub profile: CommandProfile,
    /// Setpoint rate the daemon will send at [Hz], for the link budget. Default 200.
    pub command_rate_hz: f64,
    /// Our heartbeat rate [Hz]. Default 1.
    pub heartbeat_rate_hz: f64,
    /// TIMESYNC request rate [Hz] (0 disables). Default 1.
    pub timesync_rate_hz: f64,
    /// (u, M) ↔ normalized command ranges. Default: the ranges of the default [`Params`].
    pub normalization: Normalization,
    /// Health thresholds.
    pub health: HealthConfig,
    /// COMMAND_LONG retry policy.
    pub ack: AckConfig,
    /// Capacity of the outgoing queue [items]. Default 64.
    pub tx_queue_capacity: usize,
    /// Capacity of the telemetry queue [samples]. Default 1024.
    pub rx_queue_capacity: usize,
    /// Setpoints older than this when the I/O thread dequeues them are dropped [s]. Default 0.05.
    pub max_setpoint_age_s: f64,
    /// First reconnect delay after the device vanished [s]; doubles per failure. Default 0.05.
    pub reconnect_backoff_min_s: f64,
    /// Longest reconnect delay [s]. Default 1.0.
    pub reconnect_backoff_max_s: f64,
    /// Link-budget utilization above which the budget verdict is `Warn`. Default 0.8.
    pub budget_warn_utilization: f64,
    /// MAVLink 2 signing (off by default).
    pub signing: Option<SigningSettings>,
    /// RAW_IMU scale factors.
    pub raw_imu_scale: RawImuScale,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            device: PathBuf::from("/dev/rfcomm0"),
            baud: 115_200,
            exclusive: true,
            system_id: 1,
            component_id: COMP_ID_ONBOARD_COMPUTER,
            vehicle_system_id: 1,
            vehicle_component_id: COMP_ID_AUTOPILOT,
            profile: CommandProfile::Torque,
            command_rate_hz: 200.0,
            heartbeat_rate_hz: 1.0,
            timesync_rate_hz: 1.0,
            normalization: Normalization::from_params(&Params::default()),
            health: HealthConfig::default(),
            ack: AckConfig::default(),
            tx_queue_capacity: 64,
            rx_queue_capacity: 1024,
            max_setpoint_age_s: 0.05,
            reconnect_backoff_min_s: 0.05,
            reconnect_backoff_max_s: 1.0,
            budget_warn_utilization: 0.8,
            signing: None,
            raw_imu_scale: RawImuScale::default(),
        }
    }
}

impl LinkConfig {
    /// The uplink budget of this configuration.
    pub fn budget(&self) -> LinkBudget {
        budget::uplink(
            &UplinkLoad {
                baud: self.baud,
                profile: self.profile,
                command_rate_hz: self.command_rate_hz,
                heartbeat_rate_hz: self.heartbeat_rate_hz,
                timesync_rate_hz: self.timesync_rate_hz,
                // Reserve one COMMAND_LONG (or retry) per second.
                command_long_rate_hz: 1.0,
                signed: self.signing.is_some(),
            },
            self.budget_warn_utilization,
        )
    }

    /// Checks ranges and the link budget.
    pub fn validate(&self) -> Result<LinkBudget, LinkError> {
        let bad = |what: &'static str| Err(LinkError::Config(what));
        if self.baud == 0 {
            return bad("baud must be > 0");
        }
        if !(self.command_rate_hz.is_finite() && self.command_rate_hz >= 0.0) {
            return bad("command_rate_hz must be finite and >= 0");
        }
        if !(self.heartbeat_rate_hz.is_finite() && self.heartbeat_rate_hz > 0.0) {
            return bad("heartbeat_rate_hz must be finite and > 0");
        }
        if !(self.timesync_rate_hz.is_finite() && self.timesync_rate_hz >= 0.0) {
            return bad("timesync_rate_hz must be finite and >= 0");
        }
        self.normalization.validate().map_err(LinkError::Config)?;
        let h = &self.health;
        if !(h.degraded_after_s > 0.0
            && h.lost_after_s > h.degraded_after_s
            && h.heartbeat_timeout_s > 0.0)
        {
            return bad(
                "health: need 0 < degraded_after_s < lost_after_s and heartbeat_timeout_s > 0",
            );
        }
        if !(self.ack.timeout_s.is_finite() && self.ack.timeout_s > 0.0) {
            return bad("ack.timeout_s must be finite and > 0");
        }
        if self.tx_queue_capacity == 0 || self.rx_queue_capacity == 0 {
            return bad("queue capacities must be > 0");
        }
        if !(self.reconnect_backoff_min_s > 0.0
            && self.reconnect_backoff_max_s >= self.reconnect_backoff_min_s)
        {
            return bad("need 0 < reconnect_backoff_min_s <= reconnect_backoff_max_s");
        }
        let b = self.budget();
        if b.verdict == BudgetVerdict::Refuse {
            return Err(LinkError::BudgetExceeded(b));
        }
        Ok(b)
    }
}

/// Errors of the link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// A configuration value is out of range.
    #[error("invalid link configuration: {0}")]
    Config(&'static str),
    /// The configuration needs more bytes per second than the line carries.
    #[error(
        "link budget exceeded: {:.0} B/s needed, {:.0} B/s available ({:.0} % of the line); lower the command rate or raise the baud rate",
        .0.required_bytes_per_s, .0.available_bytes_per_s, .0.utilization * 100.0
    )]
    BudgetExceeded(LinkBudget),
    /// The signing key could not be loaded.
    #[error(transparent)]
    Signing(#[from] SigningError),
    /// The I/O thread could not be started.
    #[error("cannot start the link I/O thread: {0}")]
    Spawn(#[source] io::Error),
}

/// Why a send did not enqueue.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SendError {
    /// The setpoint does not belong to the configured profile.
    #[error("setpoint of profile {got:?} on a link configured for {configured:?}")]
    ProfileMismatch {
        /// The configured profile.
        configured: CommandProfile,
        /// The setpoint's profile.
        got: CommandProfile,
    },
    /// The outgoing queue is full (the I/O thread is behind); the item was dropped and counted.
    #[error("outgoing queue full; dropped")]
    QueueFull,
    /// The I/O thread has stopped.
    #[error("link closed")]
    Closed,
    /// A parameter name must be 1 to 16 bytes of ASCII (MAVLink `param_id`).
    #[error("parameter name must be 1 to 16 ASCII characters")]
    ParamName,
}

/// A callback of the I/O thread that takes each valid frame received from the device (raw
/// bytes as on the wire). It runs on the I/O thread: it must not block.
pub type FrameForward = Box<dyn FnMut(&[u8]) + Send>;

/// Copies of the raw MAVLink stream the I/O thread makes (see the [module docs](self)).
#[derive(Default)]
pub struct Taps {
    /// The `.tlog` of both directions: received frames with the time of the read that
    /// completed them, sent frames with the time they were queued for the device (a frame
    /// queued just before the device vanished may be logged but never have left).
    pub tlog: Option<TlogWriter>,
    /// Every valid frame received, from any system id, in stream order.
    pub forward: Option<FrameForward>,
}

impl std::fmt::Debug for Taps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Taps")
            .field("tlog", &self.tlog)
            .field("forward", &self.forward.is_some())
            .finish()
    }
}

/// What the taps did, reported by [`Link::finish`].
#[derive(Debug, Default)]
pub struct TapsReport {
    /// The `.tlog`'s counters once closed, or the first error writing it (the file then ends
    /// at the last complete write; logging stopped there).
    pub tlog: Option<Result<TlogStats, TlogError>>,
    /// Frames handed to [`Taps::forward`].
    pub forwarded: u64,
}

/// The I/O thread's side of the taps.
struct TapState {
    tlog: Option<TlogWriter>,
    tlog_error: Option<TlogError>,
    forward: Option<FrameForward>,
    /// Splits received bytes for `forward` when there is no `.tlog` (which splits itself).
    splitter: FrameSplitter,
    forwarded: u64,
    next_flush_s: f64,
}

impl TapState {
    fn new(taps: Taps) -> Self {
        Self {
            tlog: taps.tlog,
            tlog_error: None,
            forward: taps.forward,
            splitter: FrameSplitter::default(),
            forwarded: 0,
            next_flush_s: 1.0,
        }
    }

    fn active(&self) -> bool {
        self.tlog.is_some() || self.forward.is_some()
    }

    fn fail(&mut self, e: TlogError) {
        self.tlog = None;
        self.tlog_error.get_or_insert(e);
    }

    fn sent(&mut self, frame: &[u8]) {
        if let Some(t) = self.tlog.as_mut()
            && let Err(e) = t.sent(unix_time_us(), frame)
        {
            self.fail(e);
        }
    }

    fn received(&mut self, bytes: &[u8]) {
        let (forward, forwarded) = (&mut self.forward, &mut self.forwarded);
        let mut fwd = |f: &[u8]| {
            if let Some(cb) = forward.as_mut() {
                cb(f);
                *forwarded += 1;
            }
        };
        if let Some(t) = self.tlog.as_mut() {
            if let Err(e) = t.received_with(unix_time_us(), bytes, &mut fwd) {
                self.fail(e);
            }
        } else {
            let res = self.splitter.push(bytes, |f| {
                fwd(f);
                Ok::<(), std::convert::Infallible>(())
            });
            let Ok(()) = res;
        }
    }

    /// Flushes the `.tlog` once a second.
    fn tick(&mut self, now: f64) {
        if now < self.next_flush_s {
            return;
        }
        self.next_flush_s = now + 1.0;
        if let Some(t) = self.tlog.as_mut()
            && let Err(e) = t.flush()
        {
            self.fail(e);
        }
    }

    fn finish(self) -> TapsReport {
        let tlog = match (self.tlog, self.tlog_error) {
            (_, Some(e)) => Some(Err(e)),
            (Some(t), None) => Some(t.finish()),
            (None, None) => None,
        };
        TapsReport {
            tlog,
            forwarded: self.forwarded,
        }
    }
}

/// Counters and ages reported by [`Link::health`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkHealth {
    /// The state at the time of the call.
    pub state: LinkState,
    /// Whether the device is open.
    pub device_open: bool,
    /// Age of the vehicle's last heartbeat [s].
    pub heartbeat_age_s: Option<f64>,
    /// Age of the last frame accepted from the vehicle [s].
    pub telemetry_age_s: Option<f64>,
    /// Decoder counters (bytes, frames, CRC / parse / signature errors, garbage).
    pub decode: DecodeStats,
    /// Frames ignored because they came from another system id.
    pub foreign_frames: u64,
    /// Frames the vehicle sent that we never saw (gaps in its sequence numbers).
    pub sequence_lost: u64,
    /// Setpoints/commands dropped because the outgoing queue was full.
    pub tx_queue_dropped: u64,
    /// Setpoints dropped because they were stale or the device was down.
    pub tx_stale_dropped: u64,
    /// Frames dropped because the device did not accept bytes fast enough.
    pub tx_device_dropped: u64,
    /// Telemetry samples dropped because the telemetry queue was full.
    pub rx_queue_dropped: u64,
    /// Frames written.
    pub tx_frames: u64,
    /// Bytes written.
    pub tx_bytes: u64,
    /// Heartbeats we sent.
    pub heartbeats_sent: u64,
    /// Successful device (re)opens.
    pub opens: u64,
    /// Times the device vanished.
    pub device_losses: u64,
    /// Last device error (open or I/O), if any.
    pub last_device_error: Option<String>,
    /// Most recent TIMESYNC round-trip time [s].
    pub rtt_s: Option<f64>,
    /// Vehicle-minus-host clock offset [s].
    pub clock_offset_s: Option<f64>,
    /// The vehicle's armed flag from its last heartbeat.
    pub vehicle_armed: Option<bool>,
    /// The vehicle's custom mode from its last heartbeat.
    pub vehicle_custom_mode: Option<u32>,
}

#[derive(Debug, Clone)]
struct Snapshot {
    monitor: HealthMonitor,
    health: LinkHealth,
}

struct Shared {
    snapshot: Mutex<Snapshot>,
    stop: AtomicBool,
    tx_queue_dropped: AtomicU64,
    rx_queue_dropped: AtomicU64,
}

enum Outgoing {
    Setpoint {
        setpoint: Setpoint,
        valid_s: f64,
        queued: Instant,
    },
    Command {
        id: CommandId,
        command: VehicleCommand,
    },
    /// PARAM_REQUEST_READ (`value` None) or PARAM_SET of a parameter id.
    Param { id: [u8; 16], value: Option<f32> },
}

/// The 16-byte `param_id` of `name` (NUL-padded; a 16-byte name has no NUL).
fn param_id(name: &str) -> Result<[u8; 16], SendError> {
    let b = name.as_bytes();
    if b.is_empty() || b.len() > 16 || !name.is_ascii() || b.contains(&0) {
        return Err(SendError::ParamName);
    }
    let mut id = [0u8; 16];
    id[..b.len()].copy_from_slice(b);
    Ok(id)
}

/// The daemon's handle on the vehicle link. Cheap, non-blocking calls; dropping it stops the
/// I/O thread. `Send` but not `Sync` (its receivers are single-consumer): own it in the loop
/// thread that consumes telemetry.
pub struct Link {
    config: LinkConfig,
    budget: LinkBudget,
    epoch: Instant,
    shared: Arc<Shared>,
    tx: SyncSender<Outgoing>,
    rx: Receiver<Telemetry>,
    outcomes: Receiver<CommandOutcome>,
    wake: UnixStream,
    next_command_id: AtomicU64,
    thread: Option<JoinHandle<TapsReport>>,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("device", &self.config.device)
            .field("state", &self.state())
            .finish_non_exhaustive()
    }
}

impl Link {
    /// Validates `config` (refusing an over-budget one), loads the signing key, and starts the
    /// I/O thread. Times reported by the link are seconds since `epoch`. The device need not
    /// exist yet: the link keeps trying to open it (state `Connecting`).
    pub fn open(config: LinkConfig, epoch: Instant) -> Result<Self, LinkError> {
        Self::open_with(config, epoch, Taps::default())
    }

    /// As [`Link::open`], with the I/O thread also feeding `taps` (a `.tlog`, a forward of the
    /// received frames); [`Link::finish`] reports on them.
    pub fn open_with(config: LinkConfig, epoch: Instant, taps: Taps) -> Result<Self, LinkError> {
        let budget = config.validate()?;
        let signing = match &config.signing {
            Some(s) => Some(Arc::new(Signing::from_settings(s)?)),
            None => None,
        };
        let (tx, tx_rx) = sync_channel(config.tx_queue_capacity);
        let (rx_tx, rx) = sync_channel(config.rx_queue_capacity);
        let (out_tx, outcomes) = sync_channel(256);
        let (wake, wake_rx) = UnixStream::pair().map_err(LinkError::Spawn)?;
        wake.set_nonblocking(true).map_err(LinkError::Spawn)?;
        wake_rx.set_nonblocking(true).map_err(LinkError::Spawn)?;
        let monitor = HealthMonitor::new(config.health);
        let shared = Arc::new(Shared {
            snapshot: Mutex::new(Snapshot {
                monitor: monitor.clone(),
                health: empty_health(),
            }),
            stop: AtomicBool::new(false),
            tx_queue_dropped: AtomicU64::new(0),
            rx_queue_dropped: AtomicU64::new(0),
        });
        let io = IoThread {
            encoder: Encoder::new(config.system_id, config.component_id, signing.clone()),
            decoder: Decoder::new(signing),
            ack: AckTracker::new(
                config.ack,
                config.vehicle_system_id,
                config.vehicle_component_id,
            ),
            timesync: TimeSync::new(16, 0.5),
            monitor,
            health: empty_health(),
            config: config.clone(),
            epoch,
            shared: Arc::clone(&shared),
            tx_rx,
            rx_tx,
            out_tx,
            wake_rx,
            port: None,
            txbuf: VecDeque::with_capacity(TXBUF_CAP),
            next_open_s: 0.0,
            backoff_s: config.reconnect_backoff_min_s,
            next_heartbeat_s: 0.0,
            next_timesync_s: 0.0,
            last_seq: [None; 256],
            resend: Vec::new(),
            finished: Vec::new(),
            taps: TapState::new(taps),
        };
        let thread = std::thread::Builder::new()
            .name("quadd-link-io".into())
            .spawn(move || io.run())
            .map_err(LinkError::Spawn)?;
        Ok(Self {
            config,
            budget,
            epoch,
            shared,
            tx,
            rx,
            outcomes,
            wake,
            next_command_id: AtomicU64::new(1),
            thread: Some(thread),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &LinkConfig {
        &self.config
    }

    /// The uplink budget of the configuration (verdict `Ok` or `Warn`; `Refuse` never opens).
    pub fn budget(&self) -> &LinkBudget {
        &self.budget
    }

    /// Host time now [s since the epoch given to `open`].
    pub fn now_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    fn poke(&self) {
        // A full wake socket already means "wake up"; nothing to do on error.
        let _ = (&self.wake).write(&[1]);
    }

    fn enqueue(&self, item: Outgoing) -> Result<(), SendError> {
        match self.tx.try_send(item) {
            Ok(()) => {
                self.poke();
                Ok(())
            }
            Err(TrySendError::Full(_)) => {
                self.shared.tx_queue_dropped.fetch_add(1, Ordering::Relaxed);
                self.poke();
                Err(SendError::QueueFull)
            }
            Err(TrySendError::Disconnected(_)) => Err(SendError::Closed),
        }
    }

    /// Queues a setpoint valid at host time `valid_s` [s since epoch]. Never blocks.
    pub fn send_setpoint(&self, setpoint: Setpoint, valid_s: f64) -> Result<(), SendError> {
        if setpoint.profile() != self.config.profile {
            return Err(SendError::ProfileMismatch {
                configured: self.config.profile,
                got: setpoint.profile(),
            });
        }
        self.enqueue(Outgoing::Setpoint {
            setpoint,
            valid_s,
            queued: Instant::now(),
        })
    }

    /// Queues a vehicle command (COMMAND_LONG with ACK tracking and retries); its outcome
    /// arrives through [`Link::try_recv_outcome`]. Never blocks.
    pub fn send_command(&self, command: VehicleCommand) -> Result<CommandId, SendError> {
        let id = CommandId(self.next_command_id.fetch_add(1, Ordering::Relaxed));
        self.enqueue(Outgoing::Command { id, command })?;
        Ok(id)
    }

    /// Asks the vehicle for parameter `name` (PARAM_REQUEST_READ by name, param_index −1, to
    /// the vehicle's system and component ids). The answer, if the vehicle has the parameter,
    /// arrives as [`Telemetry::Param`]; an unknown name is not answered (ArduPilot, PX4), and
    /// nothing is retried: ask again if no answer comes. Never blocks.
    pub fn request_param(&self, name: &str) -> Result<(), SendError> {
        let id = param_id(name)?;
        self.enqueue(Outgoing::Param { id, value: None })
    }

    /// Sets parameter `name` to `value` (PARAM_SET, type MAV_PARAM_TYPE_REAL32; ArduPilot
    /// takes integer parameters as their float value). The vehicle answers with PARAM_VALUE
    /// ([`Telemetry::Param`]) carrying the value it now holds. Not retried. Never blocks.
    pub fn set_param(&self, name: &str, value: f32) -> Result<(), SendError> {
        let id = param_id(name)?;
        self.enqueue(Outgoing::Param {
            id,
            value: Some(value),
        })
    }

    /// The next telemetry sample, if any. Never blocks.
    pub fn try_recv(&self) -> Option<Telemetry> {
        self.rx.try_recv().ok()
    }

    /// The next command outcome, if any. Never blocks.
    pub fn try_recv_outcome(&self) -> Option<CommandOutcome> {
        self.outcomes.try_recv().ok()
    }

    /// Health counters and the state, evaluated now.
    pub fn health(&self) -> LinkHealth {
        let now = self.now_s();
        let snap = self
            .shared
            .snapshot
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone();
        let mut h = snap.health;
        h.state = snap.monitor.state(now);
        h.device_open = snap.monitor.device_open();
        h.heartbeat_age_s = snap.monitor.heartbeat_age_s(now);
        h.telemetry_age_s = snap.monitor.telemetry_age_s(now);
        h.tx_queue_dropped = self.shared.tx_queue_dropped.load(Ordering::Relaxed);
        h.rx_queue_dropped = self.shared.rx_queue_dropped.load(Ordering::Relaxed);
        h
    }

    /// The link state now.
    pub fn state(&self) -> LinkState {
        let now = self.now_s();
        self.shared
            .snapshot
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .monitor
            .state(now)
    }
}

impl Link {
    /// Stops the I/O thread, closes the taps (flushing the `.tlog`) and reports on them.
    /// Dropping the link does the same and discards the report.
    pub fn finish(mut self) -> TapsReport {
        self.stop()
    }

    fn stop(&mut self) -> TapsReport {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.poke();
        // A panicked I/O thread has nothing left to report.
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

fn empty_health() -> LinkHealth {
    LinkHealth {
        state: LinkState::Connecting,
        device_open: false,
        heartbeat_age_s: None,
        telemetry_age_s: None,
        decode: DecodeStats::default(),
        foreign_frames: 0,
        sequence_lost: 0,
        tx_queue_dropped: 0,
        tx_stale_dropped: 0,
        tx_device_dropped: 0,
        rx_queue_dropped: 0,
        tx_frames: 0,
        tx_bytes: 0,
        heartbeats_sent: 0,
        opens: 0,
        device_losses: 0,
        last_device_error: None,
        rtt_s: None,
        clock_offset_s: None,
        vehicle_armed: None,
        vehicle_custom_mode: None,
    }
}

/// Bytes the I/O thread buffers for a slow device before it drops frames.
const TXBUF_CAP: usize = 4096;
/// Longest poll wait, so a stop request or a clock-driven timer is never missed for long.
const MAX_WAIT: Duration = Duration::from_millis(50);

struct IoThread {
    config: LinkConfig,
    epoch: Instant,
    shared: Arc<Shared>,
    tx_rx: Receiver<Outgoing>,
    rx_tx: SyncSender<Telemetry>,
    out_tx: SyncSender<CommandOutcome>,
    wake_rx: UnixStream,
    encoder: Encoder,
    decoder: Decoder,
    ack: AckTracker,
    timesync: TimeSync,
    monitor: HealthMonitor,
    health: LinkHealth,
    port: Option<serialport::TTYPort>,
    txbuf: VecDeque<u8>,
    next_open_s: f64,
    backoff_s: f64,
    next_heartbeat_s: f64,
    next_timesync_s: f64,
    last_seq: [Option<u8>; 256],
    resend: Vec<crate::dialect::COMMAND_LONG_DATA>,
    finished: Vec<CommandOutcome>,
    taps: TapState,
}

impl IoThread {
    fn now_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    fn now_ns(&self) -> i64 {
        i64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(i64::MAX)
    }

    fn run(mut self) -> TapsReport {
        while !self.shared.stop.load(Ordering::Relaxed) {
            let now = self.now_s();
            self.taps.tick(now);
            if self.port.is_none() && now >= self.next_open_s {
                self.try_open(now);
            }
            self.drain_outgoing(now);
            self.timers(now);
            self.flush();
            self.publish();
            let wait = self.wait_time(self.now_s());
            self.wait_and_read(wait);
        }
        // Report the end of pending commands so no caller waits forever.
        self.ack
            .poll(f64::INFINITY, &mut self.resend, &mut self.finished);
        for o in self.finished.drain(..) {
            let _ = self.out_tx.try_send(o);
        }
        self.taps.finish()
    }

    fn try_open(&mut self, now: f64) {
        match serial::open(&self.config.device, self.config.baud, self.config.exclusive) {
            Ok(port) => {
                self.port = Some(port);
                self.monitor.on_device_open(now);
                self.decoder.reset_buffer();
                self.txbuf.clear();
                self.last_seq = [None; 256];
                self.backoff_s = self.config.reconnect_backoff_min_s;
                self.health.opens += 1;
                // Announce ourselves right away.
                self.next_heartbeat_s = now;
                self.next_timesync_s = now;
            }
            Err(e) => {
                self.health.last_device_error =
                    Some(format!("open {}: {e}", self.config.device.display()));
                self.schedule_reopen(now);
            }
        }
    }

    fn schedule_reopen(&mut self, now: f64) {
        self.next_open_s = now + self.backoff_s;
        self.backoff_s = (self.backoff_s * 2.0).min(self.config.reconnect_backoff_max_s);
    }

    fn device_lost(&mut self, err: &io::Error) {
        let now = self.now_s();
        self.port = None;
        self.monitor.on_device_lost(now);
        self.health.device_losses += 1;
        self.health.last_device_error = Some(format!("{}: {err}", self.config.device.display()));
        self.txbuf.clear();
        self.backoff_s = self.config.reconnect_backoff_min_s;
        self.schedule_reopen(now);
    }

    /// Queues one frame for writing (dropping it if the device is down or backed up).
    fn send(&mut self, msg: &MavMessage) {
        if self.port.is_none() {
            return;
        }
        let bytes = self.encoder.encode(msg);
        if self.txbuf.len() + bytes.len() > TXBUF_CAP {
            self.health.tx_device_dropped += 1;
            return;
        }
        self.txbuf.extend(bytes);
        self.taps.sent(bytes);
        self.health.tx_frames += 1;
    }

    fn drain_outgoing(&mut self, now: f64) {
        loop {
            match self.tx_rx.try_recv() {
                Ok(Outgoing::Setpoint {
                    setpoint,
                    valid_s,
                    queued,
                }) => {
                    let stale = queued.elapsed().as_secs_f64() > self.config.max_setpoint_age_s;
                    if stale || self.port.is_none() {
                        self.health.tx_stale_dropped += 1;
                        continue;
                    }
                    let msg = encode_setpoint(
                        &setpoint,
                        &self.config.normalization,
                        self.config.vehicle_system_id,
                        self.config.vehicle_component_id,
                        valid_s,
                    );
                    self.send(&msg);
                }
                Ok(Outgoing::Command { id, command }) => {
                    let (first, superseded) = self.ack.submit(id, command, now);
                    if let Some(o) = superseded {
                        let _ = self.out_tx.try_send(o);
                    }
                    self.send(&MavMessage::COMMAND_LONG(first));
                }
                Ok(Outgoing::Param { id, value }) => {
                    let (target_system, target_component) = (
                        self.config.vehicle_system_id,
                        self.config.vehicle_component_id,
                    );
                    let msg = match value {
                        None => MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                            param_index: -1,
                            target_system,
                            target_component,
                            param_id: id.into(),
                        }),
                        Some(param_value) => MavMessage::PARAM_SET(PARAM_SET_DATA {
                            param_value,
                            target_system,
                            target_component,
                            param_id: id.into(),
                            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                        }),
                    };
                    self.send(&msg);
                }
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => break,
            }
        }
    }

    fn timers(&mut self, now: f64) {
        if now >= self.next_heartbeat_s {
            self.next_heartbeat_s = now + 1.0 / self.config.heartbeat_rate_hz;
            if self.port.is_some() {
                self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: 0,
                    mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                    base_mode: MavModeFlag::empty(),
                    system_status: MavState::MAV_STATE_ACTIVE,
                    mavlink_version: 3,
                }));
                self.health.heartbeats_sent += 1;
            }
        }
        if self.config.timesync_rate_hz > 0.0 && now >= self.next_timesync_s {
            self.next_timesync_s = now + 1.0 / self.config.timesync_rate_hz;
            let ts1 = self.now_ns();
            self.send(&MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 0,
                ts1,
                target_system: self.config.vehicle_system_id,
                target_component: self.config.vehicle_component_id,
            }));
        }
        self.ack.poll(now, &mut self.resend, &mut self.finished);
        let mut resend = std::mem::take(&mut self.resend);
        for c in resend.drain(..) {
            self.send(&MavMessage::COMMAND_LONG(c));
        }
        self.resend = resend;
        for o in self.finished.drain(..) {
            let _ = self.out_tx.try_send(o);
        }
    }

    fn flush(&mut self) {
        let Some(port) = &self.port else { return };
        let fd = port.as_raw_fd();
        while !self.txbuf.is_empty() {
            let (a, _) = self.txbuf.as_slices();
            match serial::write(fd, a) {
                serial::Xfer::Bytes(n) => {
                    self.txbuf.drain(..n);
                    self.health.tx_bytes += n as u64;
                }
                serial::Xfer::WouldBlock => return,
                serial::Xfer::Gone(e) => {
                    self.device_lost(&e);
                    return;
                }
            }
        }
    }

    fn wait_time(&self, now: f64) -> Duration {
        let mut next = self.next_heartbeat_s;
        if self.config.timesync_rate_hz > 0.0 {
            next = next.min(self.next_timesync_s);
        }
        if let Some(d) = self.ack.next_deadline_s() {
            next = next.min(d);
        }
        if self.port.is_none() {
            next = next.min(self.next_open_s);
        }
        Duration::from_secs_f64((next - now).clamp(0.0, MAX_WAIT.as_secs_f64()))
    }

    fn wait_and_read(&mut self, wait: Duration) {
        let wake_fd = self.wake_rx.as_raw_fd();
        let port_fd = self.port.as_ref().map(AsRawFd::as_raw_fd);
        let want_write = !self.txbuf.is_empty();
        let ready = match port_fd {
            Some(fd) => serial::poll([(wake_fd, false), (fd, want_write)], wait),
            None => serial::poll([(wake_fd, false), (wake_fd, false)], wait),
        };
        let Ok(ready) = ready else {
            std::thread::sleep(wait);
            return;
        };
        if ready[0].readable {
            let mut sink = [0u8; 64];
            while matches!(io::Read::read(&mut (&self.wake_rx), &mut sink), Ok(n) if n > 0) {}
        }
        let Some(fd) = port_fd else { return };
        if ready[1].readable || ready[1].hangup {
            self.read_port(fd);
        }
        if self.port.is_some() && ready[1].hangup && !ready[1].readable {
            self.device_lost(&io::Error::new(io::ErrorKind::BrokenPipe, "hang-up"));
        }
    }

    fn read_port(&mut self, fd: i32) {
        let mut buf = [0u8; 4096];
        loop {
            match serial::read(fd, &mut buf) {
                serial::Xfer::Bytes(n) => {
                    if self.taps.active() {
                        self.taps.received(&buf[..n]);
                    }
                    self.decoder.push(&buf[..n]);
                    while let Some(frame) = self.decoder.next_frame() {
                        self.handle_frame(&frame);
                    }
                    if n < buf.len() {
                        return;
                    }
                }
                serial::Xfer::WouldBlock => return,
                serial::Xfer::Gone(e) => {
                    self.device_lost(&e);
                    return;
                }
            }
        }
    }

    fn handle_frame(&mut self, frame: &Frame) {
        if frame.system_id != self.config.vehicle_system_id {
            self.health.foreign_frames += 1;
            return;
        }
        let now = self.now_s();
        self.monitor.on_frame(now);
        let slot = &mut self.last_seq[usize::from(frame.component_id)];
        if let Some(last) = *slot {
            self.health.sequence_lost +=
                u64::from(frame.sequence.wrapping_sub(last).wrapping_sub(1));
        }
        *slot = Some(frame.sequence);
        match &frame.message {
            MavMessage::COMMAND_ACK(ack) => {
                let for_us = ack.target_system == 0 || ack.target_system == self.config.system_id;
                if for_us && let Some(o) = self.ack.on_ack(ack, now) {
                    let _ = self.out_tx.try_send(o);
                }
                return;
            }
            MavMessage::TIMESYNC(ts) => {
                if ts.tc1 == 0 {
                    // The vehicle syncs to us: answer with our clock.
                    let reply = TIMESYNC_DATA {
                        tc1: self.now_ns(),
                        ts1: ts.ts1,
                        target_system: frame.system_id,
                        target_component: frame.component_id,
                    };
                    self.send(&MavMessage::TIMESYNC(reply));
                } else if let Some(rtt) = self.timesync.on_response(ts.tc1, ts.ts1, self.now_ns()) {
                    self.health.rtt_s = Some(rtt);
                    self.health.clock_offset_s = self.timesync.offset_s();
                }
                return;
            }
            MavMessage::HEARTBEAT(hb) => {
                self.monitor.on_heartbeat(now);
                self.health.vehicle_armed = Some(
                    hb.base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                );
                self.health.vehicle_custom_mode = Some(hb.custom_mode);
            }
            _ => {}
        }
        if let Some(mut sample) = telemetry::decode(&frame.message, now, &self.config.raw_imu_scale)
        {
            if let Some(off) = self.timesync.offset_s() {
                sample.apply_clock_offset(off);
            }
            if let Err(TrySendError::Full(_)) = self.rx_tx.try_send(sample) {
                self.shared.rx_queue_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn publish(&mut self) {
        self.health.decode = self.decoder.stats();
        let mut snap = self
            .shared
            .snapshot
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        snap.monitor.clone_from(&self.monitor);
        snap.health.clone_from(&self.health);
    }
}
