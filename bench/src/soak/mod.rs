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

use plant::runtime::flags::within;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{ExitCode, ExitStatus};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use bus_types::LoopName;
use plant::runner::{ClockMode, MAX_TICKS};
use plant::runtime::stream::TickRecord;
use plant::runtime::timing::{
    self, ControllerCounters, ControllerSummary, Outcome, PlantCounters, PlantSummary, Role, Stats,
};
use serde::{Deserialize, Serialize};

use crate::WaitMode;
use crate::environment::{self, Environment, Granted};
use crate::harness::{
    Binaries, Build, ControllerOptions, Launcher, Loop, LoopFlags, Namespace, PlantOptions,
};
use crate::report;
use crate::stats::fmt_us;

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
    /// Also write the JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Output directory (default `out/soak-<UTC timestamp>`).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// No progress lines.
    #[arg(long)]
    pub quiet: bool,
    /// Seconds of each floor (bare periodic loop, raw iceoryx2 ping-pong) measured before the
    /// soak on the same cores, rate, wake-up and priority (0 = none) [0, 3600] s.
    #[arg(long, default_value_t = 30.0, value_parser = within(0.0, 3600.0))]
    pub floor_s: f64,
}

/// One process's memory from `/proc/<pid>/status`, KiB.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ProcMem {
    pub rss_kib: u64,
    pub hwm_kib: u64,
    pub size_kib: u64,
    pub rss_anon_kib: u64,
    pub rss_file_kib: u64,
    pub rss_shmem_kib: u64,
}

impl ProcMem {
    /// Parses the text of `/proc/<pid>/status`; `None` without a `VmRSS` line (a zombie, a
    /// kernel thread).
    pub fn parse(status: &str) -> Option<Self> {
        let mut out = Self::default();
        let mut rss_seen = false;
        for line in status.lines() {
            let Some((key, value)) = line.split_once(':') else {
                continue;
            };
            let slot = match key {
                "VmRSS" => {
                    rss_seen = true;
                    &mut out.rss_kib
                }
                "VmHWM" => &mut out.hwm_kib,
                "VmSize" => &mut out.size_kib,
                "RssAnon" => &mut out.rss_anon_kib,
                "RssFile" => &mut out.rss_file_kib,
                "RssShmem" => &mut out.rss_shmem_kib,
                _ => continue,
            };
            *slot = value
                .split_whitespace()
                .next()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
        }
        rss_seen.then_some(out)
    }

    /// Reads `/proc/<pid>/status`.
    pub fn read(pid: u32) -> Option<Self> {
        std::fs::read_to_string(format!("/proc/{pid}/status"))
            .ok()
            .as_deref()
            .and_then(Self::parse)
    }
}

/// One sample of both processes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemSample {
    /// Seconds since the processes were started.
    pub t_s: f64,
    /// CLOCK_MONOTONIC, ns (the clock of the summaries' `started_ns` / `ended_ns`).
    pub mono_ns: u64,
    pub plant: Option<ProcMem>,
    pub controller: Option<ProcMem>,
}

/// One process's memory over the loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemFigures {
    /// Samples taken while the plant's loop ran.
    pub samples_in_loop: usize,
    /// The baseline: the first sample at or after the warm-up (seconds into the loop).
    pub after_warmup_t_s: Option<f64>,
    pub after_warmup: Option<ProcMem>,
    /// The last sample in the loop.
    pub end_t_s: Option<f64>,
    pub end: Option<ProcMem>,
    /// RSS at the end minus RSS after the warm-up, KiB.
    pub growth_kib: Option<i64>,
    /// Least-squares slope of RSS over the samples from the baseline to the end, KiB/min.
    pub slope_kib_per_min: Option<f64>,
    pub slope_samples: usize,
    /// Lowest and highest RSS from the baseline to the end, KiB.
    pub min_rss_kib: Option<u64>,
    pub max_rss_kib: Option<u64>,
    /// Highest VmHWM of any sample (the whole process life, start-up included), KiB.
    pub peak_hwm_kib: Option<u64>,
}

/// Least-squares slope of `y` over `x`; `None` with fewer than two distinct `x`.
pub fn slope(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// The memory figures of one process from its samples in the loop (`t` seconds into the loop,
/// ascending), with the baseline at the first sample at or after `warmup_s` (or the first
/// sample when none is). `peak_hwm_kib` is the highest VmHWM of `all`.
pub fn mem_figures(in_loop: &[(f64, ProcMem)], warmup_s: f64, all: &[ProcMem]) -> MemFigures {
    let start = in_loop
        .iter()
        .position(|(t, _)| *t >= warmup_s)
        .unwrap_or(0);
    let window = in_loop.get(start..).unwrap_or(&[]);
    let first = window.first();
    let last = window.last();
    let points: Vec<(f64, f64)> = window
        .iter()
        .map(|(t, m)| (t / 60.0, m.rss_kib as f64))
        .collect();
    MemFigures {
        samples_in_loop: in_loop.len(),
        after_warmup_t_s: first.map(|s| s.0),
        after_warmup: first.map(|s| s.1),
        end_t_s: last.map(|s| s.0),
        end: last.map(|s| s.1),
        growth_kib: first
            .zip(last)
            .map(|(a, b)| b.1.rss_kib as i64 - a.1.rss_kib as i64),
        slope_kib_per_min: slope(&points),
        slope_samples: points.len(),
        min_rss_kib: window.iter().map(|s| s.1.rss_kib).min(),
        max_rss_kib: window.iter().map(|s| s.1.rss_kib).max(),
        peak_hwm_kib: all.iter().map(|m| m.hwm_kib).max(),
    }
}

/// What the plant's per-tick log (`plant::runtime::stream::TickRecord`, one per state) accounts for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogFigures {
    /// `size_of::<TickRecord>()`.
    pub record_bytes: u64,
    /// Records allocated: planned ticks + 1.
    pub records: u64,
    pub total_kib: f64,
    /// Ticks between the plant's after-warm-up sample and its end sample.
    pub ticks_in_window: u64,
    /// The growth the log would show in that window had its pages been touched as it fills
    /// (`ticks_in_window x record_bytes`), KiB.
    pub growth_if_touched_as_filled_kib: f64,
    /// The growth the log is expected to show in the loop as the plant allocates it, KiB: 0,
    /// `PlantLoop::new` fills the whole log (`vec![TickRecord::default(); ticks + 1]`) before
    /// the loop starts, so all of it is already in the baseline.
    pub expected_growth_kib: f64,
    /// The plant's RSS after the warm-up is at least the log's size (the log is resident).
    pub resident_in_baseline: Option<bool>,
}

/// What was asked for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoakSettings {
    pub duration_s: f64,
    pub rate_hz: f64,
    pub planned_ticks: u64,
    pub wait: WaitMode,
    pub plant_cpu: Option<usize>,
    pub controller_cpu: Option<usize>,
    pub rt_priority: Option<i32>,
    pub mlock: bool,
    pub preset: String,
    pub loop_name: String,
    pub iox_prefix: String,
}

/// The memory section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemoryReport {
    pub warmup_s: f64,
    pub sample_interval_s: f64,
    /// Samples taken over the whole run (start-up and shut-down included; all in
    /// `soak-memory.csv`).
    pub samples: usize,
    /// The plant's loop window the figures use (CLOCK_MONOTONIC ns), when its summary was read.
    pub loop_started_ns: Option<u64>,
    pub loop_ended_ns: Option<u64>,
    pub plant: MemFigures,
    pub controller: MemFigures,
    pub plant_log: LogFigures,
}

/// The plant's side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantPart {
    pub outcome: Outcome,
    pub error: Option<String>,
    pub last_seq: u64,
    pub steps_per_s: f64,
    pub rt_priority_granted: bool,
    pub mlock_granted: bool,
    pub counters: PlantCounters,
    /// Data rows of `plant-trajectory.csv` and `plant-ticks.csv`.
    pub trajectory_rows: Option<u64>,
    pub ticks_rows: Option<u64>,
    /// The `seq` column of `plant-ticks.csv` is 0, 1, ..., in order.
    pub ticks_seq_in_order: Option<bool>,
}

/// The controller's side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerPart {
    pub outcome: Outcome,
    pub error: Option<String>,
    pub first_seq: Option<u64>,
    pub last_seq: Option<u64>,
    pub rt_priority_granted: bool,
    pub mlock_granted: bool,
    pub counters: ControllerCounters,
}

/// The result of one invariant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Check {
    #[serde(rename = "ok")]
    Ok,
    #[serde(rename = "VIOLATED")]
    Violated,
    /// Does not apply to this run (see the note).
    #[serde(rename = "n/a")]
    NotApplicable,
}

impl Check {
    fn of(holds: bool) -> Self {
        if holds { Check::Ok } else { Check::Violated }
    }

    /// `ok`, `VIOLATED` or `n/a`.
    pub const fn as_str(self) -> &'static str {
        match self {
            Check::Ok => "ok",
            Check::Violated => "VIOLATED",
            Check::NotApplicable => "n/a",
        }
    }
}

/// One accounting invariant: what it says, the numbers it compared, and whether it held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Invariant {
    pub name: String,
    pub values: String,
    pub status: Check,
}

/// `soak-summary.json` (and `--json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoakReport {
    pub schema_version: u32,
    pub command: String,
    pub started_utc: String,
    /// Every invariant held and both processes completed.
    pub ok: bool,
    /// Processes that failed, files that could not be read.
    pub failures: Vec<String>,
    pub settings: SoakSettings,
    pub environment: Environment,
    pub memory: MemoryReport,
    pub plant: Option<PlantPart>,
    pub controller: Option<ControllerPart>,
    /// Percentiles from the summaries (ns), keyed by metric, each from the process that
    /// observes it ([`TIMING_ROWS`]).
    pub timing: BTreeMap<String, Stats>,
    /// The floors measured before the soak (`--floor-s`), to read the timing against.
    #[serde(default)]
    pub floors: Option<crate::report::Floors>,
    pub invariants: Vec<Invariant>,
    pub files: BTreeMap<String, String>,
}

/// The metrics of the timing table and the process each is taken from.
pub const TIMING_ROWS: [(&str, Role); 8] = [
    ("tick_lateness", Role::Plant),
    ("tick_interval", Role::Plant),
    ("round_trip", Role::Plant),
    ("state_to_controller", Role::Controller),
    ("command_to_plant", Role::Plant),
    ("control_law", Role::Controller),
    ("controller_cycle", Role::Controller),
    ("plant_step", Role::Plant),
];

/// The numeric counters of a summary as `(name, value)`, in name order (from their serde
/// form, so a counter added to the plant or the controller is listed without a change here).
pub fn counter_fields<T: Serialize>(counters: &T) -> Vec<(String, u64)> {
    match serde_json::to_value(counters) {
        Ok(serde_json::Value::Object(map)) => map
            .into_iter()
            .filter_map(|(k, v)| v.as_u64().map(|n| (k, n)))
            .collect(),
        _ => Vec::new(),
    }
}

/// Whether a plant counter is one cause of `missed` (every `missed_*`, and the answers the
/// actuator-path fault dropped).
pub fn is_miss_cause(name: &str) -> bool {
    name.starts_with("missed_") || name == "fault_commands_dropped"
}

/// The miss causes of the plant's counters, `(name, count)`.
pub fn miss_causes(c: &PlantCounters) -> Vec<(String, u64)> {
    counter_fields(c)
        .into_iter()
        .filter(|(k, _)| is_miss_cause(k))
        .collect()
}

/// The accounting invariants between the plant's counters, the controller's, and the plant's
/// files, for `planned` ticks.
pub fn invariants(planned: u64, p: &PlantPart, c: &ControllerPart) -> Vec<Invariant> {
    let pc = &p.counters;
    let cc = &c.counters;
    let mut out = Vec::new();
    let mut add = |name: &str, values: String, status: Check| {
        out.push(Invariant {
            name: name.to_owned(),
            values,
            status,
        });
    };
    add(
        "plant answered + missed == ticks",
        format!("{} + {} == {}", pc.answered, pc.missed, pc.ticks),
        Check::of(pc.answered + pc.missed == pc.ticks),
    );
    let causes = miss_causes(pc);
    let terms: Vec<String> = causes.iter().map(|(_, n)| n.to_string()).collect();
    add(
        "plant missed == sum of its causes",
        format!("{} == {}", pc.missed, terms.join(" + ")),
        Check::of(pc.missed == causes.iter().map(|(_, n)| n).sum::<u64>()),
    );
    add(
        "plant ticks == planned ticks",
        format!("{} == {planned}", pc.ticks),
        Check::of(pc.ticks == planned),
    );
    add(
        "plant states_published == ticks + 1",
        format!("{} == {} + 1", pc.states_published, pc.ticks),
        Check::of(pc.states_published == pc.ticks + 1),
    );
    match p.trajectory_rows {
        Some(rows) => add(
            "plant-trajectory.csv rows == ticks + 1",
            format!("{rows} == {} + 1", pc.ticks),
            Check::of(rows == pc.ticks + 1),
        ),
        None => add(
            "plant-trajectory.csv rows == ticks + 1",
            "file not read".into(),
            Check::Violated,
        ),
    }
    match (p.ticks_rows, p.ticks_seq_in_order) {
        (Some(rows), Some(in_order)) => add(
            "plant-ticks.csv rows == ticks + 1, seq 0..=ticks in order",
            format!(
                "{rows} == {} + 1, {}",
                pc.ticks,
                if in_order { "in order" } else { "NOT in order" }
            ),
            Check::of(rows == pc.ticks + 1 && in_order),
        ),
        _ => add(
            "plant-ticks.csv rows == ticks + 1, seq 0..=ticks in order",
            "file not read".into(),
            Check::Violated,
        ),
    }
    let name = "controller states_received + state_seq_gaps == last_seq - first_seq + 1";
    match (c.first_seq, c.last_seq) {
        _ if cc.state_seq_regressions > 0 => add(
            name,
            format!(
                "{} regressions: counted from the last restart only",
                cc.state_seq_regressions
            ),
            Check::NotApplicable,
        ),
        (Some(first), Some(last)) => add(
            name,
            format!(
                "{} + {} == {last} - {first} + 1",
                cc.states_received, cc.state_seq_gaps
            ),
            Check::of(last >= first && cc.states_received + cc.state_seq_gaps == last - first + 1),
        ),
        _ => add(name, "no state received".into(), Check::Violated),
    }
    add(
        "controller commands_published == states_received",
        format!("{} == {}", cc.commands_published, cc.states_received),
        Check::of(cc.commands_published == cc.states_received),
    );
    add(
        "plant answered <= controller commands_published",
        format!("{} <= {}", pc.answered, cc.commands_published),
        Check::of(pc.answered <= cc.commands_published),
    );
    add(
        "plant commands_received <= controller commands_published",
        format!("{} <= {}", pc.commands_received, cc.commands_published),
        Check::of(pc.commands_received <= cc.commands_published),
    );
    add(
        "controller states_received <= plant states_published",
        format!("{} <= {}", cc.states_received, pc.states_published),
        Check::of(cc.states_received <= pc.states_published),
    );
    add(
        "controller answered END_OF_RUN, last_seq == plant last_seq",
        format!(
            "end_of_run {}, {} == {}",
            cc.end_of_run,
            c.last_seq
                .map_or_else(|| "none".to_owned(), |s| s.to_string()),
            p.last_seq
        ),
        Check::of(cc.end_of_run && c.last_seq == Some(p.last_seq)),
    );
    out
}

/// Data rows of a CSV with a header, and whether its first column is 0, 1, 2, ... in order.
fn csv_rows(path: &Path) -> anyhow::Result<(u64, bool)> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut rows = 0u64;
    let mut in_order = true;
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("cannot read {}", path.display()))?;
        if i == 0 || line.trim().is_empty() {
            continue;
        }
        let first = line.split(',').next().unwrap_or("").trim();
        in_order &= first.parse::<u64>().ok() == Some(rows);
        rows += 1;
    }
    Ok((rows, in_order))
}

/// The CPUs this process may run on.
fn cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Runs `bench soak`.
pub fn run(args: SoakArgs) -> anyhow::Result<ExitCode> {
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
    let two = cpus() >= 2;
    let plant_cpu = args.plant_cpu.or(two.then_some(0));
    let controller_cpu = args.controller_cpu.or(two.then_some(1));
    let out_dir = args
        .out_dir
        .clone()
        .unwrap_or_else(|| crate::loop_cmd::default_out_dir("soak"));
    crate::loop_cmd::prepare_outputs(&out_dir, args.json.as_deref())?;
    let binaries = Binaries::locate(Build::WhenStale)?;
    let started_utc = report::utc_now();
    let ns = Namespace::new("sk")?;
    let loop_name = LoopName::new(&format!("soak-{}", std::process::id()))?;
    let settings = SoakSettings {
        duration_s,
        rate_hz: args.rate,
        planned_ticks,
        wait: args.wait,
        plant_cpu,
        controller_cpu,
        rt_priority: args.rt_priority,
        mlock: args.mlock,
        preset: args.preset.clone(),
        loop_name: loop_name.as_str().to_owned(),
        iox_prefix: ns.prefix.clone(),
    };
    let cpu_name =
        |c: Option<usize>| c.map_or_else(|| "unpinned".to_owned(), |c| format!("cpu {c}"));
    eprintln!(
        "bench soak: {duration_s} s real time at {} Hz ({planned_ticks} ticks), wait {}, plant {}, controller {}",
        args.rate,
        args.wait.as_str(),
        cpu_name(plant_cpu),
        cpu_name(controller_cpu)
    );
    if !(args.floor_s.is_finite() && args.floor_s >= 0.0) {
        bail!("--floor-s {}: must be 0 or more", args.floor_s);
    }
    let floors = if args.floor_s > 0.0 {
        if !args.quiet {
            eprintln!(
                "bench soak: floors first, {} s each (bare periodic loop, raw iceoryx2 ping-pong)",
                args.floor_s
            );
        }
        Some(crate::floors_cmd::measure_floors(
            args.floor_s,
            args.rate,
            args.wait,
            plant_cpu,
            controller_cpu,
            args.rt_priority,
            args.mlock,
        )?)
    } else {
        None
    };
    let flags = LoopFlags {
        wait: args.wait,
        peer_timeout_s: 10.0,
        rt_priority: args.rt_priority,
        mlock: args.mlock,
    };
    let launcher = Launcher {
        binaries: &binaries,
        ns: &ns,
        loop_name,
    };
    let plant_opts = PlantOptions::new(&out_dir)
        .clock(ClockMode::Realtime)
        .rate(args.rate)
        .duration(duration_s);
    let Loop {
        mut plant,
        mut controller,
    } = launcher.launch(
        &flags.apply(plant_opts, plant_cpu),
        &flags.apply(
            ControllerOptions::new(&out_dir).preset(&args.preset),
            controller_cpu,
        ),
    )?;

    // Sample both processes once a second until the plant exits.
    let started = Instant::now();
    let limit = Duration::from_secs_f64(duration_s + 60.0);
    let mut samples: Vec<MemSample> = Vec::with_capacity(duration_s as usize + 128);
    let mut next_sample = Duration::ZERO;
    let mut next_progress = PROGRESS_EVERY_S;
    let mut controller_status: Option<ExitStatus> = None;
    let mut failures: Vec<String> = Vec::new();
    let plant_status = loop {
        let elapsed = started.elapsed();
        if elapsed >= next_sample {
            // Neither child is reaped before it is sampled, so both pids are still theirs
            // (an exited, unreaped child has no VmRSS line and samples as `None`).
            let sample = MemSample {
                t_s: elapsed.as_secs_f64(),
                mono_ns: timing::monotonic_ns(),
                plant: plant.id().and_then(ProcMem::read),
                controller: if controller_status.is_none() {
                    controller.id().and_then(ProcMem::read)
                } else {
                    None
                },
            };
            samples.push(sample);
            while next_sample <= elapsed {
                next_sample += SAMPLE_INTERVAL;
            }
            if !args.quiet && sample.t_s >= next_progress {
                next_progress += PROGRESS_EVERY_S;
                let rss = |m: Option<ProcMem>| {
                    m.map_or_else(|| "-".to_owned(), |m| format!("{} KiB", m.rss_kib))
                };
                eprintln!(
                    "  soak {:>5.0}/{duration_s:.0} s  plant RSS {}  controller RSS {}",
                    sample.t_s,
                    rss(sample.plant),
                    rss(sample.controller)
                );
            }
        }
        if let Some(status) = plant.try_wait()? {
            break Some(status);
        }
        if controller_status.is_none()
            && let Some(status) = controller.try_wait()?
        {
            controller_status = Some(status);
            if !status.success() {
                failures.push(format!("the controller exited early ({status})"));
                plant.terminate();
                break plant.wait_timeout(Duration::from_secs(10))?;
            }
        }
        if started.elapsed() > limit {
            failures.push(format!(
                "the plant did not finish within {} s; stopped with SIGTERM",
                limit.as_secs()
            ));
            plant.terminate();
            break plant.wait_timeout(Duration::from_secs(10))?;
        }
        let to_next = next_sample.saturating_sub(started.elapsed());
        std::thread::sleep(to_next.clamp(Duration::from_millis(1), Duration::from_millis(50)));
    };
    let controller_status = match controller_status {
        Some(s) => Some(s),
        None => controller.wait_or_terminate(Duration::from_secs(10))?,
    };
    if !plant_status.is_some_and(|s| s.success()) {
        failures.push(format!("the plant failed ({plant_status:?})"));
        eprintln!("bench soak: plant stderr:\n{}", plant.stderr_text());
    }
    if !controller_status.is_some_and(|s| s.success()) {
        failures.push(format!("the controller failed ({controller_status:?})"));
        eprintln!(
            "bench soak: controller stderr:\n{}",
            controller.stderr_text()
        );
    }
    drop(controller);
    drop(plant);
    drop(ns);

    // What the processes wrote.
    let ps: Option<PlantSummary> =
        match timing::read_json(&timing::summary_path(&out_dir, Role::Plant)) {
            Ok(s) => Some(s),
            Err(e) => {
                failures.push(format!("cannot read the plant's summary: {e}"));
                None
            }
        };
    let cs: Option<ControllerSummary> =
        match timing::read_json(&timing::summary_path(&out_dir, Role::Controller)) {
            Ok(s) => Some(s),
            Err(e) => {
                failures.push(format!("cannot read the controller's summary: {e}"));
                None
            }
        };
    let plant_part = ps.as_ref().map(|ps| {
        let traj = csv_rows(&timing::trajectory_path(&out_dir));
        let ticks = csv_rows(&timing::ticks_path(&out_dir));
        if let Err(e) = &traj {
            failures.push(format!("{e:#}"));
        }
        if let Err(e) = &ticks {
            failures.push(format!("{e:#}"));
        }
        PlantPart {
            outcome: ps.run.outcome,
            error: ps.run.error.clone(),
            last_seq: ps.last_seq,
            steps_per_s: ps.steps_per_s,
            rt_priority_granted: ps.run.rt_priority_granted,
            mlock_granted: ps.run.mlock_granted,
            counters: ps.counters,
            trajectory_rows: traj.as_ref().ok().map(|r| r.0),
            ticks_rows: ticks.as_ref().ok().map(|r| r.0),
            ticks_seq_in_order: ticks.as_ref().ok().map(|r| r.1),
        }
    });
    let controller_part = cs.as_ref().map(|cs| ControllerPart {
        outcome: cs.run.outcome,
        error: cs.run.error.clone(),
        first_seq: cs.first_seq,
        last_seq: cs.last_seq,
        rt_priority_granted: cs.run.rt_priority_granted,
        mlock_granted: cs.run.mlock_granted,
        counters: cs.counters,
    });
    for (who, outcome) in [
        ("plant", plant_part.as_ref().map(|p| p.outcome)),
        ("controller", controller_part.as_ref().map(|c| c.outcome)),
    ] {
        if let Some(o) = outcome
            && o != Outcome::Completed
        {
            failures.push(format!("the {who}'s run ended {o:?}, not completed"));
        }
    }

    // Memory over the plant's loop.
    let window = ps.as_ref().map(|ps| (ps.run.started_ns, ps.run.ended_ns));
    let loop_start_ns = window.map_or_else(|| samples.first().map_or(0, |s| s.mono_ns), |w| w.0);
    let in_window = |s: &MemSample| window.is_none_or(|(a, b)| s.mono_ns >= a && s.mono_ns <= b);
    let loop_t = |s: &MemSample| (s.mono_ns as f64 - loop_start_ns as f64) / 1e9;
    let warmup_s = if duration_s >= 2.0 * WARMUP_S {
        WARMUP_S
    } else {
        0.0
    };
    let series = |pick: &dyn Fn(&MemSample) -> Option<ProcMem>| {
        let in_loop: Vec<(f64, ProcMem)> = samples
            .iter()
            .filter(|s| in_window(s))
            .filter_map(|s| pick(s).map(|m| (loop_t(s), m)))
            .collect();
        let all: Vec<ProcMem> = samples.iter().filter_map(pick).collect();
        mem_figures(&in_loop, warmup_s, &all)
    };
    let plant_mem = series(&|s| s.plant);
    let controller_mem = series(&|s| s.controller);
    let record_bytes = std::mem::size_of::<TickRecord>() as u64;
    let records = planned_ticks + 1;
    let ticks_in_window = match (plant_mem.after_warmup_t_s, plant_mem.end_t_s) {
        (Some(a), Some(b)) => ((b - a).max(0.0) * args.rate).round() as u64,
        _ => 0,
    };
    let total_kib = (records * record_bytes) as f64 / 1024.0;
    let plant_log = LogFigures {
        record_bytes,
        records,
        total_kib,
        ticks_in_window,
        growth_if_touched_as_filled_kib: (ticks_in_window * record_bytes) as f64 / 1024.0,
        expected_growth_kib: 0.0,
        resident_in_baseline: plant_mem
            .after_warmup
            .map(|m| m.rss_kib as f64 >= total_kib),
    };

    // Timing, invariants, files.
    let mut timing_map = BTreeMap::new();
    for (name, role) in TIMING_ROWS {
        let metrics = match role {
            Role::Plant => ps.as_ref().map(|s| &s.metrics),
            Role::Controller => cs.as_ref().map(|s| &s.metrics),
        };
        if let Some(st) = metrics.and_then(|m| m.get(name)) {
            timing_map.insert(name.to_owned(), *st);
        }
    }
    let checks = match (&plant_part, &controller_part) {
        (Some(p), Some(c)) => invariants(planned_ticks, p, c),
        _ => Vec::new(),
    };
    let mut files = BTreeMap::new();
    for (k, v) in [
        ("report", "soak-summary.json"),
        ("memory_samples", "soak-memory.csv"),
        ("plant_summary", "plant-summary.json"),
        ("controller_summary", "controller-summary.json"),
        ("plant_trajectory", "plant-trajectory.csv"),
        ("plant_ticks", "plant-ticks.csv"),
        ("plant_histograms", "plant-histograms.hlog"),
        ("controller_histograms", "controller-histograms.hlog"),
    ] {
        files.insert(k.to_owned(), v.to_owned());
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
            plant_cpu,
            controller_cpu,
            Granted {
                rt_priority: args.rt_priority,
                mlock: args.mlock,
                ..Granted::default()
            },
        ),
        settings,
        memory: MemoryReport {
            warmup_s,
            sample_interval_s: SAMPLE_INTERVAL.as_secs_f64(),
            samples: samples.len(),
            loop_started_ns: window.map(|w| w.0),
            loop_ended_ns: window.map(|w| w.1),
            plant: plant_mem,
            controller: controller_mem,
            plant_log,
        },
        plant: plant_part,
        controller: controller_part,
        timing: timing_map,
        floors,
        invariants: checks,
        files,
    };
    // Every file is tried whatever happened to the others; each failure is reported.
    let failures: Vec<_> = [
        Some(write_samples(
            &out_dir.join("soak-memory.csv"),
            &samples,
            loop_start_ns,
        )),
        Some(timing::write_json(
            &out_dir.join("soak-summary.json"),
            &report,
        )),
        args.json
            .as_ref()
            .map(|json| timing::write_json(json, &report)),
    ]
    .into_iter()
    .flatten()
    .filter_map(Result::err)
    .collect();
    print!("{}", table(&report));
    println!("wrote {}", out_dir.display());
    for e in &failures {
        eprintln!("bench soak: error: {e}");
    }
    Ok(if report.ok && failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// Writes every memory sample (empty fields where a process was not running).
fn write_samples(
    path: &Path,
    samples: &[MemSample],
    loop_start_ns: u64,
) -> Result<(), plant::runtime::output::OutputError> {
    plant::runtime::output::write_file(path, |out| write_samples_to(out, samples, loop_start_ns))
}

fn write_samples_to(
    out: &mut impl std::io::Write,
    samples: &[MemSample],
    loop_start_ns: u64,
) -> std::io::Result<()> {
    let cols = [
        "rss_kib",
        "hwm_kib",
        "size_kib",
        "anon_kib",
        "file_kib",
        "shmem_kib",
    ];
    let mut header = String::from("t_s,t_loop_s,mono_ns");
    for who in ["plant", "controller"] {
        for c in cols {
            let _ = write!(header, ",{who}_{c}");
        }
    }
    writeln!(out, "{header}")?;
    for s in samples {
        let mut row = format!(
            "{:.3},{:.3},{}",
            s.t_s,
            (s.mono_ns as f64 - loop_start_ns as f64) / 1e9,
            s.mono_ns
        );
        for m in [s.plant, s.controller] {
            match m {
                Some(m) => {
                    let _ = write!(
                        row,
                        ",{},{},{},{},{},{}",
                        m.rss_kib,
                        m.hwm_kib,
                        m.size_kib,
                        m.rss_anon_kib,
                        m.rss_file_kib,
                        m.rss_shmem_kib
                    );
                }
                None => row.push_str(",,,,,,"),
            }
        }
        writeln!(out, "{row}")?;
    }
    Ok(())
}

/// Appends `name value` pairs, indented, a few to a line.
fn wrap_counters(s: &mut String, fields: &[(String, u64)]) {
    let mut line = String::from(" ");
    for (k, n) in fields {
        let item = format!(" {k} {n},");
        if line.len() + item.len() > 110 {
            let _ = writeln!(s, "{}", line.trim_end_matches(','));
            line = String::from(" ");
        }
        line.push_str(&item);
    }
    if !line.trim().is_empty() {
        let _ = writeln!(s, "{}", line.trim_end_matches(','));
    }
}

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(|| "-".to_owned(), |v| v.to_string())
}

/// The terminal table.
pub fn table(r: &SoakReport) -> String {
    let mut s = String::new();
    let st = &r.settings;
    let cpu = |c: Option<usize>| c.map_or_else(|| "unpinned".to_owned(), |c| format!("cpu {c}"));
    let _ = writeln!(
        s,
        "soak: {} s real time at {} Hz ({} ticks), wait {}, plant {}, controller {}, rt priority {}, mlock {}",
        st.duration_s,
        st.rate_hz,
        st.planned_ticks,
        st.wait.as_str(),
        cpu(st.plant_cpu),
        cpu(st.controller_cpu),
        opt(st.rt_priority),
        st.mlock
    );
    let e = &r.environment;
    let _ = writeln!(
        s,
        "machine: {} CPUs ({}), kernel {}{}{}, load average at the end {}",
        e.cpus_online,
        e.cpu_model,
        e.kernel_release,
        if e.preempt_rt { " PREEMPT_RT" } else { "" },
        if e.hypervisor {
            ", virtual machine"
        } else {
            ""
        },
        e.loadavg
    );

    let m = &r.memory;
    let _ = writeln!(
        s,
        "\nmemory (KiB; {} samples, {} in the loop; warm-up {} s)",
        m.samples,
        m.plant.samples_in_loop.max(m.controller.samples_in_loop),
        m.warmup_s
    );
    let _ = writeln!(s, "  {:<30} {:>14} {:>14}", "", "plant", "controller");
    let row = |s: &mut String, name: &str, f: &dyn Fn(&MemFigures) -> String| {
        let _ = writeln!(
            s,
            "  {name:<30} {:>14} {:>14}",
            f(&m.plant),
            f(&m.controller)
        );
    };
    row(&mut s, "RSS after warm-up", &|f| {
        opt(f.after_warmup.map(|m| m.rss_kib))
    });
    row(&mut s, "  at (s into the loop)", &|f| {
        opt(f.after_warmup_t_s.map(|t| format!("{t:.1}")))
    });
    row(&mut s, "RSS at the end", &|f| opt(f.end.map(|m| m.rss_kib)));
    row(&mut s, "  at (s into the loop)", &|f| {
        opt(f.end_t_s.map(|t| format!("{t:.1}")))
    });
    row(&mut s, "growth", &|f| {
        opt(f.growth_kib.map(|g| format!("{g:+}")))
    });
    row(&mut s, "slope, KiB/min (least squares)", &|f| {
        opt(f.slope_kib_per_min.map(|v| format!("{v:+.2}")))
    });
    row(&mut s, "  over samples", &|f| f.slope_samples.to_string());
    row(&mut s, "RSS min / max after warm-up", &|f| {
        format!("{}/{}", opt(f.min_rss_kib), opt(f.max_rss_kib))
    });
    row(&mut s, "RssAnon / RssShmem at end", &|f| {
        f.end.map_or_else(
            || "-".to_owned(),
            |m| format!("{}/{}", m.rss_anon_kib, m.rss_shmem_kib),
        )
    });
    row(&mut s, "VmHWM (peak of the process)", &|f| {
        opt(f.peak_hwm_kib)
    });
    row(&mut s, "VmSize at the end", &|f| {
        opt(f.end.map(|m| m.size_kib))
    });
    let l = &m.plant_log;
    let _ = writeln!(
        s,
        "  plant per-tick log: {} records x {} B = {:.0} KiB, filled before the loop (PlantLoop::new),\n    so expected growth from it in the loop: {:.0} KiB (had it been touched as it fills: {:.0} KiB over the {} ticks measured); resident in the baseline: {}",
        l.records,
        l.record_bytes,
        l.total_kib,
        l.expected_growth_kib,
        l.growth_if_touched_as_filled_kib,
        l.ticks_in_window,
        opt(l.resident_in_baseline.map(|b| if b { "yes" } else { "no" }))
    );

    if let Some(p) = &r.plant {
        let c = &p.counters;
        let _ = writeln!(
            s,
            "\nplant: {:?}, {} ticks, {} states published, {} commands received, {:.0} steps/s, rt priority granted {}, mlock granted {}",
            p.outcome,
            c.ticks,
            c.states_published,
            c.commands_received,
            p.steps_per_s,
            p.rt_priority_granted,
            p.mlock_granted
        );
        let causes: Vec<String> = miss_causes(c)
            .into_iter()
            .map(|(k, n)| format!("{} {n}", k.trim_start_matches("missed_")))
            .collect();
        let _ = writeln!(
            s,
            "  answered {}  missed {}: {}",
            c.answered,
            c.missed,
            causes.join(", ")
        );
        let shown = [
            "ticks",
            "states_published",
            "commands_received",
            "answered",
            "missed",
        ];
        let rest: Vec<(String, u64)> = counter_fields(c)
            .into_iter()
            .filter(|(k, _)| !is_miss_cause(k) && !shown.contains(&k.as_str()))
            .collect();
        wrap_counters(&mut s, &rest);
        if let Some(e) = &p.error {
            let _ = writeln!(s, "  error: {e}");
        }
    }
    if let Some(cp) = &r.controller {
        let c = &cp.counters;
        let _ = writeln!(
            s,
            "controller: {:?}, states received {} (seq {}..={}), commands published {}, answered {}, END_OF_RUN answered {}",
            cp.outcome,
            c.states_received,
            opt(cp.first_seq),
            opt(cp.last_seq),
            c.commands_published,
            c.states_answered,
            c.end_of_run
        );
        let shown = ["states_received", "commands_published", "states_answered"];
        let rest: Vec<(String, u64)> = counter_fields(c)
            .into_iter()
            .filter(|(k, _)| !shown.contains(&k.as_str()))
            .collect();
        wrap_counters(&mut s, &rest);
        if let Some(e) = &cp.error {
            let _ = writeln!(s, "  error: {e}");
        }
    }

    if !r.timing.is_empty() {
        let _ = writeln!(
            s,
            "\ntiming (us)                 {:>9} {:>9} {:>9} {:>9} {:>9}",
            "n", "p50", "p99", "p99.9", "max"
        );
        for (name, _) in TIMING_ROWS {
            if let Some(t) = r.timing.get(name) {
                let _ = writeln!(
                    s,
                    "  {name:<25} {:>9} {:>9} {:>9} {:>9} {:>9}",
                    t.n,
                    fmt_us(t.p50),
                    fmt_us(t.p99),
                    fmt_us(t.p999),
                    fmt_us(t.max)
                );
            }
        }
    }

    if let (Some(f), Some(p)) = (&r.floors, &r.plant) {
        let _ = writeln!(
            s,
            "\nbeside the floors of this run ({} s each before the soak, same cores, rate, wake-up, priority)",
            f.periodic.ticks as f64 / f.periodic.rate_hz
        );
        let _ = writeln!(
            s,
            "  {:<34} {:>9} {:>9} {:>9} {:>9} {:>11}",
            "", "p50", "p99", "p99.9", "max", "p50 ratio"
        );
        let row = |s: &mut String, name: &str, loop_stats: Option<&Stats>, floor: &Stats| {
            if let Some(l) = loop_stats {
                let _ = writeln!(
                    s,
                    "  {name:<34} {:>9} {:>9} {:>9} {:>9} {:>10.2}x",
                    fmt_us(l.p50),
                    fmt_us(l.p99),
                    fmt_us(l.p999),
                    fmt_us(l.max),
                    l.p50 as f64 / floor.p50.max(1) as f64
                );
            }
            let _ = writeln!(
                s,
                "  {:<34} {:>9} {:>9} {:>9} {:>9}",
                "  floor",
                fmt_us(floor.p50),
                fmt_us(floor.p99),
                fmt_us(floor.p999),
                fmt_us(floor.max)
            );
        };
        row(
            &mut s,
            "tick lateness (periodic floor)",
            r.timing.get("tick_lateness"),
            &f.periodic.lateness,
        );
        row(
            &mut s,
            "round trip (ping-pong floor)",
            r.timing.get("round_trip"),
            &f.pingpong.round_trip,
        );
        let ticks = p.counters.ticks.max(1) as f64;
        let _ = writeln!(
            s,
            "  misses: loop {:.4} % of ticks (overrun {:.4} %); periodic floor {:.4} %; ping-pong floor lost {:.4} %",
            100.0 * p.counters.missed as f64 / ticks,
            100.0 * p.counters.ticks_overrun as f64 / ticks,
            100.0 * f.periodic.miss_share,
            100.0 * f.pingpong.lost as f64 / f.pingpong.pings.max(1) as f64
        );
    }

    let _ = writeln!(s, "\ninvariants");
    for inv in &r.invariants {
        let _ = writeln!(
            s,
            "  {:<9} {:<72} {}",
            inv.status.as_str(),
            inv.name,
            inv.values
        );
    }
    for f in &r.failures {
        let _ = writeln!(s, "  FAILED    {f}");
    }
    let violated = r
        .invariants
        .iter()
        .filter(|i| i.status == Check::Violated)
        .count();
    let held = r
        .invariants
        .iter()
        .filter(|i| i.status == Check::Ok)
        .count();
    let _ = writeln!(
        s,
        "result: {}: {held} invariants hold, {violated} VIOLATED, {} process failures",
        if r.ok { "OK" } else { "NOT OK" },
        r.failures.len()
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const STATUS: &str = "Name:\tplant\nVmPeak:\t  200000 kB\nVmSize:\t  180000 kB\nVmHWM:\t   71000 kB\nVmRSS:\t   70500 kB\nRssAnon:\t   66000 kB\nRssFile:\t    4000 kB\nRssShmem:\t     500 kB\nThreads:\t1\n";

    #[test]
    fn proc_status_is_parsed_and_a_zombie_has_no_rss() {
        let m = ProcMem::parse(STATUS).unwrap();
        assert_eq!(
            m,
            ProcMem {
                rss_kib: 70500,
                hwm_kib: 71000,
                size_kib: 180000,
                rss_anon_kib: 66000,
                rss_file_kib: 4000,
                rss_shmem_kib: 500,
            }
        );
        assert_eq!(ProcMem::parse("Name:\tplant\nState:\tZ (zombie)\n"), None);
        let own = ProcMem::read(std::process::id()).unwrap();
        assert!(own.rss_kib > 0 && own.hwm_kib >= own.rss_kib);
    }

    #[test]
    fn the_slope_is_exact_on_a_line_and_needs_two_points() {
        let pts: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, 3.0 * i as f64 + 7.0)).collect();
        assert!((slope(&pts).unwrap() - 3.0).abs() < 1e-12);
        assert_eq!(slope(&pts[..1]), None);
        assert_eq!(slope(&[(1.0, 1.0), (1.0, 2.0)]), None);
    }

    fn mem(rss: u64) -> ProcMem {
        ProcMem {
            rss_kib: rss,
            hwm_kib: rss + 10,
            ..ProcMem::default()
        }
    }

    #[test]
    fn the_baseline_is_the_first_sample_after_the_warm_up() {
        // 1 s samples, RSS rising 60 KiB/min after a start-up step.
        let samples: Vec<(f64, ProcMem)> = (0..=60)
            .map(|t| {
                let rss = if t < 5 { 1000 } else { 5000 + t };
                (t as f64 + 0.25, mem(rss))
            })
            .collect();
        let all: Vec<ProcMem> = samples.iter().map(|s| s.1).collect();
        let f = mem_figures(&samples, 10.0, &all);
        assert_eq!(f.samples_in_loop, 61);
        assert_eq!(f.after_warmup_t_s, Some(10.25));
        assert_eq!(f.after_warmup.unwrap().rss_kib, 5010);
        assert_eq!(f.end.unwrap().rss_kib, 5060);
        assert_eq!(f.growth_kib, Some(50));
        assert_eq!(f.slope_samples, 51);
        assert!((f.slope_kib_per_min.unwrap() - 60.0).abs() < 1e-9);
        assert_eq!(f.peak_hwm_kib, Some(5070));
        // A short run: the first sample is the baseline.
        let f = mem_figures(&samples[..3], 0.0, &all[..3]);
        assert_eq!(f.after_warmup.unwrap().rss_kib, 1000);
        assert_eq!(f.growth_kib, Some(0));
        // Nothing sampled in the loop.
        let f = mem_figures(&[], 10.0, &[]);
        assert_eq!(
            (f.after_warmup, f.growth_kib, f.slope_kib_per_min),
            (None, None, None)
        );
    }

    fn parts(ticks: u64) -> (PlantPart, ControllerPart) {
        let p = PlantPart {
            outcome: Outcome::Completed,
            error: None,
            last_seq: ticks,
            steps_per_s: 1000.0,
            rt_priority_granted: false,
            mlock_granted: false,
            counters: PlantCounters {
                ticks,
                states_published: ticks + 1,
                commands_received: ticks - 2,
                answered: ticks - 3,
                missed: 3,
                missed_no_command: 2,
                missed_stale_command: 1,
                ..PlantCounters::default()
            },
            trajectory_rows: Some(ticks + 1),
            ticks_rows: Some(ticks + 1),
            ticks_seq_in_order: Some(true),
        };
        let c = ControllerPart {
            outcome: Outcome::Completed,
            error: None,
            first_seq: Some(0),
            last_seq: Some(ticks),
            rt_priority_granted: false,
            mlock_granted: false,
            counters: ControllerCounters {
                states_received: ticks - 1,
                commands_published: ticks - 1,
                states_answered: ticks - 1,
                state_seq_gaps: 2,
                end_of_run: true,
                ..ControllerCounters::default()
            },
        };
        (p, c)
    }

    #[test]
    fn consistent_counters_pass_every_invariant() {
        let (p, c) = parts(1000);
        let checks = invariants(1000, &p, &c);
        assert!(checks.len() >= 10);
        assert!(checks.iter().all(|c| c.status == Check::Ok), "{checks:#?}");
    }

    #[test]
    fn each_broken_count_violates_its_invariant() {
        let violated = |p: &PlantPart, c: &ControllerPart| -> Vec<String> {
            invariants(1000, p, c)
                .into_iter()
                .filter(|i| i.status == Check::Violated)
                .map(|i| i.name)
                .collect()
        };
        let (mut p, c) = parts(1000);
        p.counters.missed_stale_command = 0;
        assert_eq!(violated(&p, &c), ["plant missed == sum of its causes"]);
        let (mut p, c) = parts(1000);
        p.trajectory_rows = Some(1000);
        assert_eq!(violated(&p, &c), ["plant-trajectory.csv rows == ticks + 1"]);
        let (p, mut c) = parts(1000);
        c.counters.state_seq_gaps = 1;
        assert_eq!(
            violated(&p, &c),
            ["controller states_received + state_seq_gaps == last_seq - first_seq + 1"]
        );
        let (p, mut c) = parts(1000);
        c.counters.commands_published = 990;
        assert_eq!(
            violated(&p, &c),
            [
                "controller commands_published == states_received",
                "plant answered <= controller commands_published",
                "plant commands_received <= controller commands_published",
            ]
        );
        let (p, c) = parts(1000);
        assert_eq!(
            invariants(1001, &p, &c)
                .into_iter()
                .filter(|i| i.status == Check::Violated)
                .map(|i| i.name)
                .collect::<Vec<_>>(),
            ["plant ticks == planned ticks"]
        );
        // A regression makes the seq accounting not applicable, not violated.
        let (p, mut c) = parts(1000);
        c.counters.state_seq_regressions = 1;
        c.counters.state_seq_gaps = 0;
        let checks = invariants(1000, &p, &c);
        assert!(checks.iter().all(|c| c.status != Check::Violated));
        assert!(checks.iter().any(|c| c.status == Check::NotApplicable));
    }
}
