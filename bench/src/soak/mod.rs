//! `bench soak`: the long real-time run (a 10-minute real-time soak at 1 kHz: no memory
//! growth, every miss and gap counted, nothing lost).
//!
//! The plant (`plant run --clock realtime`) and the controller (`controller run`) run as two
//! processes on their own loop name and iceoryx2 namespace, pinned to cores 0 and 1 when there
//! are two or more CPUs, with the wake-up and real-time flags of `bench swingup`. While they
//! run, this (unpinned, mostly sleeping) process reads both processes' `VmRSS`, `VmHWM`,
//! `VmSize` (and `RssAnon`/`RssFile`/`RssShmem`) from `/proc/<pid>/status` once a second. After
//! the run it reads both summaries and reports:
//!
//! * memory: RSS after the warm-up against RSS at the end of the plant's loop, the growth and
//!   its least-squares slope, beside what the plant's per-tick log accounts for;
//! * every tick, miss cause, gap, regression and hold the processes counted;
//! * the accounting invariants between the two processes' counters and the files, each `ok`
//!   or `VIOLATED`;
//! * the timing percentiles of both summaries, for context.
//!
//! The exit code is 1 when an invariant is violated or a process failed, never for a memory
//! figure: those are reported, the reader judges them.
//!
//! Memory samples are kept only while the plant's loop runs (between the first tick's deadline
//! and the END_OF_RUN state, from `plant-summary.json`): start-up, peer discovery and writing
//! the output files are not part of the soak.
//!
//! The command in its parts: [`orchestrate`] runs and samples the processes, [`collect`] reads
//! what they wrote, [`memory`] and [`analyse`] make the figures and the invariants (pure),
//! [`report`] is the JSON's layout, [`render`] the table and the memory CSV.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::bail;
use bus_types::LoopName;
use plant::runner::MAX_TICKS;
use plant::runtime::flags::within;
use plant::runtime::timing::{self, Outcome};

use crate::WaitMode;
use crate::environment::{self, Granted};
use crate::harness::{Binaries, Build, Namespace};
use crate::monitor::Background;
use crate::outputs::{McapArgs, OutputArgs};

pub mod analyse;
pub mod collect;
pub mod memory;
pub mod orchestrate;
pub mod render;
pub mod report;

pub use analyse::{counter_fields, invariants, is_miss_cause, miss_causes};
pub use memory::{
    LogFigures, MemFigures, MemSample, MemoryReport, ProcMem, mem_figures, memory_report, slope,
};
pub use render::table;
pub use report::{
    Check, ControllerPart, Invariant, PlantPart, SoakReport, SoakSettings, TIMING_ROWS,
};

/// Version of the JSON layout of [`SoakReport`].
pub const SCHEMA_VERSION: u32 = 1;

/// Seconds into the loop before the memory baseline is taken (runs shorter than twice this
/// take their first sample in the loop).
pub const WARMUP_S: f64 = 10.0;

/// Interval between memory samples.
pub const SAMPLE_INTERVAL: Duration = Duration::from_secs(1);

/// Seconds between progress lines.
pub const PROGRESS_EVERY_S: f64 = 10.0;

/// Arguments of `bench soak`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("out_dir", |a| a.help("Output directory (default `out/soak-<UTC timestamp>`)")))]
pub struct SoakArgs {
    /// Length of the soak, minutes of real time [0.001, 1440] min.
    #[arg(long, default_value_t = 10.0, value_parser = within(0.001, 1440.0))]
    pub minutes: f64,
    /// Length of the soak in seconds instead of minutes (for short runs) [0.01, 86400] s.
    #[arg(long, conflicts_with = "minutes", value_parser = within(0.01, 86_400.0))]
    pub duration_s: Option<f64>,
    /// Tick rate [1, 100000] Hz.
    #[arg(long, default_value_t = 1000.0, value_parser = within(1.0, 100_000.0))]
    pub rate: f64,
    /// Wake-up mode of both processes (event: at most one core spins on a 2-core machine).
    #[arg(long, value_enum, default_value_t = WaitMode::Event)]
    pub wait: WaitMode,
    /// CPU of the plant (default 0 when there are 2 or more CPUs, else unpinned) [0, 1023].
    #[arg(long, value_parser = within(0usize, 1023))]
    pub plant_cpu: Option<usize>,
    /// CPU of the controller (default 1 when there are 2 or more CPUs, else unpinned) [0, 1023].
    #[arg(long, value_parser = within(0usize, 1023))]
    pub controller_cpu: Option<usize>,
    /// Ask for SCHED_FIFO at this priority (carries on when not granted) [1, 99].
    #[arg(long, value_parser = within(1, 99))]
    pub rt_priority: Option<i32>,
    /// Lock memory with mlockall (carries on when not granted; RSS is then flat by design).
    #[arg(long)]
    pub mlock: bool,
    /// Controller preset.
    #[arg(long, default_value = "default")]
    pub preset: String,
    #[command(flatten)]
    pub outputs: OutputArgs,
    #[command(flatten)]
    pub mcap: McapArgs,
    /// No progress lines.
    #[arg(long)]
    pub quiet: bool,
    /// Seconds of each floor (bare periodic loop, raw iceoryx2 ping-pong) measured before the
    /// soak on the same cores, rate, wake-up and priority (0 = none) [0, 3600] s.
    #[arg(long, default_value_t = 30.0, value_parser = within(0.0, 3600.0))]
    pub floor_s: f64,
}

/// The CPUs this process may run on.
fn cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The files of a soak, by their key in the report.
const FILES: [(&str, &str); 8] = [
    ("report", "soak-summary.json"),
    ("memory_samples", "soak-memory.csv"),
    ("plant_summary", "plant-summary.json"),
    ("controller_summary", "controller-summary.json"),
    ("plant_trajectory", "plant-trajectory.csv"),
    ("plant_ticks", "plant-ticks.csv"),
    ("plant_histograms", "plant-histograms.hlog"),
    ("controller_histograms", "controller-histograms.hlog"),
];

/// The soak's length in seconds and its ticks, checked.
fn planned(args: &SoakArgs) -> anyhow::Result<(f64, u64)> {
    let duration_s = args.duration_s.unwrap_or(args.minutes * 60.0);
    if !(duration_s.is_finite() && duration_s > 0.0) {
        bail!("the soak's length must be positive (--minutes / --duration-s)");
    }
    if !(args.rate.is_finite() && args.rate > 0.0 && args.rate <= 100_000.0) {
        bail!("--rate {}: expected 0 < rate <= 100000 Hz", args.rate);
    }
    let planned_ticks = (duration_s * args.rate).round() as u64;
    if planned_ticks == 0 || planned_ticks > MAX_TICKS {
        bail!(
            "{duration_s} s at {} Hz is {planned_ticks} ticks; the plant takes 1 to {MAX_TICKS}",
            args.rate
        );
    }
    Ok((duration_s, planned_ticks))
}

/// The floors before the soak (`--floor-s`), none at 0 s.
fn floors(
    args: &SoakArgs,
    plan: orchestrate::Plan,
) -> anyhow::Result<Option<crate::report::Floors>> {
    if !(args.floor_s.is_finite() && args.floor_s >= 0.0) {
        bail!("--floor-s {}: must be 0 or more", args.floor_s);
    }
    if args.floor_s <= 0.0 {
        return Ok(None);
    }
    if !args.quiet {
        eprintln!(
            "bench soak: floors first, {} s each (bare periodic loop, raw iceoryx2 ping-pong)",
            args.floor_s
        );
    }
    Ok(Some(crate::floors_cmd::measure_floors(
        args.floor_s,
        args.rate,
        args.wait,
        plan.plant_cpu,
        plan.controller_cpu,
        args.rt_priority,
        args.mlock,
    )?))
}

/// A failure for each process whose run did not complete.
fn outcome_failures(written: &collect::Collected, failures: &mut Vec<String>) {
    for (who, outcome) in [
        ("plant", written.plant.as_ref().map(|p| p.outcome)),
        ("controller", written.controller.as_ref().map(|c| c.outcome)),
    ] {
        if let Some(o) = outcome
            && o != Outcome::Completed
        {
            failures.push(format!("the {who}'s run ended {o:?}, not completed"));
        }
    }
}

/// Runs `bench soak`.
pub fn run(args: SoakArgs) -> anyhow::Result<ExitCode> {
    let (duration_s, planned_ticks) = planned(&args)?;
    let two = cpus() >= 2;
    let plan = orchestrate::Plan {
        duration_s,
        plant_cpu: args.plant_cpu.or(two.then_some(0)),
        controller_cpu: args.controller_cpu.or(two.then_some(1)),
    };
    let out_dir = args.outputs.prepare("soak")?;
    let binaries = Binaries::locate(Build::WhenStale)?;
    let started_utc = crate::report::utc_now();
    let ns = Namespace::new("sk")?;
    let loop_name = LoopName::new(&format!("soak-{}", std::process::id()))?;
    let settings = SoakSettings {
        duration_s,
        rate_hz: args.rate,
        planned_ticks,
        wait: args.wait,
        plant_cpu: plan.plant_cpu,
        controller_cpu: plan.controller_cpu,
        rt_priority: args.rt_priority,
        mlock: args.mlock,
        preset: args.preset.clone(),
        loop_name: loop_name.as_str().to_owned(),
        iox_prefix: ns.prefix.clone(),
    };
    eprintln!(
        "bench soak: {duration_s} s real time at {} Hz ({planned_ticks} ticks), wait {}, plant {}, controller {}",
        args.rate,
        args.wait.as_str(),
        render::cpu_name(plan.plant_cpu),
        render::cpu_name(plan.controller_cpu)
    );
    let floors = floors(&args, plan)?;
    let recording = Background::start_in(
        args.mcap.no_mcap,
        None,
        &loop_name,
        &ns.bus_args(),
        &out_dir,
        None,
    )?;
    let sampled = orchestrate::run_loop(&args, plan, &binaries, ns, loop_name, &out_dir)?;
    let recorded = Background::finish_some(recording, "bench soak", args.quiet)?.is_some();
    let mut failures = sampled.failures;
    let samples = sampled.samples;
    let written = collect::read_outputs(&out_dir, &mut failures);
    outcome_failures(&written, &mut failures);
    let window = written
        .plant_summary
        .as_ref()
        .map(|ps| (ps.run.started_ns, ps.run.ended_ns));
    let memory = memory_report(&samples, window, duration_s, args.rate, planned_ticks);
    let checks = match (&written.plant, &written.controller) {
        (Some(p), Some(c)) => invariants(planned_ticks, p, c),
        _ => Vec::new(),
    };
    let mut files: BTreeMap<String, String> = FILES
        .iter()
        .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
        .collect();
    if recorded {
        files.insert("mcap".into(), crate::mcap_record::FILE_NAME.into());
    }
    let ok = failures.is_empty()
        && !checks.is_empty()
        && checks.iter().all(|c| c.status != Check::Violated);
    let report = SoakReport {
        schema_version: SCHEMA_VERSION,
        command: "soak".to_owned(),
        started_utc,
        ok,
        failures,
        environment: environment::capture(
            plan.plant_cpu,
            plan.controller_cpu,
            Granted {
                rt_priority: args.rt_priority,
                mlock: args.mlock,
                ..Granted::default()
            },
        ),
        settings,
        memory,
        timing: analyse::timing_rows(
            written.plant_summary.as_ref(),
            written.controller_summary.as_ref(),
        ),
        plant: written.plant,
        controller: written.controller,
        floors,
        invariants: checks,
        files,
    };
    let loop_start_ns = memory::loop_start_ns(&samples, window);
    Ok(write_and_print(
        &report,
        &samples,
        loop_start_ns,
        &args,
        &out_dir,
    ))
}

/// Writes the memory CSV, the summary and `--json` (each tried whatever happened to the
/// others), prints the table; exit 1 unless the soak was ok and every file was written.
fn write_and_print(
    report: &SoakReport,
    samples: &[MemSample],
    loop_start_ns: u64,
    args: &SoakArgs,
    out_dir: &std::path::Path,
) -> ExitCode {
    let failures: Vec<_> = [
        Some(render::write_samples(
            &out_dir.join("soak-memory.csv"),
            samples,
            loop_start_ns,
        )),
        Some(timing::write_json(
            &out_dir.join("soak-summary.json"),
            report,
        )),
        args.outputs
            .json
            .as_ref()
            .map(|json| timing::write_json(json, report)),
    ]
    .into_iter()
    .flatten()
    .filter_map(Result::err)
    .collect();
    print!("{}", table(report));
    println!("wrote {}", out_dir.display());
    for e in &failures {
        eprintln!("bench soak: error: {e}");
    }
    if report.ok && failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}
