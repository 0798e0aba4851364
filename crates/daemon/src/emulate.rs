//! `quadd emulate --pty [--camera-port PORT] [--seed N] [--config FILE] [--summary FILE.json]
//! [--no-local-position]`: closed-loop hardware-in-the-loop without a drone.
//!
//! # The vehicle
//!
//! The link crate's [`Emulator`] (1 kHz plant, MAVLink 2 on a new pty) built as the vehicle the
//! `landing` simulation flies ([`emulator_config`]): the configured vehicle as the simulation's
//! truth flies it (`[vehicle]` under `[truth]`: mass, inertia, frame, rotor limits, motor lag,
//! ground effect, drag; docs/vehicle.md), reading the torque setpoints with the link's
//! normalization ([`quadd_config::Config::torque_normalization`]), its IMU and barometer models (with the
//! configuration's `sim.imu_*` / `sim.baro_*` keys, as [`quadd_config::vision::sim_config`] reads
//! them), resting on its landing gear (`gear_height_m` = 0.15 m) on the ground plane z = 0 at
//! the start offset `quadd_sim::scenario::start_offset(seed, sim.start_offset_max_m)` (1 m by
//! default) from the pad, which is the origin — the offset a `landing` run of the same seed
//! starts from. `--seed` (default `sim.seed`) seeds the offset, the sensor noise and the camera
//! noise. `--no-local-position`: the vehicle has no position fix and never sends
//! LOCAL_POSITION_NED.
//!
//! # The camera (`--camera-port PORT`, 0 = any free port)
//!
//! A renderer thread draws the synthetic downward camera
//! ([`quadd_vision::render::SyntheticCamera`] with `SimConfig`'s camera, pad and render
//! settings — the configured `[camera]` and `[pad]` the `landing` simulation flies with, so
//! `--hardware --camera` with the same configuration needs no calibration file) from the
//! emulator's **true** state at `camera.rate_hz`
//! (30 Hz, absolute deadlines; a late frame is skipped, not bunched), JPEG-encodes it
//! ([`quadd_vision::image_io::encode_jpeg_gray`], quality [`JPEG_QUALITY`]) and hands it to an [`MjpegServer`] on 127.0.0.1, which
//! serves it as MJPEG over HTTP: `GET /stream.mjpg` (or `/`) answers `multipart/x-mixed-replace;
//! boundary=frame`, each part `Content-Type: image/jpeg` + `Content-Length`. The frame is what
//! the camera sees at the moment it is rendered: no artificial latency is added (the stream's
//! own is measured in [`crate::camera`]; `truth.camera_latency_s` is the simulation's, not the
//! emulator's). With the camera at or below the pad plane the frame is
//! uniform ground (`render.ground_dn`), as `quadd_sim::world::VisionWorld` delivers it.
//! `GET /state.json` answers the emulator's true state ([`quadd_link::EmulatorStatus`] as JSON),
//! for tests.
//!
//! # Output
//!
//! stdout line 1 is the pty path (pinned); with a camera line 2 is `camera URL`
//! (`camera http://127.0.0.1:PORT/stream.mjpg`); a human line follows, then a status line
//! every 5 s. SIGINT/SIGTERM stop it (exit 0) after writing `--summary` ([`summary_json`]): the
//! seed, the start offset, whether the vehicle `landed` (on the ground after a touchdown under
//! 1 m/s) and the true last `touchdown` relative to the pad.
//!
//! Exit 2: bad arguments (no `--pty`), a bad configuration, or a camera port that cannot be
//! listened on (in use, or privileged).

use std::io::{BufRead as _, BufReader, Write as _};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use opencv::core::{Mat, Scalar};
use quadd_dynamics::State;
use quadd_link::{Emulator, EmulatorConfig, EmulatorStatus, TouchdownRecord};
use quadd_sim::profile::SimConfig;
use quadd_sim::scenario::start_offset;
use quadd_sim::world::{HiddenMarkers, PadMotion};
use quadd_vision::image_io;
use quadd_vision::render::SyntheticCamera;
use serde_json::json;

use crate::clock::monotonic_ns;
use crate::run::{DaemonError, Outcome};
use quadd_config::Config;

/// JPEG quality of the served frames (the IJG scale, 1–100).
pub const JPEG_QUALITY: u8 = 90;
/// Most clients streaming at once; more are answered 503.
pub const MAX_CLIENTS: usize = 8;
/// Kernel send buffer per client [bytes]: about two frames, so a slow client sees the newest
/// frame instead of a queue of old ones.
const CLIENT_SNDBUF_BYTES: libc::c_int = 128 * 1024;
/// A client that cannot take a frame for this long is dropped.
const CLIENT_WRITE_TIMEOUT: Duration = Duration::from_secs(2);

/// What `quadd emulate` was asked for (the CLI flags).
#[derive(Debug, Clone, Default)]
pub struct EmulateOptions {
    /// `--pty`: serve on a new pseudo-terminal (the only transport).
    pub pty: bool,
    /// `--camera-port PORT`: serve the synthetic camera on 127.0.0.1:PORT (0: any free port).
    pub camera_port: Option<u16>,
    /// `--seed N` (default: `sim.seed` of the configuration).
    pub seed: Option<u64>,
    /// `--config FILE`.
    pub config: Option<PathBuf>,
    /// `--summary FILE.json`, written on SIGINT/SIGTERM.
    pub summary: Option<PathBuf>,
    /// `--no-local-position`: never send LOCAL_POSITION_NED.
    pub no_local_position: bool,
    /// `--autopilot`: the autopilot to behave as (default: `link.autopilot`).
    pub autopilot: Option<quadd_link::Autopilot>,
    /// `--no-barometer`: the vehicle has no barometer.
    pub no_barometer: bool,
    /// `--guid-options N`: the emulated ArduCopter's GUID_OPTIONS.
    pub guid_options: Option<u32>,
}

/// The emulated vehicle of `config` and `seed`, and its start offset (north, east) [m] from the
/// pad: the `landing` simulation's vehicle (see the module docs).
pub fn emulator_config(config: &Config, seed: u64) -> (EmulatorConfig, [f64; 2]) {
    let sim = quadd_config::vision::sim_config(config);
    let start = start_offset(seed, config.sim.start_offset_max_m);
    let mut emu = EmulatorConfig::landing_vehicle(
        sim.params,
        sim.imu,
        sim.baro,
        sim.gear_height_m,
        start,
        seed,
    );
    // The emulated autopilot reads the torque setpoints with the link's normalization (the
    // one `--hardware` sends with); the plant behind it is the simulated truth.
    emu.normalization = config.torque_normalization();
    // It is the configured autopilot, with the configured ids; its hover thrust is the true
    // vehicle's (what PX4's MPC_THR_HOVER / ArduPilot's MOT_THST_HOVER learn in flight).
    emu.autopilot = config.link.autopilot;
    emu.system_id = config.link.vehicle_system_id;
    emu.component_id = config.link.vehicle_component_id;
    emu.hover_thrust = Some(sim.params.hover_thrust() / emu.normalization.thrust_max_n);
    (emu, start)
}

/// The `--summary` of an emulator run from its final `status`: `seed`, `start_offset_m`
/// (north, east) [m], `landed` (on the ground after a touchdown under 1 m/s relative to the
/// pad), `touchdown` (`x`, `y` [m] relative to the pad at touchdown, NED axes; `speed` [m/s]
/// relative to the pad; `error_m`; `yaw_error_rad`, the vehicle's final heading minus the pad's
/// at touchdown in [−π, π]; `t` [s] plant time; `null` if it never touched down), and the
/// counters. `pad` is the world's pad (`sim.pad_*`).
pub fn summary_json(
    seed: u64,
    start_ne_m: [f64; 2],
    status: &EmulatorStatus,
    camera: Option<&CameraStats>,
    pad: &PadMotion,
) -> serde_json::Value {
    let landed = landed(status, pad);
    let td = status.last_touchdown.map(|td| {
        let (x, y, v) = relative_touchdown(&td, pad);
        let yaw = quadd_dynamics::kinematics::wrap_angle(
            status.state[quadd_dynamics::state::PSI] - pad.pose_at(td.t_s).yaw_rad,
        );
        json!({
            "x": x,
            "y": y,
            "speed": v.iter().map(|c| c * c).sum::<f64>().sqrt(),
            "error_m": x.hypot(y),
            "yaw_error_rad": yaw,
            "t": td.t_s,
            "velocity_ned": v,
        })
    });
    let names = [
        "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r",
    ];
    let state: serde_json::Map<String, serde_json::Value> = names
        .iter()
        .zip(status.state)
        .map(|(n, v)| ((*n).to_string(), json!(v)))
        .collect();
    json!({
        "seed": seed,
        "start_offset_m": start_ne_m,
        "landed": landed,
        "touchdown": td,
        "touchdowns": status.touchdowns,
        "on_ground": status.on_ground,
        "armed": status.armed,
        "t_s": status.t_s,
        "final_state": state,
        "setpoints_received": status.setpoints_received,
        "command_timeouts": status.command_timeouts,
        "overrun_steps": status.overrun_steps,
        "plant_error": status.plant_error,
        "autopilot": {
            "name": status.autopilot.as_str(),
            "mode": status.mode_name,
            "modes": status.mode_log.iter().map(|(t, m)| json!({"t": t, "mode": m})).collect::<Vec<_>>(),
            "unsupported_setpoints": status.unsupported_setpoints,
            "landing_targets_used": status.landing_targets_used,
            "failsafe": status.failsafe,
        },
        "camera": camera.map(|c| json!({
            "url": c.url,
            "frames": c.frames,
            "ground_frames": c.ground_frames,
            "late_frames": c.late_frames,
            "clients": c.clients,
        })),
    })
}

/// A touchdown relative to the pad at its time: position (north, east) [m] and velocity
/// (NED) [m/s].
pub fn relative_touchdown(td: &TouchdownRecord, pad: &PadMotion) -> (f64, f64, [f64; 3]) {
    let pose = pad.pose_at(td.t_s);
    let w = pad.velocity_at(td.t_s);
    let v = td.velocity_ned_m_s;
    (
        td.position_ned_m[0] - pose.north_m,
        td.position_ned_m[1] - pose.east_m,
        [v[0] - w[0], v[1] - w[1], v[2]],
    )
}

/// Landed: resting on the ground after a soft touchdown relative to the pad — the verdict's
/// ground-side rule ([`quadd_sim::verdict::GroundContact::rests_after_a_soft_touchdown`]), without
/// the mission phase the emulator cannot see.
pub fn landed(status: &EmulatorStatus, pad: &PadMotion) -> bool {
    quadd_sim::verdict::GroundContact {
        on_ground: status.on_ground && status.touchdowns > 0,
        touchdown_speed_m_s: status.last_touchdown.map(|td| {
            let (_, _, v) = relative_touchdown(&td, pad);
            v.iter().map(|c| c * c).sum::<f64>().sqrt()
        }),
    }
    .rests_after_a_soft_touchdown()
}

/// `quadd emulate`.
pub fn emulate(opts: &EmulateOptions) -> Result<Outcome, DaemonError> {
    if !opts.pty {
        return Err(DaemonError::Usage(
            "`quadd emulate` serves on a pseudo-terminal only: use `quadd emulate --pty`".into(),
        ));
    }
    // Output paths at start-up, not at the stop (exit 2): the summary's folder exists and is
    // writable, and it is not the configuration.
    let mut paths = Vec::new();
    if let Some(p) = &opts.config {
        paths.push(quadd_process::paths::NamedPath {
            option: "--config",
            path: p,
            role: quadd_process::paths::Role::Input,
        });
    }
    if let Some(p) = &opts.summary {
        paths.push(quadd_process::paths::NamedPath {
            option: "--summary",
            path: p,
            role: quadd_process::paths::Role::Output,
        });
    }
    quadd_process::paths::check(&paths)?;
    let config = match &opts.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let seed = opts.seed.unwrap_or(config.sim.seed);
    let mut config = config;
    if let Some(a) = opts.autopilot {
        config.link.autopilot = a;
    }
    let (mut emu_cfg, start) = emulator_config(&config, seed);
    emu_cfg.local_position = !opts.no_local_position;
    emu_cfg.barometer = !opts.no_barometer;
    if let Some(g) = opts.guid_options {
        emu_cfg.guid_options = g;
    }
    let sim = quadd_config::vision::sim_config(&config);
    // Bind first: a port in use is refused before anything starts.
    let server = opts
        .camera_port
        .map(|port| {
            MjpegServer::bind(port).map_err(|e| {
                DaemonError::Usage(format!(
                    "--camera-port {port}: cannot listen on 127.0.0.1:{port}: {e}"
                ))
            })
        })
        .transpose()?;
    quadd_process::signals::install().map_err(|source| DaemonError::Io {
        what: "installing the SIGINT/SIGTERM handler".into(),
        source,
    })?;
    let emulator = Arc::new(
        Emulator::spawn_pty(emu_cfg)
            .map_err(|e| DaemonError::Usage(format!("cannot start the emulator: {e}")))?,
    );
    let mut server = server;
    let camera = match server.as_mut() {
        Some(srv) => {
            let em = Arc::clone(&emulator);
            srv.set_state_source(Box::new(move || {
                serde_json::to_string(&em.status()).unwrap_or_else(|_| "{}".into())
            }));
            let em = Arc::clone(&emulator);
            Some(CameraRenderer::start(
                &sim,
                seed,
                srv.publisher(),
                Box::new(move || {
                    let s = em.status();
                    (s.t_s, s.state)
                }),
            )?)
        }
        None => None,
    };
    let path = emulator
        .device_path()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{path}");
        if let Some(srv) = &server {
            let _ = writeln!(out, "camera {}", srv.url());
        }
        let _ = writeln!(
            out,
            "quadd emulate: vehicle emulator (1 kHz plant, MAVLink 2) on {path}, resting on the \
             ground {:.2} m N, {:.2} m E of the pad (seed {seed}){}; fly it with `quadd \
             --hardware {path}`; Ctrl-C stops",
            start[0],
            start[1],
            if opts.no_local_position {
                ", no LOCAL_POSITION_NED"
            } else {
                ""
            }
        );
        let _ = out.flush();
    }
    let mut last_print = Instant::now();
    while quadd_process::signals::stop_requested().is_none() {
        std::thread::sleep(Duration::from_millis(50));
        if last_print.elapsed() >= Duration::from_secs(5) {
            last_print = Instant::now();
            let s = emulator.status();
            println!(
                "  t {:.1} s  armed {}  altitude {:.2} m  on ground {}  touchdowns {}  setpoints \
                 {}  host heartbeats {}{}",
                s.t_s,
                s.armed,
                -s.state[2],
                s.on_ground,
                s.touchdowns,
                s.setpoints_received,
                s.host_heartbeats,
                if s.command_timed_out {
                    "  (command timeout: motors idle)"
                } else {
                    ""
                }
            );
        }
    }
    let status = emulator.status();
    let camera_stats = camera.map(|c| {
        let mut st = c.stop();
        if let Some(srv) = &server {
            st.url = srv.url();
            st.clients = srv.clients_served();
        }
        st
    });
    drop(server);
    drop(emulator);
    if let Some(p) = &opts.summary {
        write_summary(
            p,
            &summary_json(
                seed,
                start,
                &status,
                camera_stats.as_ref(),
                &sim.pad_motion(),
            ),
        )?;
    }
    println!(
        "quadd emulate: stopped at t {:.1} s: {}",
        status.t_s,
        match status.last_touchdown {
            Some(td) if landed(&status, &sim.pad_motion()) => {
                let (x, y, _) = relative_touchdown(&td, &sim.pad_motion());
                format!("landed at ({x:.3}, {y:.3}) m from the pad")
            }
            Some(td) => format!(
                "not landed (last touchdown at {:.2} m/s, on ground {})",
                td.speed_m_s, status.on_ground
            ),
            None => "no touchdown".into(),
        }
    );
    Ok(Outcome::Success)
}

fn write_summary(path: &Path, v: &serde_json::Value) -> Result<(), DaemonError> {
    let text = serde_json::to_string_pretty(v).unwrap_or_default();
    quadd_files::write(path, (text + "\n").as_bytes()).map_err(|source| DaemonError::Io {
        what: format!("writing the summary {}", path.display()),
        source,
    })
}

/// Counters of the camera renderer.
#[derive(Debug, Clone, Default)]
pub struct CameraStats {
    /// The stream's URL.
    pub url: String,
    /// Frames rendered and published.
    pub frames: u64,
    /// Frames served as uniform ground (camera at or below the pad plane).
    pub ground_frames: u64,
    /// Frame times skipped because the renderer fell a whole period behind.
    pub late_frames: u64,
    /// Clients that connected to the stream.
    pub clients: u64,
}

/// The renderer thread: the synthetic camera from a true-state source at the camera rate,
/// JPEG-encoded, published to an [`MjpegServer`].
pub struct CameraRenderer {
    quit: Arc<AtomicBool>,
    thread: Option<JoinHandle<CameraStats>>,
}

/// The vehicle's plant time [s] and true state in the pinned order, NED/FRD, sampled when a
/// frame is rendered (the time places the pad: [`quadd_sim::world::PadMotion::pose_at`]).
pub type StateSource = Box<dyn Fn() -> (f64, [f64; 12]) + Send>;

impl CameraRenderer {
    /// Starts rendering `sim`'s camera, pad and render settings (noise seeded by `seed`) from
    /// `state()` at `sim.stack.camera.frame_rate_hz`, publishing each JPEG to `out`.
    pub fn start(
        sim: &SimConfig,
        seed: u64,
        out: FramePublisher,
        state: StateSource,
    ) -> Result<Self, DaemonError> {
        let mut camera = SyntheticCamera::new(&sim.stack.camera, &sim.stack.pad, sim.render, seed)
            .map_err(|e| DaemonError::Usage(format!("emulator camera: {e}")))?;
        // Partial occlusion as in the simulated world (quadd_sim::world): the whole run, or
        // below `hidden_marker_below_m` of camera height.
        let hidden = HiddenMarkers::new(sim);
        camera
            .set_hidden_markers(hidden.covered(None))
            .map_err(|e| DaemonError::Usage(format!("emulator camera: {e}")))?;
        let (w, h) = (
            sim.stack.camera.intrinsics.width,
            sim.stack.camera.intrinsics.height,
        );
        let ground = Mat::new_rows_cols_with_default(
            h,
            w,
            opencv::core::CV_8UC1,
            Scalar::all(sim.render.ground_dn),
        )
        .map_err(|e| DaemonError::Usage(format!("emulator camera: {}", e.message)))?;
        let period_ns = (1e9 / sim.stack.camera.frame_rate_hz).round() as u64;
        let pad = sim.pad_motion();
        let quit = Arc::new(AtomicBool::new(false));
        let q = Arc::clone(&quit);
        let thread = std::thread::Builder::new()
            .name("quadd-emu-camera".into())
            .spawn(move || {
                let scene = Scene { pad, hidden };
                render_loop(camera, &scene, &ground, period_ns, &out, &state, &q)
            })
            .map_err(|source| DaemonError::Io {
                what: "starting the emulator camera thread".into(),
                source,
            })?;
        Ok(Self {
            quit,
            thread: Some(thread),
        })
    }

    /// Stops the thread and returns its counters.
    pub fn stop(mut self) -> CameraStats {
        self.quit.store(true, Ordering::Relaxed);
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for CameraRenderer {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// What the emulator camera sees besides the vehicle's pose: the pad's true motion and the
/// markers covered on it.
struct Scene {
    pad: PadMotion,
    hidden: HiddenMarkers,
}

fn render_loop(
    mut camera: SyntheticCamera,
    scene: &Scene,
    ground: &Mat,
    period_ns: u64,
    out: &FramePublisher,
    state: &StateSource,
    quit: &AtomicBool,
) -> CameraStats {
    let mut stats = CameraStats::default();
    let mut buf = Vec::new();
    let t0 = monotonic_ns();
    let mut k: u64 = 0;
    while !quit.load(Ordering::Relaxed) {
        let release = t0 + k * period_ns;
        let now = monotonic_ns();
        if now < release {
            std::thread::sleep(Duration::from_nanos((release - now).min(50_000_000)));
            continue;
        }
        // A whole period late: skip to the current frame time.
        let behind = (now - release) / period_ns;
        stats.late_frames += behind;
        k += behind + 1;
        let (t, x) = state();
        let x = State::from_row_slice(&x);
        // The ids were checked at start, so this cannot fail.
        let _ = camera.set_hidden_markers(scene.hidden.covered(Some(&x)));
        let img = if let Ok(img) = camera.render_with_pad(&x, &scene.pad.pose_at(t)) {
            img
        } else {
            stats.ground_frames += 1;
            ground
        };
        let encoded = image_io::gray_pixels(img)
            .and_then(|(px, w, h)| image_io::encode_jpeg_gray(px, w, h, JPEG_QUALITY, &mut buf));
        if encoded.is_ok() {
            out.publish(buf.clone());
            stats.frames += 1;
        }
    }
    stats
}

/// One published JPEG frame.
#[derive(Debug, Clone)]
struct Frame {
    seq: u64,
    jpeg: Arc<Vec<u8>>,
}

#[derive(Default)]
struct Latest {
    frame: Mutex<Option<Frame>>,
    cond: Condvar,
}

/// The producer's handle on an [`MjpegServer`]: newest frame wins.
#[derive(Clone)]
pub struct FramePublisher {
    latest: Arc<Latest>,
    seq: Arc<AtomicU64>,
}

impl std::fmt::Debug for FramePublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FramePublisher")
            .field("published", &self.seq.load(Ordering::Relaxed))
            .finish_non_exhaustive()
    }
}

impl FramePublisher {
    /// Replaces the served frame with `jpeg` (a complete JPEG file) and wakes the clients.
    /// Holds the lock only for the swap; never waits for a client.
    pub fn publish(&self, jpeg: Vec<u8>) {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed) + 1;
        let frame = Frame {
            seq,
            jpeg: Arc::new(jpeg),
        };
        *self
            .latest
            .frame
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = Some(frame);
        self.latest.cond.notify_all();
    }

    /// Frames published so far.
    pub fn published(&self) -> u64 {
        self.seq.load(Ordering::Relaxed)
    }
}

type StateJson = Arc<Mutex<Option<Box<dyn Fn() -> String + Send>>>>;

/// An MJPEG-over-HTTP server on 127.0.0.1 (std::net only): an accept thread and one thread per
/// client (at most [`MAX_CLIENTS`]), each sending the newest published frame whenever a new one
/// arrives (frames published while a client is still writing are skipped for it). Dropping it
/// stops every thread.
pub struct MjpegServer {
    addr: SocketAddr,
    latest: Arc<Latest>,
    seq: Arc<AtomicU64>,
    quit: Arc<AtomicBool>,
    served: Arc<AtomicU64>,
    state_json: StateJson,
    accept: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for MjpegServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MjpegServer")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

impl MjpegServer {
    /// Listens on 127.0.0.1:`port` (0: a free port chosen by the system).
    pub fn bind(port: u16) -> std::io::Result<Self> {
        let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, port))?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let latest = Arc::new(Latest::default());
        let quit = Arc::new(AtomicBool::new(false));
        let served = Arc::new(AtomicU64::new(0));
        let state_json: StateJson = Arc::new(Mutex::new(None));
        let ctx = ClientCtx {
            latest: Arc::clone(&latest),
            quit: Arc::clone(&quit),
            active: Arc::new(AtomicUsize::new(0)),
            served: Arc::clone(&served),
            state_json: Arc::clone(&state_json),
        };
        let accept = std::thread::Builder::new()
            .name("quadd-mjpeg".into())
            .spawn(move || accept_loop(&listener, &ctx))?;
        Ok(Self {
            addr,
            latest,
            seq: Arc::new(AtomicU64::new(0)),
            quit,
            served,
            state_json,
            accept: Some(accept),
        })
    }

    /// The address listened on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The stream's URL, `http://127.0.0.1:PORT/stream.mjpg`.
    pub fn url(&self) -> String {
        format!("http://{}/stream.mjpg", self.addr)
    }

    /// The producer's handle.
    pub fn publisher(&self) -> FramePublisher {
        FramePublisher {
            latest: Arc::clone(&self.latest),
            seq: Arc::clone(&self.seq),
        }
    }

    /// Serves `f()` as `GET /state.json` (`application/json`).
    pub fn set_state_source(&self, f: Box<dyn Fn() -> String + Send>) {
        *self
            .state_json
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = Some(f);
    }

    /// Stream clients accepted so far.
    pub fn clients_served(&self) -> u64 {
        self.served.load(Ordering::Relaxed)
    }
}

impl Drop for MjpegServer {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
        self.latest.cond.notify_all();
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
    }
}

struct ClientCtx {
    latest: Arc<Latest>,
    quit: Arc<AtomicBool>,
    active: Arc<AtomicUsize>,
    served: Arc<AtomicU64>,
    state_json: StateJson,
}

impl ClientCtx {
    fn clone_ctx(&self) -> Self {
        Self {
            latest: Arc::clone(&self.latest),
            quit: Arc::clone(&self.quit),
            active: Arc::clone(&self.active),
            served: Arc::clone(&self.served),
            state_json: Arc::clone(&self.state_json),
        }
    }
}

fn accept_loop(listener: &TcpListener, ctx: &ClientCtx) {
    let mut clients: Vec<JoinHandle<()>> = Vec::new();
    while !ctx.quit.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                clients.retain(|c| !c.is_finished());
                let c = ctx.clone_ctx();
                if let Ok(h) = std::thread::Builder::new()
                    .name("quadd-mjpeg-client".into())
                    .spawn(move || serve_client(&stream, &c))
                {
                    clients.push(h);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    for c in clients {
        let _ = c.join();
    }
}

/// Reads the request line and headers; returns the path of a GET.
fn read_request(stream: &TcpStream) -> Option<String> {
    let mut reader = BufReader::new(stream.try_clone().ok()?);
    let mut line = String::new();
    reader.read_line(&mut line).ok()?;
    let mut parts = line.split_whitespace();
    let method = parts.next()?;
    let path = parts.next()?.to_string();
    // Headers until the blank line (bounded).
    for _ in 0..100 {
        let mut h = String::new();
        match reader.read_line(&mut h) {
            Ok(0) | Err(_) => break,
            Ok(_) if h.trim().is_empty() => break,
            Ok(_) => {}
        }
    }
    (method == "GET").then_some(path)
}

fn respond(mut stream: &TcpStream, status: &str, ctype: &str, body: &str) {
    let _ = write!(
        stream,
        "HTTP/1.0 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nConnection: \
         close\r\n\r\n{body}",
        body.len()
    );
}

fn set_sndbuf(stream: &TcpStream, bytes: libc::c_int) {
    // SAFETY: setsockopt on a socket we own, with a pointer to a c_int that outlives the call.
    unsafe {
        libc::setsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDBUF,
            (&raw const bytes).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
    }
}

fn serve_client(stream: &TcpStream, ctx: &ClientCtx) {
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_read_timeout(Some(Duration::from_secs(2)));
    let _ = stream.set_write_timeout(Some(CLIENT_WRITE_TIMEOUT));
    let _ = stream.set_nodelay(true);
    let Some(path) = read_request(stream) else {
        respond(stream, "400 Bad Request", "text/plain", "GET only\n");
        return;
    };
    let path = path.split('?').next().unwrap_or_default();
    match path {
        "/" | "/stream.mjpg" => {}
        "/state.json" => {
            let body = ctx
                .state_json
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .as_ref()
                .map(|f| f());
            match body {
                Some(b) => respond(stream, "200 OK", "application/json", &b),
                None => respond(stream, "404 Not Found", "text/plain", "no state\n"),
            }
            return;
        }
        _ => {
            respond(
                stream,
                "404 Not Found",
                "text/plain",
                "try /stream.mjpg or /state.json\n",
            );
            return;
        }
    }
    if ctx.active.fetch_add(1, Ordering::AcqRel) >= MAX_CLIENTS {
        ctx.active.fetch_sub(1, Ordering::AcqRel);
        respond(
            stream,
            "503 Service Unavailable",
            "text/plain",
            "too many clients\n",
        );
        return;
    }
    ctx.served.fetch_add(1, Ordering::Relaxed);
    set_sndbuf(stream, CLIENT_SNDBUF_BYTES);
    stream_frames(stream, ctx);
    ctx.active.fetch_sub(1, Ordering::AcqRel);
}

fn stream_frames(mut stream: &TcpStream, ctx: &ClientCtx) {
    let head = "HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=frame\r\n\
                Cache-Control: no-cache, no-store\r\nPragma: no-cache\r\nConnection: close\r\n\r\n";
    if stream.write_all(head.as_bytes()).is_err() {
        return;
    }
    let mut last_seq = 0;
    loop {
        let frame = {
            let mut g = ctx
                .latest
                .frame
                .lock()
                .unwrap_or_else(PoisonError::into_inner);
            loop {
                if ctx.quit.load(Ordering::Relaxed) {
                    return;
                }
                if let Some(f) = g.as_ref()
                    && f.seq != last_seq
                {
                    break f.clone();
                }
                g = ctx
                    .latest
                    .cond
                    .wait_timeout(g, Duration::from_millis(200))
                    .unwrap_or_else(PoisonError::into_inner)
                    .0;
            }
        };
        last_seq = frame.seq;
        let part = format!(
            "--frame\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n\r\n",
            frame.jpeg.len()
        );
        let ok = stream.write_all(part.as_bytes()).is_ok()
            && stream.write_all(&frame.jpeg).is_ok()
            && stream.write_all(b"\r\n").is_ok();
        if !ok {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{MatTraitConst as _, Vector};
    use opencv::imgcodecs;
    use std::io::Read as _;

    fn get(addr: SocketAddr, path: &str) -> TcpStream {
        let mut s = TcpStream::connect(addr).unwrap();
        write!(s, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        s
    }

    /// Reads one multipart part; returns its body.
    fn read_part(r: &mut BufReader<TcpStream>) -> Vec<u8> {
        let mut line = String::new();
        // Boundary (skipping the blank line after a previous part).
        loop {
            line.clear();
            r.read_line(&mut line).unwrap();
            if line.trim() == "--frame" {
                break;
            }
            assert!(line.trim().is_empty(), "unexpected line {line:?}");
        }
        let mut len = None;
        let mut ctype = None;
        loop {
            line.clear();
            r.read_line(&mut line).unwrap();
            let l = line.trim();
            if l.is_empty() {
                break;
            }
            if let Some(v) = l.strip_prefix("Content-Length: ") {
                len = Some(v.parse::<usize>().unwrap());
            }
            if let Some(v) = l.strip_prefix("Content-Type: ") {
                ctype = Some(v.to_string());
            }
        }
        assert_eq!(ctype.as_deref(), Some("image/jpeg"));
        let mut body = vec![0; len.unwrap()];
        r.read_exact(&mut body).unwrap();
        body
    }

    #[test]
    fn the_server_streams_the_newest_frame_as_multipart_jpeg_parts() {
        let srv = MjpegServer::bind(0).unwrap();
        assert!(srv.url().starts_with("http://127.0.0.1:"));
        let publisher = srv.publisher();
        publisher.publish(b"first".to_vec());
        publisher.publish(b"second".to_vec());
        let s = get(srv.addr(), "/stream.mjpg");
        let mut r = BufReader::new(s);
        let mut status = String::new();
        r.read_line(&mut status).unwrap();
        assert!(status.starts_with("HTTP/1.0 200"), "{status}");
        let mut ctype = String::new();
        loop {
            let mut l = String::new();
            r.read_line(&mut l).unwrap();
            if l.trim().is_empty() {
                break;
            }
            if l.starts_with("Content-Type:") {
                ctype = l.trim().to_string();
            }
        }
        assert_eq!(
            ctype,
            "Content-Type: multipart/x-mixed-replace; boundary=frame"
        );
        // A new client gets the newest frame first (the older one was replaced) ...
        assert_eq!(read_part(&mut r), b"second");
        // ... then each frame published after it.
        publisher.publish(b"third".to_vec());
        assert_eq!(read_part(&mut r), b"third");
        assert_eq!(srv.clients_served(), 1);
        assert_eq!(publisher.published(), 3);
    }

    #[test]
    fn the_server_answers_state_and_refuses_other_paths_and_extra_clients() {
        let srv = MjpegServer::bind(0).unwrap();
        srv.set_state_source(Box::new(|| "{\"t_s\":1.5}".into()));
        let mut body = String::new();
        get(srv.addr(), "/state.json")
            .read_to_string(&mut body)
            .unwrap();
        assert!(body.starts_with("HTTP/1.0 200 OK"), "{body}");
        assert!(body.ends_with("{\"t_s\":1.5}"), "{body}");
        let mut body = String::new();
        get(srv.addr(), "/nope").read_to_string(&mut body).unwrap();
        assert!(body.starts_with("HTTP/1.0 404"), "{body}");
        // MAX_CLIENTS streams are served; the next is refused.
        srv.publisher().publish(b"f".to_vec());
        let mut held = Vec::new();
        for _ in 0..MAX_CLIENTS {
            let mut r = BufReader::new(get(srv.addr(), "/stream.mjpg"));
            let mut status = String::new();
            r.read_line(&mut status).unwrap();
            assert!(status.starts_with("HTTP/1.0 200"), "{status}");
            held.push(r);
        }
        let mut body = String::new();
        get(srv.addr(), "/stream.mjpg")
            .read_to_string(&mut body)
            .unwrap();
        assert!(body.starts_with("HTTP/1.0 503"), "{body}");
    }

    /// The first JPEG part of `srv`'s stream, decoded to gray.
    fn first_frame(srv: &MjpegServer) -> Mat {
        let s = get(srv.addr(), "/stream.mjpg");
        let mut r = BufReader::new(s);
        let mut l = String::new();
        loop {
            l.clear();
            r.read_line(&mut l).unwrap();
            if l.trim().is_empty() {
                break;
            }
        }
        let jpeg = Vector::<u8>::from_slice(&read_part(&mut r));
        imgcodecs::imdecode(&jpeg, imgcodecs::IMREAD_GRAYSCALE).unwrap()
    }

    fn min_max(img: &Mat) -> (f64, f64) {
        let (mut lo, mut hi) = (0.0, 0.0);
        opencv::core::min_max_loc(
            img,
            Some(&mut lo),
            Some(&mut hi),
            None,
            None,
            &opencv::core::no_array(),
        )
        .unwrap();
        (lo, hi)
    }

    #[test]
    fn the_renderer_serves_the_pad_from_above_and_bare_ground_from_below_the_pad_plane() {
        let sim = SimConfig::default();
        for (z, pad_visible) in [(-1.5, true), (0.05, false)] {
            let srv = MjpegServer::bind(0).unwrap();
            let mut x = [0.0; 12];
            x[2] = z;
            let r = CameraRenderer::start(&sim, 1, srv.publisher(), Box::new(move || (0.0, x)))
                .unwrap();
            let img = first_frame(&srv);
            let st = r.stop();
            assert_eq!((img.cols(), img.rows()), (640, 480));
            let (lo, hi) = min_max(&img);
            if pad_visible {
                // 1.5 m above the pad: black marker cells and white paper in view.
                assert!(lo < 60.0 && hi > 180.0, "z {z}: {lo}..{hi}");
                assert_eq!(st.ground_frames, 0);
            } else {
                // Below the pad plane: uniform ground (JPEG keeps a flat image flat).
                let g = sim.render.ground_dn;
                assert!(
                    (lo - g).abs() <= 1.0 && (hi - g).abs() <= 1.0,
                    "z {z}: {lo}..{hi}"
                );
                assert!(st.ground_frames >= 1 && st.ground_frames == st.frames);
            }
        }
    }

    #[test]
    fn a_port_in_use_is_refused() {
        let srv = MjpegServer::bind(0).unwrap();
        let e = MjpegServer::bind(srv.addr().port()).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::AddrInUse);
    }

    #[test]
    fn the_emulated_vehicle_is_the_landing_simulations_vehicle_at_the_seeded_offset() {
        let config = Config::default();
        let (emu, start) = emulator_config(&config, 7);
        let sim = SimConfig::default();
        assert_eq!(start, start_offset(7, 1.0));
        assert_eq!(emu.params, sim.params);
        assert_eq!(emu.imu, sim.imu);
        assert_eq!(emu.environment.ground_z_m, Some(-sim.gear_height_m));
        assert_eq!(
            &emu.initial_state[..3],
            &[start[0], start[1], -sim.gear_height_m]
        );
        assert_eq!(emu.seed, 7);
        assert!(emu.local_position);
    }
}
