//! Random local search over the default preset's gains on a robustness campaign:
//! `tune ITERATIONS SEED RANDOM_CASES [START.toml]`; writes the best preset to /tmp/tuned.toml.
//! `TUNE_RIGS=N` adds N random rigs of the same seed (`campaign::rig_random_cases`) and lets the
//! search move the believed drive lag and its compensation too.
use controller::Config;
use controller::campaign::{self, Case};
use rand::{Rng, SeedableRng};

fn score(config: &Config, cases: &[Case]) -> f64 {
    let Ok(out) = campaign::run_cases(config, cases) else {
        return -1.0;
    };
    let ok = out.iter().filter(|o| o.success).count() as f64;
    let t: f64 = out
        .iter()
        .filter(|o| o.success)
        .filter_map(|o| o.upright_time_s)
        .sum::<f64>();
    ok - 0.002 * t
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let iters: usize = args[1].parse()?;
    let seed: u64 = args[2].parse()?;
    let n: usize = args[3].parse()?;
    let mut best = Config::load(args.get(4).map_or("default", String::as_str))?;
    let mut cases = campaign::named_cases();
    cases.extend(campaign::random_cases(n, seed));
    let rigs: usize = std::env::var("TUNE_RIGS").map_or(Ok(0), |s| s.parse())?;
    cases.extend(campaign::rig_random_cases(
        rigs,
        seed,
        &campaign::RigRanges::RIG,
        false,
    ));
    let choices = if rigs > 0 { 31 } else { 26 };
    let mut best_score = score(&best, &cases);
    println!("start score {best_score:.3} of {}", cases.len());
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x5eed);
    for it in 0..iters {
        let mut c = best.clone();
        let k = rng.random_range(1..=3);
        for _ in 0..k {
            let f = (rng.random_range(-0.35f64..0.35)).exp();
            match rng.random_range(0..choices) {
                0 => c.stage1.lambda = (c.stage1.lambda * f).min(8.0),
                1 => {
                    c.stage1.energy_target =
                        (c.stage1.energy_target + rng.random_range(-0.05..0.05)).clamp(-0.2, 0.4)
                }
                2 => c.stage1.kx *= f,
                3 => c.stage1.kv *= f,
                4 => c.stage2.kp *= f,
                5 => c.stage2.kd *= f,
                6 => c.stage2.beta2 *= f,
                7 => {
                    c.stage2.energy_target =
                        (c.stage2.energy_target + rng.random_range(-0.02..0.02)).clamp(-0.05, 0.2)
                }
                8 => c.stage2.energy_band *= f,
                9 => c.stage2.rate_band *= f,
                10 => c.stage2.rate_band_top *= f,
                11 => c.stage2.near_top = (c.stage2.near_top * f).min(1.5),
                12 => c.stage2.kxi *= f,
                13 => c.stage2.kxi_dot *= f,
                14 => c.stage2.tilt_max = (c.stage2.tilt_max * f).min(0.5),
                15 => c.stage2.tilt_tau *= f,
                16 => {
                    c.stage2.fade_start *= f;
                    c.stage2.fade_end = c.stage2.fade_end.max(c.stage2.fade_start + 0.02);
                }
                17 => c.stage2.fade_end = (c.stage2.fade_end * f).max(c.stage2.fade_start + 0.02),
                18 => c.supervisor.catch2_rate *= f,
                19 => c.supervisor.catch2_predicted = (c.supervisor.catch2_predicted * f).min(0.3),
                20 => c.supervisor.catch1_rate *= f,
                22 => c.stage1.stop_decel *= f,
                23 => {
                    c.stage1.fade_start = (c.stage1.fade_start * f).min(0.45);
                    c.stage1.fade_end = c.stage1.fade_end.max(c.stage1.fade_start + 0.02);
                }
                24 => {
                    c.stage1.fade_end =
                        (c.stage1.fade_end * f).clamp(c.stage1.fade_start + 0.02, 0.48)
                }
                26 => c.model.actuator_tau = (c.model.actuator_tau * f).clamp(0.002, 0.04),
                27 => c.actuator.lead_tau = (c.actuator.lead_tau * f).clamp(0.001, 0.02),
                28 => {
                    c.stage2.top_apex_margin =
                        (c.stage2.top_apex_margin + rng.random_range(-0.03..0.03)).clamp(0.0, 0.3)
                }
                29 => {
                    c.supervisor.catch1_stop = if c.supervisor.catch1_stop > 0.0 {
                        (c.supervisor.catch1_stop * f).min(0.48)
                    } else {
                        0.45
                    }
                }
                30 => c.stage3.r *= f,
                _ => c.supervisor.lost2 = (c.supervisor.lost2 * f).clamp(0.15, 1.0),
            }
        }
        if c.validate("tune").is_err() {
            continue;
        }
        let s = score(&c, &cases);
        if s > best_score {
            best_score = s;
            best = c;
            println!("it {it}: score {s:.3}");
            std::fs::write("/tmp/tuned.toml", toml::to_string(&best)?)?;
        }
    }
    println!("best score {best_score:.3}");
    Ok(())
}
