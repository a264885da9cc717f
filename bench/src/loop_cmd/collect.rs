//! What the loop's processes wrote: both summaries, the plant's per-tick file, both
//! histogram logs.

use std::path::Path;

use anyhow::Context;
use plant::runtime::timing::{self, ControllerSummary, PlantSummary, Role};

use crate::histogram_logs::ProcessHistograms;

/// The files of one loop run, read back.
#[derive(Debug)]
pub struct Written {
    pub plant_summary: PlantSummary,
    pub controller_summary: ControllerSummary,
    /// `plant-ticks.csv` as text.
    pub ticks_csv: String,
    pub histograms: ProcessHistograms,
}

/// Reads the run's files from `out_dir` (the summaries and the per-tick file are required).
pub fn read_outputs(out_dir: &Path) -> anyhow::Result<Written> {
    let plant_summary: PlantSummary =
        timing::read_json(&timing::summary_path(out_dir, Role::Plant))
            .context("cannot read the plant's summary")?;
    let controller_summary: ControllerSummary =
        timing::read_json(&timing::summary_path(out_dir, Role::Controller))
            .context("cannot read the controller's summary")?;
    let ticks_csv = std::fs::read_to_string(timing::ticks_path(out_dir))
        .context("cannot read the plant's per-tick file")?;
    Ok(Written {
        plant_summary,
        controller_summary,
        ticks_csv,
        histograms: ProcessHistograms::read(out_dir),
    })
}
