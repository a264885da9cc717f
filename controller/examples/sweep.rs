//! Monte Carlo sweep for tuning: `cargo run --release -p controller --example sweep -- [N] [SEED] [PRESET]`.
//!
//! Runs the nominal case, the named robustness cases, and N random combinations
//! (mismatch up to +-20 % on m2, m3, l1, l2; delay 0-2 ms; noise 0-1 mrad with estimated
//! velocities; a kick once upright), in parallel over the available cores.

use controller::Config;
use controller::campaign::{self, Case};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(Ok(200), |s| s.parse())?;
    let seed: u64 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let preset = args.get(3).map_or("default", String::as_str);
    let config = Config::load(preset)?;
    let verbose = std::env::var("SWEEP_VERBOSE").is_ok();

    let named = campaign::named_cases();
    let results = campaign::run_cases(&config, &named)?;
    let mut pass = 0;
    for (case, r) in named.iter().zip(&results) {
        pass += usize::from(r.success);
        println!(
            "{:<28} {:<5} upright {:>7} max|x| {:.3} transitions {}",
            case.name,
            r.success,
            r.upright_time_s.map_or("-".into(), |t| format!("{t:.2}")),
            r.max_abs_x_m,
            r.transitions_total
        );
    }
    println!("named: {pass}/{} succeeded", named.len());

    let random: Vec<Case> = campaign::random_cases(n, seed);
    let results = campaign::run_cases(&config, &random)?;
    let ok = results.iter().filter(|r| r.success).count();
    let times: Vec<f64> = results.iter().filter_map(|r| r.upright_time_s).collect();
    let mean_t = times.iter().sum::<f64>() / times.len().max(1) as f64;
    let max_x = results.iter().map(|r| r.max_abs_x_m).fold(0.0, f64::max);
    for (case, r) in random.iter().zip(&results) {
        if verbose || !r.success {
            println!(
                "  {} {:<5} upright {:>7} max|x| {:.3} rail {} final th1 {:.2} th2 {:.2}",
                case.name,
                r.success,
                r.upright_time_s.map_or("-".into(), |t| format!("{t:.2}")),
                r.max_abs_x_m,
                r.rail_touched,
                plant::model::wrap_angle(r.final_state[2]),
                plant::model::wrap_angle(r.final_state[4]),
            );
        }
    }
    println!(
        "random: {ok}/{n} succeeded ({:.1} %), mean upright time {mean_t:.2} s, worst max|x| {max_x:.3} m (seed {seed})",
        100.0 * ok as f64 / n as f64
    );
    Ok(())
}
