//! What the swing-up's processes wrote: both summaries, the trajectory, both histogram logs.

use std::path::Path;

use plant::runtime::timing::{self, ControllerSummary, PlantSummary, Role};

use super::{TrajRow, read_trajectory};
use crate::histogram_logs::ProcessHistograms;

/// The files of one swing-up, read back.
#[derive(Debug)]
pub struct Written {
    pub plant: PlantSummary,
    pub controller: ControllerSummary,
    pub rows: Vec<TrajRow>,
    pub histograms: ProcessHistograms,
}

/// Reads the run's files from `out_dir` (the summaries and the trajectory are required).
pub fn read_outputs(out_dir: &Path) -> anyhow::Result<Written> {
    let plant: PlantSummary = timing::read_json(&timing::summary_path(out_dir, Role::Plant))?;
    let controller: ControllerSummary =
        timing::read_json(&timing::summary_path(out_dir, Role::Controller))?;
    let rows = read_trajectory(&timing::trajectory_path(out_dir))?;
    Ok(Written {
        plant,
        controller,
        rows,
        histograms: ProcessHistograms::read(out_dir),
    })
}
