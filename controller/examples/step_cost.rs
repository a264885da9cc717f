//! What one `Controller::step` costs, per stage, with measured and estimated velocities:
//! `cargo run --release -p controller --example step_cost`. (A rough timing, not a benchmark:
//! the percentiles are of single calls timed with the clock, on a shared machine.)
//!
//! `step_cost GAP_US [spin|sleep|spin-warm|sleep-warm] [LEAD_US]` waits that long between
//! steps, busy-polling the clock or sleeping, as a real-time loop at one step per period does:
//! the law's time after such a gap against back to back, with no bus at all (pin it with
//! `taskset -c 1`); `-warm` rehearses the step (`Controller::rehearse`) LEAD_US before it.
//!
//! Beside it, the work between states (`Controller::foresee`, timed after each step): the
//! calls that simulated a catch of rod 2 ahead, and what they cost.
use std::time::{Duration, Instant};

use controller::{Config, Controller, Measurement};
use plant::{Limits, Model, Simulator, StateVector};

/// Waits `gap` after a step: spinning on the clock, or sleeping.
fn wait(gap: Duration, sleep: bool) {
    if gap.is_zero() {
        return;
    }
    if sleep {
        std::thread::sleep(gap);
    } else {
        let start = Instant::now();
        while start.elapsed() < gap {
            std::hint::spin_loop();
        }
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let gap = Duration::from_micros(args.get(1).map_or(Ok(0), |s| s.parse())?);
    let sleep = args.get(2).is_some_and(|m| m.starts_with("sleep"));
    // `spin-warm` / `sleep-warm`: a rehearsal (`Controller::rehearse`) before the timed step,
    // REHEARSAL_US (third argument, default 0) ahead of it.
    let warm = args.get(2).is_some_and(|m| m.ends_with("warm"));
    let after_rehearsal = Duration::from_micros(args.get(3).map_or(Ok(0), |s| s.parse())?);
    if !gap.is_zero() {
        let how = if sleep { "sleeping" } else { "spinning" };
        println!("{} us {how} between steps", gap.as_micros());
    }
    for estimate in [false, true] {
        let mut controller = Controller::new(Config::preset("default")?)?;
        let mut scratch = controller.clone();
        let mut sim = Simulator::new(
            Model::default(),
            Limits::default(),
            4,
            StateVector::from(plant::model::HANGING),
        );
        let mut ns = [0u128; 5];
        let mut n = [0u64; 5];
        let mut each = Vec::with_capacity(20_000);
        let mut foresight = Vec::with_capacity(20_000);
        for k in 0..20_000 {
            let s = *sim.state();
            let m = Measurement {
                t: k as f64 * 0.001,
                x: [s[0], s[1], s[2], s[3], s[4], s[5]],
                velocities_valid: !estimate,
            };
            if warm {
                controller.rehearse(&mut scratch);
                wait(after_rehearsal, false);
            }
            let t0 = Instant::now();
            let out = std::hint::black_box(controller.step(std::hint::black_box(&m)));
            let dt = t0.elapsed().as_nanos();
            ns[out.stage as usize] += dt;
            each.push(dt);
            n[out.stage as usize] += 1;
            let t1 = Instant::now();
            controller.foresee();
            foresight.push(t1.elapsed().as_nanos());
            sim.step(out.u, 0.001);
            wait(gap, sleep);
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
        // A call that simulated nothing returns in well under a microsecond.
        let mut ran: Vec<u128> = foresight.into_iter().filter(|&t| t > 2_000).collect();
        ran.sort_unstable();
        if let (Some(first), Some(last)) = (ran.first(), ran.last()) {
            println!(
                "estimate {estimate:<5} foresight: {} of 20000 calls simulated a catch: min {} ns, p50 {} ns, max {} ns",
                ran.len(),
                first,
                ran[ran.len() / 2],
                last
            );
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
