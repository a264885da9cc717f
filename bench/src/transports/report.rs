//! The JSON report of `bench transports` (`--json`, and `report.json` in the output
//! directory). Every figure is in nanoseconds unless its name says otherwise; percentile
//! summaries are [`Stats`] (n, min, p50, p90, p99, p99.9, max, mean) as everywhere in the bench.

use serde::{Deserialize, Serialize};

use super::link::{ReadMode, Transport};
use super::paced::RealtimeFigures;
use crate::WaitMode;
use crate::environment::Environment;
use crate::stats::{Ratios, Spread, Stats};

/// The report's format name; a change of meaning changes its number.
pub const SCHEMA: &str = "dip.bench.transports/2";

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransportsReport {
    /// [`SCHEMA`].
    pub schema: String,
    /// When the run ended (UTC, RFC 3339).
    pub utc: String,
    /// What the figures were measured on.
    pub environment: Environment,
    /// Lockstep steps of every loop, and how many at the start each leaves out of its
    /// statistics (page faults and caches warming up).
    pub steps: u64,
    pub warmup_steps: u64,
    /// The same loop in one process (`controller simulate`'s closed loop, no transport): what
    /// every loop over a transport must reproduce bit for bit.
    pub reference: Reference,
    /// How many times every lockstep case ran (`--rounds`), interleaved: round after round.
    pub rounds: usize,
    /// One entry per transport, wake-up, payload size, read mode and round, in the order they
    /// ran.
    pub cases: Vec<CaseReport>,
    /// One entry per transport, wake-up, payload size and read mode: its figures over the
    /// rounds (with one round, that round's).
    pub over_rounds: Vec<CaseRounds>,
    /// iceoryx2 loops side by side, one entry per number of loops.
    pub scale: Vec<ScaleReport>,
    /// The same loops paced by the clock (`None` with `--realtime-s 0`).
    #[serde(default)]
    pub realtime: Option<RealtimeReport>,
}

/// The in-process run every loop is checked against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// The plant's state after the last step.
    pub final_state: [f64; 6],
    /// FNV-1a over every command's `u` bits, stage and flags, in order (see
    /// `transports::peer::digest_command`).
    pub command_digest: u64,
}

/// One loop over one transport, in one round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseReport {
    /// The round it ran in, from 0.
    pub round: usize,
    pub transport: Transport,
    /// `spin` (busy-poll) or `event` (blocking wake-up: iceoryx2 events, `ppoll` on a socket).
    pub wait: WaitMode,
    /// Extra payload bytes behind the State (written in place every step by the plant).
    pub payload_bytes: usize,
    /// How the controller read the payload: `full` (checksum over every byte) or `roi` (256
    /// bytes in the middle).
    pub read: ReadMode,
    /// Bytes of one frame: the State (its `repr(C)` size, 112 bytes) and the payload.
    pub frame_bytes: usize,
    /// `ok`, `error` (the run failed: `error` says why) or `skipped` (not run: `error` says
    /// why, e.g. a receive buffer too small for the frame).
    pub outcome: String,
    pub error: Option<String>,
    /// Lockstep steps per second (wall time of the whole loop: simulator, payload writes,
    /// transport both ways, law).
    pub steps_per_s: Option<f64>,
    /// Frame published (payload written) to its answer taken by the plant.
    pub round_trip: Option<Stats>,
    /// The controller's share of each round trip: frame taken to answer sent (the payload
    /// read and the law).
    pub controller_time: Option<Stats>,
    /// The law's own time per answer, measured by the controller around
    /// `controller::answer::decide` (the intake check, the law, the guard).
    #[serde(default)]
    pub law: Option<Stats>,
    /// Round trip over the physical floor's (`shm`) of the same payload, read mode and round.
    pub vs_floor: Option<Ratios>,
    /// Frames whose payload (the part read) was not the bytes written for that step: 0.
    pub payload_mismatches: Option<u64>,
    /// Final state and command digest equal the reference's, bit for bit.
    pub matches_reference: Option<bool>,
    pub command_digest: Option<u64>,
    pub final_state: Option<[f64; 6]>,
}

/// One case over the rounds it ran in. A shared host can move the cost of moving bytes
/// between the two cores by 2-4x from one second to the next (most likely where it places the
/// two vCPUs), so one run's ratio to a floor measured seconds earlier can read anything in
/// that range; the ratio taken within each round, a few seconds apart at most, and its spread
/// over the rounds are the figures to read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseRounds {
    pub transport: Transport,
    pub wait: WaitMode,
    pub payload_bytes: usize,
    pub read: ReadMode,
    pub frame_bytes: usize,
    /// Rounds it ran in, and of them those that ran (`ok`).
    pub rounds: usize,
    pub ok_rounds: usize,
    /// Over the rounds that ran: steps/s, the round trip's p50 and p99 (ns), the controller's
    /// share p50 (ns), and the round trip p50 over the floor's of the same round.
    pub steps_per_s: Option<Spread>,
    pub round_trip_p50_ns: Option<Spread>,
    pub round_trip_p99_ns: Option<Spread>,
    pub controller_time_p50_ns: Option<Spread>,
    pub vs_floor_p50: Option<Spread>,
    /// Every round that ran reproduced the reference and saw only the payloads written.
    pub all_match_reference: bool,
    /// The first round that did not run: its outcome and why (`skipped: ...`, `error: ...`).
    pub first_failure: Option<String>,
}

impl CaseRounds {
    /// The cases of `cases` grouped over their rounds, in the order they first ran (pure).
    pub fn of_all(cases: &[CaseReport]) -> Vec<Self> {
        let key = |c: &CaseReport| (c.transport, c.wait, c.payload_bytes, c.read);
        let mut keys = Vec::new();
        for c in cases {
            if !keys.contains(&key(c)) {
                keys.push(key(c));
            }
        }
        keys.into_iter()
            .map(|k| {
                let of: Vec<&CaseReport> = cases.iter().filter(|c| key(c) == k).collect();
                Self::of(&of)
            })
            .collect()
    }

    fn of(rounds: &[&CaseReport]) -> Self {
        let ok: Vec<&&CaseReport> = rounds.iter().filter(|c| c.outcome == "ok").collect();
        let spread =
            |f: &dyn Fn(&CaseReport) -> Option<f64>| Spread::of(ok.iter().filter_map(|c| f(c)));
        let first = rounds[0];
        Self {
            transport: first.transport,
            wait: first.wait,
            payload_bytes: first.payload_bytes,
            read: first.read,
            frame_bytes: first.frame_bytes,
            rounds: rounds.len(),
            ok_rounds: ok.len(),
            steps_per_s: spread(&|c| c.steps_per_s),
            round_trip_p50_ns: spread(&|c| c.round_trip.map(|s| s.p50 as f64)),
            round_trip_p99_ns: spread(&|c| c.round_trip.map(|s| s.p99 as f64)),
            controller_time_p50_ns: spread(&|c| c.controller_time.map(|s| s.p50 as f64)),
            vs_floor_p50: spread(&|c| c.vs_floor.and_then(|v| v.p50)),
            all_match_reference: ok
                .iter()
                .all(|c| c.matches_reference == Some(true) && c.payload_mismatches == Some(0)),
            first_failure: rounds
                .iter()
                .find_map(|c| Some(format!("{}: {}", c.outcome, c.error.as_ref()?))),
        }
    }
}

/// iceoryx2 loops side by side in lockstep (each its own loop name and services, every plant
/// on the plant's core and every controller on the controller's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScaleReport {
    pub loops: usize,
    pub wait: WaitMode,
    pub payload_bytes: usize,
    /// `ok` or `error` (`error` says why).
    pub outcome: String,
    pub error: Option<String>,
    /// Steps of all loops over the longest loop's wall time.
    pub aggregate_steps_per_s: Option<f64>,
    pub per_loop: Vec<ScaleLoop>,
    /// Every loop reproduced the reference bit for bit (no crosstalk, nothing lost).
    pub all_match_reference: Option<bool>,
}

/// One loop of a side-by-side run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScaleLoop {
    pub loop_name: String,
    pub steps_per_s: f64,
    pub round_trip: Stats,
    pub payload_mismatches: u64,
    pub matches_reference: bool,
}

/// The real-time part: every transport paced by the clock, iceoryx2 loops side by side at the
/// rate, and the rate sweep. The State alone (no extra payload).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RealtimeReport {
    /// Seconds of every case and side-by-side run (`--realtime-s`), its rate (`--realtime-hz`)
    /// and its warm-up ticks (left out of every figure and count).
    pub seconds: f64,
    pub rate_hz: f64,
    pub warmup_ticks: u64,
    /// One entry per transport and wake-up, the floor (`shm`, spin) first.
    pub cases: Vec<RealtimeCase>,
    /// iceoryx2 loops side by side at the rate, one entry per number of loops (`--loops`).
    pub scale: Vec<RealtimeScale>,
    /// `None` with `--sweep-s 0`.
    pub sweep: Option<RateSweep>,
}

/// One transport in one wake-up mode paced by the clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RealtimeCase {
    pub transport: Transport,
    pub wait: WaitMode,
    pub rate_hz: f64,
    /// `ok`, `error` or `skipped` (`error` says why).
    pub outcome: String,
    pub error: Option<String>,
    /// The schedule: ticks, answers in time, misses, the wake's and the answer's lateness.
    pub figures: Option<RealtimeFigures>,
    /// Frame published to its answer taken, answered ticks.
    pub round_trip: Option<Stats>,
    /// The controller's share of each answered round trip (frame taken to answer sent).
    pub controller_time: Option<Stats>,
    /// The law's own time per answer inside the loop (as [`CaseReport::law`]).
    pub law: Option<Stats>,
    /// Round trip over the floor's (`shm` at the same rate in the same part of the run).
    pub vs_floor: Option<Ratios>,
    pub payload_mismatches: Option<u64>,
    /// With no miss at all (warm-up included) the commands and final state equal the
    /// in-process run's of as many steps, bit for bit; `None` when a tick missed (the plant
    /// then held the last command, so the run differs by design).
    pub matches_reference: Option<bool>,
}

/// iceoryx2 loops side by side in real time (each its own services, every plant on the
/// plant's core and every controller on the controller's, all on one schedule's rate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RealtimeScale {
    pub loops: usize,
    pub wait: WaitMode,
    pub rate_hz: f64,
    /// `ok` or `error` (`error` says why).
    pub outcome: String,
    pub error: Option<String>,
    pub per_loop: Vec<RealtimeCase>,
    /// Misses of all loops, and of the worst loop.
    pub total_misses: Option<u64>,
    pub worst_loop_misses: Option<u64>,
}

/// Every transport and wake-up at rising rates, short runs; the highest clean rate of each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RateSweep {
    /// Seconds per point (`--sweep-s`) and the rates (`--sweep-rates`).
    pub seconds_per_point: f64,
    pub rates_hz: Vec<f64>,
    /// A point is clean when it ran and its misses are at most this share of its ticks
    /// (`--clean-miss-share`).
    pub max_miss_share: f64,
    pub points: Vec<SweepPoint>,
    pub highest_clean: Vec<HighestClean>,
}

/// One point of the sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    #[serde(flatten)]
    pub case: RealtimeCase,
    /// Misses over ticks (after the warm-up).
    pub miss_share: Option<f64>,
    pub clean: bool,
}

/// The highest clean rate of one transport and wake-up (`None`: no rate was clean).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HighestClean {
    pub transport: Transport,
    pub wait: WaitMode,
    pub rate_hz: Option<f64>,
}
