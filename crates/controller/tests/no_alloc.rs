//! DESIGN invariant: the controller does not allocate per step. A counting global allocator
//! watches `Controller::step` in both modes and both profiles.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use quadd_controller::attitude_target::{AttitudeTargetDesign, AttitudeTargetLaw};
use quadd_controller::controller::{Controller, Setpoint};
use quadd_controller::profile::{self, FlightDesign};
use quadd_controller::supervisor::{Mode, SwitchPolicy};
use quadd_dynamics::Params;
use quadd_dynamics::state::{self, State};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The tests run one at a time: the counter is global, and a test's set-up would be counted in
/// another's window.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn controller_step_does_not_allocate() {
    let _serial = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let p = Params::default();
    let paper = profile::paper_config(&p, SwitchPolicy::AtTime { t_s: 0.05 }).unwrap();
    let design = FlightDesign::default();
    let fp = profile::flight_params(&p, &design);
    let (flight, _) = profile::flight_config(&fp, &design).unwrap();
    let mut ctrls = [
        Controller::new(&paper, &p).unwrap(),
        Controller::new(&flight, &fp).unwrap(),
    ];
    let mut x = State::zeros();
    x[state::PHI] = 0.01;
    x[state::Z] = -1.0;
    let sp = Setpoint::at(0.5, 0.0, -1.0);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let mut sum = 0.0;
    for c in &mut ctrls {
        for k in 0..200 {
            // Crosses the paper profile's time switch at 0.05 s (a blend starts).
            let cmd = c.step(f64::from(k) * 1e-3, &x, &sp).unwrap();
            sum += cmd.wrench.u;
        }
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(sum > 0.0);
    assert_eq!(after - before, 0, "Controller::step allocated");
    assert_eq!(ctrls[0].mode().number(), 2);
}

#[test]
fn attitude_target_law_update_does_not_allocate() {
    let _serial = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let p = Params::default();
    let design = FlightDesign::default();
    let fp = profile::flight_params(&p, &design);
    let (flight, _) = profile::flight_config(&fp, &design).unwrap();
    let (mut law, _) =
        AttitudeTargetLaw::new(&AttitudeTargetDesign::default(), flight.altitude, &fp).unwrap();
    let mut x = State::zeros();
    x[state::PHI] = 0.01;
    x[state::Z] = -1.0;
    let sp = Setpoint::at(0.5, 0.0, -1.0);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let mut sum = 0.0;
    for k in 0..200 {
        // A mode change half way starts a blend.
        let mode = if k < 100 {
            Mode::AttitudeAltitude
        } else {
            Mode::LinearPosition
        };
        let t = law.update(f64::from(k) * 5e-3, mode, &x, &sp).unwrap();
        sum += t.thrust_n + t.euler_rad.y;
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(sum > 0.0);
    assert_eq!(after - before, 0, "AttitudeTargetLaw::update allocated");
}
