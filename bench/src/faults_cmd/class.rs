//! The fault classes of `bench faults` and the case each builds for a seed.

use std::fmt;
use std::str::FromStr;

use anyhow::Context;
use controller::campaign::{self, Case, KICK_T, RigRanges};
use controller::closed_loop::Kick;
use serde::{Deserialize, Serialize};

use super::{CaseId, DURATION_S, FaultCase, KILL_RECOVERY_S, KillPlan, KillTarget};

/// A fault class: what is wrong in every case of its row of the matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultClass {
    Nominal,
    Mismatch,
    Delay,
    Noise,
    Kick,
    Combined,
    Rig,
    StateDrops,
    CommandDrops,
    StateDelay,
    CommandBurst,
    Stuck,
    ControllerKill,
    ControllerKillSwing,
    PlantKill,
}

impl FaultClass {
    /// Every class, in table order.
    pub const ALL: [FaultClass; 15] = [
        FaultClass::Nominal,
        FaultClass::Mismatch,
        FaultClass::Delay,
        FaultClass::Noise,
        FaultClass::Kick,
        FaultClass::Combined,
        FaultClass::Rig,
        FaultClass::StateDrops,
        FaultClass::CommandDrops,
        FaultClass::StateDelay,
        FaultClass::CommandBurst,
        FaultClass::Stuck,
        FaultClass::ControllerKill,
        FaultClass::ControllerKillSwing,
        FaultClass::PlantKill,
    ];

    /// The name on the command line and in the report.
    pub const fn name(self) -> &'static str {
        match self {
            FaultClass::Nominal => "nominal",
            FaultClass::Mismatch => "mismatch",
            FaultClass::Delay => "delay",
            FaultClass::Noise => "noise",
            FaultClass::Kick => "kick",
            FaultClass::Combined => "combined",
            FaultClass::Rig => "rig",
            FaultClass::StateDrops => "state-drops",
            FaultClass::CommandDrops => "command-drops",
            FaultClass::StateDelay => "state-delay",
            FaultClass::CommandBurst => "command-burst",
            FaultClass::Stuck => "stuck",
            FaultClass::ControllerKill => "controller-kill",
            FaultClass::ControllerKillSwing => "controller-kill-swing",
            FaultClass::PlantKill => "plant-kill",
        }
    }
}

impl fmt::Display for FaultClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for FaultClass {
    type Err = String;

    /// A class by its name (surrounding blanks ignored); the error lists every known class.
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        FaultClass::ALL
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| {
                let known: Vec<&str> = FaultClass::ALL.iter().map(|c| c.name()).collect();
                format!("unknown class {s:?}; known: {}", known.join(", "))
            })
    }
}

/// splitmix64: a few reproducible draws per case without another dependency.
fn mix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform draw in `[lo, hi)`.
fn uniform(state: &mut u64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * ((mix(state) >> 11) as f64 / (1u64 << 53) as f64)
}

/// A uniform plant time in `[lo, hi)` s, to the millisecond.
fn uniform_ms(state: &mut u64, lo: f64, hi: f64) -> f64 {
    (uniform(state, lo, hi) * 1000.0).round() / 1000.0
}

pub(super) fn flags(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| (*s).to_owned()).collect()
}

/// Builds case `seed` of `class`.
pub fn make_case(class: FaultClass, seed: u64) -> anyhow::Result<FaultCase> {
    let mut rng = seed ^ 0xD1B5_4A32_D192_ED03;
    let mut case = FaultCase {
        id: CaseId {
            class,
            seed,
            fault: String::new(),
        },
        plant_flags: Vec::new(),
        plant_params: None,
        estimate_velocities: false,
        fault_at_s: None,
        kill: None,
        duration_s: DURATION_S,
        reference: None,
        judged_by_case: false,
    };
    let mut reference = campaign::named_cases()
        .into_iter()
        .next()
        .context("the campaign has no nominal case")?;
    reference.seed = seed;
    let rng = &mut rng;
    let c = &mut case;
    match class {
        FaultClass::Nominal => {
            c.id.fault = "none".into();
            c.reference = Some(reference);
        }
        FaultClass::Mismatch => mismatch(c, reference, rng),
        FaultClass::Delay => delay(c, reference, rng),
        FaultClass::Noise => noise(c, reference),
        FaultClass::Kick => kick(c, reference, rng),
        FaultClass::Combined => combined(c)?,
        FaultClass::Rig => rig(c)?,
        FaultClass::StateDrops => drops(c, "states", "--state-drop-rate"),
        FaultClass::CommandDrops => drops(c, "commands", "--command-drop-rate"),
        FaultClass::StateDelay => {
            let n = 1 + mix(rng) % 2;
            c.id.fault = format!("state delay {n} periods");
            c.plant_flags = flags(&["--state-delay", &n.to_string()]);
        }
        FaultClass::CommandBurst => command_burst(c, rng),
        FaultClass::Stuck => stuck(c, rng),
        FaultClass::ControllerKill => {
            kill(c, rng, KillTarget::Controller, (12.0, 14.0), (0.5, 3.0))
        }
        FaultClass::ControllerKillSwing => {
            kill(c, rng, KillTarget::Controller, (1.0, 7.0), (0.2, 1.5));
        }
        FaultClass::PlantKill => kill(c, rng, KillTarget::Plant, (3.0, 14.0), (0.2, 2.0)),
    }
    Ok(case)
}

/// The campaign's random mismatch: each of m2, m3, l1, l2 within +-20 %.
fn mismatch(case: &mut FaultCase, mut reference: Case, rng: &mut u64) {
    let m = [0; 4].map(|_| uniform(rng, -0.2, 0.2));
    reference.mismatch = m;
    case.id.fault = format!(
        "m2 {:+.0}% m3 {:+.0}% l1 {:+.0}% l2 {:+.0}%",
        m[0] * 100.0,
        m[1] * 100.0,
        m[2] * 100.0,
        m[3] * 100.0
    );
    case.plant_params = Some(reference.plant());
    case.reference = Some(reference);
}

fn delay(case: &mut FaultCase, mut reference: Case, rng: &mut u64) {
    let ms = 1 + mix(rng) % 2;
    reference.delay_ms = ms as f64;
    case.id.fault = format!("command delay {ms} ms");
    case.plant_flags = flags(&["--command-delay", &ms.to_string()]);
    case.reference = Some(reference);
}

fn noise(case: &mut FaultCase, mut reference: Case) {
    reference.noise_rad = 1e-3;
    reference.estimate_velocities = true;
    case.id.fault = "1 mrad on both angles, estimated velocities".into();
    case.plant_flags = flags(&[
        "--noise-rad",
        "0.001",
        "--fault-seed",
        &case.id.seed.to_string(),
    ]);
    case.estimate_velocities = true;
    case.reference = Some(reference);
}

fn kick(case: &mut FaultCase, mut reference: Case, rng: &mut u64) {
    let rod = 1 + (mix(rng) % 2) as usize;
    let rate = if mix(rng).is_multiple_of(2) {
        2.0
    } else {
        -2.0
    };
    reference.kick = Some(Kick {
        t: KICK_T,
        rod,
        rate,
    });
    case.id.fault = format!("kick rod {rod} {rate:+} rad/s at {KICK_T} s");
    case.plant_flags = flags(&["--kick", &format!("{KICK_T},{rod},{rate}")]);
    case.fault_at_s = Some(KICK_T);
    case.reference = Some(reference);
}

/// The controller campaign's random combinations (mismatch, delay, noise with estimated
/// velocities, kick), one per seed.
fn combined(case: &mut FaultCase) -> anyhow::Result<()> {
    let reference = campaign::random_cases(1, case.id.seed)
        .pop()
        .context("the campaign made no random case")?;
    case.id.fault = reference.name.trim_start_matches("#0 ").to_owned();
    if reference.mismatch != [0.0; 4] {
        case.plant_params = Some(reference.plant());
    }
    let periods = (reference.delay_ms).round() as u64;
    if periods > 0 {
        case.plant_flags
            .extend(flags(&["--command-delay", &periods.to_string()]));
    }
    if reference.noise_rad > 0.0 {
        case.plant_flags.extend(flags(&[
            "--noise-rad",
            &reference.noise_rad.to_string(),
            "--fault-seed",
            &reference.seed.to_string(),
        ]));
    }
    case.estimate_velocities = reference.estimate_velocities;
    if let Some(k) = reference.kick {
        case.plant_flags
            .extend(flags(&["--kick", &format!("{},{},{}", k.t, k.rod, k.rate)]));
        case.fault_at_s = Some(k.t);
    }
    case.reference = Some(reference);
    Ok(())
}

/// The controller campaign's random rig (parameters, joint friction, actuator lag and gain)
/// read through the rig's encoders, one per seed, judged as the campaign judges a rig: upright
/// early enough and held to the end of a shorter run.
fn rig(case: &mut FaultCase) -> anyhow::Result<()> {
    let reference = campaign::rig_random_cases(1, case.id.seed, &RigRanges::RIG, false)
        .pop()
        .context("the campaign made no rig case")?;
    case.id.fault = reference.name.trim_start_matches("rig #0 ").to_owned();
    case.plant_params = Some(reference.plant());
    let e = reference.encoders;
    case.plant_flags = flags(&[
        "--quantize",
        &format!("{},{}", e.angle_step_rad, e.cart_step_m),
    ]);
    if e.positions_only {
        case.plant_flags.push("--positions-only".into());
    }
    case.estimate_velocities = reference.estimate_velocities;
    case.duration_s = campaign::RIG_DURATION_S;
    case.judged_by_case = true;
    case.reference = Some(reference);
    Ok(())
}

/// 2 % of the `what` samples dropped, by the plant flag `flag`.
fn drops(case: &mut FaultCase, what: &str, flag: &str) {
    case.id.fault = format!("2 % of {what} dropped");
    case.plant_flags = flags(&[flag, "0.02", "--fault-seed", &case.id.seed.to_string()]);
}

/// Longer than the watchdog (20 periods): the plant brakes, then resumes.
fn command_burst(case: &mut FaultCase, rng: &mut u64) {
    let at = uniform_ms(rng, 20.0, 22.0);
    let n = 30 + mix(rng) % 71;
    case.id.fault = format!("commands lost for {n} periods at {at} s");
    case.plant_flags = flags(&["--command-drop-burst", &format!("{at},{n}")]);
    case.fault_at_s = Some(at);
}

fn stuck(case: &mut FaultCase, rng: &mut u64) {
    let at = uniform_ms(rng, 20.0, 22.0);
    let ms = 20 + mix(rng) % 81;
    let channel = if mix(rng).is_multiple_of(2) {
        "theta1"
    } else {
        "theta2"
    };
    let until = at + ms as f64 * 1e-3;
    case.id.fault = format!("{channel} stuck for {ms} ms at {at} s");
    case.plant_flags = flags(&["--stuck", &format!("{channel},{at},{until}")]);
    case.fault_at_s = Some(at);
}

/// A SIGKILL of `target` at a plant time drawn in `window` s, the restart after a wall time
/// drawn in `restart` s. Stage 3 is held from about 8 s on; the swing-up runs before that.
fn kill(
    case: &mut FaultCase,
    rng: &mut u64,
    target: KillTarget,
    window: (f64, f64),
    restart: (f64, f64),
) {
    let at = uniform_ms(rng, window.0, window.1);
    let after = (uniform(rng, restart.0, restart.1) * 100.0).round() / 100.0;
    let who = match target {
        KillTarget::Controller => "controller",
        KillTarget::Plant => "plant",
    };
    case.id.fault = format!("SIGKILL {who} at {at} s, restart after {after} s");
    case.kill = Some(KillPlan {
        target,
        at_s: at,
        restart_after_s: after,
    });
    case.fault_at_s = Some(at);
    // Room to recover: a restart can meet the rods falling fast and spinning, which takes
    // longer to catch than the swing-up from rest.
    case.duration_s = match target {
        KillTarget::Controller => (at + after + KILL_RECOVERY_S).ceil(),
        // Killed long before its end.
        KillTarget::Plant => 30.0,
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_class_builds_reproducible_cases() {
        for class in FaultClass::ALL {
            let a = make_case(class, 3).unwrap();
            let b = make_case(class, 3).unwrap();
            assert_eq!(a.plant_flags, b.plant_flags, "{class}");
            assert_eq!(a.id.fault, b.id.fault, "{class}");
        }
        assert_ne!(
            make_case(FaultClass::Kick, 1).unwrap().id.fault,
            make_case(FaultClass::Kick, 2).unwrap().id.fault
        );
    }

    #[test]
    fn a_class_reads_back_from_its_name_and_an_unknown_one_lists_the_known() {
        for class in FaultClass::ALL {
            assert_eq!(class.name().parse::<FaultClass>(), Ok(class));
            assert_eq!(
                serde_json::to_value(class).unwrap(),
                serde_json::Value::from(class.name())
            );
        }
        assert_eq!(" kick ".parse::<FaultClass>(), Ok(FaultClass::Kick));
        let err = "bogus".parse::<FaultClass>().unwrap_err();
        assert!(
            err.contains("\"bogus\"") && err.contains("controller-kill-swing, plant-kill"),
            "{err}"
        );
    }

    #[test]
    fn a_rig_case_is_the_campaigns_random_rig_with_its_encoders_on_the_plant_flags() {
        let case = make_case(FaultClass::Rig, 7).unwrap();
        let reference = campaign::rig_random_cases(1, 7, &RigRanges::RIG, false)
            .pop()
            .unwrap();
        assert_eq!(case.plant_params, Some(reference.plant()));
        let e = campaign::RIG_ENCODERS;
        assert_eq!(
            case.plant_flags,
            flags(&[
                "--quantize",
                &format!("{},{}", e.angle_step_rad, e.cart_step_m),
                "--positions-only"
            ])
        );
        // The flag reads back the campaign's count exactly.
        let angle: f64 = case.plant_flags[1]
            .split(',')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(angle.to_bits(), e.angle_step_rad.to_bits());
        assert!(case.estimate_velocities && case.judged_by_case);
        assert_eq!(case.duration_s, campaign::RIG_DURATION_S);
        let r = case.reference.as_ref().unwrap();
        assert_eq!(
            (r.deadline_s, r.hold_to_end),
            (campaign::RIG_DEADLINE_S, true)
        );
        assert_ne!(
            make_case(FaultClass::Rig, 8).unwrap().id.fault,
            case.id.fault
        );
    }
}
