//! The summaries a run writes, `plant-summary.json` and `controller-summary.json`: how the
//! run ended, what was asked and granted, the counters, the events, the percentiles; and the
//! JSON they are written and read as. The file layout of a run is in
//! [`crate::runtime::timing`].

use std::collections::BTreeMap;
use std::fs;
use std::io::{self, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::runtime::bus::WaitMode;
use crate::runtime::clock::ClockMode;
use crate::runtime::output::{OutputError, OutputFile};
use crate::runtime::timing::{Role, Stats};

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
    pub wait: WaitMode,
    /// `--cpu`, if given (pinning failure is an error, so a value here was granted).
    pub cpu: Option<usize>,
    /// The real-time settings asked for and granted (their keys at this level of the JSON).
    #[serde(flatten)]
    pub rt: RtGrant,
    /// Process id (for matching logs).
    pub pid: u32,
    /// CLOCK_MONOTONIC ns when the loop started (after peer discovery) and ended.
    pub started_ns: u64,
    pub ended_ns: u64,
    /// How the run ended, and the error message when it failed.
    pub outcome: Outcome,
    pub error: Option<String>,
}

/// `--rt-priority` and `--mlock` as asked for, and whether the system granted them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RtGrant {
    /// `--rt-priority`, if given, and whether SCHED_FIFO was granted.
    pub rt_priority: Option<i32>,
    pub rt_priority_granted: bool,
    /// `--mlock` given, and whether mlockall was granted.
    pub mlock: bool,
    pub mlock_granted: bool,
}

impl RunInfo {
    /// A run about to start: what the process was asked for and granted, the loop window and
    /// the outcome still to come.
    pub fn running(loop_name: &str, wait: WaitMode, cpu: Option<usize>, rt: RtGrant) -> Self {
        Self {
            loop_name: loop_name.to_owned(),
            wait,
            cpu,
            rt,
            pid: std::process::id(),
            started_ns: 0,
            ended_ns: 0,
            outcome: Outcome::Running,
            error: None,
        }
    }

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
    /// Ticks answered by a command for an older state within `--command-max-age` (a link
    /// slower than the period); counted in `answered`, not in `late_commands`.
    #[serde(default)]
    pub aged_answers: u64,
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
    /// Pings of the in-loop floor sent (`--probe-floor`), and those whose echo came within a
    /// quarter period (each one a `probe_round_trip_ns` in the per-tick file).
    #[serde(default)]
    pub probes_sent: u64,
    #[serde(default)]
    pub probes_answered: u64,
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
    pub clock: ClockMode,
    pub rate_hz: f64,
    /// The period of the schedule, ns (rounded from `1 / rate_hz`); the integration step is
    /// exactly `1 / rate_hz` s.
    pub period_ns: u64,
    /// Real time: the deadlines fall this long after whole periods of the monotonic clock,
    /// ns (`--phase-us`); 0 in lockstep.
    #[serde(default)]
    pub phase_ns: u64,
    pub substeps: u32,
    pub watchdog_periods: u64,
    /// How many periods older than the newest state an answer may be and still count
    /// (`--command-max-age`; 0: only the answer to the newest state).
    #[serde(default)]
    pub command_max_age: u64,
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
    /// Rehearsals of the law before a state was due (`controller run --rehearse-us`).
    #[serde(default)]
    pub rehearsals: u64,
    /// Pings of the in-loop floor echoed (`controller run --probe-floor`).
    #[serde(default)]
    pub probes_echoed: u64,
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

/// A summary with its run record, so both processes end their run the same way.
pub trait RunRecord: Serialize {
    fn run_mut(&mut self) -> &mut RunInfo;
}

impl RunRecord for PlantSummary {
    fn run_mut(&mut self) -> &mut RunInfo {
        &mut self.run
    }
}

impl RunRecord for ControllerSummary {
    fn run_mut(&mut self) -> &mut RunInfo {
        &mut self.run
    }
}

/// Writes the final summary to `file`, whole or not at all, after marking the run failed by
/// the outputs lost so far (`failures`); a write that fails is added to both.
pub fn write_final_summary<S: RunRecord>(
    file: OutputFile,
    summary: &mut S,
    failures: &mut Vec<OutputError>,
) {
    summary.run_mut().add_failures(failures);
    if let Err(e) = file.write(|w| write_json_to(w, &*summary)) {
        summary.run_mut().add_failures(std::slice::from_ref(&e));
        failures.push(e);
    }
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
