//! `bench monitor`: an observer that joins a running loop (or waits for one) as one more
//! subscriber of its state and command services and records every sample to an MCAP file
//! ([`crate::mcap_record`]).
//!
//! It never publishes, so the loop's processes neither see it nor wait for it: its
//! subscribers have buffers of their own (safe overflow: when it falls that far behind, its
//! oldest samples go, never the loop's). It may start and stop at any time. It ends on
//! SIGINT/SIGTERM, after `--duration`, when the loop ends (the answer to the END_OF_RUN state,
//! or a second after that state), or when the plant's publisher goes away; in every case it
//! drains what arrived and finishes the file (summary and indexes), so the file is whole.
//!
//! With the feature `bridge`, `--zenoh-connect tcp/HOST:PORT` watches a loop on another host
//! instead, through its bridges' Zenoh keys `dip/<loop>/state` and `dip/<loop>/command`
//! ([`crate::bridge::observe`]): still only a subscriber, and on no bus at all. Zenoh has no
//! publisher liveness to watch, so such a recording ends with the loop's END_OF_RUN, a
//! signal or `--duration` only.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use bus_types::{Command, CommandFlags, LoopName, State, StateFlags};
use plant::runtime::bus::{BusArgs, LoopObserver, shutdown};
use plant::runtime::flags::within;

use crate::mcap_record::{Counts, Geometry, McapFile, Recorder};

mod background;
pub mod live;
pub use background::Background;
pub use live::{LiveArgs, LiveServer, MonitorSink};

/// How long the recorder sleeps between drains: far below its buffer at any loop rate it
/// can follow (4096 samples: 4 s at 1 kHz), and a small share of a core.
const POLL: Duration = Duration::from_micros(500);
/// After the END_OF_RUN state, how long the answer to it is waited for.
const LAST_ANSWER: Duration = Duration::from_secs(1);
/// How often the liveness of the plant's publisher is checked (it touches the file system).
const LIVENESS: Duration = Duration::from_millis(250);

/// Arguments of `bench monitor`.
#[derive(Debug, clap::Args)]
pub struct MonitorArgs {
    /// The loop to observe (`--loop` of its processes).
    #[arg(long = "loop", default_value = "default")]
    pub loop_name: String,
    /// The MCAP file to write.
    #[arg(long, default_value = "run.mcap")]
    pub out: PathBuf,
    /// Stop after this many seconds of wall time (default: when the loop ends) [0.01, 86400].
    #[arg(long, value_parser = within(0.01, 86_400.0))]
    pub duration: Option<f64>,
    /// The rig's parameter file (`plant run --params`), for the rods' lengths in the 3D view.
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    #[command(flatten)]
    pub live: LiveArgs,
    #[command(flatten)]
    pub bus: BusArgs,
    #[cfg(feature = "bridge")]
    #[command(flatten)]
    pub zenoh: crate::bridge::observe::ZenohObserverArgs,
}

/// Where a recording's samples come from: this host's bus, or (feature `bridge`) another
/// host's loop through Zenoh.
pub trait Source {
    /// Hands every state received since the last call to `each`, oldest first.
    fn drain_states(&self, each: impl FnMut(State)) -> anyhow::Result<usize>;
    /// Hands every command received since the last call to `each`, oldest first.
    fn drain_commands(&self, each: impl FnMut(Command)) -> anyhow::Result<usize>;
    /// Whether the plant's publisher is up now; `None` when this source cannot tell.
    fn plant_up(&self) -> Option<bool>;
}

impl Source for LoopObserver {
    fn drain_states(&self, each: impl FnMut(State)) -> anyhow::Result<usize> {
        LoopObserver::drain_states(self, each)
    }
    fn drain_commands(&self, each: impl FnMut(Command)) -> anyhow::Result<usize> {
        LoopObserver::drain_commands(self, each)
    }
    fn plant_up(&self) -> Option<bool> {
        // A killed plant's publisher would look present until its node is cleaned up.
        self.cleanup_dead_nodes();
        Some(self.publishers().0 > 0)
    }
}

#[cfg(feature = "bridge")]
impl Source for crate::bridge::observe::ZenohObserver {
    fn drain_states(&self, each: impl FnMut(State)) -> anyhow::Result<usize> {
        Ok(crate::bridge::observe::ZenohObserver::drain_states(
            self, each,
        ))
    }
    fn drain_commands(&self, each: impl FnMut(Command)) -> anyhow::Result<usize> {
        Ok(crate::bridge::observe::ZenohObserver::drain_commands(
            self, each,
        ))
    }
    fn plant_up(&self) -> Option<bool> {
        None
    }
}

/// What a recording ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Ending {
    /// The loop's END_OF_RUN state (and its answer, unless it did not come within 1 s).
    EndOfRun,
    /// The plant's publisher went away without an END_OF_RUN state.
    PlantGone,
    /// The stop flag (a signal, or the caller).
    Stopped,
    /// `--duration` passed.
    Duration,
}

/// What was recorded and why it ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Recording {
    pub counts: Counts,
    pub ending: Ending,
}

/// The drawing's geometry for the rig of `params` (Table 1 without one).
pub fn geometry(params: Option<&Path>) -> anyhow::Result<Geometry> {
    let p = match params {
        Some(path) => plant::model::Params::from_file(path)?,
        None => plant::model::Params::TABLE_1,
    };
    Ok(Geometry::of(&p))
}

/// `bench monitor`.
pub fn run(args: MonitorArgs) -> anyhow::Result<ExitCode> {
    shutdown::install();
    let loop_name = LoopName::new(&args.loop_name).context("--loop")?;
    let geometry = geometry(args.params.as_deref())?;
    let limit = args.duration.map(Duration::from_secs_f64);
    #[cfg(feature = "bridge")]
    if args.zenoh.wanted() {
        let Some(observer) = crate::bridge::observe::ZenohObserver::open(&loop_name, &args.zenoh)?
        else {
            return Ok(ExitCode::SUCCESS);
        };
        let r = record_to_file(&args, &loop_name, &geometry, &observer, limit);
        let dropped = &observer.dropped;
        let (malformed, overflow) = (
            dropped.malformed.load(Ordering::Relaxed),
            dropped.overflow.load(Ordering::Relaxed),
        );
        observer.close();
        if malformed + overflow > 0 {
            eprintln!(
                "bench monitor: {malformed} malformed payloads and {overflow} samples past the queue dropped"
            );
        }
        return r;
    }
    let observer = LoopObserver::open(&loop_name, &args.bus)?;
    record_to_file(&args, &loop_name, &geometry, &observer, limit)
}

/// Records `source` to `--out` (and the live view) until it ends; says what it holds.
fn record_to_file(
    args: &MonitorArgs,
    loop_name: &LoopName,
    geometry: &Geometry,
    source: &impl Source,
    limit: Option<Duration>,
) -> anyhow::Result<ExitCode> {
    // The port first: a busy port is refused before the file is replaced.
    let live = args.live.port().map(LiveServer::start).transpose()?;
    let file = McapFile::create(&args.out, loop_name.as_str())?;
    if let Some(l) = &live {
        eprintln!("bench monitor: live view on ws://127.0.0.1:{}", l.port());
    }
    let recorder = Recorder::new(MonitorSink::new(Some(file), live), geometry)?;
    eprintln!(
        "bench monitor: recording loop {:?} to {} (Ctrl-C ends it)",
        loop_name.as_str(),
        args.out.display()
    );
    let r = record(source, recorder, limit, true, shutdown::flag())?;
    eprintln!(
        "bench monitor: {} states, {} commands, {} events, {} states missing ({:?}) in {}",
        r.counts.states,
        r.counts.commands,
        r.counts.events,
        r.counts.state_gaps,
        r.ending,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Records `observer`'s samples into `recorder` until the loop ends, `limit` passes, `stop`
/// is set or (when `plant_gone_ends`) the plant's publisher goes away, then finishes the file.
/// A recording that follows a plant's restart (a fault case) leaves `plant_gone_ends` off.
pub fn record(
    observer: &impl Source,
    mut recorder: Recorder<MonitorSink>,
    limit: Option<Duration>,
    plant_gone_ends: bool,
    stop: &AtomicBool,
) -> anyhow::Result<Recording> {
    let started = Instant::now();
    let mut plant_seen = false;
    let mut end_of_run: Option<(u64, Instant)> = None;
    let mut last_liveness = Instant::now();
    let ending = loop {
        // Read before draining: whatever came before the flag was set is still taken.
        let stopping = stop.load(Ordering::Relaxed);
        let mut failed = None;
        // The in-loop floor's pings and echoes (`--probe-floor`) are not samples of the loop.
        observer.drain_states(|s| {
            if s.flags & StateFlags::PROBE != 0 {
                return;
            }
            if failed.is_none() {
                failed = recorder.state(&s).err();
            }
            if s.flags & StateFlags::END_OF_RUN != 0 && end_of_run.is_none() {
                end_of_run = Some((s.seq, Instant::now()));
            }
        })?;
        let mut answered = false;
        observer.drain_commands(|c| {
            if c.flags & CommandFlags::PROBE != 0 {
                return;
            }
            if failed.is_none() {
                failed = recorder.command(&c).err();
            }
            answered |= end_of_run.is_some_and(|(seq, _)| c.seq >= seq);
        })?;
        if let Some(e) = failed {
            return Err(e);
        }
        if let Some((_, at)) = end_of_run
            && (answered || at.elapsed() >= LAST_ANSWER)
        {
            break Ending::EndOfRun;
        }
        if stopping {
            break Ending::Stopped;
        }
        if limit.is_some_and(|l| started.elapsed() >= l) {
            break Ending::Duration;
        }
        if last_liveness.elapsed() >= LIVENESS
            && let Some(plant_up) = observer.plant_up()
        {
            last_liveness = Instant::now();
            if plant_gone_ends && plant_seen && !plant_up && end_of_run.is_none() {
                break Ending::PlantGone;
            }
            plant_seen |= plant_up || recorder.counts().states > 0;
        }
        std::thread::sleep(POLL);
    };
    let counts = recorder.finish()?;
    Ok(Recording { counts, ending })
}
