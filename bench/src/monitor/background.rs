//! A recording on a thread of the calling process, for the bench commands that run a loop:
//! started before the loop's processes (so it sees state 0), finished after they exit.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use anyhow::anyhow;
use bus_types::LoopName;
use plant::runtime::bus::{BusArgs, LoopObserver};

use super::{LiveServer, MonitorSink, Recording, record};
use crate::mcap_record::{FILE_NAME, Geometry, McapFile, Recorder};

/// A loop being recorded to an MCAP file by a thread of this process.
#[derive(Debug)]
pub struct Background {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<anyhow::Result<Recording>>>,
}

impl Background {
    /// Subscribes to `loop_name` on the bus of `bus`, creates the MCAP file `path` and serves
    /// the live view on `live` (either or both); fails at once if any cannot be done. Returns
    /// the live view's port too. (The ports are single-threaded, so the thread opens them.)
    pub fn start(
        loop_name: &LoopName,
        bus: &BusArgs,
        path: Option<&Path>,
        live: Option<u16>,
        geometry: Geometry,
    ) -> anyhow::Result<(Self, Option<u16>)> {
        let stop = Arc::new(AtomicBool::new(false));
        let (opened_tx, opened_rx) = std::sync::mpsc::channel::<anyhow::Result<Option<u16>>>();
        let (loop_name, bus, path): (LoopName, BusArgs, Option<PathBuf>) =
            (loop_name.clone(), bus.clone(), path.map(Path::to_owned));
        let flag = Arc::clone(&stop);
        let handle = std::thread::Builder::new()
            .name("mcap-recorder".into())
            .spawn(move || {
                let opened = open(&loop_name, &bus, path.as_deref(), live, &geometry);
                match opened {
                    Ok((observer, recorder, port)) => {
                        let _ = opened_tx.send(Ok(port));
                        record(&observer, recorder, None, false, &flag)
                    }
                    Err(e) => {
                        let message = format!("{e:#}");
                        let _ = opened_tx.send(Err(e));
                        Err(anyhow!(message))
                    }
                }
            })?;
        let port = opened_rx
            .recv()
            .map_err(|_| anyhow!("the MCAP recorder thread ended before it started"))??;
        let started = Self {
            stop,
            handle: Some(handle),
        };
        Ok((started, port))
    }

    /// Starts recording the loop to `dir/run.mcap` unless `no_mcap`, and serving it live on
    /// `live`; nothing when neither. The rig is drawn from `params` (Table 1 without).
    pub fn start_in(
        no_mcap: bool,
        live: Option<u16>,
        loop_name: &LoopName,
        bus: &BusArgs,
        dir: &Path,
        params: Option<&Path>,
    ) -> anyhow::Result<Option<Self>> {
        if no_mcap && live.is_none() {
            return Ok(None);
        }
        let geometry = super::geometry(params)?;
        let path = (!no_mcap).then(|| dir.join(FILE_NAME));
        let (started, port) = Self::start(loop_name, bus, path.as_deref(), live, geometry)?;
        if let Some(port) = port {
            eprintln!("live view on ws://127.0.0.1:{port} (Foxglove: Open connection)");
        }
        Ok(Some(started))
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

/// The observer, the recorder on its file and live view, and the live view's port.
fn open(
    loop_name: &LoopName,
    bus: &BusArgs,
    path: Option<&Path>,
    live: Option<u16>,
    geometry: &Geometry,
) -> anyhow::Result<(LoopObserver, Recorder<MonitorSink>, Option<u16>)> {
    let observer = LoopObserver::open(loop_name, bus)?;
    let live = live.map(LiveServer::start).transpose()?;
    let file = path
        .map(|p| McapFile::create(p, loop_name.as_str()))
        .transpose()?;
    let port = live.as_ref().map(LiveServer::port);
    let recorder = Recorder::new(MonitorSink::new(file, live), geometry)?;
    Ok((observer, recorder, port))
}
