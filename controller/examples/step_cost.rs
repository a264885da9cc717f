//! What one `Controller::step` costs, per stage, with measured and estimated velocities:
//! `cargo run --release -p controller --example step_cost`. (A rough timing, not a benchmark:
//! the percentiles are of single calls timed with the clock, on a shared machine.)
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
            StateVector::from(plant::model::HANGING),
        );
        let mut ns = [0u128; 5];
        let mut n = [0u64; 5];
        let mut each = Vec::with_capacity(20_000);
        for k in 0..20_000 {
            let s = *sim.state();
            let m = Measurement {
                t: k as f64 * 0.001,
                x: [s[0], s[1], s[2], s[3], s[4], s[5]],
                velocities_valid: !estimate,
            };
            let t0 = Instant::now();
            let out = std::hint::black_box(controller.step(std::hint::black_box(&m)));
            let dt = t0.elapsed().as_nanos();
            ns[out.stage as usize] += dt;
            each.push(dt);
            n[out.stage as usize] += 1;
            sim.step(out.u, 0.001);
        }
        each.sort_unstable();
        let pct = |q: f64| each[((each.len() - 1) as f64 * q) as usize];
        println!(
            "estimate {estimate:<5} every step: p50 {} ns, p99 {} ns, p99.9 {} ns, max {} ns (clock read included)",
            pct(0.5),
            pct(0.99),
            pct(0.999),
            each[each.len() - 1]
        );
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
