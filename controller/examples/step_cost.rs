//! What one `Controller::step` costs, per stage, with measured and estimated velocities:
//! `cargo run --release -p controller --example step_cost`. (A rough timing, not a benchmark.)
use std::time::Instant;

use controller::{Config, Controller, Measurement};
use plant::{Limits, Model, Simulator, StateVector};

fn main() -> anyhow::Result<()> {
    for estimate in [false, true] {
        let mut controller = Controller::new(Config::preset("default")?)?;
        let mut sim = Simulator::new(
            Model::default(),
            Limits::default(),
            4,
            StateVector::new(
                0.0,
                0.0,
                std::f64::consts::PI,
                0.0,
                std::f64::consts::PI,
                0.0,
            ),
        );
        let mut ns = [0u128; 5];
        let mut n = [0u64; 5];
        for k in 0..20_000 {
            let s = *sim.state();
            let m = Measurement {
                t: k as f64 * 0.001,
                x: [s[0], s[1], s[2], s[3], s[4], s[5]],
                velocities_valid: !estimate,
            };
            let t0 = Instant::now();
            let out = std::hint::black_box(controller.step(std::hint::black_box(&m)));
            ns[out.stage as usize] += t0.elapsed().as_nanos();
            n[out.stage as usize] += 1;
            sim.step(out.u, 0.001);
        }
        for (i, name) in ["idle", "swing_rod1", "swing_rod2", "balance", "rail_guard"]
            .iter()
            .enumerate()
        {
            if n[i] > 0 {
                println!(
                    "estimate {estimate:<5} {name:<11} {:>6.0} ns/step over {} steps",
                    ns[i] as f64 / n[i] as f64,
                    n[i]
                );
            }
        }
    }
    Ok(())
}
