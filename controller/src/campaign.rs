//! Robustness campaigns: the named cases of issue 3 and random combinations of them, run in
//! parallel with the in-process closed loop. Used by the tests and the `sweep` example.

use plant::Params;
use rand::{Rng, SeedableRng};

use crate::Config;
use crate::closed_loop::{self, Kick, RunConfig, Summary};

/// A robust run must be upright (5 s within 0.05 rad) starting before this, s.
pub const DEADLINE_S: f64 = 15.0;
/// When the kick comes in the kick cases (late enough that a run upright by the deadline has
/// completed its 5 s hold), s.
pub const KICK_T: f64 = 20.0;

/// One case of a campaign.
#[derive(Debug, Clone)]
pub struct Case {
    pub name: String,
    /// Relative errors of the plant's m2, m3, l1, l2 against the controller's model.
    pub mismatch: [f64; 4],
    pub delay_ms: f64,
    pub noise_rad: f64,
    pub estimate_velocities: bool,
    pub kick: Option<Kick>,
    pub seed: u64,
}

impl Case {
    fn nominal(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            mismatch: [0.0; 4],
            delay_ms: 0.0,
            noise_rad: 0.0,
            estimate_velocities: false,
            kick: None,
            seed: 0,
        }
    }

    /// The plant's parameters.
    pub fn plant(&self) -> Params {
        let p = Params::TABLE_1;
        Params {
            m2: p.m2 * (1.0 + self.mismatch[0]),
            m3: p.m3 * (1.0 + self.mismatch[1]),
            l1: p.l1 * (1.0 + self.mismatch[2]),
            l2: p.l2 * (1.0 + self.mismatch[3]),
            ..p
        }
    }

    /// The closed-loop run of this case with `config`.
    pub fn run_config(&self, config: &Config) -> RunConfig {
        let mut rc = RunConfig::new(config.clone()).with_delay_ms(self.delay_ms);
        rc.plant = self.plant();
        rc.noise_rad = self.noise_rad;
        rc.estimate_velocities = self.estimate_velocities;
        rc.kick = self.kick;
        rc.seed = self.seed;
        rc.duration_s = if self.kick.is_some() {
            KICK_T + 10.0
        } else {
            20.0
        };
        rc
    }
}

/// Robust success: upright before the deadline, upright at the end, rail never touched.
pub fn robust_success(s: &Summary) -> bool {
    s.success && s.upright_time_s.is_some_and(|t| t <= DEADLINE_S)
}

const PARAM_NAMES: [&str; 4] = ["m2", "m3", "l1", "l2"];

/// The named cases of issue 3: nominal; +-20 % on each of m2, m3, l1, l2 and on each pair;
/// 1 and 2 ms of delay; 1 mrad noise with estimated velocities; 2 rad/s kicks on either rod.
pub fn named_cases() -> Vec<Case> {
    let mut cases = vec![Case::nominal("nominal")];
    for (i, name) in PARAM_NAMES.iter().enumerate() {
        for sign in [1.0, -1.0] {
            let mut c = Case::nominal(&format!("{name}{:+.0}%", sign * 20.0));
            c.mismatch[i] = 0.2 * sign;
            cases.push(c);
        }
    }
    for (i, name_i) in PARAM_NAMES.iter().enumerate() {
        for (j, name_j) in PARAM_NAMES.iter().enumerate().skip(i + 1) {
            for (si, sj) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                let mut c = Case::nominal(&format!(
                    "{name_i}{:+.0}% {name_j}{:+.0}%",
                    si * 20.0,
                    sj * 20.0
                ));
                c.mismatch[i] = 0.2 * si;
                c.mismatch[j] = 0.2 * sj;
                cases.push(c);
            }
        }
    }
    for ms in [1.0, 2.0] {
        let mut c = Case::nominal(&format!("delay {ms} ms"));
        c.delay_ms = ms;
        cases.push(c);
    }
    let mut c = Case::nominal("noise 1 mrad, estimated");
    c.noise_rad = 1e-3;
    c.estimate_velocities = true;
    c.seed = 1;
    cases.push(c);
    for rod in [1, 2] {
        for rate in [2.0, -2.0] {
            let mut c = Case::nominal(&format!("kick rod {rod} {rate:+} rad/s"));
            c.kick = Some(Kick {
                t: KICK_T,
                rod,
                rate,
            });
            cases.push(c);
        }
    }
    cases
}

/// `n` random combinations: each of m2, m3, l1, l2 uniform within +-20 %, delay 0, 1 or 2 ms,
/// half the cases with 1 mrad noise and estimated velocities, half with a 2 rad/s kick on a
/// random rod in a random direction.
pub fn random_cases(n: usize, seed: u64) -> Vec<Case> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let mismatch = [0; 4].map(|_| rng.random_range(-0.2..=0.2));
            let delay_ms = f64::from(rng.random_range(0..=2u8));
            let noisy = rng.random_bool(0.5);
            let kick = rng.random_bool(0.5).then(|| Kick {
                t: KICK_T,
                rod: rng.random_range(1..=2),
                rate: if rng.random_bool(0.5) { 2.0 } else { -2.0 },
            });
            let name = format!(
                "#{i} m2 {:+.2} m3 {:+.2} l1 {:+.2} l2 {:+.2} delay {delay_ms} noise {noisy} kick {}",
                mismatch[0],
                mismatch[1],
                mismatch[2],
                mismatch[3],
                kick.map_or("-".into(), |k| format!("{}:{:+}", k.rod, k.rate))
            );
            Case {
                name,
                mismatch,
                delay_ms,
                noise_rad: if noisy { 1e-3 } else { 0.0 },
                estimate_velocities: noisy,
                kick,
                seed: seed.wrapping_mul(1000).wrapping_add(i as u64),
            }
        })
        .collect()
}

/// Outcome of one case.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub success: bool,
    pub upright_time_s: Option<f64>,
    pub max_abs_x_m: f64,
    pub rail_touched: bool,
    pub transitions_total: usize,
    pub final_state: [f64; 6],
}

/// Runs all cases (in parallel over the available cores), in order.
pub fn run_cases(config: &Config, cases: &[Case]) -> anyhow::Result<Vec<Outcome>> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let chunk = cases.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = cases
            .chunks(chunk)
            .map(|part| {
                scope.spawn(move || {
                    part.iter()
                        .map(|c| {
                            let s = closed_loop::run(&c.run_config(config))?.summary;
                            Ok(Outcome {
                                success: robust_success(&s),
                                upright_time_s: s.upright_time_s,
                                max_abs_x_m: s.max_abs_x_m,
                                rail_touched: s.rail_touched,
                                transitions_total: s.transitions_total,
                                final_state: s.final_state,
                            })
                        })
                        .collect::<anyhow::Result<Vec<_>>>()
                })
            })
            .collect();
        let mut out = Vec::with_capacity(cases.len());
        for h in handles {
            out.extend(
                h.join()
                    .map_err(|_| anyhow::anyhow!("a campaign thread panicked"))??,
            );
        }
        Ok(out)
    })
}
