//! The output flags the commands that run a loop share, in one place: where the files go
//! (`--out-dir`, `--json`), and what may be left out (`--no-plots`, `--no-mcap`). Each command
//! flattens the parts it has and keeps its own default directory and, through `mut_arg`, its
//! own help for them.

use std::path::{Path, PathBuf};

use anyhow::Context;

/// `--json` and `--out-dir`.
#[derive(Debug, Clone, clap::Args)]
pub struct OutputArgs {
    /// Also write the JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Output directory (default `out/<command>-<UTC timestamp>`).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
}

/// `--no-plots`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct PlotArgs {
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
}

/// `--no-mcap`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct McapArgs {
    /// No `run.mcap` (the recording of every state and command for Foxglove, by an extra
    /// subscriber in this process).
    #[arg(long)]
    pub no_mcap: bool,
}

impl OutputArgs {
    /// `--out-dir`, or a fresh `out/<command>-<UTC timestamp>`.
    pub fn dir(&self, command: &str) -> PathBuf {
        self.out_dir
            .clone()
            .unwrap_or_else(|| default_out_dir(command))
    }

    /// The output directory (as [`Self::dir`]), created and proved writable with `--json`
    /// before any work.
    pub fn prepare(&self, command: &str) -> anyhow::Result<PathBuf> {
        let dir = self.dir(command);
        prepare_outputs(&dir, self.json.as_deref())?;
        Ok(dir)
    }
}

/// `out/<command>-<UTC timestamp>`.
pub fn default_out_dir(command: &str) -> PathBuf {
    PathBuf::from("out").join(format!("{command}-{}", crate::report::stamp()))
}

/// Creates the output directory and proves it and `--json` writable, before any work: a bad
/// path is refused in one line now, not after the floors and the run.
pub fn prepare_outputs(out_dir: &Path, json: Option<&Path>) -> anyhow::Result<()> {
    plant::runtime::output::probe_dir(out_dir)
        .with_context(|| format!("--out-dir {}", out_dir.display()))?;
    if let Some(json) = json {
        plant::runtime::output::probe_file(json)
            .with_context(|| format!("--json {}", json.display()))?;
    }
    Ok(())
}
