//! `bench loop`: the floors, then the real loop (`plant run` + `controller run`, real-time
//! clock, pinned), and the report of one against the other.
//!
//! The command in its parts: [`orchestrate`] measures the floors and runs the processes,
//! [`collect`] reads what they wrote, [`analyse`] makes the figures (pure), [`render`] writes the
//! bench's own files (the JSON report, histograms, plots).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, bail};
use hdrhistogram::Histogram;
use plant::runtime::flags::within;
use plant::runtime::timing;

use crate::WaitMode;
use crate::environment::{self, DmaLatencyGuard, Granted};
use crate::outputs::{OutputArgs, PlotArgs};
use crate::report::{self, FloorRatios, LoopReport, Settings, Targets};

pub mod analyse;
pub mod collect;
mod monitor_compare;
mod orchestrate;
pub mod paired;
pub mod render;
pub mod slices;

pub use analyse::{PerTick, analyse_ticks};
pub use render::write_outputs;

/// The options shared by `bench loop` and `bench sweep`.
#[derive(Debug, Clone, clap::Args)]
pub struct LoopOptions {
    /// Seconds measured (after the warm-up), for the loop and for each floor [0.01, 86400] s.
    #[arg(long, default_value_t = 5.0, value_parser = within(0.01, 86_400.0))]
    pub seconds: f64,
    /// Warm-up seconds before measuring (excluded from the per-tick figures) [0, 3600] s.
    #[arg(long, default_value_t = 1.0, value_parser = within(0.0, 3600.0))]
    pub warmup: f64,
    /// CPU of the plant (and of the periodic floor and the ping side) [0, 1023].
    #[arg(long, default_value_t = 0, value_parser = within(0usize, 1023))]
    pub plant_cpu: usize,
    /// CPU of the controller (and of the pong side) [0, 1023].
    #[arg(long, default_value_t = 1, value_parser = within(0usize, 1023))]
    pub controller_cpu: usize,
    /// Ask for SCHED_FIFO at this priority for every process [1, 99] (carries on when not
    /// granted).
    #[arg(long, value_parser = within(1, 99))]
    pub rt_priority: Option<i32>,
    /// Lock memory with mlockall in every process (carries on when not granted).
    #[arg(long)]
    pub mlock: bool,
    /// Hold /dev/cpu_dma_latency at this many us during the run [0, 1000000] us (0: no deep
    /// idle states).
    #[arg(long, value_name = "US", value_parser = within(0, 1_000_000))]
    pub cpu_dma_latency: Option<i32>,
    /// Deadline of an answer after its tick's deadline [0.1, 1000000] us (default: one
    /// period).
    #[arg(long, value_name = "US", value_parser = within(0.1, 1_000_000.0))]
    pub deadline_us: Option<f64>,
    /// Controller preset (`controller run --preset`).
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// `controller run --rehearse-us`: rehearse the law this long before each state is due
    /// [0, 1000000] us (0: off).
    #[arg(long, value_name = "US", default_value_t = 0.0, value_parser = within(0.0, 1e6))]
    pub rehearse_us: f64,
    /// Also measure the ping-pong floor inside the loop, tick by tick (`plant run
    /// --probe-floor`: a bare ping in the middle of every period on the loop's own services,
    /// echoed by the controller), and report the loop against it (`paired_floor`). Spin only.
    #[arg(long)]
    pub probe_floor: bool,
    /// Stretches of consecutive ticks the paired ratio is also given for, with their spread
    /// [1, 1000].
    #[arg(long, default_value_t = 10, value_parser = within(1u32, 1000))]
    pub probe_slices: u32,
    /// `plant run --phase-us`: where the deadlines fall within the period, below one period
    /// [0, 1000000] us (default: the plant's, a quarter period).
    #[arg(long, value_name = "US", value_parser = within(0.0, 1_000_000.0))]
    pub phase_us: Option<f64>,
}

/// Arguments of `bench loop`.
#[derive(Debug, clap::Args)]
#[command(
    mut_arg("json", |a| a.help(
        "Also write the JSON report here (it is always written to the output directory)"
    )),
    mut_arg("out_dir", |a| a.help("Output directory (default `out/loop-<UTC timestamp>`)"))
)]
pub struct LoopArgs {
    #[command(flatten)]
    pub opts: LoopOptions,
    /// Tick rate [1, 100000] Hz.
    #[arg(long, default_value_t = 1000.0, value_parser = within(1.0, 100_000.0))]
    pub rate: f64,
    /// Wake-up mode of both processes (and of the floors).
    #[arg(long, value_enum, default_value_t = WaitMode::Spin)]
    pub wait: WaitMode,
    #[command(flatten)]
    pub outputs: OutputArgs,
    #[command(flatten)]
    pub plots: PlotArgs,
    /// Then run it again (floors and loop) with `bench monitor`'s recorder subscribed, into
    /// `with-monitor/` (its `run.mcap` beside the report), and compare the two runs' round
    /// trips and misses (`monitor-comparison.json`).
    #[arg(long)]
    pub with_monitor: bool,
    /// Alternate the floors and the loop in this many slices of `--seconds / N` each (fresh
    /// processes per slice, each with its warm-up), and report the loop-to-floor ratio of every
    /// slice and its spread (`slices.json`) instead of one long run [1, 1000] (1: one run).
    #[arg(long, default_value_t = 1, value_parser = within(1u32, 1000))]
    pub slices: u32,
}

/// One run of the loop with its floors, and what it recorded beyond the report.
#[derive(Debug)]
pub struct LoopRun {
    pub report: LoopReport,
    pub lateness_series: Vec<u64>,
    pub floor_lateness_series: Vec<u64>,
    pub histograms: BTreeMap<String, Histogram<u64>>,
    /// What the MCAP recorder took, when the run was recorded.
    pub recording: Option<crate::monitor::Recording>,
}

/// `--phase-us` within the period at `rate` (what the plant would refuse), checked up front.
pub fn check_phase(opts: &LoopOptions, rate: f64) -> anyhow::Result<()> {
    plant::runner::schedule_phase_ns(plant::runner::period_ns_at(rate), opts.phase_us).map(drop)
}

/// Runs the floors and the loop once, writing the processes' files to `out_dir`; the loop is
/// recorded to `out_dir/run.mcap` when `record` is set.
pub fn run_once(
    opts: &LoopOptions,
    rate: f64,
    wait: WaitMode,
    out_dir: &Path,
    record: bool,
    progress: bool,
) -> anyhow::Result<LoopRun> {
    if !(rate.is_finite() && rate > 0.0 && rate <= 100_000.0) {
        bail!("--rate {rate}: expected 0 < rate <= 100000 Hz");
    }
    if !(opts.seconds > 0.0 && opts.warmup >= 0.0) {
        bail!("--seconds must be > 0 and --warmup >= 0");
    }
    if opts.probe_floor && wait != WaitMode::Spin {
        bail!("--probe-floor needs --wait spin");
    }
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let binaries = crate::harness::Binaries::locate(crate::harness::Build::WhenStale)?;
    let period_ns = (1e9 / rate).round() as u64;
    let deadline_ns = opts
        .deadline_us
        .map_or(period_ns, |us| (us * 1000.0).round() as u64);
    let ticks = plant::runner::ticks_for("--seconds", opts.seconds, rate)?;
    let warmup_ticks = (opts.warmup * rate).round() as u64;
    let started_utc = report::utc_now();

    let mut granted = Granted {
        rt_priority: opts.rt_priority,
        mlock: opts.mlock,
        cpu_dma_latency_us: opts.cpu_dma_latency,
        ..Granted::default()
    };
    granted.mlock_granted = opts.mlock && crate::rt::try_mlock_all();
    let _dma = opts.cpu_dma_latency.and_then(DmaLatencyGuard::hold);
    granted.cpu_dma_latency_held = _dma.is_some();

    let schedule = orchestrate::Schedule {
        rate,
        wait,
        period_ns,
        warmup_ticks,
        ticks,
    };
    let floors = orchestrate::measure_floors(opts, &schedule, &mut granted, progress)?;
    let mcap = record.then(|| out_dir.join(crate::mcap_record::FILE_NAME));
    let (loop_name, recording) = orchestrate::run_loop(
        opts,
        &schedule,
        &binaries,
        out_dir,
        mcap.as_deref(),
        progress,
    )?;
    let written = collect::read_outputs(out_dir)?;
    let per_tick = analyse_ticks(&written.ticks_csv, warmup_ticks, period_ns, deadline_ns)?;
    let figures = analyse::loop_figures(&per_tick, &written);
    let budget = analyse::budget(&per_tick, &figures, period_ns, deadline_ns);
    let ratios = FloorRatios::of(&figures, &budget, &floors.summaries);
    let paired_floor = if opts.probe_floor {
        paired::paired_floor(
            &per_tick.probe_pairs,
            per_tick.probes_missing,
            opts.probe_slices,
        )
    } else {
        None
    };
    let targets = Targets::of(&figures, &ratios);
    let environment =
        environment::capture(Some(opts.plant_cpu), Some(opts.controller_cpu), granted);
    let histograms = analyse::histograms(&per_tick, &written, &floors);
    let report = LoopReport {
        schema_version: report::SCHEMA_VERSION,
        command: "loop".to_owned(),
        started_utc,
        settings: Settings {
            seconds: opts.seconds,
            warmup_seconds: opts.warmup,
            rate_hz: rate,
            period_ns,
            deadline_ns,
            wait,
            plant_cpu: Some(opts.plant_cpu),
            controller_cpu: Some(opts.controller_cpu),
            rt_priority: opts.rt_priority,
            mlock: opts.mlock,
            loop_name,
        },
        environment,
        warmup: analyse::warmup(opts.warmup, warmup_ticks),
        loop_figures: figures,
        budget,
        floors: floors.summaries,
        ratios,
        targets,
        paired_floor,
        plant_summary: serde_json::to_value(&written.plant_summary)?,
        controller_summary: serde_json::to_value(&written.controller_summary)?,
        files: BTreeMap::new(),
    };
    Ok(LoopRun {
        report,
        lateness_series: per_tick.lateness_series,
        floor_lateness_series: floors.periodic.lateness_series,
        histograms,
        recording,
    })
}

/// Runs `bench loop --slices N` into `out_dir`.
fn run_slices(args: &LoopArgs, out_dir: &Path) -> anyhow::Result<ExitCode> {
    let report = slices::run(&args.opts, args.rate, args.wait, args.slices, out_dir)?;
    println!("{}", report.table());
    timing::write_json(&out_dir.join("slices.json"), &report)?;
    if let Some(json) = &args.outputs.json {
        timing::write_json(json, &report)?;
    }
    println!("wrote {}", out_dir.display());
    Ok(ExitCode::SUCCESS)
}

/// Runs `bench loop`.
pub fn run(args: LoopArgs) -> anyhow::Result<ExitCode> {
    plant::runner::ticks_for("--seconds", args.opts.seconds + args.opts.warmup, args.rate)?;
    check_phase(&args.opts, args.rate)?;
    if args.opts.probe_floor && args.wait != WaitMode::Spin {
        bail!("--probe-floor needs --wait spin");
    }
    if args.slices > 1 {
        if args.with_monitor {
            bail!("--slices and --with-monitor: give one of them");
        }
        slices::slice_options(&args.opts, args.rate, args.slices)?;
        let out_dir = args.outputs.prepare("loop")?;
        return run_slices(&args, &out_dir);
    }
    let out_dir = args.outputs.prepare("loop")?;
    let mut run = run_once(&args.opts, args.rate, args.wait, &out_dir, false, true)?;
    let mut failures = write_outputs(&mut run, &out_dir, args.plots.no_plots);
    if args.with_monitor {
        failures.extend(monitor_compare::run(&args, &run, &out_dir)?);
    }
    if let Some(json) = &args.outputs.json
        && let Err(e) = timing::write_json(json, &run.report)
    {
        failures.push(e.to_string());
    }
    println!("{}", report::table(&run.report));
    if !failures.is_empty() {
        // The run itself is in the table above and in every file that could be written.
        eprintln!("bench loop: error: {}", failures.join("; "));
        return Ok(ExitCode::from(1));
    }
    println!("wrote {}", out_dir.display());
    Ok(ExitCode::SUCCESS)
}
