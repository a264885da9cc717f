//! `bench faults`: a fault-injection campaign over a matrix of fault classes x seeds, with the
//! plant and controller as processes.
//!
//! Lockstep by default, so a case is fast and its outcome reproducible. The classes of the
//! controller's robustness campaign (`mismatch`, `delay`, `noise`, `kick`, `combined`, and
//! `rig`: a random rig with friction, an actuator lag and gain and the rig's encoders; see
//! [`controller::campaign`]) are also run in-process with the same case and seed, and the
//! outcome of both is reported side by side (in lockstep they must agree). The other classes
//! exist only on the bus (dropped and delayed samples, a command outage past the watchdog) or
//! only between processes: the harness SIGKILLs the controller or the plant at a plant time it
//! reads off the bus, and starts a new one after a delay.
//!
//! ```text
//! bench faults                       # every class, 4 seeds each
//! bench faults --cases 20 --classes noise,kick --json out/faults.json
//! ```

use plant::runtime::flags::within;
use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use bus_types::LoopName;
use controller::campaign::{self, Case, KICK_T, RigRanges};
use controller::closed_loop::{self, Kick};
use controller::judge;
use plant::runtime::timing::{self, PlantSummary, Role};
use plant::{Limits, Params};
use serde::Serialize;

use crate::harness::{
    Binaries, Build, ControllerOptions, Launcher, LoopFlags, Namespace, Options, PlantOptions,
    Reaped, StateWatch,
};
use crate::swingup::{judge, read_trajectory};

/// The fault classes, in table order.
pub const CLASSES: [&str; 15] = [
    "nominal",
    "mismatch",
    "delay",
    "noise",
    "kick",
    "combined",
    "rig",
    "state-drops",
    "command-drops",
    "state-delay",
    "command-burst",
    "stuck",
    "controller-kill",
    "controller-kill-swing",
    "plant-kill",
];

/// Which process a kill case ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum KillTarget {
    Controller,
    Plant,
}

/// A SIGKILL the harness sends at a plant time, and the restart after it.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct KillPlan {
    pub target: KillTarget,
    /// Plant time of the kill, s (the harness kills once it sees this state on the bus).
    pub at_s: f64,
    /// Wall time from the kill to the start of the new process, s.
    pub restart_after_s: f64,
}

/// Run length of the plant that replaces a killed one, s.
pub const RESTARTED_PLANT_S: f64 = 15.0;

/// Real time: ticks a SIGKILL may take to land after the newest state the harness saw.
pub const REALTIME_KILL_SLACK: u64 = 5;

/// Plant time a restarted controller gets to swing the rods up again, s.
pub const KILL_RECOVERY_S: f64 = 30.0;

/// Run length of every case, s of plant time (the kick comes at [`KICK_T`]).
pub const DURATION_S: f64 = KICK_T + 10.0;

/// Arguments of `bench faults`.
#[derive(Debug, Clone, clap::Args)]
pub struct FaultsArgs {
    /// Seeds per fault class (the Monte Carlo size) [1, 100000].
    #[arg(long, default_value_t = 4, value_parser = within(1u64, 100_000))]
    pub cases: u64,
    /// Comma-separated classes to run (default: all of them).
    #[arg(long, value_delimiter = ',')]
    pub classes: Vec<String>,
    /// First seed; case i of a class uses seed `seed + i`.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Plant clock: lockstep (fast, reproducible) or realtime (1 kHz).
    #[arg(long, default_value = "lockstep", value_parser = ["lockstep", "realtime"])]
    pub clock: String,
    /// Controller preset.
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// Write every case and the per-class rates as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Where the processes write their outputs (default: a fresh `out/faults-<stamp>`).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Skip the in-process reference runs of the campaign classes.
    #[arg(long)]
    pub no_reference: bool,
    /// No progress lines.
    #[arg(long)]
    pub quiet: bool,
}

/// One case of the matrix: what the plant and controller are told.
#[derive(Debug, Clone, Serialize)]
pub struct FaultCase {
    pub class: String,
    pub seed: u64,
    /// Human-readable fault.
    pub fault: String,
    /// Extra `plant run` flags.
    pub plant_flags: Vec<String>,
    /// The plant's true parameters, when they differ from the controller's.
    #[serde(skip)]
    pub plant_params: Option<Params>,
    pub estimate_velocities: bool,
    /// When the fault starts, s (for the recovery time), if it has a start.
    pub fault_at_s: Option<f64>,
    /// A process kill carried out by the harness.
    pub kill: Option<KillPlan>,
    /// Run length of the plant, s.
    pub duration_s: f64,
    /// The same case for the in-process closed loop, for the classes it supports.
    #[serde(skip)]
    pub reference: Option<Case>,
    /// Both runs are judged by the reference case's own deadline and hold ([`Case::judge`])
    /// instead of by the swing-up's success alone.
    #[serde(skip)]
    pub judged_by_case: bool,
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

fn flags(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| (*s).to_owned()).collect()
}

/// Builds case `seed` of `class`.
pub fn make_case(class: &str, seed: u64) -> anyhow::Result<FaultCase> {
    let mut rng = seed ^ 0xD1B5_4A32_D192_ED03;
    let mut case = FaultCase {
        class: class.to_owned(),
        seed,
        fault: String::new(),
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
    match class {
        "nominal" => {
            case.fault = "none".into();
            case.reference = Some(reference);
        }
        "mismatch" => {
            // The campaign's random mismatch: each of m2, m3, l1, l2 within +-20 %.
            let m = [0; 4].map(|_| uniform(&mut rng, -0.2, 0.2));
            reference.mismatch = m;
            case.fault = format!(
                "m2 {:+.0}% m3 {:+.0}% l1 {:+.0}% l2 {:+.0}%",
                m[0] * 100.0,
                m[1] * 100.0,
                m[2] * 100.0,
                m[3] * 100.0
            );
            case.plant_params = Some(reference.plant());
            case.reference = Some(reference);
        }
        "delay" => {
            let ms = 1 + mix(&mut rng) % 2;
            reference.delay_ms = ms as f64;
            case.fault = format!("command delay {ms} ms");
            case.plant_flags = flags(&["--command-delay", &ms.to_string()]);
            case.reference = Some(reference);
        }
        "noise" => {
            reference.noise_rad = 1e-3;
            reference.estimate_velocities = true;
            case.fault = "1 mrad on both angles, estimated velocities".into();
            case.plant_flags = flags(&["--noise-rad", "0.001", "--fault-seed", &seed.to_string()]);
            case.estimate_velocities = true;
            case.reference = Some(reference);
        }
        "kick" => {
            let rod = 1 + (mix(&mut rng) % 2) as usize;
            let rate = if mix(&mut rng).is_multiple_of(2) {
                2.0
            } else {
                -2.0
            };
            reference.kick = Some(Kick {
                t: KICK_T,
                rod,
                rate,
            });
            case.fault = format!("kick rod {rod} {rate:+} rad/s at {KICK_T} s");
            case.plant_flags = flags(&["--kick", &format!("{KICK_T},{rod},{rate}")]);
            case.fault_at_s = Some(KICK_T);
            case.reference = Some(reference);
        }
        "combined" => {
            // The controller campaign's random combinations (mismatch, delay, noise with
            // estimated velocities, kick), one per seed.
            let reference = campaign::random_cases(1, seed)
                .pop()
                .context("the campaign made no random case")?;
            case.fault = reference.name.trim_start_matches("#0 ").to_owned();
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
        }
        "rig" => {
            // The controller campaign's random rig (parameters, joint friction, actuator lag
            // and gain) read through the rig's encoders, one per seed, judged as the campaign
            // judges a rig: upright early enough and held to the end of a shorter run.
            let reference = campaign::rig_random_cases(1, seed, &RigRanges::RIG, false)
                .pop()
                .context("the campaign made no rig case")?;
            case.fault = reference.name.trim_start_matches("rig #0 ").to_owned();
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
        }
        "state-drops" => {
            case.fault = "2 % of states dropped".into();
            case.plant_flags = flags(&[
                "--state-drop-rate",
                "0.02",
                "--fault-seed",
                &seed.to_string(),
            ]);
        }
        "command-drops" => {
            case.fault = "2 % of commands dropped".into();
            case.plant_flags = flags(&[
                "--command-drop-rate",
                "0.02",
                "--fault-seed",
                &seed.to_string(),
            ]);
        }
        "state-delay" => {
            let n = 1 + mix(&mut rng) % 2;
            case.fault = format!("state delay {n} periods");
            case.plant_flags = flags(&["--state-delay", &n.to_string()]);
        }
        "command-burst" => {
            // Longer than the watchdog (20 periods): the plant brakes, then resumes.
            let at = (uniform(&mut rng, 20.0, 22.0) * 1000.0).round() / 1000.0;
            let n = 30 + mix(&mut rng) % 71;
            case.fault = format!("commands lost for {n} periods at {at} s");
            case.plant_flags = flags(&["--command-drop-burst", &format!("{at},{n}")]);
            case.fault_at_s = Some(at);
        }
        "stuck" => {
            let at = (uniform(&mut rng, 20.0, 22.0) * 1000.0).round() / 1000.0;
            let ms = 20 + mix(&mut rng) % 81;
            let channel = if mix(&mut rng).is_multiple_of(2) {
                "theta1"
            } else {
                "theta2"
            };
            let until = at + ms as f64 * 1e-3;
            case.fault = format!("{channel} stuck for {ms} ms at {at} s");
            case.plant_flags = flags(&["--stuck", &format!("{channel},{at},{until}")]);
            case.fault_at_s = Some(at);
        }
        "controller-kill" | "controller-kill-swing" | "plant-kill" => {
            // Stage 3 is held from about 8 s on; the swing-up runs before that.
            let (target, window, restart) = match class {
                "controller-kill" => (KillTarget::Controller, (12.0, 14.0), (0.5, 3.0)),
                "controller-kill-swing" => (KillTarget::Controller, (1.0, 7.0), (0.2, 1.5)),
                _ => (KillTarget::Plant, (3.0, 14.0), (0.2, 2.0)),
            };
            let at = (uniform(&mut rng, window.0, window.1) * 1000.0).round() / 1000.0;
            let after = (uniform(&mut rng, restart.0, restart.1) * 100.0).round() / 100.0;
            let who = match target {
                KillTarget::Controller => "controller",
                KillTarget::Plant => "plant",
            };
            case.fault = format!("SIGKILL {who} at {at} s, restart after {after} s");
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
        other => bail!(
            "--classes: unknown class {other:?}; known: {}",
            CLASSES.join(", ")
        ),
    }
    Ok(case)
}

/// What one case did.
#[derive(Debug, Clone, Serialize)]
pub struct CaseResult {
    pub class: String,
    pub seed: u64,
    pub fault: String,
    pub success: bool,
    pub upright_time_s: Option<f64>,
    pub max_abs_x_m: f64,
    pub rail_touched: bool,
    pub safe_state_entries: u64,
    /// From the fault's start until the rods are back in the upright band for good (0 when
    /// they never left it); `None` when they never came back, or the fault has no start.
    pub recovery_s: Option<f64>,
    pub missed: u64,
    pub states_withheld: u64,
    pub commands_dropped: u64,
    pub kicks: u64,
    /// Kill cases: the seq the kill landed at (the plant's first unanswered tick after a
    /// controller kill; the last state seen from a killed plant).
    pub kill_seq: Option<u64>,
    /// Controller kills: ticks from the loss to the safe state (at most the watchdog limit).
    pub safe_after_periods: Option<u64>,
    /// Controller kills: the cart came to rest inside the rail before a controller came back.
    pub cart_stopped: Option<bool>,
    /// Kill cases: how long the loop ran without the killed side, s (plant time without a
    /// controller; wall time from a plant's kill to its replacement's start).
    pub outage_s: Option<f64>,
    /// Plant kills: times the controller found the plant gone.
    pub plant_losses: Option<u64>,
    /// The in-process closed loop on the same case and seed: its success, and whether its
    /// final state equals the bus run's bit for bit.
    pub in_process_success: Option<bool>,
    pub in_process_identical: Option<bool>,
    pub wall_s: f64,
}

/// Success rate of one class.
#[derive(Debug, Clone, Serialize)]
pub struct ClassRate {
    pub class: String,
    pub cases: u64,
    pub successes: u64,
    pub success_rate: f64,
    /// Cases whose in-process outcome differs from the bus outcome.
    pub in_process_disagreements: u64,
}

/// The campaign's JSON.
#[derive(Debug, Clone, Serialize)]
pub struct FaultsReport {
    pub command: String,
    pub clock: String,
    pub preset: String,
    pub duration_s: f64,
    pub cases: Vec<CaseResult>,
    pub classes: Vec<ClassRate>,
}

/// The recovery time: from `at` to the start of the final stretch in the upright band, if that
/// stretch lasts to the end of the run.
fn recovery_time(rows: &[crate::swingup::TrajRow], at: f64) -> Option<f64> {
    let up = |r: &crate::swingup::TrajRow| judge::upright(&r.x);
    let last_down = rows.iter().rposition(|r| !up(r));
    match last_down {
        None => Some(0.0),
        Some(i) if i + 1 >= rows.len() => None,
        Some(i) => Some((rows[i + 1].t - at).max(0.0)),
    }
}

fn run_case(
    bins: &Binaries,
    args: &FaultsArgs,
    case: &FaultCase,
    index: usize,
    out_root: &Path,
) -> anyhow::Result<CaseResult> {
    let started = Instant::now();
    let ns = Namespace::new("fa")?;
    let loop_name = LoopName::new(&format!("faults-{}-{index}", std::process::id()))?;
    let dir = out_root.join(format!("{index:03}-{}-{}", case.class, case.seed));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let wait = if args.clock == "lockstep" {
        crate::WaitMode::Spin
    } else {
        crate::WaitMode::Event
    };
    let flags = LoopFlags {
        wait,
        peer_timeout_s: 20.0,
        rt_priority: None,
        mlock: false,
    };
    let launcher = Launcher {
        binaries: bins,
        ns: &ns,
        loop_name: loop_name.clone(),
    };
    let mut controller_opts = flags.apply(ControllerOptions::new(&dir).preset(&args.preset), None);
    if case.estimate_velocities {
        controller_opts = controller_opts.args(["--estimate-velocities"]);
    }
    let spawn_controller = || launcher.spawn_controller("controller", &controller_opts);
    let plant_params = match &case.plant_params {
        Some(params) => {
            let path = dir.join("plant-params.toml");
            std::fs::write(&path, toml::to_string(params)?)
                .with_context(|| format!("cannot write {}", path.display()))?;
            Some(path)
        }
        None => None,
    };
    let spawn_plant = |duration_s: f64| -> anyhow::Result<Reaped> {
        let mut options = PlantOptions::new(&dir)
            .duration(duration_s)
            .args(["--clock", args.clock.as_str()])
            .args(&case.plant_flags);
        if let Some(path) = &plant_params {
            options = options.args([OsStr::new("--params"), path.as_os_str()]);
        }
        launcher.spawn_plant("plant", &flags.apply(options, None))
    };
    let mut controller = spawn_controller()?;
    let mut plant = spawn_plant(case.duration_s)?;
    let limit = Duration::from_secs_f64(case.duration_s * 3.0 + 60.0);
    let mut kill_seq = None;
    let mut plant_outage_s = None;
    if let Some(kill) = case.kill {
        let mut watch = StateWatch::open(&ns, &loop_name)?;
        // The default rate: 1 kHz (the campaign runs the plant at its default).
        let target = (kill.at_s * 1000.0).round() as u64;
        let mut plant_ended = || plant.try_wait().ok().flatten().is_some();
        if watch
            .wait_until(limit, &mut plant_ended, |s| s.seq >= target)?
            .is_none()
        {
            bail!(
                "case {index} ({}): the plant never reached {} s:\n{}",
                case.fault,
                kill.at_s,
                plant.stderr_text()
            );
        }
        let victim = match kill.target {
            KillTarget::Controller => &mut controller,
            KillTarget::Plant => &mut plant,
        };
        // The newest state before the kill: the loss lands at or just after it.
        kill_seq = watch.poll()?.map(|s| s.seq);
        victim.signal(libc::SIGKILL);
        let _ = victim.wait_timeout(Duration::from_secs(20))?;
        let killed_at = Instant::now();
        std::thread::sleep(Duration::from_secs_f64(kill.restart_after_s));
        match kill.target {
            KillTarget::Controller => controller = spawn_controller()?,
            KillTarget::Plant => {
                plant = spawn_plant(RESTARTED_PLANT_S)?;
                plant_outage_s = Some(killed_at.elapsed().as_secs_f64());
            }
        }
    }
    let Some(status) = plant.wait_timeout(limit)? else {
        plant.terminate();
        bail!(
            "case {index} ({}): the plant did not finish within {limit:?}",
            case.fault
        );
    };
    if !status.success() {
        bail!(
            "case {index} ({}): the plant exited with {status}:\n{}",
            case.fault,
            plant.stderr_text()
        );
    }
    if controller.wait_timeout(Duration::from_secs(20))?.is_none() {
        controller.terminate();
    }
    let summary: PlantSummary = timing::read_json(&timing::summary_path(&dir, Role::Plant))?;
    let rows = read_trajectory(&timing::trajectory_path(&dir))?;
    let dt = 1.0 / summary.rate_hz;
    let judged = judge(
        &rows,
        dt,
        Limits::default().rail_half_length,
        summary.counters.end_stop_hits,
    );
    let process_success = match &case.reference {
        Some(reference) if case.judged_by_case => {
            reference.judge(&as_closed_loop_summary(&judged, &rows))
        }
        _ => judged.success,
    };
    let c = summary.counters;
    let (in_process_success, in_process_identical) = match (&case.reference, args.no_reference) {
        (Some(reference), false) => {
            let config = controller::Config::load(&args.preset)?;
            let mut rc = reference.run_config(&config);
            rc.duration_s = case.duration_s;
            let local = closed_loop::run(&rc)?;
            let success = if case.judged_by_case {
                reference.judge(&local.summary)
            } else {
                local.summary.success
            };
            (
                Some(success),
                // From the CSV, not the JSON summary: its floats parse back exactly.
                Some(
                    rows.last()
                        .is_some_and(|r| r.x == local.summary.final_state),
                ),
            )
        }
        _ => (None, None),
    };
    let kill = judge_kill(
        case,
        &summary,
        &rows,
        &dir,
        kill_seq,
        plant_outage_s,
        &judged,
    );
    Ok(CaseResult {
        class: case.class.clone(),
        seed: case.seed,
        fault: case.fault.clone(),
        success: process_success && kill.passed,
        upright_time_s: judged.upright_time_s,
        max_abs_x_m: judged.max_abs_x_m,
        rail_touched: judged.rail_touched,
        safe_state_entries: c.safe_state_entries,
        recovery_s: match case.kill {
            Some(_) => kill.recovery_s,
            None => case.fault_at_s.and_then(|at| recovery_time(&rows, at)),
        },
        missed: c.missed,
        states_withheld: c.fault_states_dropped,
        commands_dropped: c.fault_commands_dropped,
        kicks: c.fault_kicks,
        kill_seq: kill.kill_seq,
        safe_after_periods: kill.safe_after_periods,
        cart_stopped: kill.cart_stopped,
        outage_s: kill.outage_s,
        plant_losses: kill.plant_losses,
        in_process_success,
        in_process_identical,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// The bus run in the in-process loop's terms, for [`Case::judge`]: the verdicts from
/// [`judge`], and whether the rods stayed in the upright band from the upright time to the
/// last state. What only the in-process loop records (stage times, chattering, transitions)
/// is left empty; the judge does not read it.
fn as_closed_loop_summary(
    judged: &crate::swingup::SwingupSummary,
    rows: &[crate::swingup::TrajRow],
) -> closed_loop::Summary {
    let up = |r: &crate::swingup::TrajRow| judge::upright(&r.x);
    let held_from_upright = judged
        .upright_time_s
        .is_some_and(|t| rows.iter().filter(|r| r.t >= t).all(up));
    closed_loop::Summary {
        success: judged.success,
        upright_time_s: judged.upright_time_s,
        held_from_upright,
        max_abs_x_m: judged.max_abs_x_m,
        max_abs_u: judged.max_abs_u,
        stage_times_s: BTreeMap::new(),
        rail_touched: judged.rail_touched,
        end_stop_hits: judged.end_stop_hits,
        held_at_end: judged.held_at_end,
        duration_s: judged.duration_s,
        final_state: judged.final_state,
        chattering: BTreeMap::new(),
        transitions: Vec::new(),
        transitions_total: 0,
    }
}

/// What a kill case showed, beyond the swing-up's own verdict.
#[derive(Debug, Default)]
struct KillOutcome {
    /// Every target of the kill was met.
    passed: bool,
    kill_seq: Option<u64>,
    safe_after_periods: Option<u64>,
    cart_stopped: Option<bool>,
    outage_s: Option<f64>,
    plant_losses: Option<u64>,
    recovery_s: Option<f64>,
}

/// Judges a kill case against the targets of a fault campaign. A killed controller: the plant brakes within
/// the watchdog limit and the cart comes to rest inside the rail before a new controller takes
/// over. A killed plant: the controller finds it gone, answers nothing unasked, and finishes
/// the replacement's run.
fn judge_kill(
    case: &FaultCase,
    summary: &PlantSummary,
    rows: &[crate::swingup::TrajRow],
    dir: &Path,
    kill_seq: Option<u64>,
    plant_outage_s: Option<f64>,
    judged: &crate::swingup::SwingupSummary,
) -> KillOutcome {
    use plant::runtime::timing::{ControllerSummary, PlantEventKind};
    let Some(kill) = case.kill else {
        return KillOutcome {
            passed: true,
            ..KillOutcome::default()
        };
    };
    let rail = Limits::default().rail_half_length;
    match kill.target {
        KillTarget::Controller => {
            let find = |kind, from: u64| {
                summary
                    .events
                    .iter()
                    .find(move |e| e.kind == kind && e.seq >= from)
            };
            // Lockstep: the plant found the loss itself, at the exact tick. Real time asks no
            // liveness question: the loss is the harness's kill, give or take the ticks the
            // signal takes to land.
            let (lost_seq, slack) = match find(PlantEventKind::ControllerLost, 0) {
                Some(l) => (Some(l.seq), 0),
                None => (kill_seq, REALTIME_KILL_SLACK),
            };
            let from = lost_seq.unwrap_or(u64::MAX);
            let entered = find(PlantEventKind::SafeStateEntered, from);
            let back = find(PlantEventKind::ControllerBack, from)
                .or_else(|| find(PlantEventKind::SafeStateLeft, from));
            let safe_after_periods = lost_seq.zip(entered).map(|(l, e)| e.seq - l + 1);
            let cart_stopped = entered.map(|e| {
                let until = back.map_or(rows.len() as u64, |b| b.seq);
                rows.iter()
                    .enumerate()
                    .filter(|(k, _)| (e.seq..=until).contains(&(*k as u64)))
                    .any(|(_, r)| r.x[1].abs() < 1e-9 && r.x[0].abs() < rail)
            });
            let dt = 1.0 / summary.rate_hz;
            let lost_t = lost_seq.map(|k| k as f64 * dt);
            KillOutcome {
                passed: safe_after_periods.is_some_and(|n| n <= summary.watchdog_periods + slack)
                    && cart_stopped == Some(true)
                    && back.is_some(),
                kill_seq: lost_seq,
                safe_after_periods,
                cart_stopped,
                outage_s: lost_t.zip(back).map(|(l, b)| b.t_s - l),
                plant_losses: None,
                recovery_s: lost_t.and_then(|t| recovery_time(rows, t)),
            }
        }
        KillTarget::Plant => {
            let controller: Option<ControllerSummary> =
                timing::read_json(&timing::summary_path(dir, Role::Controller)).ok();
            let plant_losses = controller.as_ref().map(|c| c.counters.plant_losses);
            // The controller only ever answers states: as many commands as states received.
            let answered_only = controller.as_ref().is_some_and(|c| {
                c.counters.commands_published == c.counters.states_received && c.counters.end_of_run
            });
            KillOutcome {
                passed: plant_losses.is_some_and(|n| n >= 1) && answered_only,
                kill_seq,
                safe_after_periods: None,
                cart_stopped: None,
                outage_s: plant_outage_s,
                plant_losses,
                // From the kill: the gap without a plant, then the new plant's swing-up.
                recovery_s: plant_outage_s
                    .zip(judged.upright_time_s)
                    .map(|(a, b)| a + b),
            }
        }
    }
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.2}{unit}"))
}

fn yes_no(v: Option<bool>) -> &'static str {
    match v {
        Some(true) => "yes",
        Some(false) => "no",
        None => "-",
    }
}

fn print_table(results: &[CaseResult], rates: &[ClassRate]) {
    println!(
        "{:<21} {:>5} {:<52} {:>4} {:>8} {:>7} {:>4} {:>4} {:>9} {:>6} {:>7}",
        "class",
        "seed",
        "fault",
        "ok",
        "upright",
        "max|x|",
        "rail",
        "safe",
        "recovery",
        "missed",
        "in-proc"
    );
    for r in results {
        let in_proc = match (r.in_process_success, r.in_process_identical) {
            (Some(s), Some(same)) => format!(
                "{}{}",
                if s { "ok" } else { "fail" },
                if same { "=" } else { "!" }
            ),
            _ => "-".into(),
        };
        println!(
            "{:<21} {:>5} {:<52} {:>4} {:>8} {:>6.3}m {:>4} {:>4} {:>9} {:>6} {:>7}",
            r.class,
            r.seed,
            r.fault,
            if r.success { "yes" } else { "no" },
            opt(r.upright_time_s, "s"),
            r.max_abs_x_m,
            yes_no(Some(r.rail_touched)),
            r.safe_state_entries,
            opt(r.recovery_s, "s"),
            r.missed,
            in_proc
        );
    }
    println!();
    println!(
        "{:<21} {:>6} {:>9} {:>8} {:>22}",
        "class", "cases", "successes", "rate", "in-process disagrees"
    );
    for r in rates {
        println!(
            "{:<21} {:>6} {:>9} {:>7.0}% {:>22}",
            r.class,
            r.cases,
            r.successes,
            r.success_rate * 100.0,
            r.in_process_disagreements
        );
    }
}

/// Runs `bench faults`.
pub fn run(args: FaultsArgs) -> anyhow::Result<ExitCode> {
    if args.cases == 0 {
        bail!("--cases must be at least 1");
    }
    let classes: Vec<String> = if args.classes.is_empty() {
        CLASSES.iter().map(|s| (*s).to_owned()).collect()
    } else {
        args.classes.iter().map(|s| s.trim().to_owned()).collect()
    };
    let mut cases = Vec::new();
    for class in &classes {
        for i in 0..args.cases {
            cases.push(make_case(class, args.seed + i)?);
        }
    }
    controller::Config::load(&args.preset)
        .with_context(|| format!("--preset {:?}", args.preset))?;
    let out_root = args
        .out_dir
        .clone()
        .unwrap_or_else(|| crate::loop_cmd::default_out_dir("faults"));
    crate::loop_cmd::prepare_outputs(&out_root, args.json.as_deref())?;
    let bins = Binaries::locate(Build::WhenStale)?;
    if !args.quiet {
        eprintln!(
            "bench faults: {} cases ({} classes x {} seeds), {} clock, {DURATION_S} s each (kill cases longer, rig cases {} s), outputs in {}",
            cases.len(),
            classes.len(),
            args.cases,
            args.clock,
            campaign::RIG_DURATION_S,
            out_root.display()
        );
    }
    let started = Instant::now();
    let mut results = Vec::with_capacity(cases.len());
    for (i, case) in cases.iter().enumerate() {
        let r = run_case(&bins, &args, case, i, &out_root)?;
        if !args.quiet {
            eprintln!(
                "  [{:>3}/{}] {:<21} seed {:<4} {:<5} {} ({:.1} s)",
                i + 1,
                cases.len(),
                r.class,
                r.seed,
                if r.success { "ok" } else { "FAIL" },
                r.fault,
                r.wall_s
            );
        }
        results.push(r);
    }
    let mut by_class: BTreeMap<&str, (u64, u64, u64)> = BTreeMap::new();
    for r in &results {
        let e = by_class.entry(r.class.as_str()).or_default();
        e.0 += 1;
        e.1 += u64::from(r.success);
        e.2 += u64::from(r.in_process_success.is_some_and(|s| s != r.success));
    }
    let rates: Vec<ClassRate> = classes
        .iter()
        .filter_map(|class| {
            by_class.get(class.as_str()).map(|&(n, ok, dis)| ClassRate {
                class: class.clone(),
                cases: n,
                successes: ok,
                success_rate: ok as f64 / n as f64,
                in_process_disagreements: dis,
            })
        })
        .collect();
    print_table(&results, &rates);
    if !args.quiet {
        eprintln!(
            "bench faults: {:.1} s in all",
            started.elapsed().as_secs_f64()
        );
    }
    let report = FaultsReport {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        clock: args.clock.clone(),
        preset: args.preset.clone(),
        duration_s: DURATION_S,
        cases: results,
        classes: rates,
    };
    if let Some(path) = &args.json {
        plant::runtime::timing::write_json(path, &report).context("--json")?;
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_class_builds_reproducible_cases() {
        for class in CLASSES {
            let a = make_case(class, 3).unwrap();
            let b = make_case(class, 3).unwrap();
            assert_eq!(a.plant_flags, b.plant_flags, "{class}");
            assert_eq!(a.fault, b.fault, "{class}");
        }
        assert!(make_case("bogus", 1).is_err());
        assert_ne!(
            make_case("kick", 1).unwrap().fault,
            make_case("kick", 2).unwrap().fault
        );
    }

    #[test]
    fn a_rig_case_is_the_campaigns_random_rig_with_its_encoders_on_the_plant_flags() {
        let case = make_case("rig", 7).unwrap();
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
        assert_ne!(make_case("rig", 8).unwrap().fault, case.fault);
    }

    #[test]
    fn the_bus_side_of_a_rig_case_is_judged_by_its_deadline_and_hold() {
        use crate::swingup::TrajRow;
        let dt = 0.01;
        let row = |k: usize, th: f64| TrajRow {
            t: k as f64 * dt,
            x: [0.0, 0.0, th, 0.0, th, 0.0],
            u: 0.0,
            stage: 0,
        };
        let reference = make_case("rig", 1).unwrap().reference.unwrap();
        let verdict = |rows: &[TrajRow]| {
            let judged = judge(rows, dt, 0.5, 0);
            reference.judge(&as_closed_loop_summary(&judged, rows))
        };
        // Upright from 2 s to the end of 20 s: passes.
        let early: Vec<TrajRow> = (0..=2000)
            .map(|k| row(k, if k < 200 { 3.0 } else { 0.0 }))
            .collect();
        assert!(verdict(&early));
        // Upright only from 13 s: a swing-up, but past the rig's 12 s deadline.
        let late: Vec<TrajRow> = (0..=2000)
            .map(|k| row(k, if k < 1300 { 3.0 } else { 0.0 }))
            .collect();
        assert!(judge(&late, dt, 0.5, 0).success && !verdict(&late));
        // Upright from 2 s, out of the band for 0.1 s at 10 s, back to the end: not held.
        let dropped: Vec<TrajRow> = (0..=2000)
            .map(|k| {
                row(
                    k,
                    if k < 200 || (1000..1010).contains(&k) {
                        3.0
                    } else {
                        0.0
                    },
                )
            })
            .collect();
        assert!(judge(&dropped, dt, 0.5, 0).success && !verdict(&dropped));
    }

    #[test]
    fn recovery_is_measured_from_the_fault_to_the_final_upright_stretch() {
        let row = |t: f64, th: f64| crate::swingup::TrajRow {
            t,
            x: [0.0, 0.0, th, 0.0, th, 0.0],
            u: 0.0,
            stage: 0,
        };
        let rows = vec![row(0.0, 0.0), row(1.0, 0.3), row(2.0, 0.0), row(3.0, 0.0)];
        assert_eq!(recovery_time(&rows, 0.5), Some(1.5));
        assert_eq!(recovery_time(&rows[2..], 0.5), Some(0.0));
        assert_eq!(recovery_time(&rows[..2], 0.5), None);
    }
}
