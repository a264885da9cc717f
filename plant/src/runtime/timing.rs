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
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use serde::{Deserialize, Serialize};

use crate::runtime::intervals::IntervalTx;
use crate::runtime::output::OutputError;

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
/// * `flags`: the state's `StateFlags` bits.
pub const TICKS_HEADER: &str =
    "seq,deadline_ns,wake_ns,state_published_ns,command_received_ns,command_seq,flags";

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

/// How a process's run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The run went to its planned end (plant: all ticks; controller: END_OF_RUN answered).
    Completed,
    /// SIGINT or SIGTERM ended the run early; everything recorded up to then was written.
    Signal,
    /// The run failed (see `error`); everything recorded up to then was written.
    Error,
    /// The run is still going: the periodic summary of a plant or controller. Left in the
    /// file when the process died without writing its final summary (SIGKILL, a crash).
    Running,
}

/// What a process was asked to do and what the system granted, shared by both summaries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// `--loop`.
    pub loop_name: String,
    /// `--wait`: `spin` or `event`.
    pub wait: String,
    /// `--cpu`, if given (pinning failure is an error, so a value here was granted).
    pub cpu: Option<usize>,
    /// `--rt-priority`, if given, and whether SCHED_FIFO was granted.
    pub rt_priority: Option<i32>,
    pub rt_priority_granted: bool,
    /// `--mlock` given, and whether mlockall was granted.
    pub mlock: bool,
    pub mlock_granted: bool,
    /// Process id (for matching logs).
    pub pid: u32,
    /// CLOCK_MONOTONIC ns when the loop started (after peer discovery) and ended.
    pub started_ns: u64,
    pub ended_ns: u64,
    /// How the run ended, and the error message when it failed.
    pub outcome: Outcome,
    pub error: Option<String>,
}

impl RunInfo {
    /// Marks the run failed by output errors, after the error that ended it, if any: a run
    /// whose outputs were lost did not complete.
    pub fn add_failures<E: std::fmt::Display>(&mut self, failures: &[E]) {
        if failures.is_empty() {
            return;
        }
        let mut parts: Vec<String> = self.error.take().into_iter().collect();
        parts.extend(failures.iter().map(ToString::to_string));
        self.error = Some(parts.join("; "));
        self.outcome = Outcome::Error;
    }
}

/// Counters of the plant. Invariants (checked by the tests):
/// `answered + missed == ticks`;
/// `missed == missed_no_command + missed_stale_command + missed_rejected + missed_tick_late
/// + missed_state_dropped + fault_commands_dropped`;
/// in lockstep, `missed == 0` unless faults drop samples or the run ended on an error or a signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PlantCounters {
    /// Periods integrated (each one tick of the schedule).
    pub ticks: u64,
    /// States handed to the bus (`ticks + 1`: the initial state and one per tick).
    pub states_published: u64,
    /// Commands taken off the bus (any seq).
    pub commands_received: u64,
    /// Ticks whose state was answered by a valid command before the next tick.
    pub answered: u64,
    /// Ticks without such a command: the plant held the last command (or braked).
    pub missed: u64,
    /// Misses where nothing new arrived.
    pub missed_no_command: u64,
    /// Misses where only a command for an older state arrived.
    pub missed_stale_command: u64,
    /// Misses where the answer was refused (contract version, non-finite u, HOLD flag).
    pub missed_rejected: u64,
    /// Misses where nothing came but the plant itself left no time: the state was published
    /// at or after the deadline of its answer (real time: the plant was a period late).
    pub missed_tick_late: u64,
    /// Commands that arrived after their deadline (answering an older state).
    pub late_commands: u64,
    /// Command sequence numbers skipped between consecutive received commands.
    pub command_seq_gaps: u64,
    /// Commands with a seq ahead of the newest state (crosstalk or a confused peer).
    pub unexpected_commands: u64,
    /// Commands refused for a wrong contract version.
    pub bad_version_commands: u64,
    /// Commands refused for a non-finite `u`.
    pub non_finite_commands: u64,
    /// Commands carrying the HOLD flag.
    pub hold_commands: u64,
    /// Longest run of consecutive misses.
    pub max_consecutive_misses: u64,
    /// Times the watchdog put the plant into its safe state.
    pub safe_state_entries: u64,
    /// Bus samples not recorded because the recording's reserved capacity was full.
    #[serde(default)]
    pub recording_lost: u64,
    /// Ticks spent in the safe state.
    pub safe_state_ticks: u64,
    /// Real-time ticks that started a whole period or more after their deadline.
    pub ticks_overrun: u64,
    /// Ticks where the backend clamped the command to its actuator limit.
    pub saturated_ticks: u64,
    /// End-stop hits of the cart.
    pub end_stop_hits: u64,
    /// Misses of ticks whose state the sensor path withheld (no answer was expected).
    #[serde(default)]
    pub missed_state_dropped: u64,
    /// Fault injection: states withheld from the bus (drops, a sample delay line filling).
    #[serde(default)]
    pub fault_states_dropped: u64,
    /// Fault injection: published states whose values differ from the true state (noise,
    /// bias, a stuck channel, delay).
    #[serde(default)]
    pub fault_states_altered: u64,
    /// Fault injection: answers dropped on the actuator path (each one a miss).
    #[serde(default)]
    pub fault_commands_dropped: u64,
    /// Fault injection: ticks that applied a command from the delay line (or, while it
    /// fills, zero) instead of the newest one.
    #[serde(default)]
    pub fault_commands_delayed: u64,
    /// Fault injection: kicks applied to the rods.
    #[serde(default)]
    pub fault_kicks: u64,
    /// Misses while the controller was gone (lockstep then ticks at the period's pace).
    #[serde(default)]
    pub missed_peer_absent: u64,
    /// Times the controller was found gone (its iceoryx2 node dead or its ports closed) while
    /// a lockstep plant waited for its answer. Real time asks no such question: its watchdog
    /// brakes whatever the cause.
    #[serde(default)]
    pub controller_losses: u64,
    /// Events not kept because the event list's reserved room was full.
    #[serde(default)]
    pub events_lost: u64,
    /// Real time: trajectory and tick rows not written because the ring to the file writer was
    /// full (the loop never waits for the disk); the files then skip those seqs.
    #[serde(default)]
    pub records_lost: u64,
    /// Late commands answering a state too old to still be in the loop's window of publish
    /// times (see `plant::runner::PUBLISHED_WINDOW`): their round trip is not in the histogram.
    #[serde(default)]
    pub round_trips_unmeasured: u64,
}

/// What happened to the loop, and when (the plant's log of its watchdog and its peer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlantEventKind {
    /// No answer came and iceoryx2 reports the controller's node dead or its ports closed.
    ControllerLost,
    /// A command answered a state again after the controller was lost.
    ControllerBack,
    /// The watchdog braked: `watchdog_periods` ticks in a row without a valid command.
    SafeStateEntered,
    /// Valid commands for `watchdog_periods` ticks in a row: the controller drives again.
    SafeStateLeft,
}

/// One entry of [`PlantSummary::events`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantEvent {
    /// Seq of the tick it happened in (the state the tick started from).
    pub seq: u64,
    /// Plant time of that state, s.
    pub t_s: f64,
    pub kind: PlantEventKind,
}

/// `plant-summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantSummary {
    pub role: Role,
    pub contract_version: u32,
    pub run: RunInfo,
    /// `realtime` or `lockstep`.
    pub clock: String,
    pub rate_hz: f64,
    /// The period of the schedule, ns (rounded from `1 / rate_hz`); the integration step is
    /// exactly `1 / rate_hz` s.
    pub period_ns: u64,
    pub substeps: u32,
    pub watchdog_periods: u64,
    /// The backend's name (`simulator`, ...).
    pub backend: String,
    /// Seq of the last state published (it carries END_OF_RUN); in a periodic summary
    /// (`"outcome": "running"`), the newest one, whose rows `0..last_seq` are on disk.
    pub last_seq: u64,
    /// Plant time of the last state, s.
    pub plant_time_s: f64,
    /// Final state `[x, x_dot, th1, th1_dot, th2, th2_dot]`.
    pub final_state: [f64; 6],
    pub counters: PlantCounters,
    /// Percentiles of every metric, keyed by [`Metric::name`].
    pub metrics: BTreeMap<String, Stats>,
    /// Steps per second of wall time over the loop (lockstep throughput).
    pub steps_per_s: f64,
    /// The watchdog's and the peer's events, in order.
    #[serde(default)]
    pub events: Vec<PlantEvent>,
}

/// Counters of the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ControllerCounters {
    /// States taken off the bus.
    pub states_received: u64,
    /// Commands handed to the bus (with or without HOLD).
    pub commands_published: u64,
    /// States accepted and answered by the law.
    pub states_answered: u64,
    /// State sequence numbers skipped (latest-value QoS dropped them, or the plant did).
    pub state_seq_gaps: u64,
    /// States whose seq did not increase (a restarted plant); the law is reset on each.
    pub state_seq_regressions: u64,
    /// States refused for a wrong contract version.
    pub bad_version_states: u64,
    /// States refused for a non-finite value.
    pub non_finite_states: u64,
    /// Commands published with HOLD: the state was refused, or the law gave no finite command.
    pub hold_commands: u64,
    /// States refused for a finite value beyond its bound (the preset's `[state_check]`).
    #[serde(default)]
    pub out_of_range_states: u64,
    /// Real-time states refused as older than `state_check.max_age_s` when received.
    #[serde(default)]
    pub stale_states: u64,
    /// Real time: stretches of more than `--state-timeout` without a state.
    #[serde(default)]
    pub state_outages: u64,
    /// Times the plant was found gone (its iceoryx2 node dead or its ports closed) while no
    /// state came; the law is reset and the next plant is a fresh start.
    #[serde(default)]
    pub plant_losses: u64,
    /// The END_OF_RUN state was answered.
    pub end_of_run: bool,
}

/// `controller-summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerSummary {
    pub role: Role,
    pub contract_version: u32,
    pub run: RunInfo,
    /// `--preset`.
    pub preset: String,
    /// `--estimate-velocities` given.
    pub estimate_velocities: bool,
    /// Seq of the first state received since the start or the last plant restart (states
    /// before it were published before the controller's first poll); without restarts,
    /// `states_received + state_seq_gaps == last_seq - first_seq + 1`.
    pub first_seq: Option<u64>,
    /// The plant's period seen on the bus (plant time over seq), s.
    pub plant_period_s: Option<f64>,
    /// The period the controller's preset is tuned for, s.
    pub controller_period_s: f64,
    /// Seq of the last state answered.
    pub last_seq: Option<u64>,
    /// Wire value of the stage of the last command.
    pub last_stage: u32,
    pub counters: ControllerCounters,
    pub metrics: BTreeMap<String, Stats>,
}

/// Writes `value` as pretty JSON to `path`, whole or not at all (see [`crate::runtime::output`]).
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), OutputError> {
    crate::runtime::output::write_file(path, |out| write_json_to(out, value))
}

/// Writes `value` as pretty JSON and a newline to `out`.
pub fn write_json_to<T: Serialize, W: Write>(mut out: W, value: &T) -> io::Result<()> {
    // `io::Error::from` hands back the writer's own error (a full disk) unchanged.
    serde_json::to_writer_pretty(&mut out, value).map_err(io::Error::from)?;
    out.write_all(b"\n")
}

/// Reads a summary written by [`write_json`].
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> io::Result<T> {
    let text = fs::read_to_string(path)?;
    serde_json::from_str(&text).map_err(|e| {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!("{}: {e}", path.display()),
        )
    })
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
