//! Measures what the default integration step buys and costs: the worst angle error over 5 s of
//! energetic motion against a 64x finer integration, the worst relative energy drift over 10 s,
//! and the cost of one period in ns, for 1 to 16 sub-steps.
//!
//! `cargo run --release -p plant --example step_accuracy`

use std::f64::consts::PI;
use std::hint::black_box;
use std::time::Instant;

use plant::integrator::integrate;
use plant::model::{Model, StateVector};
use plant::simulator::DEFAULT_DT;

fn run(model: &Model, s0: StateVector, seconds: f64, dt: f64, substeps: u32) -> StateVector {
    let steps = (seconds / dt).round() as usize;
    (0..steps).fold(s0, |s, _| integrate(model, &s, 0.0, dt, substeps))
}

fn main() {
    let model = Model::default();
    let starts = [
        StateVector::new(0.0, 0.0, 2.0, 0.0, -1.0, 0.0),
        StateVector::new(0.1, 0.3, PI / 2.0, 5.0, 0.0, -8.0),
        StateVector::new(0.0, -0.5, 3.0, -10.0, 1.0, 12.0),
    ];
    println!("dt = {DEFAULT_DT} s");
    println!(
        "substeps  max angle error over 5 s (rad)  max rel. energy drift over 10 s  ns per period"
    );
    for substeps in [1u32, 2, 4, 8, 16] {
        let mut angle_error: f64 = 0.0;
        let mut drift: f64 = 0.0;
        for s0 in starts {
            let coarse = run(&model, s0, 5.0, DEFAULT_DT, substeps);
            let exact = run(&model, s0, 5.0, DEFAULT_DT, substeps * 64);
            angle_error = angle_error
                .max((coarse[2] - exact[2]).abs())
                .max((coarse[4] - exact[4]).abs());
            let scale = model.kinetic_energy(&s0)
                + model.coefficients().g * (model.coefficients().p1 + model.coefficients().p2);
            let end = run(&model, s0, 10.0, DEFAULT_DT, substeps);
            drift = drift.max((model.energy(&end) - model.energy(&s0)).abs() / scale);
        }
        let n = 200_000;
        let mut s = starts[0];
        let t0 = Instant::now();
        for _ in 0..n {
            s = integrate(&model, black_box(&s), black_box(0.0), DEFAULT_DT, substeps);
        }
        let ns = t0.elapsed().as_nanos() as f64 / n as f64;
        black_box(s);
        println!("{substeps:8}  {angle_error:32.3e}  {drift:31.3e}  {ns:13.0}");
    }
}
