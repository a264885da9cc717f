//! Robustness campaigns: the named mismatch, delay, noise and kick cases and random combinations of them, run in
//! parallel with the in-process closed loop. Used by the tests and the `sweep` example.

use plant::Params;
use plant::faults::Encoders;
use rand::rngs::StdRng;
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
    /// A whole rig instead of `mismatch`: the plant's true parameters (friction and actuator
    /// included).
    pub rig: Option<Params>,
    /// The rig's encoders.
    pub encoders: Encoders,
    /// The controller is told the rig's true parameters (its model is the rig's).
    pub told: bool,
    /// Upright (5 s within the band) must start before this, s.
    pub deadline_s: f64,
    /// The rods must stay in the band from the upright time to the end of the run.
    pub hold_to_end: bool,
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
            rig: None,
            encoders: Encoders::default(),
            told: false,
            deadline_s: DEADLINE_S,
            hold_to_end: false,
        }
    }

    /// The plant's parameters.
    pub fn plant(&self) -> Params {
        if let Some(rig) = self.rig {
            return rig;
        }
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
        if self.told {
            rc.controller.model = rc.plant;
            rc.controller.model_given = true;
        }
        rc.noise_rad = self.noise_rad;
        rc.estimate_velocities = self.estimate_velocities;
        rc.encoders = self.encoders;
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
    s.verdict().by(DEADLINE_S, false)
}

impl Case {
    /// Whether the run of this case succeeded by its own deadline and hold.
    pub fn judge(&self, s: &Summary) -> bool {
        s.verdict().by(self.deadline_s, self.hold_to_end)
    }
}

const PARAM_NAMES: [&str; 4] = ["m2", "m3", "l1", "l2"];

/// The named cases: nominal; +-20 % on each of m2, m3, l1, l2 and on each pair;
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
                mismatch,
                delay_ms,
                noise_rad: if noisy { 1e-3 } else { 0.0 },
                estimate_velocities: noisy,
                kick,
                seed: seed.wrapping_mul(1000).wrapping_add(i as u64),
                ..Case::nominal(&name)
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
    /// Time spent balancing (stage 3), s.
    pub balance_s: f64,
    /// How often the rail guard took over, and how often a caught rod 2 was lost.
    pub rail_guards: usize,
    pub lost_catches: usize,
    /// The first rail guard: how long after entering the stage it interrupted, s, that stage,
    /// and the stage before it.
    pub first_guard: Option<(f64, &'static str, &'static str)>,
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
                                success: c.judge(&s),
                                upright_time_s: s.upright_time_s,
                                max_abs_x_m: s.max_abs_x_m,
                                rail_touched: s.rail_touched,
                                transitions_total: s.transitions_total,
                                final_state: s.final_state,
                                balance_s: s.stage_times_s.get("balance").copied().unwrap_or(0.0),
                                rail_guards: s
                                    .transitions
                                    .iter()
                                    .filter(|t| t.to == "rail_guard")
                                    .count(),
                                lost_catches: s
                                    .transitions
                                    .iter()
                                    .filter(|t| t.from == "balance")
                                    .count(),
                                first_guard: s
                                    .transitions
                                    .windows(2)
                                    .find(|w| w[1].to == "rail_guard")
                                    .map(|w| (w[1].t - w[0].t, w[1].from, w[0].from)),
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

/// A rig must be upright (5 s within the band) starting before this, s, and stay upright to
/// the end of its run.
pub const RIG_DEADLINE_S: f64 = 12.0;
/// Length of a rig run, s.
pub const RIG_DURATION_S: f64 = 20.0;

/// The ranges a real rig of Table 1's size spans.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigRanges {
    /// Largest relative error of each of m1, l1, m2, l2, m3.
    pub params: f64,
    /// Largest actuator lag, s.
    pub actuator_tau: f64,
    /// Actuator gain range.
    pub actuator_gain: (f64, f64),
    /// Largest viscous friction per joint, N m s/rad.
    pub viscous: f64,
    /// Largest Coulomb friction per joint, N m.
    pub coulomb: f64,
}

impl RigRanges {
    /// Parameters +-25 %, lag 0-20 ms, gain 0.8-1.2, viscous friction up to 1e-3 N m s/rad and
    /// Coulomb friction up to 1.5e-3 N m in each joint.
    pub const RIG: Self = Self {
        params: 0.25,
        actuator_tau: 0.02,
        actuator_gain: (0.8, 1.2),
        viscous: 1e-3,
        coulomb: 1.5e-3,
    };
}

/// A rig's encoders: 4096 counts per turn on both angles, 0.1 mm on the cart, positions only.
pub const RIG_ENCODERS: Encoders = Encoders {
    angle_step_rad: std::f64::consts::TAU / 4096.0,
    cart_step_m: 1e-4,
    positions_only: true,
};

/// A rig case: `plant` with the rig's encoders, judged by [`RIG_DEADLINE_S`] and held to the end.
pub fn rig_case(name: &str, plant: Params, told: bool) -> Case {
    Case {
        rig: Some(plant),
        encoders: RIG_ENCODERS,
        estimate_velocities: true,
        told,
        deadline_s: RIG_DEADLINE_S,
        hold_to_end: true,
        ..Case::nominal(name)
    }
}

/// One random rig within `ranges`, drawn from `rng`.
pub fn random_rig(rng: &mut StdRng, ranges: &RigRanges) -> Params {
    let p = Params::TABLE_1;
    let mut scale = || 1.0 + rng.random_range(-ranges.params..=ranges.params);
    let (m1, l1, m2, l2, m3) = (scale(), scale(), scale(), scale(), scale());
    let (g_lo, g_hi) = ranges.actuator_gain;
    Params {
        m1: p.m1 * m1,
        l1: p.l1 * l1,
        m2: p.m2 * m2,
        l2: p.l2 * l2,
        m3: p.m3 * m3,
        joint1_viscous: rng.random_range(0.0..=ranges.viscous),
        joint2_viscous: rng.random_range(0.0..=ranges.viscous),
        joint1_coulomb: rng.random_range(0.0..=ranges.coulomb),
        joint2_coulomb: rng.random_range(0.0..=ranges.coulomb),
        actuator_tau: rng.random_range(0.0..=ranges.actuator_tau),
        actuator_gain: rng.random_range(g_lo..=g_hi),
        ..p
    }
}

/// `n` random rigs over `ranges` (seeded), the controller told their values or not.
pub fn rig_random_cases(n: usize, seed: u64, ranges: &RigRanges, told: bool) -> Vec<Case> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let rig = random_rig(&mut rng, ranges);
            let name = format!(
                "rig #{i} m1 {:.3} l1 {:.4} m2 {:.3} l2 {:.3} m3 {:.3} tau {:.1} ms gain {:.2} b {:.1e}/{:.1e} c {:.1e}/{:.1e}",
                rig.m1,
                rig.l1,
                rig.m2,
                rig.l2,
                rig.m3,
                rig.actuator_tau * 1e3,
                rig.actuator_gain,
                rig.joint1_viscous,
                rig.joint2_viscous,
                rig.joint1_coulomb,
                rig.joint2_coulomb,
            );
            Case {
                seed: seed.wrapping_mul(1000).wrapping_add(i as u64),
                ..rig_case(&name, rig, told)
            }
        })
        .collect()
}

/// The named rig corners: the rig's sensing alone (encoders, positions only); each parameter
/// at +-25 %; each non-ideality alone at its range end; the worst pairs; and each non-ideality
/// alone at twice its range (lag 40 ms, gain 0.6 and 1.4, friction doubled).
pub fn rig_named_cases() -> Vec<Case> {
    let p = Params::TABLE_1;
    let r = RigRanges::RIG;
    let lag = |tau: f64| Params {
        actuator_tau: tau,
        ..p
    };
    let gain = |k: f64| Params {
        actuator_gain: k,
        ..p
    };
    let friction = |f: f64| Params {
        joint1_viscous: f * r.viscous,
        joint2_viscous: f * r.viscous,
        joint1_coulomb: f * r.coulomb,
        joint2_coulomb: f * r.coulomb,
        ..p
    };
    let mut rigs: Vec<(String, Params)> = vec![("rig sensing".into(), p)];
    for (name, pick) in [("m1", 0usize), ("l1", 1), ("m2", 2), ("l2", 3), ("m3", 4)] {
        for sign in [1.0, -1.0] {
            let mut q = p;
            let f = 1.0 + sign * r.params;
            match pick {
                0 => q.m1 *= f,
                1 => q.l1 *= f,
                2 => q.m2 *= f,
                3 => q.l2 *= f,
                _ => q.m3 *= f,
            }
            rigs.push((format!("{name}{:+.0}%", sign * r.params * 100.0), q));
        }
    }
    let combine = |a: Params, b: Params| Params {
        actuator_tau: a.actuator_tau.max(b.actuator_tau),
        actuator_gain: a.actuator_gain * b.actuator_gain,
        joint1_viscous: a.joint1_viscous + b.joint1_viscous,
        joint2_viscous: a.joint2_viscous + b.joint2_viscous,
        joint1_coulomb: a.joint1_coulomb + b.joint1_coulomb,
        joint2_coulomb: a.joint2_coulomb + b.joint2_coulomb,
        ..p
    };
    rigs.extend([
        ("lag 20 ms".into(), lag(0.02)),
        ("gain 0.8".into(), gain(0.8)),
        ("gain 1.2".into(), gain(1.2)),
        ("friction max".into(), friction(1.0)),
        ("lag 20 ms gain 0.8".into(), combine(lag(0.02), gain(0.8))),
        ("lag 20 ms gain 1.2".into(), combine(lag(0.02), gain(1.2))),
        (
            "lag 20 ms friction max".into(),
            combine(lag(0.02), friction(1.0)),
        ),
        (
            "gain 0.8 friction max".into(),
            combine(gain(0.8), friction(1.0)),
        ),
        ("x2: lag 40 ms".into(), lag(0.04)),
        ("x2: gain 0.6".into(), gain(0.6)),
        ("x2: gain 1.4".into(), gain(1.4)),
        ("x2: friction doubled".into(), friction(2.0)),
    ]);
    rigs.into_iter()
        .map(|(name, rig)| rig_case(&name, rig, false))
        .collect()
}

/// One non-ideality of a rig, alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Nonideality {
    /// The actuator's lag.
    Lag,
    /// The actuator's gain error.
    Gain,
    /// Joint friction, viscous and Coulomb in both joints.
    Friction,
    /// The parameters off Table 1.
    Params,
}

/// `n` random rigs with one non-ideality alone over `factor` times its range in
/// [`RigRanges::RIG`] (the rest ideal, the rig's encoders kept).
pub fn rig_single_cases(which: Nonideality, factor: f64, n: usize, seed: u64) -> Vec<Case> {
    let r = RigRanges::RIG;
    let (g_lo, g_hi) = r.actuator_gain;
    // The widened range of the chosen non-ideality; none of the others.
    let scaled = |of: Nonideality, range: f64| if which == of { factor * range } else { 0.0 };
    let ranges = RigRanges {
        params: scaled(Nonideality::Params, r.params),
        actuator_tau: scaled(Nonideality::Lag, r.actuator_tau),
        actuator_gain: (
            1.0 - scaled(Nonideality::Gain, 1.0 - g_lo),
            1.0 + scaled(Nonideality::Gain, g_hi - 1.0),
        ),
        viscous: scaled(Nonideality::Friction, r.viscous),
        coulomb: scaled(Nonideality::Friction, r.coulomb),
    };
    rig_random_cases(n, seed, &ranges, false)
}
