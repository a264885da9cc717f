//! `bench loop --with-monitor`: the floors and the loop a second time, with `bench monitor`'s
//! recorder subscribed to every state and command, and the two runs side by side, to show
//! what an observer that records the whole run costs the loop.

use std::path::Path;

use anyhow::Context;
use plant::runtime::timing::{self, Stats};
use serde::Serialize;

use super::{LoopArgs, LoopRun, render, run_once};
use crate::monitor::Recording;
use crate::report::LoopReport;
use crate::stats::{fmt_ratio, fmt_us};

/// The round trip above which the recorded run is said to be disturbed, as a ratio of p50s.
const TARGET_RATIO: f64 = 1.05;

/// One run's figures that the comparison reads.
#[derive(Debug, Clone, Serialize)]
pub struct Side {
    pub round_trip: Stats,
    /// The ping-pong floor's round trip measured before this run.
    pub pingpong_round_trip: Stats,
    pub ticks: u64,
    pub misses: u64,
    /// Misses beyond the periodic floor's, scaled to the run's ticks.
    pub misses_beyond_floor: f64,
}

impl Side {
    fn of(r: &LoopReport) -> Self {
        Self {
            round_trip: r.loop_figures.round_trip,
            pingpong_round_trip: r.floors.pingpong.round_trip,
            ticks: r.loop_figures.ticks,
            misses: r.budget.misses,
            misses_beyond_floor: r.ratios.misses_beyond_floor,
        }
    }
}

/// `monitor-comparison.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub without_monitor: Side,
    pub with_monitor: Side,
    /// Round trip p50 with the monitor over without it.
    pub round_trip_p50_ratio: Option<f64>,
    pub round_trip_p50_within_1_05x: bool,
    /// Misses beyond the floor with the monitor minus those without it.
    pub extra_misses_beyond_floor: f64,
    /// What the recorder wrote (`with-monitor/run.mcap`).
    pub recording: Recording,
}

impl Comparison {
    fn of(without: &LoopReport, with: &LoopReport, recording: Recording) -> Self {
        let (without, with) = (Side::of(without), Side::of(with));
        let ratio = (without.round_trip.p50 > 0)
            .then(|| with.round_trip.p50 as f64 / without.round_trip.p50 as f64);
        Self {
            round_trip_p50_ratio: ratio,
            round_trip_p50_within_1_05x: ratio.is_some_and(|r| r <= TARGET_RATIO),
            extra_misses_beyond_floor: with.misses_beyond_floor - without.misses_beyond_floor,
            without_monitor: without,
            with_monitor: with,
            recording,
        }
    }

    fn table(&self) -> String {
        let line = |name: &str, s: &Side| {
            format!(
                "  {name:<16} round trip p50 {:>8} us p99 {:>8} us (ping-pong floor p50 {:>8} us), misses {} ({:.1} beyond the floor)\n",
                fmt_us(s.round_trip.p50),
                fmt_us(s.round_trip.p99),
                fmt_us(s.pingpong_round_trip.p50),
                s.misses,
                s.misses_beyond_floor
            )
        };
        let c = &self.recording.counts;
        format!(
            "with and without the monitor:\n{}{}  round trip p50 ratio {} (target <= {TARGET_RATIO}x); recorded {} states, {} commands, {} states missing\n",
            line("without monitor", &self.without_monitor),
            line("with monitor", &self.with_monitor),
            fmt_ratio(self.round_trip_p50_ratio),
            c.states,
            c.commands,
            c.state_gaps
        )
    }
}

/// Runs the recorded second run into `out_dir/with-monitor`, prints the comparison with
/// `first` and writes it; returns the outputs that could not be written.
pub fn run(args: &LoopArgs, first: &LoopRun, out_dir: &Path) -> anyhow::Result<Vec<String>> {
    let dir = out_dir.join("with-monitor");
    eprintln!("bench: the same again with the monitor recording the loop");
    let mut second = run_once(&args.opts, args.rate, args.wait, &dir, true, true)?;
    let mut failures = render::write_outputs(&mut second, &dir, args.plots.no_plots);
    let recording = second
        .recording
        .context("the recorded run has no recording")?;
    let comparison = Comparison::of(&first.report, &second.report, recording);
    print!("{}", comparison.table());
    if let Err(e) = timing::write_json(&out_dir.join("monitor-comparison.json"), &comparison) {
        failures.push(e.to_string());
    }
    Ok(failures)
}
