//! Rig Monte Carlo: `cargo run --release -p controller --example rig_sweep -- [N] [SEED] [PRESET]`.
//!
//! Runs the named rig corners, then N random rigs (parameters +-25 %, actuator lag 0-20 ms and
//! gain 0.8-1.2, joint friction, 4096-count encoders, positions only) with the controller told
//! nothing, the same N rigs with the controller told their true values, and N rigs per
//! non-ideality alone at twice its range (`RIG_SWEEP_FACTOR` changes the factor). A rig succeeds when it is upright before 12 s and stays
//! upright to the end of its 20 s run, the rail never touched. `RIG_SWEEP_ONLY=random` (`told`) runs only
//! the untold (told) random rigs, `lag`, `gain`, `friction` or `parameters` only that class alone; `SWEEP_VERBOSE=1` prints every case; `RIG_SWEEP_VELOCITIES=1` gives the controller
//! measured velocities (a diagnosis of the observer's share).

use controller::Config;
use controller::campaign::{self, Case, Nonideality, Outcome, RigRanges};

fn report(label: &str, cases: &[Case], out: &[Outcome], verbose: bool) {
    let ok = out.iter().filter(|r| r.success).count();
    let mut times: Vec<f64> = out
        .iter()
        .filter(|r| r.success)
        .filter_map(|r| r.upright_time_s)
        .collect();
    times.sort_by(f64::total_cmp);
    let median = times.get(times.len() / 2).copied().unwrap_or(f64::NAN);
    let p90 = times.get(times.len() * 9 / 10).copied().unwrap_or(f64::NAN);
    for (case, r) in cases.iter().zip(out) {
        if verbose || !r.success {
            println!(
                "  {:<5} {} upright {:>6} max|x| {:.3} rail {} balance {:.1} s guards {} lost {} transitions {} first guard {}",
                r.success,
                case.name,
                r.upright_time_s.map_or("-".into(), |t| format!("{t:.2}")),
                r.max_abs_x_m,
                r.rail_touched,
                r.balance_s,
                r.rail_guards,
                r.lost_catches,
                r.transitions_total,
                r.first_guard.map_or("-".into(), |(t, stage, before)| {
                    format!("{t:.2} s into {stage} (after {before})")
                })
            );
        }
    }
    // Over all rigs, a failure counting as never upright.
    let mut all: Vec<f64> = out
        .iter()
        .map(|r| match (r.success, r.upright_time_s) {
            (true, Some(t)) => t,
            _ => f64::INFINITY,
        })
        .collect();
    all.sort_by(f64::total_cmp);
    let median_all = all.get(all.len() / 2).copied().unwrap_or(f64::NAN);
    println!(
        "{label}: {ok}/{} ({:.1} %), upright time of successes p50 {median:.2} s p90 {p90:.2} s, \
         of all rigs (a failure never) p50 {median_all:.2} s",
        cases.len(),
        100.0 * ok as f64 / cases.len().max(1) as f64
    );
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(Ok(200), |s| s.parse())?;
    let seed: u64 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let preset = args.get(3).map_or("default", String::as_str);
    let config = Config::load(preset)?;
    let verbose = std::env::var("SWEEP_VERBOSE").is_ok();
    let only = std::env::var("RIG_SWEEP_ONLY").unwrap_or_default();
    let only_random = only == "random" || only == "told";
    let measured = std::env::var("RIG_SWEEP_VELOCITIES").is_ok();
    let run = |label: &str, mut cases: Vec<Case>| -> anyhow::Result<()> {
        if measured {
            // A diagnosis: the same rigs with measured velocities (no observer).
            for c in &mut cases {
                c.encoders.positions_only = false;
                c.estimate_velocities = false;
            }
        }
        let out = campaign::run_cases(&config, &cases)?;
        report(label, &cases, &out, verbose);
        Ok(())
    };
    let only_single = ["lag", "gain", "friction", "parameters"].contains(&only.as_str());
    if !only_random && !only_single {
        run("named rigs", campaign::rig_named_cases())?;
    }
    if only != "told" && !only_single {
        run(
            &format!("random rigs, told nothing (seed {seed})"),
            campaign::rig_random_cases(n, seed, &RigRanges::RIG, false),
        )?;
    }
    if only == "random" {
        return Ok(());
    }
    if !only_single {
        run(
            &format!("random rigs, told their values (seed {seed})"),
            campaign::rig_random_cases(n, seed, &RigRanges::RIG, true),
        )?;
    }
    if only == "told" {
        return Ok(());
    }
    let factor: f64 = std::env::var("RIG_SWEEP_FACTOR").map_or(Ok(2.0), |s| s.parse())?;
    for (name, which) in [
        ("lag", Nonideality::Lag),
        ("gain", Nonideality::Gain),
        ("friction", Nonideality::Friction),
        ("parameters", Nonideality::Params),
    ] {
        if !only.is_empty() && only != name {
            continue;
        }
        run(
            &format!("{name} alone at {factor} x its range (seed {seed})"),
            campaign::rig_single_cases(which, factor, n, seed),
        )?;
    }
    Ok(())
}
