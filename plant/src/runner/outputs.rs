//! The plant run's outputs: opened before the run, written at its end.

use std::path::Path;

use anyhow::Context;

use super::PlantLoop;
use crate::backend::Backend;
use crate::runtime::output::{self, OutputError, OutputFile, StreamFile};
use crate::runtime::stream::{self, StreamFiles, Writer};
use crate::runtime::summary;
use crate::runtime::timing::{self, PlantSummary, Role};

impl<B: Backend> PlantLoop<B> {
    /// Writes every output: waits for the writer to finish the streamed CSV files and the
    /// histogram log (its last interval included), writes the recording (whole or not at all,
    /// tried whatever happened to the others), then the final summary, which says the run
    /// failed when any of them was lost. Returns the failures (the summary's own included).
    pub fn write_outputs(
        &mut self,
        outputs: PlantOutputs,
        summary: &mut PlantSummary,
    ) -> Vec<OutputError> {
        // The ring closes here if the run did not (the writer ends once it is closed).
        self.close_records();
        let mut failures = Vec::new();
        let mut keep = |r: Result<(), OutputError>| failures.extend(r.err());
        if let (Some(file), Some(recording)) = (outputs.record, self.recording()) {
            keep(file.write(|w| recording.write_to(w)));
        }
        let Some(files) = outputs.out_dir else {
            summary.run.add_failures(&failures);
            return failures;
        };
        if let Some(writer) = files.writer {
            failures.extend(writer.finish());
        }
        // The records lost to a full ring, known only now that the last one was handed over.
        summary.counters.records_lost = self.counters.records_lost;
        summary::write_final_summary(files.summary, summary, &mut failures);
        failures
    }
}

/// The files of `--out-dir` (`plant-*`, see [`crate::runtime::timing`]).
#[derive(Debug)]
pub struct OutDirFiles {
    /// The final summary (the writer replaces the file with periodic ones meanwhile).
    pub summary: OutputFile,
    /// The streamed files (CSV rows and the histogram log), until [`PlantOutputs::start_stream`] hands them to the writer.
    pub stream: Option<StreamFiles>,
    writer: Option<Writer>,
}

/// Every output of a plant run, opened before the run: a bad `--out-dir` or `--record` is
/// refused before any work, and a place that was writable then is still open at the end.
#[derive(Debug, Default)]
pub struct PlantOutputs {
    pub out_dir: Option<OutDirFiles>,
    pub record: Option<OutputFile>,
}

impl PlantOutputs {
    /// Creates `out_dir` and opens its files, and the `record` file; the error names the flag,
    /// the path and the cause.
    pub fn open(out_dir: Option<&Path>, record: Option<&Path>) -> anyhow::Result<Self> {
        let out_dir = match out_dir {
            Some(dir) => {
                Some(open_out_dir(dir).with_context(|| format!("--out-dir {}", dir.display()))?)
            }
            None => None,
        };
        let record = match record {
            Some(path) => Some(
                OutputFile::create(path).with_context(|| format!("--record {}", path.display()))?,
            ),
            None => None,
        };
        Ok(Self { out_dir, record })
    }

    /// With `--out-dir`, starts the writer thread that streams the loop's records and writes
    /// the periodic summary (`template`: the summary before the run), and attaches it to `plant`.
    pub fn start_stream<B: Backend>(
        &mut self,
        plant: &mut PlantLoop<B>,
        template: PlantSummary,
    ) -> anyhow::Result<()> {
        let Some(files) = self.out_dir.as_mut() else {
            return Ok(());
        };
        let Some(stream) = files.stream.take() else {
            return Ok(());
        };
        let (tx, writer) = stream::start(stream, template, plant.cfg.dt())
            .context("cannot start the plant's file writer")?;
        plant.attach_stream(tx);
        files.writer = Some(writer);
        Ok(())
    }
}

fn open_out_dir(dir: &Path) -> Result<OutDirFiles, OutputError> {
    output::create_dir(dir)?;
    let summary_path = timing::summary_path(dir, Role::Plant);
    Ok(OutDirFiles {
        summary: OutputFile::create(&summary_path)?,
        stream: Some(StreamFiles {
            trajectory: StreamFile::create(&timing::trajectory_path(dir))?,
            ticks: StreamFile::create(&timing::ticks_path(dir))?,
            histograms: StreamFile::create(&timing::histograms_path(dir, Role::Plant))?,
            summary: summary_path,
        }),
        writer: None,
    })
}
