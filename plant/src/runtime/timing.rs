//! Timing records shared by the plant, the controller and the bench: metric names, the
//! pre-allocated [`Recorder`], and the layout of the files a run writes.
//!
//! Defined once here so every reader and writer agrees. A run with `--out-dir DIR` writes:
//!
//! | file                         | writer     | content                                             |
//! |------------------------------|------------|-----------------------------------------------------|
//! | `plant-summary.json`         | plant      | [`PlantSummary`]                                    |
//! | `plant-histograms.hlog`      | plant      | HdrHistogram interval log, per second and metric    |
//! | `plant-trajectory.csv`       | plant      | [`TRAJECTORY_HEADER`], one row per published state  |
//! | `plant-ticks.csv`            | plant      | [`TICKS_HEADER`], raw timestamps per tick           |
//! | `controller-summary.json`    | controller | [`ControllerSummary`]                               |
//! | `controller-histograms.hlog` | controller | HdrHistogram interval log, per second and metric    |
//!
//! The plant's CSV files are streamed while the run goes: a writer thread appends blocks of
//! whole rows (see [`crate::runtime::stream`]), and `plant-summary.json` is replaced (whole, by
//! rename) about once a second with the counters so far and `"outcome": "running"`, then once more
//! at the end with the final outcome and the metrics. So a plant killed mid-run leaves a summary at
//! most about a second old, and at least the rows it counts (the last line may be cut short).
//! `controller-summary.json` is replaced the same way (counters so far, no metrics), from the
//! controller's own writer thread. Both histogram logs are streamed by the same writer threads
//! (see [`crate::runtime::intervals`]): about once a second, one interval per metric, appended as
//! whole lines, the last one at the end; a killed process keeps the intervals up to about a second
//! before, and the file parses at every moment.
//!
//! Histogram values are nanoseconds of `CLOCK_MONOTONIC` (the log's max-value divisor is 1, so
//! HdrHistogram tools report ns), compressed as the standard log's V2 deflate encoding. Each
//! line is one interval of one metric, tagged with [`Metric::name`]; its start timestamp is in
//! seconds since the loop started (the summary's `run.started_ns`), its length in seconds. The
//! intervals tile the run; there is no whole-run entry: the intervals of one tag add up to the
//! whole run (see [`read_interval_log`]), exactly the histograms of the final summary's
//! `metrics`. Values come only from the samples' timestamps and the tick schedule.

use std::collections::BTreeMap;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use serde::{Deserialize, Serialize};

use crate::runtime::intervals::IntervalTx;

/// The summaries and their JSON, which readers have always found here.
pub use crate::runtime::summary::{
    ControllerCounters, ControllerSummary, Outcome, PlantCounters, PlantEvent, PlantEventKind,
    PlantSummary, RtGrant, RunInfo, read_json, write_json, write_json_to,
};

/// Now on `CLOCK_MONOTONIC`, ns: the one clock domain of every timestamp on the bus.
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * bus_types::NANOS_PER_SECOND + ts.tv_nsec as u64
}

/// One timing figure. Every process records the metrics it can observe (see each variant);
/// a metric a process cannot observe stays empty (n = 0) in its files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Metric {
    /// Plant, real-time clock: wake-up time minus the tick's absolute deadline.
    TickLateness,
    /// Plant, real-time clock: interval between consecutive wake-ups (reported beside the
    /// lateness; it hides constant lateness, so it is never the headline figure).
    TickInterval,
    /// Controller (and plant, from the command's echoes): state received - state published.
    StateToController,
    /// Plant: command received - command published.
    CommandToPlant,
    /// Plant: command received - state published, for the command answering that state.
    RoundTrip,
    /// Controller (and plant, from echoes): control law finished - state received.
    ControlLaw,
    /// Plant: time to apply the command, integrate one period and publish (wake -> published).
    PlantStep,
    /// Controller: state received -> command handed to the bus.
    ControllerCycle,
}

impl Metric {
    /// Every metric, in file order.
    pub const ALL: [Metric; 8] = [
        Metric::TickLateness,
        Metric::TickInterval,
        Metric::StateToController,
        Metric::CommandToPlant,
        Metric::RoundTrip,
        Metric::ControlLaw,
        Metric::PlantStep,
        Metric::ControllerCycle,
    ];

    /// The tag in the histogram log and the key in the summaries.
    pub const fn name(self) -> &'static str {
        match self {
            Metric::TickLateness => "tick_lateness",
            Metric::TickInterval => "tick_interval",
            Metric::StateToController => "state_to_controller",
            Metric::CommandToPlant => "command_to_plant",
            Metric::RoundTrip => "round_trip",
            Metric::ControlLaw => "control_law",
            Metric::PlantStep => "plant_step",
            Metric::ControllerCycle => "controller_cycle",
        }
    }

    /// The metric for a tag, if it is one of ours.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    const fn index(self) -> usize {
        self as usize
    }
}

/// Which process wrote a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Plant,
    Controller,
}

impl Role {
    /// The file-name prefix of this role.
    pub const fn as_str(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Controller => "controller",
        }
    }
}

/// `<dir>/<role>-summary.json`.
pub fn summary_path(dir: &Path, role: Role) -> PathBuf {
    dir.join(format!("{}-summary.json", role.as_str()))
}

/// `<dir>/<role>-histograms.hlog`.
pub fn histograms_path(dir: &Path, role: Role) -> PathBuf {
    dir.join(format!("{}-histograms.hlog", role.as_str()))
}

/// `<dir>/plant-trajectory.csv`.
pub fn trajectory_path(dir: &Path) -> PathBuf {
    dir.join("plant-trajectory.csv")
}

/// `<dir>/plant-ticks.csv`.
pub fn ticks_path(dir: &Path) -> PathBuf {
    dir.join("plant-ticks.csv")
}

/// Header of the trajectory CSV. Row k: the state published with `seq = k`, `t = k * dt`, and
/// the command `u` (with its `stage`) the plant applied over `[t, t + dt]`; the last row (the
/// END_OF_RUN state) carries the answer the controller gave to it, not applied (NaN when it
/// never came). Floats are printed in Rust's shortest round-trip form (`0.001`, `1.0`,
/// `7.9e-18`), so parsing them back is exact.
pub const TRAJECTORY_HEADER: &str = "t,x,x_dot,theta1,theta1_dot,theta2,theta2_dot,u,stage";

/// Header of the per-tick timing CSV (all `*_ns` are CLOCK_MONOTONIC ns, 0 when not
/// applicable; `command_seq` is -1 when no command answered the tick).
///
/// * `deadline_ns`: the tick's absolute deadline (real-time), or 0 (lockstep);
/// * `wake_ns`: when the plant started the tick;
/// * `state_published_ns`: when the state with this `seq` was handed to the bus;
/// * `command_received_ns`: when the command answering this state was taken off the bus;
/// * `flags`: the state's `StateFlags` bits;
/// * `probe_round_trip_ns`: with `--probe-floor`, the round trip of the bare ping sent in the
///   middle of this period over the loop's own endpoint types, on a loop of its own, and
///   echoed by the controller with nothing in between: the transport's floor, measured in the
///   same processes a few hundred microseconds from the loop's own round trip (0: no probe, or
///   its echo did not come within a quarter period);
/// * `state_received_ns`, `command_published_ns`: the controller's stamps on the command
///   answering this state (when it took the state off the bus, when it handed the command to
///   it), so the round trip splits into the way out, the controller's turn and the way back;
/// * `probe_published_ns`, `probe_received_ns`, `probe_echoed_ns`: the same three stamps for
///   the probe's ping and its echo.
pub const TICKS_HEADER: &str = "seq,deadline_ns,wake_ns,state_published_ns,command_received_ns,command_seq,flags,probe_round_trip_ns,state_received_ns,command_published_ns,probe_published_ns,probe_received_ns,probe_echoed_ns";

/// The complete lines of a streamed CSV file: a last line without its newline (a process killed
/// in the middle of a write) is left out.
pub fn complete_lines(text: &str) -> impl Iterator<Item = &str> {
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    complete.lines()
}

/// Highest value a histogram holds, ns; larger values are clamped to it (and counted as such
/// by their n, never dropped).
pub const HISTOGRAM_MAX_NS: u64 = 60 * bus_types::NANOS_PER_SECOND;

/// Significant figures of every histogram.
pub const HISTOGRAM_SIGFIG: u8 = 3;

/// Pre-allocated histograms, one per [`Metric`], over the whole run; with an interval log
/// attached, every value also goes into its current interval. Recording never allocates.
#[derive(Debug)]
pub struct Recorder {
    histograms: Vec<Histogram<u64>>,
    intervals: Option<IntervalTx>,
}

impl Default for Recorder {
    fn default() -> Self {
        Self::new()
    }
}

/// One histogram per [`Metric`], fixed bounds (recording never allocates), every count
/// written already.
pub fn metric_histograms() -> Vec<Histogram<u64>> {
    Metric::ALL
        .iter()
        .map(|_| {
            let mut h = Histogram::new_with_bounds(1, HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG)
                .expect("histogram bounds are valid");
            // Write every count now: the allocator hands out zero pages that are backed only
            // on the first write, so the first new extreme in the loop would take a page fault
            // (and show as RSS growth in a soak).
            h.clear();
            h
        })
        .collect()
}

impl Recorder {
    /// Allocates every histogram up front.
    pub fn new() -> Self {
        let histograms = metric_histograms();
        Self {
            histograms,
            intervals: None,
        }
    }

    /// Records one value, ns. Values outside `[1, HISTOGRAM_MAX_NS]` are clamped.
    #[inline]
    pub fn record(&mut self, metric: Metric, value_ns: u64) {
        let value_ns = value_ns.max(1);
        self.histograms[metric.index()].saturating_record(value_ns);
        if let Some(i) = &mut self.intervals {
            i.record(metric, value_ns);
        }
    }

    /// Streams every value from now on to the interval log behind `tx` as well.
    pub fn attach_intervals(&mut self, tx: IntervalTx) {
        self.intervals = Some(tx);
    }

    /// The loop starts at `origin_ns`: the interval log counts its time from there.
    pub fn begin_intervals(&mut self, origin_ns: u64) {
        if let Some(i) = &mut self.intervals {
            i.begin(origin_ns);
        }
    }

    /// Sends the current interval to the log's writer when one is due; true when it was sent
    /// (see [`IntervalTx::rotate`]). Allocation-free.
    #[inline]
    pub fn rotate_due(&mut self, now_ns: u64) -> bool {
        match &mut self.intervals {
            Some(i) if i.due(now_ns) => i.rotate(now_ns),
            _ => false,
        }
    }

    /// Sends the last interval (ending at `now_ns`) and closes the ring to the log's writer.
    /// The whole-run histograms stay.
    pub fn finish_intervals(&mut self, now_ns: u64) {
        if let Some(i) = self.intervals.take() {
            i.finish(now_ns);
        }
    }

    /// Records `later - earlier` (0 if the clock order is reversed, which one clock forbids).
    #[inline]
    pub fn record_span(&mut self, metric: Metric, earlier_ns: u64, later_ns: u64) {
        self.record(metric, later_ns.saturating_sub(earlier_ns));
    }

    /// The histogram of one metric.
    pub fn histogram(&self, metric: Metric) -> &Histogram<u64> {
        &self.histograms[metric.index()]
    }

    /// Percentile summary of every metric, keyed by [`Metric::name`].
    pub fn stats(&self) -> BTreeMap<String, Stats> {
        Metric::ALL
            .iter()
            .map(|m| (m.name().to_owned(), Stats::of(self.histogram(*m))))
            .collect()
    }
}

/// Reads an interval log written by [`crate::runtime::intervals`] (or any tagged log): the
/// histograms by tag, every interval of one tag added together (for our logs, the whole run so
/// far). A last line without its newline (a write cut short) is left out.
pub fn read_interval_log(path: &Path) -> io::Result<BTreeMap<String, Histogram<u64>>> {
    use base64::Engine as _;
    let bytes = fs::read(path)?;
    let complete = bytes
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(&bytes[..0], |i| &bytes[..=i]);
    let mut out: BTreeMap<String, Histogram<u64>> = BTreeMap::new();
    let mut deserializer = Deserializer::new();
    for entry in IntervalLogIterator::new(complete) {
        let entry = entry.map_err(|e| {
            io::Error::new(
                io::ErrorKind::InvalidData,
                format!("{}: {e:?}", path.display()),
            )
        })?;
        let LogEntry::Interval(interval) = entry else {
            continue;
        };
        let tag = interval
            .tag()
            .map(|t| t.as_str().to_owned())
            .unwrap_or_default();
        let raw = base64::engine::general_purpose::STANDARD
            .decode(interval.encoded_histogram())
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))?;
        let histogram: Histogram<u64> = deserializer
            .deserialize(&mut raw.as_slice())
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, format!("{e:?}")))?;
        match out.get_mut(&tag) {
            Some(existing) => existing
                .add(&histogram)
                .map_err(|e| io::Error::other(format!("{e:?}")))?,
            None => {
                out.insert(tag, histogram);
            }
        }
    }
    Ok(out)
}

/// n, min, percentiles and max of one histogram, ns (all 0 when n = 0).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Stats {
    pub n: u64,
    pub min: u64,
    pub p50: u64,
    pub p90: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
    pub mean: f64,
}

impl Stats {
    /// The summary of `h`.
    pub fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            n: h.len(),
            min: h.min(),
            p50: h.value_at_quantile(0.50),
            p90: h.value_at_quantile(0.90),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            max: h.max(),
            mean: h.mean(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metric_names_round_trip_and_are_unique() {
        for m in Metric::ALL {
            assert_eq!(Metric::from_name(m.name()), Some(m));
            assert_eq!(Metric::ALL[m.index()], m);
        }
        let mut names: Vec<_> = Metric::ALL.iter().map(|m| m.name()).collect();
        names.dedup();
        assert_eq!(names.len(), Metric::ALL.len());
    }

    #[test]
    fn the_streamed_log_adds_up_to_the_whole_run_recorder() {
        let dir = std::env::temp_dir().join(format!("timing-test-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let path = histograms_path(&dir, Role::Plant);
        let (tx, mut log) = crate::runtime::intervals::open(&path, Role::Plant).unwrap();
        let mut rec = Recorder::new();
        rec.attach_intervals(tx);
        rec.begin_intervals(0);
        for v in 1..=1000u64 {
            rec.record(Metric::RoundTrip, v * 1000);
            // Three intervals: two rotations on the way, the last at the end.
            if v % 400 == 0 {
                rec.rotate_due(v * crate::runtime::intervals::INTERVAL_NS);
                log.drain();
            }
        }
        rec.record(Metric::TickLateness, u64::MAX);
        rec.finish_intervals(2_000 * crate::runtime::intervals::INTERVAL_NS);
        assert!(log.finish().is_none());
        let back = read_interval_log(&path).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        fs::remove_dir_all(&dir).unwrap();
        assert_eq!(text.matches("Tag=round_trip,").count(), 3);
        assert_eq!(back.len(), Metric::ALL.len());
        let rt = &back["round_trip"];
        assert_eq!(rt.len(), 1000);
        assert_eq!(Stats::of(rt), Stats::of(rec.histogram(Metric::RoundTrip)));
        assert_eq!(back["tick_lateness"].len(), 1);
        assert!(back["control_law"].is_empty());
    }
}
