//! `soak-summary.json`: what was asked for, each process's side, the invariants.

use std::collections::BTreeMap;

use plant::runtime::timing::{ControllerCounters, Outcome, PlantCounters, Role, Stats};
use serde::{Deserialize, Serialize};

use super::memory::MemoryReport;
use crate::WaitMode;
use crate::environment::Environment;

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
    pub(super) fn of(holds: bool) -> Self {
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
