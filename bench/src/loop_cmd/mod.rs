//! `bench loop`: the floors, then the real loop (`plant run` + `controller run`, real-time
//! clock, pinned), and the report of one against the other.

use plant::runtime::flags::within;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use bus_types::LoopName;
use hdrhistogram::Histogram;
use plant::runner::ClockMode;
use plant::runtime::timing::{self, ControllerSummary, PlantSummary, Role, Stats};

use crate::WaitMode;
use crate::environment::{self, DmaLatencyGuard, Granted};
use crate::floor_periodic::{self, SleepMethod};
use crate::floor_pingpong::{self, PingPongConfig};
use crate::harness::{
    Binaries, Build, ControllerOptions, Launcher, Loop, LoopFlags, Namespace, PlantOptions,
};
use crate::report::{
    self, Budget, FloorRatios, Floors, LoopFigures, LoopReport, Settings, Targets, Warmup,
};
use crate::stats;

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
}

/// Arguments of `bench loop`.
#[derive(Debug, clap::Args)]
pub struct LoopArgs {
    #[command(flatten)]
    pub opts: LoopOptions,
    /// Tick rate [1, 100000] Hz.
    #[arg(long, default_value_t = 1000.0, value_parser = within(1.0, 100_000.0))]
    pub rate: f64,
    /// Wake-up mode of both processes (and of the floors).
    #[arg(long, value_enum, default_value_t = WaitMode::Spin)]
    pub wait: WaitMode,
    /// Also write the JSON report here (it is always written to the output directory).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Output directory (default `out/loop-<UTC timestamp>`).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
}

/// One run of the loop with its floors, and what it recorded beyond the report.
#[derive(Debug)]
pub struct LoopRun {
    pub report: LoopReport,
    pub lateness_series: Vec<u64>,
    pub floor_lateness_series: Vec<u64>,
    pub histograms: BTreeMap<String, Histogram<u64>>,
}

/// Runs the floors and the loop once, writing the processes' files to `out_dir`.
pub fn run_once(
    opts: &LoopOptions,
    rate: f64,
    wait: WaitMode,
    out_dir: &Path,
    progress: bool,
) -> anyhow::Result<LoopRun> {
    if !(rate.is_finite() && rate > 0.0 && rate <= 100_000.0) {
        bail!("--rate {rate}: expected 0 < rate <= 100000 Hz");
    }
    if !(opts.seconds > 0.0 && opts.warmup >= 0.0) {
        bail!("--seconds must be > 0 and --warmup >= 0");
    }
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let binaries = Binaries::locate(Build::WhenStale)?;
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

    // The floors, on the same cores, at the same rate, with the same wake-up.
    let method = SleepMethod::for_wait(wait);
    if let Some(p) = opts.rt_priority {
        granted.rt_priority_granted = crate::rt::try_rt_priority(p);
    }
    let say = |what: &str| {
        if progress {
            eprintln!("bench: {what}");
        }
    };
    say(&format!(
        "periodic floor ({} s + {} s warm-up, {method:?}, cpu {})",
        opts.seconds, opts.warmup, opts.plant_cpu
    ));
    let periodic =
        floor_periodic::measure(method, Some(opts.plant_cpu), period_ns, warmup_ticks, ticks)?;
    let pp_cfg = PingPongConfig {
        wait,
        rate_hz: rate,
        warmup_ticks,
        ticks,
        ping_cpu: Some(opts.plant_cpu),
        pong_cpu: Some(opts.controller_cpu),
        rt_priority: opts.rt_priority,
        mlock: opts.mlock,
    };
    say(&format!(
        "ping-pong floor ({} s, {}, cpus {} <-> {})",
        opts.seconds,
        wait.as_str(),
        opts.plant_cpu,
        opts.controller_cpu
    ));
    let pingpong = floor_pingpong::measure(&pp_cfg)?;
    if opts.rt_priority.is_some() {
        crate::rt::reset_scheduler();
    }
    let floors = Floors {
        periodic: periodic.summary(method, Some(opts.plant_cpu), warmup_ticks),
        pingpong: pingpong.summary(&pp_cfg),
    };

    // The loop.
    say(&format!(
        "loop: plant on cpu {}, controller on cpu {}, {} s + {} s warm-up",
        opts.plant_cpu, opts.controller_cpu, opts.seconds, opts.warmup
    ));
    let ns = Namespace::new("lp")?;
    let loop_name = LoopName::new(&format!("bench-{}", std::process::id()))?;
    let duration = opts.seconds + opts.warmup;
    let launcher = Launcher {
        binaries: &binaries,
        ns: &ns,
        loop_name: loop_name.clone(),
    };
    let flags = LoopFlags {
        wait,
        peer_timeout_s: 10.0,
        rt_priority: opts.rt_priority,
        mlock: opts.mlock,
    };
    let plant_opts = PlantOptions::new(out_dir)
        .clock(ClockMode::Realtime)
        .rate(rate)
        .duration(duration);
    let mut lp = launcher.launch(
        &flags.apply(plant_opts, Some(opts.plant_cpu)),
        &flags.apply(
            ControllerOptions::new(out_dir).preset(&opts.preset),
            Some(opts.controller_cpu),
        ),
    )?;
    wait_for_loop(&mut lp, duration, progress)?;
    drop(launcher);
    drop(ns);

    // Read what they wrote.
    let plant_summary: PlantSummary =
        timing::read_json(&timing::summary_path(out_dir, Role::Plant))
            .context("cannot read the plant's summary")?;
    let controller_summary: ControllerSummary =
        timing::read_json(&timing::summary_path(out_dir, Role::Controller))
            .context("cannot read the controller's summary")?;
    let ticks_csv = std::fs::read_to_string(timing::ticks_path(out_dir))
        .context("cannot read the plant's per-tick file")?;
    let per_tick = analyse_ticks(&ticks_csv, warmup_ticks, period_ns, deadline_ns)?;
    let plant_h = timing::read_interval_log(&timing::histograms_path(out_dir, Role::Plant))
        .unwrap_or_default();
    let controller_h =
        timing::read_interval_log(&timing::histograms_path(out_dir, Role::Controller))
            .unwrap_or_default();
    let from = |map: &BTreeMap<String, Histogram<u64>>, metric: timing::Metric| {
        map.get(metric.name()).map(Stats::of).unwrap_or_default()
    };
    let mut sources = BTreeMap::new();
    for k in [
        "tick_lateness",
        "tick_interval",
        "tick_interval_jitter",
        "round_trip",
    ] {
        sources.insert(
            k.to_owned(),
            "plant-ticks.csv (warm-up excluded)".to_owned(),
        );
    }
    for k in ["state_to_controller", "control_law", "controller_cycle"] {
        sources.insert(
            k.to_owned(),
            "controller-histograms.hlog (whole run)".to_owned(),
        );
    }
    for k in ["command_to_plant", "plant_step"] {
        sources.insert(k.to_owned(), "plant-histograms.hlog (whole run)".to_owned());
    }
    let figures = LoopFigures {
        ticks: per_tick.ticks,
        tick_lateness: Stats::of(&per_tick.lateness),
        tick_interval: Stats::of(&per_tick.interval),
        tick_interval_jitter: Stats::of(&per_tick.jitter),
        state_to_controller: from(&controller_h, timing::Metric::StateToController),
        command_to_plant: from(&plant_h, timing::Metric::CommandToPlant),
        round_trip: Stats::of(&per_tick.round_trip),
        control_law: from(&controller_h, timing::Metric::ControlLaw),
        controller_cycle: from(&controller_h, timing::Metric::ControllerCycle),
        plant_step: from(&plant_h, timing::Metric::PlantStep),
        sources,
    };
    let share = |ns: u64| ns as f64 / period_ns as f64;
    let budget = Budget {
        period_ns,
        deadline_ns,
        control_law_share_p50: share(figures.control_law.p50),
        control_law_share_p99: share(figures.control_law.p99),
        round_trip_share_p50: share(figures.round_trip.p50),
        round_trip_share_p99: share(figures.round_trip.p99),
        misses: per_tick.misses_tick_late + per_tick.misses_missing + per_tick.misses_late,
        misses_tick_late: per_tick.misses_tick_late,
        misses_command_missing: per_tick.misses_missing,
        misses_command_late: per_tick.misses_late,
        miss_share: if per_tick.ticks == 0 {
            0.0
        } else {
            (per_tick.misses_tick_late + per_tick.misses_missing + per_tick.misses_late) as f64
                / per_tick.ticks as f64
        },
        ticks_overrun: per_tick.overrun,
    };
    let ratios = FloorRatios::of(&figures, &budget, &floors);
    let targets = Targets::of(&figures, &ratios);
    let environment =
        environment::capture(Some(opts.plant_cpu), Some(opts.controller_cpu), granted);

    let mut histograms = BTreeMap::new();
    histograms.insert("loop_tick_lateness".to_owned(), per_tick.lateness);
    histograms.insert("loop_tick_interval".to_owned(), per_tick.interval);
    histograms.insert("loop_tick_interval_jitter".to_owned(), per_tick.jitter);
    histograms.insert("loop_round_trip".to_owned(), per_tick.round_trip);
    for (tag, metric, map) in [
        (
            "loop_state_to_controller",
            timing::Metric::StateToController,
            &controller_h,
        ),
        (
            "loop_control_law",
            timing::Metric::ControlLaw,
            &controller_h,
        ),
        (
            "loop_command_to_plant",
            timing::Metric::CommandToPlant,
            &plant_h,
        ),
    ] {
        if let Some(h) = map.get(metric.name()) {
            histograms.insert(tag.to_owned(), h.clone());
        }
    }
    histograms.insert(
        "floor_periodic_lateness".to_owned(),
        periodic.lateness.clone(),
    );
    histograms.insert(
        "floor_periodic_interval".to_owned(),
        periodic.interval.clone(),
    );
    histograms.insert(
        "floor_pingpong_round_trip".to_owned(),
        pingpong.round_trip.clone(),
    );
    histograms.insert(
        "floor_pingpong_ping_to_pong".to_owned(),
        pingpong.ping_to_pong.clone(),
    );
    histograms.insert(
        "floor_pingpong_pong_to_ping".to_owned(),
        pingpong.pong_to_ping.clone(),
    );
    histograms.insert(
        "floor_pingpong_ping_lateness".to_owned(),
        pingpong.ping_ticks.lateness.clone(),
    );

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
            loop_name: loop_name.as_str().to_owned(),
        },
        environment,
        warmup: Warmup {
            seconds: opts.warmup,
            ticks: warmup_ticks,
            excluded_from: [
                "tick_lateness",
                "tick_interval",
                "tick_interval_jitter",
                "round_trip",
                "budget",
                "floors",
            ]
            .map(String::from)
            .to_vec(),
            included_in: [
                "state_to_controller",
                "command_to_plant",
                "control_law",
                "controller_cycle",
                "plant_step",
            ]
            .map(String::from)
            .to_vec(),
        },
        loop_figures: figures,
        budget,
        floors,
        ratios,
        targets,
        plant_summary: serde_json::to_value(&plant_summary)?,
        controller_summary: serde_json::to_value(&controller_summary)?,
        files: BTreeMap::new(),
    };
    Ok(LoopRun {
        report,
        lateness_series: per_tick.lateness_series,
        floor_lateness_series: periodic.lateness_series,
        histograms,
    })
}

/// Waits for the plant to finish (with a progress bar), then for the controller.
fn wait_for_loop(lp: &mut Loop, duration: f64, progress: bool) -> anyhow::Result<()> {
    let bar = if progress && duration >= 3.0 {
        let bar = indicatif::ProgressBar::new((duration * 10.0).ceil() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("  loop [{bar:40}] {elapsed}/{msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_message(format!("{duration:.0}s"));
        Some(bar)
    } else {
        None
    };
    // Peer discovery, start-up and the run itself, with room for a loaded machine.
    let limit = Duration::from_secs_f64(duration + 30.0);
    let plant_status = lp.wait_for_plant(limit, Duration::from_millis(50), |elapsed| {
        if let Some(bar) = &bar {
            bar.set_position((elapsed.as_secs_f64() * 10.0) as u64);
        }
    })?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    lp.check_exits(plant_status)
}

/// What the per-tick file says, warm-up excluded.
#[derive(Debug)]
pub struct PerTick {
    pub ticks: u64,
    pub lateness: Histogram<u64>,
    pub interval: Histogram<u64>,
    pub jitter: Histogram<u64>,
    pub round_trip: Histogram<u64>,
    pub lateness_series: Vec<u64>,
    pub misses_tick_late: u64,
    pub misses_missing: u64,
    pub misses_late: u64,
    pub overrun: u64,
}

/// Analyses `plant-ticks.csv` ([`timing::TICKS_HEADER`]): rows with `seq >= 1 + warmup`
/// (row 0 is the initial state, before any tick) and a deadline are ticks. A tick misses its
/// deadline when the command answering its state was not received by `deadline_ns` after the
/// tick's own deadline; the cause is the tick itself (it started `deadline_ns` or more late),
/// a missing command, or a late one.
pub fn analyse_ticks(
    csv: &str,
    warmup_ticks: u64,
    period_ns: u64,
    deadline_ns: u64,
) -> anyhow::Result<PerTick> {
    let mut lines = csv.lines();
    let header = lines.next().context("the per-tick file is empty")?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let col = |name: &str| {
        cols.iter()
            .position(|c| *c == name)
            .with_context(|| format!("the per-tick file has no column {name:?}"))
    };
    let (c_seq, c_deadline, c_wake, c_pub, c_recv, c_cseq) = (
        col("seq")?,
        col("deadline_ns")?,
        col("wake_ns")?,
        col("state_published_ns")?,
        col("command_received_ns")?,
        col("command_seq")?,
    );
    let mut out = PerTick {
        ticks: 0,
        lateness: stats::histogram(),
        interval: stats::histogram(),
        jitter: stats::histogram(),
        round_trip: stats::histogram(),
        lateness_series: Vec::new(),
        misses_tick_late: 0,
        misses_missing: 0,
        misses_late: 0,
        overrun: 0,
    };
    let mut previous_wake: Option<u64> = None;
    for (i, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let get = |c: usize| -> anyhow::Result<i128> {
            f.get(c)
                .and_then(|v| v.trim().parse::<i128>().ok())
                .with_context(|| format!("per-tick file, line {}: bad field {c}", i + 2))
        };
        let seq = get(c_seq)? as u64;
        let deadline = get(c_deadline)? as u64;
        let wake = get(c_wake)? as u64;
        let published = get(c_pub)? as u64;
        let received = get(c_recv)? as u64;
        let command_seq = get(c_cseq)?;
        if seq == 0 || deadline == 0 {
            previous_wake = Some(wake);
            continue;
        }
        if seq <= warmup_ticks {
            previous_wake = Some(wake);
            continue;
        }
        out.ticks += 1;
        let lateness = wake.saturating_sub(deadline);
        stats::record(&mut out.lateness, lateness);
        out.lateness_series.push(lateness);
        if lateness >= period_ns {
            out.overrun += 1;
        }
        if let Some(prev) = previous_wake {
            let interval = wake.saturating_sub(prev);
            stats::record(&mut out.interval, interval);
            stats::record(&mut out.jitter, interval.abs_diff(period_ns));
        }
        previous_wake = Some(wake);
        let answered = received > 0 && command_seq == seq as i128;
        if answered {
            stats::record(&mut out.round_trip, received.saturating_sub(published));
        }
        if lateness >= deadline_ns {
            out.misses_tick_late += 1;
        } else if !answered {
            out.misses_missing += 1;
        } else if received > deadline + deadline_ns {
            out.misses_late += 1;
        }
    }
    Ok(out)
}

/// The default output directory of a command: `out/<command>-<UTC timestamp>`.
pub fn default_out_dir(command: &str) -> PathBuf {
    PathBuf::from("out").join(format!("{command}-{}", report::stamp()))
}

/// Creates the output directory and proves it and `--json` writable, before any work: a bad
/// path is refused in one line now, not after the floors and the run.
pub fn prepare_outputs(out_dir: &Path, json: Option<&Path>) -> anyhow::Result<()> {
    plant::runtime::output::probe_dir(out_dir)
        .with_context(|| format!("--out-dir {}", out_dir.display()))?;
    if let Some(json) = json {
        plant::runtime::output::probe_file(json)
            .with_context(|| format!("--json {}", json.display()))?;
    }
    Ok(())
}

/// Writes the report, the harness's histograms and (unless `no_plots`) the plots.
/// Writes the bench's own files beside the processes'; every one is tried whatever happened
/// to the others, and the failures (each naming its file) are returned.
pub fn write_outputs(run: &mut LoopRun, out_dir: &Path, no_plots: bool) -> Vec<String> {
    let mut failures = Vec::new();
    let mut note = |result: anyhow::Result<()>| {
        if let Err(e) = result {
            failures.push(format!("{e:#}"));
        }
    };
    let hlog = out_dir.join("bench-histograms.hlog");
    let tagged: Vec<(&str, &Histogram<u64>)> = run
        .histograms
        .iter()
        .map(|(k, v)| (k.as_str(), v))
        .collect();
    note(
        report::write_interval_log(
            &hlog,
            "bench loop: loop figures (warm-up excluded where the report says so) and floors, ns",
            Duration::from_secs_f64(run.report.settings.seconds),
            &tagged,
        )
        .map_err(anyhow::Error::from),
    );
    let files = &mut run.report.files;
    files.insert("report".into(), "report.json".into());
    files.insert("bench_histograms".into(), "bench-histograms.hlog".into());
    files.insert("plant_histograms".into(), "plant-histograms.hlog".into());
    files.insert(
        "controller_histograms".into(),
        "controller-histograms.hlog".into(),
    );
    files.insert("plant_ticks".into(), "plant-ticks.csv".into());
    files.insert("plant_summary".into(), "plant-summary.json".into());
    files.insert(
        "controller_summary".into(),
        "controller-summary.json".into(),
    );
    if !no_plots {
        let percentiles = out_dir.join("latency-percentiles.png");
        let curves: Vec<(&str, &Histogram<u64>)> = [
            ("loop round trip", "loop_round_trip"),
            ("ping-pong round trip (floor)", "floor_pingpong_round_trip"),
            ("loop tick lateness", "loop_tick_lateness"),
            ("periodic lateness (floor)", "floor_periodic_lateness"),
            ("loop control law", "loop_control_law"),
        ]
        .iter()
        .filter_map(|(label, tag)| run.histograms.get(*tag).map(|h| (*label, h)))
        .collect();
        note(
            crate::plot::percentile_plot(
                &percentiles,
                "Latency by percentile: loop vs floors",
                &curves,
            )
            .with_context(|| format!("cannot write {}", percentiles.display())),
        );
        files.insert("plot_percentiles".into(), "latency-percentiles.png".into());
        let lateness = out_dir.join("lateness-over-time.png");
        note(
            crate::plot::lateness_over_time(
                &lateness,
                run.report.settings.period_ns,
                &[
                    ("loop tick lateness", &run.lateness_series),
                    ("periodic floor lateness", &run.floor_lateness_series),
                ],
            )
            .with_context(|| format!("cannot write {}", lateness.display())),
        );
        files.insert("plot_lateness".into(), "lateness-over-time.png".into());
    }
    note(
        timing::write_json(&out_dir.join("report.json"), &run.report).map_err(anyhow::Error::from),
    );
    failures
}

/// Runs `bench loop`.
pub fn run(args: LoopArgs) -> anyhow::Result<ExitCode> {
    plant::runner::ticks_for("--seconds", args.opts.seconds + args.opts.warmup, args.rate)?;
    let out_dir = args
        .out_dir
        .clone()
        .unwrap_or_else(|| default_out_dir("loop"));
    prepare_outputs(&out_dir, args.json.as_deref())?;
    let mut run = run_once(&args.opts, args.rate, args.wait, &out_dir, true)?;
    let mut failures = write_outputs(&mut run, &out_dir, args.no_plots);
    if let Some(json) = &args.json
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

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 1_000_000;

    /// A per-tick file of `n` ticks, every answer 5 us after its state, with `edit` applied.
    fn ticks_csv(n: u64, edit: impl Fn(u64, &mut [i128; 7])) -> String {
        let mut out = String::from(timing::TICKS_HEADER);
        out.push('\n');
        let t0 = 1_000_000_000u64;
        for seq in 0..=n {
            let deadline = t0 + seq * P;
            let wake = deadline + 50_000;
            let published = wake + 2_000;
            let mut row = [
                seq as i128,
                deadline as i128,
                wake as i128,
                published as i128,
                (published + 5_000) as i128,
                seq as i128,
                0,
            ];
            edit(seq, &mut row);
            let fields: Vec<String> = row.iter().map(|v| v.to_string()).collect();
            out.push_str(&fields.join(","));
            out.push('\n');
        }
        out
    }

    #[test]
    fn an_on_time_run_has_no_misses_and_exact_figures() {
        let t = analyse_ticks(&ticks_csv(1000, |_, _| {}), 100, P, P).unwrap();
        assert_eq!(t.ticks, 900);
        let l = Stats::of(&t.lateness);
        assert!(l.p50.abs_diff(50_000) <= 50 && l.max.abs_diff(50_000) <= 50);
        let r = Stats::of(&t.round_trip);
        assert_eq!(r.n, 900);
        assert!(r.min.abs_diff(5_000) <= 5 && r.max.abs_diff(5_000) <= 5);
        assert_eq!(t.misses_tick_late + t.misses_missing + t.misses_late, 0);
    }

    #[test]
    fn a_skipped_tick_and_bad_answers_are_counted_with_their_causes() {
        let csv = ticks_csv(1000, |seq, row| match seq {
            // The plant woke 1.5 periods late for tick 500: a miss caused by the tick.
            500 => {
                row[2] = row[1] + (P + P / 2) as i128;
                row[3] = row[2] + 1_000;
                row[4] = row[3] + 5_000;
            }
            // No answer to state 600.
            600 => {
                row[4] = 0;
                row[5] = -1;
            }
            // The answer to state 700 came 1.2 periods after the tick's deadline.
            700 => row[4] = row[1] + (P + P / 5) as i128,
            _ => {}
        });
        let t = analyse_ticks(&csv, 10, P, P).unwrap();
        assert_eq!(t.ticks, 990);
        assert_eq!(t.misses_tick_late, 1);
        assert_eq!(t.misses_missing, 1);
        assert_eq!(t.misses_late, 1);
        assert_eq!(t.overrun, 1);
        // The skipped tick is recorded with its true lateness, not dropped.
        assert_eq!(t.lateness.len(), 990);
        assert_eq!(Stats::of(&t.round_trip).n, 989);
    }

    #[test]
    fn warm_up_ticks_are_excluded() {
        let csv = ticks_csv(100, |seq, row| {
            if seq <= 20 {
                row[2] = row[1] + 5 * P as i128;
            }
        });
        let t = analyse_ticks(&csv, 20, P, P).unwrap();
        assert_eq!(t.ticks, 80);
        assert_eq!(t.overrun, 0);
    }

    #[test]
    fn a_file_without_a_needed_column_is_refused() {
        let err = analyse_ticks("seq,wake_ns\n1,2\n", 0, P, P).unwrap_err();
        assert!(err.to_string().contains("deadline_ns"), "{err}");
    }
}
