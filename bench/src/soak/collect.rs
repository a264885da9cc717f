//! What the soak's processes wrote: both summaries, and the row counts of the plant's files.

use std::io::{BufRead, BufReader};
use std::path::Path;

use anyhow::Context;
use plant::runtime::timing::{self, ControllerSummary, PlantSummary, Role};

use super::report::{ControllerPart, PlantPart};

/// The summaries as read (`None` where a file could not be read, with the reason in
/// `failures`) and each process's side of the report.
#[derive(Debug)]
pub struct Collected {
    pub plant_summary: Option<PlantSummary>,
    pub controller_summary: Option<ControllerSummary>,
    pub plant: Option<PlantPart>,
    pub controller: Option<ControllerPart>,
}

/// Reads both summaries and the plant's CSV files from `out_dir`; whatever cannot be read is
/// added to `failures`.
pub fn read_outputs(out_dir: &Path, failures: &mut Vec<String>) -> Collected {
    let plant_summary: Option<PlantSummary> =
        match timing::read_json(&timing::summary_path(out_dir, Role::Plant)) {
            Ok(s) => Some(s),
            Err(e) => {
                failures.push(format!("cannot read the plant's summary: {e}"));
                None
            }
        };
    let controller_summary: Option<ControllerSummary> =
        match timing::read_json(&timing::summary_path(out_dir, Role::Controller)) {
            Ok(s) => Some(s),
            Err(e) => {
                failures.push(format!("cannot read the controller's summary: {e}"));
                None
            }
        };
    let plant = plant_summary.as_ref().map(|ps| {
        let traj = csv_rows(&timing::trajectory_path(out_dir));
        let ticks = csv_rows(&timing::ticks_path(out_dir));
        if let Err(e) = &traj {
            failures.push(format!("{e:#}"));
        }
        if let Err(e) = &ticks {
            failures.push(format!("{e:#}"));
        }
        PlantPart {
            outcome: ps.run.outcome,
            error: ps.run.error.clone(),
            last_seq: ps.last_seq,
            steps_per_s: ps.steps_per_s,
            rt_priority_granted: ps.run.rt.rt_priority_granted,
            mlock_granted: ps.run.rt.mlock_granted,
            counters: ps.counters,
            trajectory_rows: traj.as_ref().ok().map(|r| r.0),
            ticks_rows: ticks.as_ref().ok().map(|r| r.0),
            ticks_seq_in_order: ticks.as_ref().ok().map(|r| r.1),
        }
    });
    let controller = controller_summary.as_ref().map(|cs| ControllerPart {
        outcome: cs.run.outcome,
        error: cs.run.error.clone(),
        first_seq: cs.first_seq,
        last_seq: cs.last_seq,
        rt_priority_granted: cs.run.rt.rt_priority_granted,
        mlock_granted: cs.run.rt.mlock_granted,
        counters: cs.counters,
    });
    Collected {
        plant_summary,
        controller_summary,
        plant,
        controller,
    }
}

/// Data rows of a CSV with a header, and whether its first column is 0, 1, 2, ... in order.
fn csv_rows(path: &Path) -> anyhow::Result<(u64, bool)> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut rows = 0u64;
    let mut in_order = true;
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("cannot read {}", path.display()))?;
        if i == 0 || line.trim().is_empty() {
            continue;
        }
        let first = line.split(',').next().unwrap_or("").trim();
        in_order &= first.parse::<u64>().ok() == Some(rows);
        rows += 1;
    }
    Ok((rows, in_order))
}
