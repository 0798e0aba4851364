//! DESIGN invariant, as for the plant and the controller: a vision-flight tick does not allocate.
//! A counting global allocator watches whole ticks of a projected-camera landing — world
//! (plant, sensors, projected camera, frame ring), pose stage (IPPE, board fusion), estimator,
//! health monitor, mission, controller, allocation and the run's metrics — after a warm-up
//! in which the reusable buffers reach their size. A failure names where the first
//! allocations happened.

use std::alloc::{GlobalAlloc, Layout, System};
use std::backtrace::Backtrace;
use std::cell::Cell;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use quadd_sim::CameraModel;
use quadd_sim::scenario::{VisionOptions, VisionScenario};
use quadd_sim::session::Flow;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
/// Whether allocations are being watched (and their sites recorded).
static WATCHING: AtomicBool = AtomicBool::new(false);
/// The first few allocation sites seen while watching.
static SITES: Mutex<Vec<String>> = Mutex::new(Vec::new());

thread_local! {
    /// Set while recording a site (the backtrace allocates; those are not counted).
    static RECORDING: Cell<bool> = const { Cell::new(false) };
}

fn record_site() {
    if !WATCHING.load(Ordering::SeqCst) || RECORDING.with(Cell::get) {
        return;
    }
    ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    RECORDING.with(|r| r.set(true));
    if let Ok(mut sites) = SITES.try_lock()
        && sites.len() < 4
    {
        sites.push(Backtrace::force_capture().to_string());
    }
    RECORDING.with(|r| r.set(false));
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        record_site();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        record_site();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The frames of a backtrace inside this workspace's crates (the rest is std and OpenCV).
fn ours(bt: &str) -> String {
    bt.lines()
        .filter(|l| l.contains("quadd_") || l.contains("crates/"))
        .take(12)
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn a_projected_landing_tick_does_not_allocate() {
    // GIVEN a landing with the projected camera, warmed up for 3 s (take-off: every buffer
    // has met a frame, a fix and the estimator's histories their length)
    let mut opts = VisionOptions::new(VisionScenario::Landing);
    opts.seed = 424_242;
    opts.record_trace = false;
    opts.config.camera = CameraModel::Projected;
    let mut session = opts.session().expect("session");
    let mut obs = ();
    let warm_up = 600;
    for _ in 0..warm_up {
        assert_eq!(session.tick(&mut obs).expect("tick"), Flow::Continue);
    }
    // WHEN the rest of the landing's 60 s runs, tick by tick (through touchdown and disarm)
    let mut ticks = 0u64;
    WATCHING.store(true, Ordering::SeqCst);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for _ in warm_up..12_000 {
        let flow = session.tick(&mut obs).expect("tick");
        ticks += 1;
        if flow == Flow::Stop {
            break;
        }
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    WATCHING.store(false, Ordering::SeqCst);
    // THEN no tick allocated — and the ticks did fly the vision path
    let frames_with_markers = session.stack().stats().detections;
    let sites = SITES.lock().map(|s| s.clone()).unwrap_or_default();
    let report: Vec<String> = sites.iter().map(|s| ours(s)).collect();
    assert!(
        frames_with_markers > 100,
        "only {frames_with_markers} marker fixes in {ticks} ticks"
    );
    assert_eq!(
        after - before,
        0,
        "{} allocations in {ticks} ticks; first sites:\n{}",
        after - before,
        report.join("\n----\n")
    );
}
