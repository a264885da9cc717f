//! `bridge-<side>-summary.json`: how the bridge's run ended (the processes' own `run` block),
//! what it forwarded each way, what it dropped and why, and the link's comings and goings.

use std::path::{Path, PathBuf};

use plant::runtime::summary::{RunInfo, RunRecord};
use serde::{Deserialize, Serialize};

use super::link::Mode;

/// Which end of the loop the bridge stands in for on its host.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BridgeSide {
    /// Beside the plant: local states out to the link, remote commands in (it is the plant's
    /// controller on this host's bus).
    Plant,
    /// Beside the controller: local commands out, remote states in (it is the controller's
    /// plant on this host's bus).
    Controller,
}

impl BridgeSide {
    /// The flag value.
    pub const fn as_str(self) -> &'static str {
        match self {
            BridgeSide::Plant => "plant",
            BridgeSide::Controller => "controller",
        }
    }
}

/// `<dir>/bridge-<side>-summary.json`.
pub fn summary_path(dir: &Path, side: BridgeSide) -> PathBuf {
    dir.join(format!("bridge-{}-summary.json", side.as_str()))
}

/// What the bridge forwarded and dropped. "Out" is local bus -> link (states on the plant
/// side, commands on the controller side), "in" is link -> local bus.
///
/// Invariants: `in_received == in_forwarded + in_superseded + in_delay_overflow + pending`,
/// where `pending` (at most one, plus the delay line) is what the run's end left undelivered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct BridgeCounters {
    /// Local samples put on the link.
    pub out_forwarded: u64,
    /// Jumps of more than one in `seq` between consecutive local samples: samples the local
    /// subscriber's buffer of one replaced before the bridge read them, or never published.
    pub out_seq_gaps: u64,
    /// Puts that Zenoh refused (the sample is lost; the next one goes out as usual).
    pub out_put_errors: u64,
    /// Seq of the last local sample forwarded.
    pub last_out_seq: Option<u64>,
    /// Samples of one sample's size that came off the link.
    pub in_received: u64,
    /// Samples off the link replaced by a newer one before the bridge published them.
    pub in_superseded: u64,
    /// Payloads of another size than one sample, dropped.
    pub in_malformed: u64,
    /// Samples dropped from a full delay line (`--delay-ms`), oldest first.
    pub in_delay_overflow: u64,
    /// Samples off the link published on the local bus.
    pub in_forwarded: u64,
    /// Seq of the last sample published on the local bus.
    pub last_in_seq: Option<u64>,
    /// The far bridge's subscriber appeared (the link came up with the far side ready) and
    /// disappeared (the link or the far bridge went away).
    pub link_up: u64,
    pub link_down: u64,
}

/// One change of the link, as our publisher's matching subscribers show it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkEvent {
    /// CLOCK_MONOTONIC ns.
    pub t_ns: u64,
    /// `true`: the far side appeared; `false`: it went.
    pub up: bool,
}

/// `bridge-<side>-summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgeSummary {
    /// The process's run as the plant and the controller report theirs (`cpu` and the
    /// real-time grants unused).
    pub run: RunInfo,
    pub side: BridgeSide,
    pub mode: Mode,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub multicast_scouting: bool,
    /// The Zenoh key expressions of the loop.
    pub state_key: String,
    pub command_key: String,
    /// `--delay-ms`: one-way delay added to the samples off the link.
    pub delay_ms: f64,
    pub counters: BridgeCounters,
    pub events: Vec<LinkEvent>,
}

impl RunRecord for BridgeSummary {
    fn run_mut(&mut self) -> &mut RunInfo {
        &mut self.run
    }
}
