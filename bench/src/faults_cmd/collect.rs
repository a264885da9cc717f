//! What the processes of one case wrote.

use std::path::Path;

use plant::runtime::timing::{self, ControllerSummary, PlantSummary, Role};

use crate::swingup::{TrajRow, read_trajectory};

/// The files of one case, read back.
#[derive(Debug)]
pub struct Written {
    pub plant: PlantSummary,
    /// `None` when the controller's summary is missing or does not parse (a kill case judges
    /// that itself).
    pub controller: Option<ControllerSummary>,
    pub rows: Vec<TrajRow>,
}

/// Reads the plant's summary and trajectory (both required) and the controller's summary.
pub fn read_case(dir: &Path) -> anyhow::Result<Written> {
    let plant: PlantSummary = timing::read_json(&timing::summary_path(dir, Role::Plant))?;
    let rows = read_trajectory(&timing::trajectory_path(dir))?;
    let controller = timing::read_json(&timing::summary_path(dir, Role::Controller)).ok();
    Ok(Written {
        plant,
        controller,
        rows,
    })
}
