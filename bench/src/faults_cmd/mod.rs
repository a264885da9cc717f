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
//! bench faults --cases 200 --shard 3/8 --json shard-3.json   # one job of eight
//! bench faults-merge shard-*.json --json faults.json          # the report one run gives
//! ```
//!
//! The command in its parts: [`class`] builds the cases, [`orchestrate`] runs the processes of
//! one case, [`collect`] reads what they wrote, [`analyse`] judges it (pure), [`render`] prints
//! the table; [`shard`] splits a campaign across machines and merges it back.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use controller::campaign::{self, Case, KICK_T};
use plant::Params;
use plant::runner::ClockMode;
use plant::runtime::flags::within;
use serde::{Deserialize, Serialize};

use crate::harness::{Binaries, Build};
use crate::outputs::{McapArgs, OutputArgs};

pub mod analyse;
pub mod class;
pub mod collect;
pub mod orchestrate;
pub mod render;
pub mod shard;

pub use class::{FaultClass, make_case};
pub use shard::Shard;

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
#[command(
    mut_arg("json", |a| a.help("Write every case and the per-class rates as JSON here")),
    mut_arg("out_dir", |a| a.help(
        "Where the processes write their outputs (default: a fresh `out/faults-<stamp>`)"
    )),
    mut_arg("no_mcap", |a| a.help(
        "No `run.mcap` in each case's directory (the recording of every state and command for Foxglove, by an extra subscriber in this process)"
    ))
)]
pub struct FaultsArgs {
    /// Seeds per fault class (the Monte Carlo size) [1, 100000].
    #[arg(long, default_value_t = 4, value_parser = within(1u64, 100_000))]
    pub cases: u64,
    /// Comma-separated classes to run (default: all of them).
    #[arg(long, value_delimiter = ',', value_parser = clap::builder::ValueParser::new(str::parse::<FaultClass>))]
    pub classes: Vec<FaultClass>,
    /// First seed; case i of a class uses seed `seed + i`.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Plant clock: lockstep (fast, reproducible) or realtime (1 kHz).
    #[arg(long, value_enum, default_value_t = ClockMode::Lockstep)]
    pub clock: ClockMode,
    /// Controller preset.
    #[arg(long, default_value = "default")]
    pub preset: String,
    #[command(flatten)]
    pub outputs: OutputArgs,
    #[command(flatten)]
    pub mcap: McapArgs,
    /// Skip the in-process reference runs of the campaign classes.
    #[arg(long)]
    pub no_reference: bool,
    /// No progress lines.
    #[arg(long)]
    pub quiet: bool,
    /// Run only shard K of N: every N-th case of the matrix from the K-th (1 <= K <= N <=
    /// 100000); `bench faults-merge` joins the shards' `--json` reports.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<Shard>,
}

/// Which case: its class, seed and fault, the first keys of the case and of its result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseId {
    pub class: FaultClass,
    pub seed: u64,
    /// Human-readable fault.
    pub fault: String,
}

/// One case of the matrix: what the plant and controller are told.
#[derive(Debug, Clone, Serialize)]
pub struct FaultCase {
    /// As fields of this object.
    #[serde(flatten)]
    pub id: CaseId,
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

/// What one case did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CaseResult {
    /// As fields of this object.
    #[serde(flatten)]
    pub id: CaseId,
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
    /// What the kill measured, as fields of this object.
    #[serde(flatten)]
    pub kill: KillFigures,
    /// The in-process closed loop on the same case and seed: its success, and whether its
    /// final state equals the bus run's bit for bit.
    pub in_process_success: Option<bool>,
    pub in_process_identical: Option<bool>,
    pub wall_s: f64,
}

/// What a kill case measured (every figure absent in a case without a kill).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct KillFigures {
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
}

/// Success rate of one class.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClassRate {
    pub class: FaultClass,
    pub cases: u64,
    pub successes: u64,
    pub success_rate: f64,
    /// Cases whose in-process outcome differs from the bus outcome.
    pub in_process_disagreements: u64,
}

/// The campaign's JSON.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FaultsReport {
    pub command: String,
    pub clock: ClockMode,
    pub preset: String,
    pub duration_s: f64,
    /// The shard this run was (absent for a whole campaign).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
    pub cases: Vec<CaseResult>,
    pub classes: Vec<ClassRate>,
}

/// Runs `bench faults`.
pub fn run(args: FaultsArgs) -> anyhow::Result<ExitCode> {
    if args.cases == 0 {
        bail!("--cases must be at least 1");
    }
    let classes: Vec<FaultClass> = if args.classes.is_empty() {
        FaultClass::ALL.to_vec()
    } else {
        args.classes.clone()
    };
    // Each case keeps its position in the whole matrix (its output directory's number).
    let mut cases = Vec::new();
    for &class in &classes {
        for i in 0..args.cases {
            let position = cases.len();
            cases.push((position, make_case(class, args.seed + i)?));
        }
    }
    if let Some(shard) = args.shard {
        cases.retain(|(position, _)| shard.takes(*position));
    }
    controller::Config::load(&args.preset)
        .with_context(|| format!("--preset {:?}", args.preset))?;
    let out_root = args.outputs.prepare("faults")?;
    let bins = Binaries::locate(Build::WhenStale)?;
    if !args.quiet {
        eprintln!(
            "bench faults: {} cases ({} classes x {} seeds{}), {} clock, {DURATION_S} s each (kill cases longer, rig cases {} s), outputs in {}",
            cases.len(),
            classes.len(),
            args.cases,
            args.shard.map_or(String::new(), |s| format!(", shard {s}")),
            args.clock.as_str(),
            campaign::RIG_DURATION_S,
            out_root.display()
        );
    }
    let started = Instant::now();
    let mut results = Vec::with_capacity(cases.len());
    for (i, (position, case)) in cases.iter().enumerate() {
        let r = run_case(&bins, &args, case, *position, &out_root)?;
        if !args.quiet {
            render::progress_line(i, cases.len(), &r);
        }
        results.push(r);
    }
    let rates = analyse::class_rates(&classes, &results);
    render::print_table(&results, &rates);
    if !args.quiet {
        eprintln!(
            "bench faults: {:.1} s in all",
            started.elapsed().as_secs_f64()
        );
    }
    let report = FaultsReport {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        clock: args.clock,
        preset: args.preset.clone(),
        duration_s: DURATION_S,
        shard: args.shard,
        cases: results,
        classes: rates,
    };
    if let Some(path) = &args.outputs.json {
        plant::runtime::timing::write_json(path, &report).context("--json")?;
    }
    Ok(ExitCode::SUCCESS)
}

/// One case: its processes, what they wrote, the in-process reference, the verdict.
fn run_case(
    bins: &Binaries,
    args: &FaultsArgs,
    case: &FaultCase,
    index: usize,
    out_root: &std::path::Path,
) -> anyhow::Result<CaseResult> {
    let started = Instant::now();
    let ran = orchestrate::run_processes(bins, args, case, index, out_root)?;
    let written = collect::read_case(&ran.dir)?;
    let reference = if args.no_reference {
        None
    } else {
        orchestrate::run_reference(case, &args.preset)?
    };
    let mut result = analyse::case_result(case, &ran, &written, reference.as_ref());
    result.wall_s = started.elapsed().as_secs_f64();
    Ok(result)
}
