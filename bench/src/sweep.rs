//! `bench sweep`: the loop at rising rates in both wake-up modes, each point with its floors
//! measured right before it, the misses beyond the floor's, and the highest clean rate.

use plant::runtime::flags::within;
use std::process::ExitCode;

use serde::{Deserialize, Serialize};

use crate::WaitMode;
use crate::loop_cmd::{self, LoopOptions};
use crate::stats::{fmt_ratio, fmt_us};

/// A point is clean only when the bare periodic floor missed under this share of its ticks.
pub const MAX_FLOOR_MISS_SHARE: f64 = 0.10;

/// Arguments of `bench sweep`.
#[derive(Debug, clap::Args)]
#[command(
    mut_arg("json", |a| a.help("Also write the JSON sweep report here")),
    mut_arg("out_dir", |a| a.help(
        "Output directory (default `out/sweep-<UTC timestamp>`); one sub-directory per point"
    ))
)]
pub struct SweepArgs {
    #[command(flatten)]
    pub opts: LoopOptions,
    /// Rates [1, 100000] Hz.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1000,2000,5000,10000,20000",
        value_parser = within(1.0, 100_000.0)
    )]
    pub rates: Vec<f64>,
    /// Wake-up modes.
    #[arg(long, value_delimiter = ',', value_enum, default_value = "spin,event")]
    pub waits: Vec<WaitMode>,
    #[command(flatten)]
    pub outputs: crate::outputs::OutputArgs,
}

/// One point of the sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    pub rate_hz: f64,
    pub wait: WaitMode,
    pub ticks: u64,
    pub loop_misses: u64,
    pub loop_miss_share: f64,
    /// The periodic floor's misses scaled to the loop's tick count.
    pub floor_misses_scaled: f64,
    pub misses_beyond_floor: f64,
    /// Loop misses minus the ping-pong floor's lost pings (scaled).
    pub misses_beyond_pingpong_floor: f64,
    pub clean: bool,
    pub round_trip_p50_ns: u64,
    pub floor_round_trip_p50_ns: u64,
    pub round_trip_p50_ratio: Option<f64>,
    pub lateness_p99_ns: u64,
    pub floor_lateness_p99_ns: u64,
    /// The point's own report directory (relative to the sweep's).
    pub dir: String,
    /// Set when the point could not be run.
    pub error: Option<String>,
}

/// The sweep report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepReport {
    pub schema_version: u32,
    pub command: String,
    pub started_utc: String,
    pub seconds_per_point: f64,
    pub environment: crate::environment::Environment,
    pub points: Vec<SweepPoint>,
    /// Per wake-up mode, the highest clean rate: the loop added no misses beyond its floor's,
    /// and the floor itself missed under [`MAX_FLOOR_MISS_SHARE`] of its ticks.
    pub highest_clean_rate_hz: std::collections::BTreeMap<String, Option<f64>>,
}

/// Runs `bench sweep`.
pub fn run(args: SweepArgs) -> anyhow::Result<ExitCode> {
    for &rate in &args.rates {
        plant::runner::ticks_for("--seconds", args.opts.seconds + args.opts.warmup, rate)?;
        crate::loop_cmd::check_phase(&args.opts, rate)?;
    }
    if args.opts.probe_floor && args.waits.contains(&WaitMode::Event) {
        anyhow::bail!("--probe-floor needs --waits spin (the probe busy-polls)");
    }
    let out_dir = args.outputs.prepare("sweep")?;
    let started_utc = crate::report::utc_now();
    let mut points = Vec::new();
    let mut write_failures: Vec<String> = Vec::new();
    let total = args.rates.len() * args.waits.len();
    for wait in &args.waits {
        for rate in &args.rates {
            let dir = format!("{}-{}hz", wait.as_str(), *rate as u64);
            eprintln!(
                "bench sweep: point {}/{total}: {} Hz, {}",
                points.len() + 1,
                rate,
                wait.as_str()
            );
            let point_dir = out_dir.join(&dir);
            let point = match loop_cmd::run_once(&args.opts, *rate, *wait, &point_dir, false, false)
            {
                Ok(mut run) => {
                    write_failures.extend(loop_cmd::write_outputs(&mut run, &point_dir, true));
                    point_of(&run.report, *rate, *wait, dir)
                }
                Err(e) => failed_point(*rate, *wait, dir, &e),
            };
            points.push(point);
        }
    }
    let highest_clean_rate_hz = highest_clean_rates(&args.waits, &points);
    let report = SweepReport {
        schema_version: crate::report::SCHEMA_VERSION,
        command: "sweep".to_owned(),
        started_utc,
        seconds_per_point: args.opts.seconds,
        environment: crate::environment::capture(
            Some(args.opts.plant_cpu),
            Some(args.opts.controller_cpu),
            crate::environment::Granted::default(),
        ),
        points,
        highest_clean_rate_hz,
    };
    println!("{}", table(&report));
    let sweep_json = out_dir.join("sweep.json");
    for path in std::iter::once(sweep_json.as_path()).chain(args.outputs.json.as_deref()) {
        if let Err(e) = plant::runtime::timing::write_json(path, &report) {
            write_failures.push(e.to_string());
        }
    }
    if !write_failures.is_empty() {
        eprintln!("bench sweep: error: {}", write_failures.join("; "));
        return Ok(ExitCode::from(1));
    }
    println!("wrote {}", out_dir.display());
    Ok(ExitCode::SUCCESS)
}

/// The point of a loop run at `rate` and `wait`, its files in `dir`.
fn point_of(r: &crate::report::LoopReport, rate: f64, wait: WaitMode, dir: String) -> SweepPoint {
    let scaled = r.budget.misses as f64 - r.ratios.misses_beyond_floor;
    SweepPoint {
        rate_hz: rate,
        wait,
        ticks: r.loop_figures.ticks,
        loop_misses: r.budget.misses,
        loop_miss_share: r.budget.miss_share,
        floor_misses_scaled: scaled,
        misses_beyond_floor: r.ratios.misses_beyond_floor,
        misses_beyond_pingpong_floor: r.ratios.misses_beyond_pingpong_floor,
        // The loop adds no misses beyond the floor's, and the floor itself keeps the rate
        // (misses under 10 %): a rate the machine cannot hold even bare is not clean, whatever
        // the loop does.
        clean: r.ratios.misses_beyond_floor <= 0.0
            && r.floors.periodic.miss_share < MAX_FLOOR_MISS_SHARE,
        round_trip_p50_ns: r.loop_figures.round_trip.p50,
        floor_round_trip_p50_ns: r.floors.pingpong.round_trip.p50,
        round_trip_p50_ratio: r.ratios.round_trip_vs_pingpong.p50,
        lateness_p99_ns: r.loop_figures.tick_lateness.p99,
        floor_lateness_p99_ns: r.floors.periodic.lateness.p99,
        dir,
        error: None,
    }
}

/// The point of a loop run that failed with `e`.
fn failed_point(rate: f64, wait: WaitMode, dir: String, e: &anyhow::Error) -> SweepPoint {
    SweepPoint {
        rate_hz: rate,
        wait,
        ticks: 0,
        loop_misses: 0,
        loop_miss_share: 0.0,
        floor_misses_scaled: 0.0,
        misses_beyond_floor: 0.0,
        misses_beyond_pingpong_floor: 0.0,
        clean: false,
        round_trip_p50_ns: 0,
        floor_round_trip_p50_ns: 0,
        round_trip_p50_ratio: None,
        lateness_p99_ns: 0,
        floor_lateness_p99_ns: 0,
        dir,
        error: Some(format!("{e:#}")),
    }
}

/// Per wake-up mode, the highest rate whose point was clean.
fn highest_clean_rates(
    waits: &[WaitMode],
    points: &[SweepPoint],
) -> std::collections::BTreeMap<String, Option<f64>> {
    waits
        .iter()
        .map(|w| {
            let best = points
                .iter()
                .filter(|p| p.wait == *w && p.clean && p.error.is_none())
                .map(|p| p.rate_hz)
                .fold(None, |a: Option<f64>, r| Some(a.map_or(r, |a| a.max(r))));
            (w.as_str().to_owned(), best)
        })
        .collect()
}

/// The terminal table of a sweep.
pub fn table(r: &SweepReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:>8} {:>6} {:>8} {:>9} {:>9} {:>10} {:>6} {:>9} {:>10} {:>10} {:>7} {:>11} {:>11}",
        "rate Hz",
        "wait",
        "ticks",
        "misses",
        "miss %",
        "floor (sc)",
        "beyond",
        "beyond pp",
        "rt p50 us",
        "floor p50",
        "ratio",
        "late p99 us",
        "floor p99"
    );
    for p in &r.points {
        if let Some(e) = &p.error {
            let _ = writeln!(out, "{:>8} {:>6}  failed: {e}", p.rate_hz, p.wait.as_str());
            continue;
        }
        let _ = writeln!(
            out,
            "{:>8} {:>6} {:>8} {:>9} {:>8.2}% {:>10.1} {:>+6.0} {:>+9.0} {:>10} {:>10} {:>7} {:>11} {:>11}{}",
            p.rate_hz,
            p.wait.as_str(),
            p.ticks,
            p.loop_misses,
            p.loop_miss_share * 100.0,
            p.floor_misses_scaled,
            p.misses_beyond_floor,
            p.misses_beyond_pingpong_floor,
            fmt_us(p.round_trip_p50_ns),
            fmt_us(p.floor_round_trip_p50_ns),
            fmt_ratio(p.round_trip_p50_ratio),
            fmt_us(p.lateness_p99_ns),
            fmt_us(p.floor_lateness_p99_ns),
            if p.clean { "  clean" } else { "" }
        );
    }
    for (w, rate) in &r.highest_clean_rate_hz {
        let _ = writeln!(
            out,
            "highest rate with no misses beyond the floor's, {w}: {}",
            rate.map_or_else(|| "none".to_owned(), |r| format!("{r} Hz"))
        );
    }
    out
}
