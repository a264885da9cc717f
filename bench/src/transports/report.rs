//! The JSON report of `bench transports` (`--json`, and `report.json` in the output
//! directory). Every figure is in nanoseconds unless its name says otherwise; percentile
//! summaries are [`Stats`] (n, min, p50, p90, p99, p99.9, max, mean) as everywhere in the bench.

use serde::{Deserialize, Serialize};

use super::link::{ReadMode, Transport};
use crate::WaitMode;
use crate::environment::Environment;
use crate::stats::{Ratios, Stats};

/// The report's format name; a change of meaning changes its number.
pub const SCHEMA: &str = "dip.bench.transports/1";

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
    /// One entry per transport, wake-up, payload size and read mode.
    pub cases: Vec<CaseReport>,
    /// iceoryx2 loops side by side, one entry per number of loops.
    pub scale: Vec<ScaleReport>,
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

/// One loop over one transport.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseReport {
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
    /// Round trip over the physical floor's (`shm`) of the same payload and read mode.
    pub vs_floor: Option<Ratios>,
    /// Frames whose payload (the part read) was not the bytes written for that step: 0.
    pub payload_mismatches: Option<u64>,
    /// Final state and command digest equal the reference's, bit for bit.
    pub matches_reference: Option<bool>,
    pub command_digest: Option<u64>,
    pub final_state: Option<[f64; 6]>,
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
