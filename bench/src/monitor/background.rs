//! A recording on a thread of the calling process, for the bench commands that run a loop:
//! started before the loop's processes (so it sees state 0), finished after they exit.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use anyhow::anyhow;
use bus_types::LoopName;
use plant::runtime::bus::{BusArgs, LoopObserver};

use super::{Recording, record};
use crate::mcap_record::{FILE_NAME, Geometry, Recorder};

/// A loop being recorded to an MCAP file by a thread of this process.
#[derive(Debug)]
pub struct Background {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<anyhow::Result<Recording>>>,
}

impl Background {
    /// Subscribes to `loop_name` on the bus of `bus` and creates `path`; fails at once if
    /// either cannot be done. (The ports are single-threaded, so the thread opens them.)
    pub fn start(
        loop_name: &LoopName,
        bus: &BusArgs,
        path: &Path,
        geometry: Geometry,
    ) -> anyhow::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let (opened_tx, opened_rx) = std::sync::mpsc::channel::<anyhow::Result<()>>();
        let (loop_name, bus, path): (LoopName, BusArgs, PathBuf) =
            (loop_name.clone(), bus.clone(), path.to_owned());
        let flag = Arc::clone(&stop);
        let handle = std::thread::Builder::new()
            .name("mcap-recorder".into())
            .spawn(move || {
                let opened = LoopObserver::open(&loop_name, &bus).and_then(|o| {
                    Recorder::create(&path, loop_name.as_str(), &geometry).map(|r| (o, r))
                });
                match opened {
                    Ok((observer, recorder)) => {
                        let _ = opened_tx.send(Ok(()));
                        record(&observer, recorder, None, false, &flag)
                    }
                    Err(e) => {
                        let message = format!("{e:#}");
                        let _ = opened_tx.send(Err(e));
                        Err(anyhow!(message))
                    }
                }
            })?;
        opened_rx
            .recv()
            .map_err(|_| anyhow!("the MCAP recorder thread ended before it started"))??;
        Ok(Self {
            stop,
            handle: Some(handle),
        })
    }

    /// Starts recording the loop to `dir/run.mcap` unless `off` (`--no-mcap`), the rig drawn
    /// from `params` (Table 1 without).
    pub fn start_in(
        off: bool,
        loop_name: &LoopName,
        bus: &BusArgs,
        dir: &Path,
        params: Option<&Path>,
    ) -> anyhow::Result<Option<Self>> {
        if off {
            return Ok(None);
        }
        let geometry = super::geometry(params)?;
        Self::start(loop_name, bus, &dir.join(FILE_NAME), geometry).map(Some)
    }

    /// Finishes `recording` when there is one and, unless `quiet`, says what it holds in a
    /// line starting with `command`.
    pub fn finish_some(
        recording: Option<Self>,
        command: &str,
        quiet: bool,
    ) -> anyhow::Result<Option<Recording>> {
        let Some(recording) = recording else {
            return Ok(None);
        };
        let r = recording.finish()?;
        if !quiet {
            eprintln!(
                "{command}: {FILE_NAME}: {} states, {} commands, {} events, {} states missing",
                r.counts.states, r.counts.commands, r.counts.events, r.counts.state_gaps
            );
        }
        Ok(Some(r))
    }

    /// Stops the recording (after it has drained what arrived) and finishes the file.
    pub fn finish(mut self) -> anyhow::Result<Recording> {
        self.stop.store(true, Ordering::Relaxed);
        match self.handle.take() {
            Some(h) => h
                .join()
                .map_err(|_| anyhow!("the MCAP recorder thread panicked"))?,
            None => Err(anyhow!("the MCAP recording was finished already")),
        }
    }
}

impl Drop for Background {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
