//! The controller's files of `--out-dir` and its report on stderr.

use std::path::Path;

use anyhow::Context;
use bus_types::CONTRACT_VERSION;
use plant::runtime::intervals;
use plant::runtime::output::{self, OutputError, OutputFile, StreamFile};
use plant::runtime::stream::{self, Writer};
use plant::runtime::timing::{self, ControllerSummary, Outcome, Role};

use super::{ControllerLoop, Progress};
use crate::bus_law::BusLaw;

/// The files of `--out-dir` (`controller-*`, see `plant::runtime::timing`), opened before the run so a
/// bad directory is refused before any work and is still open at the end.
#[derive(Debug)]
pub struct ControllerOutputs {
    /// The final summary (the writer replaces the file with periodic ones meanwhile).
    pub summary: OutputFile,
    /// `controller-histograms.hlog`, until [`ControllerOutputs::start_stream`] hands it to the
    /// writer.
    pub histograms: Option<StreamFile>,
    pub(super) writer: Option<Writer>,
}

impl ControllerOutputs {
    /// Creates `dir` and opens its files; the error names the flag, the path and the cause.
    pub fn open(dir: &Path) -> anyhow::Result<Self> {
        let open = || -> Result<Self, OutputError> {
            output::create_dir(dir)?;
            Ok(Self {
                summary: OutputFile::create(&timing::summary_path(dir, Role::Controller))?,
                histograms: Some(StreamFile::create(&timing::histograms_path(
                    dir,
                    Role::Controller,
                ))?),
                writer: None,
            })
        };
        open().with_context(|| format!("--out-dir {}", dir.display()))
    }

    /// Starts the writer of the periodic summary (`template`: the summary before the run) and
    /// of the histogram log, and attaches it to `ctl`.
    pub fn start_stream<L: BusLaw>(
        &mut self,
        ctl: &mut ControllerLoop<L>,
        mut template: ControllerSummary,
    ) -> anyhow::Result<()> {
        template.metrics.clear();
        let path = self.summary.path().to_owned();
        let log = self.histograms.take().map(|file| {
            let (tx, log) = intervals::channel(file, Role::Controller);
            ctl.attach_intervals(tx);
            log
        });
        let (tx, writer) =
            stream::start_summary_writer("controller", path, template, log, |s, p: &Progress| {
                p.update(s)
            })
            .context("cannot start the controller's file writer")?;
        ctl.attach_progress(tx);
        self.writer = Some(writer);
        Ok(())
    }
}

/// The run's report on stderr: the counters in one line.
pub(super) fn print_report(summary: &ControllerSummary) {
    let c = &summary.counters;
    eprintln!(
        "controller: {}, loop {}: {} states, {} answered, {} gaps, {} regressions, {} refused ({} version, {} non-finite, {} out of range, {} stale), {} holds, {} outages, {} plant losses",
        match summary.run.outcome {
            Outcome::Completed => "completed",
            Outcome::Signal => "stopped by signal",
            Outcome::Error => "failed",
            Outcome::Running => "running",
        },
        summary.run.loop_name,
        c.states_received,
        c.states_answered,
        c.state_seq_gaps,
        c.state_seq_regressions,
        c.bad_version_states + c.non_finite_states + c.out_of_range_states + c.stale_states,
        c.bad_version_states,
        c.non_finite_states,
        c.out_of_range_states,
        c.stale_states,
        c.hold_commands,
        c.state_outages,
        c.plant_losses,
    );
    if c.bad_version_states > 0 {
        eprintln!(
            "controller: warning: {} states carried another contract version (this controller speaks {CONTRACT_VERSION}) and were answered with HOLD: build the plant against the same bus-types",
            c.bad_version_states
        );
    }
}
