//! `Controller::step` allocates nothing, in every stage (the swing-up to balance, then the rail
//! guard), with the observer on and with the planner on; nor does `Controller::foresee`, the
//! work between states.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use bus_types::Stage;
use controller::{Config, Controller, Measurement};
use plant::{Limits, Model, Simulator, StateVector};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only this thread's allocations while `step` runs count: the test harness's own threads
    // may allocate at any time.
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if ARMED.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator, only counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// What the controller measures of `sim` at period `k`.
fn measurement(sim: &Simulator, k: u64, estimate: bool) -> Measurement {
    let s = *sim.state();
    Measurement {
        t: k as f64 * 0.001,
        x: [s[0], s[1], s[2], s[3], s[4], s[5]],
        velocities_valid: !estimate,
    }
}

/// Runs the control periods `steps` on `sim`; returns the allocations made inside `step` and
/// `foresee`.
fn run(
    controller: &mut Controller,
    sim: &mut Simulator,
    steps: std::ops::Range<u64>,
    estimate: bool,
    seen: &mut [bool; 5],
) -> usize {
    let mut during_step = 0;
    for k in steps {
        let m = measurement(sim, k, estimate);
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        ARMED.with(|a| a.set(true));
        let out = controller.step(&m);
        controller.foresee();
        ARMED.with(|a| a.set(false));
        during_step += ALLOCATIONS.load(Ordering::Relaxed) - before;
        seen[out.stage as usize] = true;
        sim.step(out.u, 0.001);
    }
    during_step
}

#[test]
fn step_never_allocates() {
    for (estimate, given) in [(false, false), (true, false), (false, true), (true, true)] {
        let mut config = Config::preset("default").unwrap();
        // A model given as the rig's turns the planner on.
        config.model_given = given;
        let mut controller = Controller::new(config).unwrap();
        let hanging = StateVector::from(plant::model::HANGING);
        let mut sim = Simulator::new(Model::default(), Limits::default(), 4, hanging);
        let mut seen = [false; 5];
        let mut during_step = run(&mut controller, &mut sim, 0..15_000, estimate, &mut seen);
        // Then the balanced cart thrown towards the rail end: the guard takes over.
        sim.reset(StateVector::new(0.4, 2.0, 0.0, 0.0, 0.0, 0.0));
        during_step += run(
            &mut controller,
            &mut sim,
            15_000..15_500,
            estimate,
            &mut seen,
        );
        assert_eq!(during_step, 0, "estimate {estimate}, planner {given}");
        for stage in [
            Stage::SwingRod1,
            Stage::SwingRod2,
            Stage::Balance,
            Stage::RailGuard,
        ] {
            assert!(
                seen[stage as usize],
                "estimate {estimate}: never in {stage:?}"
            );
        }
    }
}

/// A rehearsal before every step allocates nothing and leaves every command as it was.
#[test]
fn a_rehearsal_allocates_nothing_and_changes_no_command() {
    for estimate in [false, true] {
        let mut plain = Controller::new(Config::preset("default").unwrap()).unwrap();
        let mut rehearsed = plain.clone();
        let mut scratch = plain.clone();
        let hanging = StateVector::from(plant::model::HANGING);
        let mut sim = Simulator::new(Model::default(), Limits::default(), 4, hanging);
        let mut during_rehearsal = 0;
        let mut seen = [false; 5];
        for k in 0..15_500u64 {
            if k == 15_000 {
                sim.reset(StateVector::new(0.4, 2.0, 0.0, 0.0, 0.0, 0.0));
            }
            let m = measurement(&sim, k, estimate);
            let before = ALLOCATIONS.load(Ordering::Relaxed);
            ARMED.with(|a| a.set(true));
            rehearsed.rehearse(&mut scratch);
            ARMED.with(|a| a.set(false));
            during_rehearsal += ALLOCATIONS.load(Ordering::Relaxed) - before;
            let out = plain.step(&m);
            assert_eq!(rehearsed.step(&m), out, "estimate {estimate}, step {k}");
            // The work between states, as a loop does after its answer.
            plain.foresee();
            rehearsed.foresee();
            seen[out.stage as usize] = true;
            sim.step(out.u, 0.001);
        }
        assert_eq!(during_rehearsal, 0, "estimate {estimate}");
        assert!(seen[Stage::Balance as usize] && seen[Stage::RailGuard as usize]);
    }
}
