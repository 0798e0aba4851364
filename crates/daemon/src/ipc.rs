//! The iceoryx2 side: one node per `quadd` process named `quadd/<instance>`, one
//! publish–subscribe service per topic (`quadd/<instance>/<topic>`, see [`quadd_log::topics`]), and
//! the start-up cleanup of services left behind by `quadd` processes that died.
//!
//! Services use the default iceoryx2 configuration (docs/shared-memory.md), so any subscriber — Rust or the
//! official Python bindings — opens them without extra settings. The subscriber buffer is
//! raised to [`SUBSCRIBER_BUFFER`] samples so a subscriber that polls every few ticks loses
//! nothing, and a short history lets a late subscriber see the latest samples at once.

use iceoryx2::node::NodeView;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use quadd_log::topics::{
    self, CameraFrame, CommandSample, FRAME_HEIGHT, FRAME_WIDTH, ImuPayload, MarkerSample,
    PoseSample, StateSample, TickRecord, TimingSample, Topic,
};

/// Samples a subscriber may queue per service.
pub const SUBSCRIBER_BUFFER: usize = 256;
/// Samples a new subscriber receives from before it connected.
pub const HISTORY: usize = 4;

/// An iceoryx2 failure, with what was being done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("iceoryx2: {what}: {detail}")]
pub struct IpcError {
    /// The operation.
    pub what: String,
    /// iceoryx2's error.
    pub detail: String,
}

fn ipc_err(what: impl Into<String>, e: impl std::fmt::Debug) -> IpcError {
    IpcError {
        what: what.into(),
        detail: format!("{e:?}"),
    }
}

/// What the start-up cleanup found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead `quadd` nodes whose resources were removed.
    pub removed: usize,
    /// Dead `quadd` nodes that could not be removed (permissions, or being cleaned elsewhere).
    pub failed: usize,
    /// Services of this instance that a `quadd` killed while creating them left unfinished
    /// (removed; see [`remove_unfinished_services`]).
    pub unfinished_services: usize,
}

/// Sets iceoryx2's own logging to errors only (its default warns that no config file exists,
/// which is the pinned, intended setup).
pub fn quiet_logs() {
    set_log_level(LogLevel::Error);
}

/// The node name of instance `instance`.
pub fn node_name(instance: &str) -> String {
    format!("quadd/{instance}")
}

/// Removes the resources of dead `quadd` nodes (any instance) and reports whether a live
/// `quadd` node of `instance` exists.
pub fn cleanup_and_check(instance: &str) -> Result<(CleanupReport, bool), IpcError> {
    let own = node_name(instance);
    let mut report = CleanupReport::default();
    let mut alive = false;
    let config = Config::global_config();
    Node::<ipc::Service>::list(config, |state| {
        match state {
            NodeState::Dead(view) => {
                let is_quadd = view
                    .details()
                    .as_ref()
                    .is_some_and(|d| d.name().as_str().starts_with("quadd/"));
                if is_quadd {
                    match view.try_remove_stale_resources() {
                        Ok(()) => report.removed += 1,
                        Err(_) => report.failed += 1,
                    }
                }
            }
            NodeState::Alive(view) => {
                if view
                    .details()
                    .as_ref()
                    .is_some_and(|d| d.name().as_str() == own)
                {
                    alive = true;
                }
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ipc_err("listing nodes", e))?;
    if !alive {
        report.unfinished_services = remove_unfinished_services(instance);
    }
    Ok((report, alive))
}

/// Removes the static configurations of `quadd/<instance>/…` services that a process killed
/// while creating them left unfinished, and returns how many.
///
/// iceoryx2 0.10 writes a service's static configuration (a file `<prefix><hash>.service` in
/// `<root>/services/`) with owner read-write permissions and makes it read-only once it is
/// complete (`iceoryx2-cal` `static_storage::file`, `INIT_PERMISSIONS` → `FINAL_PERMISSIONS`).
/// A creator SIGKILLed in between leaves the file at 0600 forever, no node owns it, and every
/// later open of the service fails with `HangsInCreation`: before this cleanup, one SIGKILL at
/// the wrong moment of start-up made the instance name unusable until the file was deleted by
/// hand (the soak script's "runs killed before any log"). Only called when no live `quadd`
/// node of `instance` exists, so no `quadd` of this instance is creating them. A file younger
/// than iceoryx2's creation time-out (1 s) is waited for until it is that old — iceoryx2's own
/// open declares a service hung after the same time — and removed if it is still unfinished.
fn remove_unfinished_services(instance: &str) -> usize {
    let global = &Config::global_config().global;
    let dir = std::path::Path::new(&global.root_path().to_string())
        .join(global.service.directory.to_string());
    let prefix = global.prefix.to_string();
    let suffix = global.service.static_config_storage_suffix.to_string();
    let own = format!("service_name = \"{}/", node_name(instance));
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return 0;
    };
    let candidates: Vec<std::path::PathBuf> = entries
        .flatten()
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.starts_with(&prefix) && name.ends_with(&suffix)
        })
        .map(|e| e.path())
        .filter(|p| unfinished_age(p).is_some())
        .filter(|p| {
            std::fs::read_to_string(p).is_ok_and(|text| text.lines().any(|l| l.starts_with(&own)))
        })
        .collect();
    let timeout = global.creation_timeout;
    // The longest a candidate still has to wait to be `timeout` old (bounded by `timeout`).
    let wait = candidates
        .iter()
        .filter_map(|p| unfinished_age(p))
        .map(|age| timeout.saturating_sub(age))
        .max()
        .unwrap_or_default()
        .min(timeout);
    if !wait.is_zero() {
        std::thread::sleep(wait);
    }
    candidates
        .iter()
        .filter(|p| unfinished_age(p).is_some_and(|age| age >= timeout))
        .filter(|p| std::fs::remove_file(p).is_ok())
        .count()
}

/// The age of `path` if it is an unfinished iceoryx2 static configuration (a regular file at
/// the creation permissions 0600).
fn unfinished_age(path: &std::path::Path) -> Option<std::time::Duration> {
    use std::os::unix::fs::PermissionsExt as _;
    const UNFINISHED_MODE: u32 = 0o600;
    let meta = std::fs::metadata(path).ok()?;
    if !meta.is_file() || meta.permissions().mode() & 0o777 != UNFINISHED_MODE {
        return None;
    }
    // A modification time in the future (clock steps) counts as new.
    Some(meta.modified().ok()?.elapsed().unwrap_or_default())
}

/// Creates the node of `instance` (no iceoryx2 signal handling: `quadd` handles SIGINT and
/// SIGTERM itself, see [`quadd_process::signals`]).
pub fn create_node(instance: &str) -> Result<Node<ipc::Service>, IpcError> {
    let name = NodeName::new(&node_name(instance)).map_err(|e| ipc_err("node name", e))?;
    NodeBuilder::new()
        .name(&name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| ipc_err("creating the node", e))
}

fn publisher<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<ipc::Service>,
    instance: &str,
    topic: Topic,
) -> Result<Publisher<ipc::Service, T, ()>, IpcError> {
    let name = topic.service_name(instance);
    let service_name: ServiceName = name
        .as_str()
        .try_into()
        .map_err(|e| ipc_err(format!("service name {name}"), e))?;
    let service = node
        .service_builder(&service_name)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .history_size(HISTORY)
        .open_or_create()
        .map_err(|e| ipc_err(format!("opening service {name}"), e))?;
    service
        .publisher_builder()
        .create()
        .map_err(|e| ipc_err(format!("creating the publisher of {name}"), e))
}

/// Camera frames queued per subscriber (frames are 300 KB; a slow reader skips to the newest).
pub const CAMERA_BUFFER: usize = 2;

/// The publisher of `camera/image`: frames are written once, straight into the loaned shared
/// memory sample, and subscribers read them in place (no copy on either side of the hop).
pub struct CameraPublisher {
    publisher: Publisher<ipc::Service, CameraFrame, ()>,
    index: u64,
    /// Frames that could not be published (wrong size, no free sample).
    pub errors: u64,
}

impl std::fmt::Debug for CameraPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CameraPublisher")
            .field("index", &self.index)
            .field("errors", &self.errors)
            .finish_non_exhaustive()
    }
}

impl CameraPublisher {
    /// Opens (or creates) `quadd/<instance>/camera/image` on `node`.
    pub fn new(node: &Node<ipc::Service>, instance: &str) -> Result<Self, IpcError> {
        let name = topics::CAMERA_IMAGE.service_name(instance);
        let service_name: ServiceName = name
            .as_str()
            .try_into()
            .map_err(|e| ipc_err(format!("service name {name}"), e))?;
        let service = node
            .service_builder(&service_name)
            .publish_subscribe::<CameraFrame>()
            .subscriber_max_buffer_size(CAMERA_BUFFER)
            .history_size(1)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| ipc_err(format!("opening service {name}"), e))?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| ipc_err(format!("creating the publisher of {name}"), e))?;
        Ok(Self {
            publisher,
            index: 0,
            errors: 0,
        })
    }

    /// Publishes one gray frame captured at `t` [s]: `pixels` must hold exactly
    /// `FRAME_WIDTH × FRAME_HEIGHT` bytes, row-major. Returns whether it was sent.
    pub fn publish(&mut self, t: f64, pixels: &[u8]) -> bool {
        let n = FRAME_WIDTH * FRAME_HEIGHT;
        if pixels.len() != n {
            self.errors += 1;
            return false;
        }
        let Ok(mut sample) = self.publisher.loan_uninit() else {
            self.errors += 1;
            return false;
        };
        let p = sample.payload_mut().as_mut_ptr();
        // SAFETY: `p` points to a loaned, properly aligned, writable `CameraFrame` in shared
        // memory; every field is written exactly once below (the pixels by one copy of `n`
        // bytes from a slice of length `n`) before `assume_init`.
        let sample = unsafe {
            (&raw mut (*p).t).write(t);
            (&raw mut (*p).index).write(self.index);
            (&raw mut (*p).width).write(FRAME_WIDTH as u32);
            (&raw mut (*p).height).write(FRAME_HEIGHT as u32);
            std::ptr::copy_nonoverlapping(pixels.as_ptr(), (&raw mut (*p).pixels).cast::<u8>(), n);
            sample.assume_init()
        };
        self.index += 1;
        if sample.send().is_err() {
            self.errors += 1;
            return false;
        }
        true
    }
}

/// The publishers of every topic of [`topics::PUBLISHED`].
pub struct Publishers {
    truth: Publisher<ipc::Service, StateSample, ()>,
    estimate: Publisher<ipc::Service, StateSample, ()>,
    command: Publisher<ipc::Service, CommandSample, ()>,
    marker: Publisher<ipc::Service, MarkerSample, ()>,
    imu: Publisher<ipc::Service, ImuPayload, ()>,
    timing: Publisher<ipc::Service, TimingSample, ()>,
    pose: Publisher<ipc::Service, PoseSample, ()>,
    /// Sends that failed (counted, never fatal inside the tick).
    pub send_errors: u64,
    /// The camera frames' publisher (vision scenarios).
    pub camera: Option<CameraPublisher>,
    // Declared last: ports must drop before their node.
    node: Node<ipc::Service>,
}

impl std::fmt::Debug for Publishers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publishers")
            .field("send_errors", &self.send_errors)
            .finish_non_exhaustive()
    }
}

impl Publishers {
    /// Opens (or creates) every service of `instance` on `node` and a publisher on each.
    pub fn new(node: Node<ipc::Service>, instance: &str) -> Result<Self, IpcError> {
        Ok(Self {
            truth: publisher(&node, instance, topics::TRUTH_STATE)?,
            estimate: publisher(&node, instance, topics::ESTIMATE_STATE)?,
            command: publisher(&node, instance, topics::CONTROL_COMMAND)?,
            marker: publisher(&node, instance, topics::VISION_MARKER)?,
            imu: publisher(&node, instance, topics::IMU)?,
            timing: publisher(&node, instance, topics::LOOP_TIMING)?,
            pose: publisher(&node, instance, topics::POSE)?,
            send_errors: 0,
            camera: None,
            node,
        })
    }

    /// Opens `camera/image` for this instance (vision scenarios).
    pub fn enable_camera(&mut self, instance: &str) -> Result<(), IpcError> {
        self.camera = Some(CameraPublisher::new(&self.node, instance)?);
        Ok(())
    }

    fn send<T: std::fmt::Debug + ZeroCopySend + Copy>(
        p: &Publisher<ipc::Service, T, ()>,
        v: T,
        errors: &mut u64,
    ) {
        let ok = p
            .loan_uninit()
            .ok()
            .and_then(|s| s.write_payload(v).send().ok());
        if ok.is_none() {
            *errors += 1;
        }
    }

    /// Publishes everything of one tick (zero-copy: each payload is written once into shared
    /// memory). No allocation; failures are counted in [`Self::send_errors`].
    pub fn publish(&mut self, r: &TickRecord) {
        let e = &mut self.send_errors;
        if let Some(truth) = r.truth {
            Self::send(&self.truth, truth, e);
        }
        Self::send(&self.estimate, r.estimate, e);
        Self::send(&self.command, r.command, e);
        if let Some(m) = r.marker {
            Self::send(&self.marker, m, e);
        }
        if let Some(i) = r.imu {
            Self::send(&self.imu, i, e);
        }
        Self::send(&self.timing, r.timing, e);
        let pose_source = r.truth.unwrap_or(r.estimate);
        Self::send(
            &self.pose,
            PoseSample::from_state(pose_source.t, &pose_source.state),
            e,
        );
    }
}
