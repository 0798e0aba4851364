//! `GcsStream::on_tick` allocates nothing (its own binary: it needs a counting global
//! allocator), and how long it takes: run with `--nocapture` to see p50/p99 [µs] (printed,
//! not asserted: the machine's load decides).

#![allow(clippy::unwrap_used, reason = "test")]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::net::UdpSocket;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use quadd_daemon::gcs::{GcsConfig, GcsStatus, GcsStream};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static TRACK: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator; the counter is a relaxed atomic.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if TRACK.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if TRACK.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn on_tick_does_not_allocate_and_its_cost_is_reported() {
    // GIVEN a stream to a station that reads nothing (its buffer fills: drops are counted)
    let station = UdpSocket::bind("127.0.0.1:0").unwrap();
    let spec = format!("udp:{}", station.local_addr().unwrap());
    let mut g = GcsStream::open(&spec, GcsConfig::default()).unwrap();
    let x = [0.1; 12];
    let status = GcsStatus {
        armed: true,
        mode: 2,
        estimator_healthy: true,
        compute_fraction: 0.1,
        marker_ned_m: Some([0.1, 0.0, 1.0]),
        ..GcsStatus::default()
    };
    let n = 40_000u32;
    let mut dt = Vec::with_capacity(n as usize);
    // WHEN 200 s of ticks run with allocation tracking on
    TRACK.with(|t| t.set(true));
    for k in 0..n {
        let t = f64::from(k) * 0.005;
        let t0 = Instant::now();
        g.on_tick(t, &x, &status);
        dt.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    TRACK.with(|t| t.set(false));
    // THEN nothing was allocated, and every message was sent or counted
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed), 0);
    let s = g.stats();
    // 200 s: 200 heartbeats + 200 statuses, 4000 + 4000 state, 2000 targets.
    assert_eq!(s.sent + s.dropped + s.errors, 10_400, "{s:?}");
    dt.sort_by(f64::total_cmp);
    let q = |p: f64| dt[((dt.len() - 1) as f64 * p) as usize];
    println!(
        "gcs on_tick: p50 {:.2} us, p99 {:.2} us, max {:.2} us over {n} ticks; {s:?}",
        q(0.5),
        q(0.99),
        dt[dt.len() - 1]
    );
}
