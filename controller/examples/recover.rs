//! Swing-up from where a restarted controller finds the rods: `cargo run --release -p controller
//! --example recover -- [N] [SEED] [PRESET]`.
//!
//! A controller that starts (or restarts, after a crash) while the rods fall or spin meets
//! states far from hanging at rest. Each case starts with the cart at rest somewhere on the
//! rail (the plant's safe state braked it) and the rods at random angles and rates, and has
//! 30 s to be upright; the output is the success rate and the upright times.

use controller::Config;
use controller::closed_loop::{self, RunConfig};

/// splitmix64, so the cases depend on the seed only.
fn next(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(Ok(100), |s| s.parse())?;
    let seed: u64 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let preset = args.get(3).map_or("default", String::as_str);
    let config = Config::load(preset)?;
    let mut rng = seed;
    let pi = std::f64::consts::PI;
    let initial: Vec<[f64; 6]> = (0..n)
        .map(|_| {
            let mut u = |lo: f64, hi: f64| lo + (hi - lo) * next(&mut rng);
            [
                u(-0.2, 0.2),
                0.0,
                u(-pi, pi),
                u(-15.0, 15.0),
                u(-pi, pi),
                u(-20.0, 20.0),
            ]
        })
        .collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let results: Vec<(usize, closed_loop::Summary)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (config, initial) = (&config, &initial);
                scope.spawn(move || {
                    (t..initial.len())
                        .step_by(threads)
                        .map(|i| {
                            let mut rc = RunConfig::new(config.clone());
                            rc.duration_s = 30.0;
                            rc.initial = initial[i];
                            closed_loop::run(&rc).map(|r| (i, r.summary))
                        })
                        .collect::<anyhow::Result<Vec<_>>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("worker"))
            .collect::<anyhow::Result<Vec<Vec<_>>>>()
            .map(|v| v.into_iter().flatten().collect())
    })?;
    let mut results = results;
    results.sort_by_key(|(i, _)| *i);
    let verbose = std::env::var("RECOVER_VERBOSE").is_ok();
    let mut times = Vec::new();
    for (i, s) in &results {
        if let Some(t) = s.upright_time_s.filter(|_| s.success) {
            times.push(t);
        }
        if verbose || !s.success {
            println!(
                "#{i:<4} {:<5} upright {:>6} rail {:<5} from {:?}",
                s.success,
                s.upright_time_s.map_or("-".into(), |t| format!("{t:.2}")),
                s.rail_touched,
                initial[*i].map(|v| (v * 100.0).round() / 100.0)
            );
            if std::env::var("RECOVER_EXACT").is_ok() {
                let exact: Vec<String> = initial[*i].iter().map(f64::to_string).collect();
                println!("      exact {}", exact.join(","));
            }
        }
    }
    times.sort_by(f64::total_cmp);
    let pct = |p: f64| times.get(((times.len() as f64 - 1.0) * p).round() as usize);
    println!(
        "recover: {}/{} upright within 30 s (preset {preset}, seed {seed}); upright time p50 {:.2} s, p90 {:.2} s, max {:.2} s",
        times.len(),
        n,
        pct(0.5).copied().unwrap_or(f64::NAN),
        pct(0.9).copied().unwrap_or(f64::NAN),
        times.last().copied().unwrap_or(f64::NAN)
    );
    Ok(())
}
