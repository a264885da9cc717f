//! The report of `bench loop`: its JSON form (schema in `bench/REPORT.md`), the terminal table
//! and the HdrHistogram interval log of the harness's own figures.

use std::collections::BTreeMap;
use std::io::{self, Write};
use std::path::Path;
use std::time::Duration;

use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use serde::{Deserialize, Serialize};

use crate::environment::Environment;
use crate::floor_cache::CacheFloorSummary;
use crate::floor_law::LawFloorSummary;
use crate::floor_periodic::PeriodicSummary;
use crate::floor_pingpong::PingPongSummary;
use crate::stats::{Ratios, Stats, fmt_ratio, fmt_us};

/// Version of the report layout; bumped when a key changes meaning or goes away.
pub const SCHEMA_VERSION: u32 = 1;

/// The settings of a `bench loop` run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    pub seconds: f64,
    pub warmup_seconds: f64,
    pub rate_hz: f64,
    pub period_ns: u64,
    pub deadline_ns: u64,
    pub wait: crate::WaitMode,
    pub plant_cpu: Option<usize>,
    pub controller_cpu: Option<usize>,
    pub rt_priority: Option<i32>,
    pub mlock: bool,
    pub loop_name: String,
}

/// The warm-up: how long, and which figures it was excluded from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Warmup {
    pub seconds: f64,
    pub ticks: u64,
    /// Figures computed per tick with the warm-up ticks left out.
    pub excluded_from: Vec<String>,
    /// Figures taken from the processes' whole-run histograms (warm-up included).
    pub included_in: Vec<String>,
}

/// The loop's figures (ns), each as n, min, p50, p90, p99, p99.9, max, mean.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LoopFigures {
    /// Ticks after the warm-up.
    pub ticks: u64,
    pub tick_lateness: Stats,
    pub tick_interval: Stats,
    pub tick_interval_jitter: Stats,
    pub state_to_controller: Stats,
    pub command_to_plant: Stats,
    pub round_trip: Stats,
    pub control_law: Stats,
    pub controller_cycle: Stats,
    pub plant_step: Stats,
    /// Where each figure came from (`plant-ticks.csv` or a histogram file).
    pub sources: BTreeMap<String, String>,
}

/// The deadline budget.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Budget {
    pub period_ns: u64,
    pub deadline_ns: u64,
    /// Control-law time and round trip as a share of the period (p50, p99).
    pub control_law_share_p50: f64,
    pub control_law_share_p99: f64,
    pub round_trip_share_p50: f64,
    pub round_trip_share_p99: f64,
    /// Ticks (after warm-up) whose answer was not on the plant by `deadline` after the tick's
    /// own deadline, and why: the tick itself started a whole deadline late; no answer
    /// arrived at all; an answer arrived, too late.
    pub misses: u64,
    pub misses_tick_late: u64,
    pub misses_command_missing: u64,
    pub misses_command_late: u64,
    pub miss_share: f64,
    /// Ticks (after warm-up) that started a whole period or more after their deadline.
    pub ticks_overrun: u64,
}

/// The floors measured in the same run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Floors {
    pub periodic: PeriodicSummary,
    pub pingpong: PingPongSummary,
    /// What a wait between states does to memory touched before it, on the controller's core
    /// (`bench loop` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cache: Option<CacheFloorSummary>,
    /// The control law on the controller's core after the loop's wait, with no bus, and hot
    /// (`bench loop` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<LawFloorSummary>,
}

/// Our figures over the floors' (p50, p99, p99.9).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FloorRatios {
    pub tick_lateness_vs_periodic: Ratios,
    pub round_trip_vs_pingpong: Ratios,
    pub state_to_controller_vs_ping_to_pong: Ratios,
    pub command_to_plant_vs_pong_to_ping: Ratios,
    /// Loop misses minus the periodic floor's misses scaled to the loop's tick count.
    pub misses_beyond_floor: f64,
    /// Loop misses minus the ping-pong floor's lost pings (answer not back by the next tick,
    /// whatever the cause) scaled to the loop's tick count: the floor with both processes and
    /// the transport running.
    pub misses_beyond_pingpong_floor: f64,
}

/// The targets, each with the measured value and whether it was met.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Targets {
    /// Round trip p50 within 1.2x of the ping-pong floor's p50.
    pub round_trip_p50_ratio: Option<f64>,
    pub round_trip_p50_within_1_2x: bool,
    /// Tick lateness p50 and p99 at most 1.1x the periodic floor's.
    pub lateness_p50_ratio: Option<f64>,
    pub lateness_p99_ratio: Option<f64>,
    pub lateness_within_1_1x: bool,
    /// Control-law p99 under 1 us.
    pub control_law_p99_ns: u64,
    pub control_law_p99_under_1us: bool,
    /// No misses beyond the floor's (the issue asks this at 1 kHz in spin mode).
    pub no_misses_beyond_floor: bool,
}

/// The whole `bench loop` report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopReport {
    pub schema_version: u32,
    pub command: String,
    /// UTC wall-clock start, RFC 3339.
    pub started_utc: String,
    pub settings: Settings,
    pub environment: Environment,
    pub warmup: Warmup,
    #[serde(rename = "loop")]
    pub loop_figures: LoopFigures,
    pub budget: Budget,
    pub floors: Floors,
    pub ratios: FloorRatios,
    pub targets: Targets,
    /// The loop against the ping-pong floor measured inside it, tick by tick
    /// (`--probe-floor`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paired_floor: Option<crate::loop_cmd::paired::PairedFloor>,
    /// The plant's and controller's own summaries (counters, granted settings), as written.
    pub plant_summary: serde_json::Value,
    pub controller_summary: serde_json::Value,
    /// Files written, relative to the output directory.
    pub files: BTreeMap<String, String>,
}

impl FloorRatios {
    /// The ratios of `figures` to `floors`.
    pub fn of(figures: &LoopFigures, budget: &Budget, floors: &Floors) -> Self {
        let scaled_floor_misses = if floors.periodic.ticks == 0 {
            0.0
        } else {
            floors.periodic.missed as f64 * figures.ticks as f64 / floors.periodic.ticks as f64
        };
        let scaled_pingpong_misses = if floors.pingpong.pings == 0 {
            0.0
        } else {
            floors.pingpong.lost as f64 * figures.ticks as f64 / floors.pingpong.pings as f64
        };
        Self {
            tick_lateness_vs_periodic: Ratios::of(
                &figures.tick_lateness,
                &floors.periodic.lateness,
            ),
            round_trip_vs_pingpong: Ratios::of(&figures.round_trip, &floors.pingpong.round_trip),
            state_to_controller_vs_ping_to_pong: Ratios::of(
                &figures.state_to_controller,
                &floors.pingpong.ping_to_pong,
            ),
            command_to_plant_vs_pong_to_ping: Ratios::of(
                &figures.command_to_plant,
                &floors.pingpong.pong_to_ping,
            ),
            misses_beyond_floor: budget.misses as f64 - scaled_floor_misses,
            misses_beyond_pingpong_floor: budget.misses as f64 - scaled_pingpong_misses,
        }
    }
}

impl Targets {
    /// The benchmark's targets against the measured figures.
    pub fn of(figures: &LoopFigures, ratios: &FloorRatios) -> Self {
        let rt = ratios.round_trip_vs_pingpong.p50;
        let l50 = ratios.tick_lateness_vs_periodic.p50;
        let l99 = ratios.tick_lateness_vs_periodic.p99;
        Self {
            round_trip_p50_ratio: rt,
            round_trip_p50_within_1_2x: rt.is_some_and(|r| r <= 1.2),
            lateness_p50_ratio: l50,
            lateness_p99_ratio: l99,
            lateness_within_1_1x: l50.is_some_and(|r| r <= 1.1) && l99.is_some_and(|r| r <= 1.1),
            control_law_p99_ns: figures.control_law.p99,
            control_law_p99_under_1us: figures.control_law.n > 0 && figures.control_law.p99 < 1000,
            no_misses_beyond_floor: ratios.misses_beyond_floor <= 0.0,
        }
    }
}

/// A row of the terminal table.
fn row(out: &mut String, name: &str, s: &Stats, floor: Option<&Stats>) {
    use std::fmt::Write as _;
    let ratio = floor.map(|f| {
        let r = Ratios::of(s, f);
        format!("{} / {}", fmt_ratio(r.p50), fmt_ratio(r.p99))
    });
    let _ = writeln!(
        out,
        "  {name:<30} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}  {}",
        s.n,
        fmt_us(s.min),
        fmt_us(s.p50),
        fmt_us(s.p90),
        fmt_us(s.p99),
        fmt_us(s.p999),
        fmt_us(s.max),
        ratio.unwrap_or_default()
    );
}

fn header(out: &mut String, title: &str, ratio_title: &str) {
    use std::fmt::Write as _;
    let _ = writeln!(
        out,
        "{title:<32} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}  {ratio_title}",
        "n", "min", "p50", "p90", "p99", "p99.9", "max"
    );
}

/// The readable table of a loop report (times in us).
pub fn table(r: &LoopReport) -> String {
    let mut out = String::new();
    settings_lines(&mut out, r);
    figure_rows(&mut out, r);
    budget_lines(&mut out, r);
    if let Some(p) = &r.paired_floor {
        out += &p.lines();
    }
    out
}

/// What was asked for, the machine, the pinning and what was granted.
fn settings_lines(out: &mut String, r: &LoopReport) {
    use std::fmt::Write as _;
    let e = &r.environment;
    let s = &r.settings;
    let _ = writeln!(
        out,
        "bench loop: {:.0} Hz, wait {}, {:.1} s measured after a {:.1} s warm-up (excluded from the per-tick figures)",
        s.rate_hz,
        s.wait.as_str(),
        s.seconds,
        s.warmup_seconds
    );
    let _ = writeln!(
        out,
        "machine: {} ({} CPUs{}), kernel {}, clocksource {}, governor {:?}, load {}",
        e.cpu_model,
        e.cpus_online,
        if e.hypervisor { ", VM" } else { "" },
        e.kernel_release,
        e.clocksource,
        e.governor,
        e.loadavg
    );
    let granted = |asked: bool, got: bool| match (asked, got) {
        (false, _) => "not asked",
        (true, true) => "granted",
        (true, false) => "NOT granted",
    };
    let _ = writeln!(
        out,
        "pinning: plant/ping/periodic cpu {:?}, controller/pong cpu {:?}; SCHED_FIFO {:?}: {}; mlockall: {}; build {}",
        s.plant_cpu,
        s.controller_cpu,
        s.rt_priority,
        granted(
            e.granted.rt_priority.is_some(),
            e.granted.rt_priority_granted
        ),
        granted(e.granted.mlock, e.granted.mlock_granted),
        e.build_profile
    );
    if s.wait == crate::WaitMode::Spin
        && e.granted.rt_priority_granted
        && e.sched_rt_runtime_us.is_some_and(|v| v >= 0)
    {
        let _ = writeln!(
            out,
            "warning: spinning at SCHED_FIFO with RT throttling on (sched_rt_runtime_us = {}): the kernel takes each core away for {} ms every second; use --wait event, or turn throttling off on a dedicated machine",
            e.sched_rt_runtime_us.unwrap_or(0),
            (1_000_000 - e.sched_rt_runtime_us.unwrap_or(0)) / 1000
        );
    }
    let _ = writeln!(out, "times in us; ratio = ours / floor at p50 / p99\n");
}

/// The loop's figures beside their floors, then the floors themselves.
fn figure_rows(out: &mut String, r: &LoopReport) {
    use std::fmt::Write as _;
    let f = &r.loop_figures;
    let fl = &r.floors;
    header(out, "loop", "ratio to floor");
    let periodic_lateness = format!("periodic lateness ({:?})", fl.periodic.method).to_lowercase();
    let loop_rows: [(&str, &Stats, Option<&Stats>); 8] = [
        (
            "tick lateness (vs schedule)",
            &f.tick_lateness,
            Some(&fl.periodic.lateness),
        ),
        (
            "tick interval jitter",
            &f.tick_interval_jitter,
            Some(&fl.periodic.interval_jitter),
        ),
        (
            "state -> controller",
            &f.state_to_controller,
            Some(&fl.pingpong.ping_to_pong),
        ),
        (
            "command -> plant",
            &f.command_to_plant,
            Some(&fl.pingpong.pong_to_ping),
        ),
        ("round trip", &f.round_trip, Some(&fl.pingpong.round_trip)),
        ("control law", &f.control_law, None),
        ("controller cycle", &f.controller_cycle, None),
        ("plant step", &f.plant_step, None),
    ];
    for (name, stats, floor) in loop_rows {
        row(out, name, stats, floor);
    }
    let _ = writeln!(out);
    header(out, "floors (same run, same pinning)", "");
    let floor_rows: [(&str, &Stats); 6] = [
        (&periodic_lateness, &fl.periodic.lateness),
        ("periodic interval jitter", &fl.periodic.interval_jitter),
        ("ping-pong round trip", &fl.pingpong.round_trip),
        ("ping-pong ping -> pong", &fl.pingpong.ping_to_pong),
        ("ping-pong pong -> ping", &fl.pingpong.pong_to_ping),
        (
            "ping-pong ping-side lateness",
            &fl.pingpong.ping_ticks.lateness,
        ),
    ];
    for (name, stats) in floor_rows {
        row(out, name, stats, None);
    }
    if let Some(c) = &fl.cache {
        let kib = c.working_set_bytes / 1024;
        row(
            out,
            &format!("{kib} KiB re-read back to back"),
            &c.back_to_back,
            None,
        );
        for g in &c.after_gap {
            let name = format!(
                "{kib} KiB re-read, {} us {}",
                fmt_us(g.gap_ns),
                c.wait.as_str()
            );
            row(out, &name, &g.reread, None);
        }
    }
    if let Some(l) = &fl.law {
        let wait = l.wait.as_str();
        row(out, "law floor, back to back", &l.hot, None);
        let name = if l.rehearse_lead_ns > 0 {
            format!("law floor, rehearsed {} us", fmt_us(l.rehearse_lead_ns))
        } else {
            format!("law floor, a period {wait}")
        };
        row(out, &name, &l.after_wait, None);
        if let (Some(cpu), Some(beside)) = (l.neighbour_cpu, &l.beside_spin) {
            row(
                out,
                &format!("  ... beside CPU {cpu} spinning"),
                beside,
                None,
            );
        }
        let name = format!("law floor, {} us {wait}", fmt_us(l.short_gap_ns));
        row(out, &name, &l.after_short_wait, None);
    }
}

/// The deadline budget, the misses beside the floors', and the targets.
fn budget_lines(out: &mut String, r: &LoopReport) {
    use std::fmt::Write as _;
    let f = &r.loop_figures;
    let fl = &r.floors;
    let b = &r.budget;
    let _ = writeln!(
        out,
        "\nbudget: period {} us, deadline {} us; control law {:.3} % / {:.3} % of the period (p50/p99), round trip {:.2} % / {:.2} %",
        fmt_us(b.period_ns),
        fmt_us(b.deadline_ns),
        b.control_law_share_p50 * 100.0,
        b.control_law_share_p99 * 100.0,
        b.round_trip_share_p50 * 100.0,
        b.round_trip_share_p99 * 100.0
    );
    let _ = writeln!(
        out,
        "misses: {} of {} ticks ({:.2} %): tick late {}, command missing {}, command late {}; ticks overrun {}",
        b.misses,
        f.ticks,
        b.miss_share * 100.0,
        b.misses_tick_late,
        b.misses_command_missing,
        b.misses_command_late,
        b.ticks_overrun
    );
    let _ = writeln!(
        out,
        "floor misses: periodic {} of {} ticks, ping-pong lost {} of {} (ping side missed {}); loop misses beyond the periodic floor: {:+.1}, beyond the ping-pong floor: {:+.1}",
        fl.periodic.missed,
        fl.periodic.ticks,
        fl.pingpong.lost,
        fl.pingpong.pings,
        fl.pingpong.ping_ticks.missed,
        r.ratios.misses_beyond_floor,
        r.ratios.misses_beyond_pingpong_floor
    );
    let t = &r.targets;
    let yes = |b: bool| if b { "met" } else { "NOT met" };
    let _ = writeln!(
        out,
        "targets: round trip p50 <= 1.2x floor: {} ({}); lateness p50,p99 <= 1.1x floor: {} ({} / {}); control law p99 < 1 us: {} ({} us); no misses beyond floor: {}",
        yes(t.round_trip_p50_within_1_2x),
        fmt_ratio(t.round_trip_p50_ratio),
        yes(t.lateness_within_1_1x),
        fmt_ratio(t.lateness_p50_ratio),
        fmt_ratio(t.lateness_p99_ratio),
        yes(t.control_law_p99_under_1us),
        fmt_us(t.control_law_p99_ns),
        yes(t.no_misses_beyond_floor)
    );
}

/// Writes tagged histograms as one interval each (values in ns) in the HdrHistogram log format,
/// whole or not at all (see `plant::runtime::output`).
pub fn write_interval_log(
    path: &Path,
    comment: &str,
    run: Duration,
    histograms: &[(&str, &Histogram<u64>)],
) -> Result<(), plant::runtime::output::OutputError> {
    plant::runtime::output::write_file(path, |out| {
        write_interval_log_to(out, comment, run, histograms)
    })
}

fn write_interval_log_to(
    mut out: impl Write,
    comment: &str,
    run: Duration,
    histograms: &[(&str, &Histogram<u64>)],
) -> io::Result<()> {
    // The compressed encoding is the one interval-log readers (HistogramLogProcessor, the
    // Python `hdrhistogram` package) accept; the plain V2 one they refuse.
    let mut serializer = V2DeflateSerializer::new();
    {
        let mut writer = IntervalLogWriterBuilder::new()
            .add_comment(comment)
            .with_base_time(std::time::UNIX_EPOCH)
            .with_max_value_divisor(1.0)
            .begin_log_with(&mut out, &mut serializer)
            .map_err(io::Error::other)?;
        for (tag, h) in histograms {
            writer
                .write_histogram(h, Duration::ZERO, run, Tag::new(tag))
                .map_err(|e| io::Error::other(format!("{e:?}")))?;
        }
    }
    out.flush()
}

/// Now as RFC 3339 UTC (seconds), without a date crate.
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil from days (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// A compact timestamp for directory names: `20261213-171146`.
pub fn stamp() -> String {
    utc_now()
        .replace(['-', ':'], "")
        .replace('T', "-")
        .trim_end_matches('Z')
        .to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::WaitMode;
    use crate::floor_periodic::SleepMethod;
    use crate::stats::stats_of_values;

    fn periodic(values: &[u64]) -> PeriodicSummary {
        PeriodicSummary {
            method: SleepMethod::Sleep,
            cpu: Some(0),
            rate_hz: 1000.0,
            period_ns: 1_000_000,
            warmup_ticks: 10,
            ticks: values.len() as u64,
            missed: 1,
            miss_share: 1.0 / values.len() as f64,
            lateness: stats_of_values(values.iter().copied()),
            interval: stats_of_values([1_000_000]),
            interval_jitter: stats_of_values([10]),
        }
    }

    /// A report made of synthetic figures, as `bench loop` assembles it.
    fn example() -> LoopReport {
        let lateness: Vec<u64> = (1..=1000).map(|k| k * 100).collect();
        let figures = LoopFigures {
            ticks: 1000,
            tick_lateness: stats_of_values(lateness.iter().map(|v| v + v / 10)),
            round_trip: stats_of_values([3000, 3100, 3200]),
            control_law: stats_of_values([500, 600, 700]),
            ..LoopFigures::default()
        };
        let floors = Floors {
            periodic: periodic(&lateness),
            pingpong: PingPongSummary {
                wait: WaitMode::Spin,
                ping_cpu: Some(0),
                pong_cpu: Some(1),
                payload_out_bytes: 112,
                payload_back_bytes: 72,
                rate_hz: 1000.0,
                pings: 1000,
                lost: 0,
                round_trip: stats_of_values([2500, 2600]),
                ping_to_pong: Stats::default(),
                pong_to_ping: Stats::default(),
                ping_ticks: periodic(&lateness),
            },
            cache: Some(CacheFloorSummary {
                cpu: Some(1),
                wait: WaitMode::Spin,
                working_set_bytes: 16384,
                samples: 3,
                back_to_back: stats_of_values([100, 110, 120]),
                after_gap: vec![crate::floor_cache::GapFigures {
                    gap_ns: 1_000_000,
                    reread: stats_of_values([300, 900, 2500]),
                }],
            }),
            law: Some(LawFloorSummary {
                cpu: Some(1),
                wait: WaitMode::Spin,
                preset: "default".into(),
                samples: 3,
                rehearse_lead_ns: 50_000,
                hot: stats_of_values([60, 70, 80]),
                after_wait: stats_of_values([300, 400, 1500]),
                short_gap_ns: 50_000,
                after_short_wait: stats_of_values([120, 150, 300]),
                neighbour_cpu: Some(0),
                beside_spin: Some(stats_of_values([300, 900, 2500])),
            }),
        };
        let budget = Budget {
            misses: 3,
            ..Budget::default()
        };
        let ratios = FloorRatios::of(&figures, &budget, &floors);
        let targets = Targets::of(&figures, &ratios);
        LoopReport {
            schema_version: SCHEMA_VERSION,
            command: "loop".into(),
            started_utc: utc_now(),
            settings: Settings {
                seconds: 1.0,
                warmup_seconds: 0.0,
                rate_hz: 1000.0,
                period_ns: 1_000_000,
                deadline_ns: 1_000_000,
                wait: WaitMode::Spin,
                plant_cpu: Some(0),
                controller_cpu: Some(1),
                rt_priority: None,
                mlock: false,
                loop_name: "x".into(),
            },
            environment: crate::environment::capture(Some(0), Some(1), Default::default()),
            warmup: Warmup {
                seconds: 0.0,
                ticks: 0,
                excluded_from: vec![],
                included_in: vec![],
            },
            loop_figures: figures,
            budget,
            floors,
            ratios,
            targets,
            paired_floor: crate::loop_cmd::paired::paired_floor(
                &[
                    crate::loop_cmd::paired::Pair {
                        loop_round_trip: 3_000,
                        probe_round_trip: 2_500,
                        loop_turn: Some(400),
                        probe_turn: Some(20),
                    },
                    crate::loop_cmd::paired::Pair::round_trips(2_800, 2_600),
                ],
                1,
                2,
            ),
            plant_summary: serde_json::json!({}),
            controller_summary: serde_json::json!({}),
            files: BTreeMap::new(),
        }
    }

    const STATS_FIELDS: [&str; 8] = ["n", "min", "p50", "p90", "p99", "p999", "max", "mean"];

    /// Every key of the schema table in REPORT.md, with its documented type.
    fn documented_keys() -> Vec<(String, String)> {
        let doc = include_str!("../REPORT.md");
        let table = doc
            .split("## JSON schema of `report.json`")
            .nth(1)
            .expect("REPORT.md has the schema section");
        table
            .lines()
            .filter_map(|l| l.strip_prefix("| `"))
            .filter_map(|l| {
                let (key, rest) = l.split_once('`')?;
                let ty = rest.split('|').nth(1)?.trim().to_owned();
                Some((key.to_owned(), ty))
            })
            .collect()
    }

    #[test]
    fn the_json_report_has_every_documented_key() {
        let value = serde_json::to_value(example()).unwrap();
        let keys = documented_keys();
        assert!(keys.len() > 100, "only {} keys documented", keys.len());
        for (key, ty) in &keys {
            let mut v = &value;
            for part in key.split('.') {
                v = v
                    .get(part)
                    .unwrap_or_else(|| panic!("documented key {key:?} is not in the report"));
            }
            match ty.as_str() {
                "stats" => {
                    for f in STATS_FIELDS {
                        assert!(v.get(f).is_some(), "{key}.{f} missing");
                    }
                }
                "ratios" => {
                    for f in ["p50", "p99", "p999"] {
                        assert!(v.get(f).is_some(), "{key}.{f} missing");
                    }
                }
                _ => {}
            }
        }
    }

    #[test]
    fn every_key_of_the_report_is_documented() {
        let value = serde_json::to_value(example()).unwrap();
        let keys: std::collections::BTreeSet<String> =
            documented_keys().into_iter().map(|(k, _)| k).collect();
        // Leaves below documented objects (stats, ratios, maps, summaries) are covered by
        // their parent's entry.
        fn walk(v: &serde_json::Value, path: &str, keys: &std::collections::BTreeSet<String>) {
            if keys.contains(path) {
                return;
            }
            match v.as_object() {
                Some(map) if !path.is_empty() || !map.is_empty() => {
                    for (k, child) in map {
                        let p = if path.is_empty() {
                            k.clone()
                        } else {
                            format!("{path}.{k}")
                        };
                        walk(child, &p, keys);
                    }
                }
                _ => panic!("report key {path:?} is not documented in REPORT.md"),
            }
        }
        walk(&value, "", &keys);
    }

    #[test]
    fn ratios_and_targets_follow_the_figures() {
        let r = example();
        // Lateness is 1.1x the floor's at every percentile (to histogram precision).
        let l50 = r.ratios.tick_lateness_vs_periodic.p50.unwrap();
        assert!((l50 - 1.1).abs() < 0.01, "{l50}");
        assert!(r.targets.control_law_p99_under_1us);
        // 3 loop misses against 1 floor miss in as many ticks.
        assert!((r.ratios.misses_beyond_floor - 2.0).abs() < 1e-9);
        assert!(!r.targets.no_misses_beyond_floor);
        let text = table(&r);
        assert!(text.contains("tick lateness"));
        assert!(text.contains("misses: 3 of 1000"));
    }

    #[test]
    fn utc_timestamps_are_well_formed() {
        let s = utc_now();
        assert_eq!(s.len(), 20, "{s}");
        assert!(s.ends_with('Z') && s.as_bytes()[10] == b'T');
        assert_eq!(stamp().len(), 15);
    }
}
