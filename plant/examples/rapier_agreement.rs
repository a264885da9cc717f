//! Measures how closely the rapier plant follows the RK4 model (`Simulator`) on open-loop cases,
//! its energy drift, and the cost of one 1 ms period, for several engine sub-step counts. The
//! tolerances in `tests/rapier_plant.rs` and `DEFAULT_ENGINE_SUBSTEPS` come from this.
//!
//! `cargo run --release -p plant --example rapier_agreement`

use std::alloc::{GlobalAlloc, Layout, System};
use std::f64::consts::PI;
use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use plant::model::{Model, Params, StateVector};
use plant::rapier_plant::RapierPlant;
use plant::simulator::{DEFAULT_DT, DEFAULT_SUBSTEPS, Limits, Simulator};

/// Counts allocations, to report what rapier allocates per period.
struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(layout.size() as u64, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract is passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

struct Case {
    name: &'static str,
    start: StateVector,
    seconds: f64,
    u: fn(f64) -> f64,
}

fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "small oscillation from hanging, u = 0",
            start: StateVector::new(0.0, 0.0, PI + 0.05, 0.0, PI - 0.03, 0.0),
            seconds: 10.0,
            u: |_| 0.0,
        },
        Case {
            name: "hanging at rest, x = -0.2, u = 2 cos(pi t)",
            start: StateVector::new(-0.2, 0.0, PI, 0.0, PI, 0.0),
            seconds: 10.0,
            u: |t| 2.0 * (PI * t).cos(),
        },
        Case {
            name: "hanging at rest, u = 8 cos(5 pi t)",
            start: StateVector::from(plant::model::HANGING),
            seconds: 10.0,
            u: |t| 8.0 * (5.0 * PI * t).cos(),
        },
        Case {
            name: "hanging at rest, x = -0.2, u = 4 cos(1.4 pi t) (near the slow mode)",
            start: StateVector::new(-0.2, 0.0, PI, 0.0, PI, 0.0),
            seconds: 5.0,
            u: |t| 4.0 * (1.4 * PI * t).cos(),
        },
        Case {
            name: "large angles (2, -1) rad, u = 0",
            start: StateVector::new(0.0, 0.0, 2.0, 0.0, -1.0, 0.0),
            seconds: 2.0,
            u: |_| 0.0,
        },
        Case {
            name: "large angles (2, -1) rad, u = 0",
            start: StateVector::new(0.0, 0.0, 2.0, 0.0, -1.0, 0.0),
            seconds: 5.0,
            u: |_| 0.0,
        },
        Case {
            name: "fast start (pi/2, 5; 0, -8), u = 0",
            start: StateVector::new(0.1, 0.3, PI / 2.0, 5.0, 0.0, -8.0),
            seconds: 1.0,
            u: |_| 0.0,
        },
        Case {
            name: "near upright (0.1, 0.05), u = 3 for 0.2 s",
            start: StateVector::new(0.0, 0.0, 0.1, 0.0, 0.05, 0.0),
            seconds: 0.5,
            u: |t| if t < 0.2 { 3.0 } else { 0.0 },
        },
        Case {
            name: "end stop: hanging, u = 15 for 0.5 s",
            start: StateVector::from(plant::model::HANGING),
            seconds: 1.0,
            u: |t| if t < 0.5 { 15.0 } else { 0.0 },
        },
    ]
}

/// Worst |difference| over the run, per state component.
fn compare(case: &Case, substeps: u32) -> ([f64; 6], f64, f64) {
    let params = Params::default();
    let model = Model::new(params);
    let mut sim = Simulator::new(model, Limits::default(), DEFAULT_SUBSTEPS, case.start);
    let mut rp = RapierPlant::with_substeps(params, Limits::default(), substeps, case.start);
    let steps = (case.seconds / DEFAULT_DT).round() as usize;
    let mut worst = [0.0f64; 6];
    let e0 = model.energy(&case.start);
    let mut drift: f64 = 0.0;
    let mut vcmd: f64 = 0.0;
    for k in 0..steps {
        let u = (case.u)(k as f64 * DEFAULT_DT);
        sim.step(u, DEFAULT_DT);
        rp.step(u, DEFAULT_DT);
        let d = sim.state() - rp.state();
        for (w, v) in worst.iter_mut().zip(d.iter()) {
            *w = w.max(v.abs());
        }
        drift = drift.max((rp.body_energy() - e0).abs());
        vcmd = vcmd.max((rp.state()[1] - rp.commanded_cart_velocity()).abs());
    }
    (worst, drift, vcmd)
}

fn main() {
    // `-- cost` skips the agreement tables.
    let cost_only = std::env::args().any(|a| a == "cost");
    println!("dt = {DEFAULT_DT} s; reference: Simulator, RK4 x {DEFAULT_SUBSTEPS}");
    for case in cases().into_iter().filter(|_| !cost_only) {
        println!("\n{} ({} s)", case.name, case.seconds);
        println!(
            "  substeps  |dx| m     |dxdot|    |dth1| rad |dth1dot|  |dth2| rad |dth2dot|  \
             |dE| J (u=0)  |xdot - vcmd|"
        );
        for substeps in [1, 2, 4, 8, 16, 32] {
            let (w, drift, vcmd) = compare(&case, substeps);
            println!(
                "  {substeps:8}  {:9.2e}  {:9.2e}  {:9.2e}  {:9.2e}  {:9.2e}  {:9.2e}  {:9.2e}  {:9.2e}",
                w[0], w[1], w[2], w[3], w[4], w[5], drift, vcmd
            );
        }
    }

    println!("\ncost of one {DEFAULT_DT} s period (energetic motion, u = 1):");
    for substeps in [1, 2, 4, 8, 16] {
        let mut rp = RapierPlant::with_substeps(
            Params::default(),
            Limits::default(),
            substeps,
            StateVector::new(0.0, 0.0, 2.0, 0.0, -1.0, 0.0),
        );
        let n = 20_000;
        for _ in 0..1000 {
            rp.step(black_box(0.0), DEFAULT_DT);
        }
        let t0 = Instant::now();
        for k in 0..n {
            // Alternate the sign so the cart stays near the centre.
            let u = if (k / 500) % 2 == 0 { 1.0 } else { -1.0 };
            black_box(rp.step(black_box(u), DEFAULT_DT));
        }
        let ns = t0.elapsed().as_nanos() as f64 / f64::from(n);
        let (a0, b0) = (
            ALLOCS.load(Ordering::Relaxed),
            BYTES.load(Ordering::Relaxed),
        );
        for _ in 0..1000 {
            black_box(rp.step(black_box(1.0), DEFAULT_DT));
        }
        let allocs = (ALLOCS.load(Ordering::Relaxed) - a0) as f64 / 1000.0;
        let bytes = (BYTES.load(Ordering::Relaxed) - b0) as f64 / 1000.0;
        println!(
            "  substeps {substeps:3}: {ns:9.0} ns per period, {allocs:.0} allocations \
             ({bytes:.0} bytes) per period, all inside rapier"
        );
    }
}
