//! A remote observer's end of the link: `bench monitor --zenoh-connect` subscribes to
//! `dip/<loop>/state` and `dip/<loop>/command` on another host's bridge and records what comes,
//! never publishing a sample, so the loop neither sees it nor waits for it.
//!
//! Unlike the bridges (latest value), the observer queues every sample for the recorder, up to
//! [`QUEUE`] each way; past that the newest are dropped and counted, so a stalled recorder
//! never holds up Zenoh's own threads.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::Duration;

use anyhow::anyhow;
use bus_types::{Command, LoopName, State};
use plant::runtime::bus::shutdown;
use zenoh::Wait;

use super::link::{Mode, SessionPlan};
use super::wire::{self, Pod};

/// Samples queued each way between Zenoh and the recorder: 16 s at 4 kHz.
const QUEUE: usize = 65_536;

/// `bench monitor`'s flags to observe a loop on another host through its bridges.
#[derive(Debug, Clone, clap::Args)]
pub struct ZenohObserverArgs {
    /// Observe the loop through Zenoh at this endpoint, `tcp/HOST:PORT` (a bridge's
    /// `--listen`, or a router; repeatable) instead of this host's bus.
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,
    /// Zenoh mode of the observer: `client` (routed by the bridge it connects to) or `peer`.
    #[arg(long, value_enum, default_value_t = Mode::Client)]
    pub zenoh_mode: Mode,
}

impl ZenohObserverArgs {
    /// Whether the loop is to be observed through Zenoh.
    pub fn wanted(&self) -> bool {
        !self.zenoh_connect.is_empty()
    }
}

/// What the subscribers' callbacks counted.
#[derive(Debug, Default)]
pub struct Dropped {
    /// Payloads of another size than one sample.
    pub malformed: AtomicU64,
    /// Samples dropped because the recorder's queue was full.
    pub overflow: AtomicU64,
}

/// The observer's session and its two subscriptions.
pub struct ZenohObserver {
    states: Receiver<State>,
    commands: Receiver<Command>,
    pub dropped: Arc<Dropped>,
    _subscribers: [zenoh::pubsub::Subscriber<()>; 2],
    session: zenoh::Session,
}

impl std::fmt::Debug for ZenohObserver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohObserver").finish_non_exhaustive()
    }
}

impl ZenohObserver {
    /// Connects, subscribes to both keys of `loop_name`, and waits until a bridge of the loop
    /// answers a query (so the subscriptions have reached it); false from the wait when a
    /// signal came first.
    pub fn open(loop_name: &LoopName, args: &ZenohObserverArgs) -> anyhow::Result<Option<Self>> {
        let plan = SessionPlan {
            mode: args.zenoh_mode,
            listen: Vec::new(),
            connect: args.zenoh_connect.clone(),
            multicast_scouting: false,
        };
        // Named by the monitor's own flag before the plan's check names `--connect`.
        for e in &args.zenoh_connect {
            super::link::check_endpoint("--zenoh-connect", e)?;
        }
        plan.check()?;
        let session = plan.open()?;
        let names = loop_name.services();
        let dropped = Arc::new(Dropped::default());
        let (state_sub, states) = queue::<State>(&session, &names.state, &dropped)?;
        let (command_sub, commands) = queue::<Command>(&session, &names.command, &dropped)?;
        let observer = Self {
            states,
            commands,
            dropped,
            _subscribers: [state_sub, command_sub],
            session,
        };
        Ok(observer.wait_for_bridge(loop_name)?.then_some(observer))
    }

    /// Queries the bridges' `dip/<loop>/bridge/*` until one answers: its answer comes after
    /// our subscriptions on the same link, so from then on it forwards to us too.
    fn wait_for_bridge(&self, loop_name: &LoopName) -> anyhow::Result<bool> {
        let key = super::bridge_key(loop_name, "*");
        while !shutdown::requested() {
            let replies = self
                .session
                .get(key.as_str())
                .timeout(Duration::from_secs(1))
                .wait()
                .map_err(|e| anyhow!("cannot query {key}: {e}"))?;
            while let Ok(reply) = replies.recv() {
                if reply.result().is_ok() {
                    return Ok(true);
                }
            }
        }
        Ok(false)
    }

    /// Every state queued since the last call, oldest first.
    pub fn drain_states(&self, mut each: impl FnMut(State)) -> usize {
        self.states.try_iter().map(&mut each).count()
    }

    /// Every command queued since the last call, oldest first.
    pub fn drain_commands(&self, mut each: impl FnMut(Command)) -> usize {
        self.commands.try_iter().map(&mut each).count()
    }

    /// Ends the session.
    pub fn close(self) {
        let _ = self.session.close().wait();
    }
}

/// Subscribes to `key` into a bounded queue.
fn queue<T: Pod>(
    session: &zenoh::Session,
    key: &str,
    dropped: &Arc<Dropped>,
) -> anyhow::Result<(zenoh::pubsub::Subscriber<()>, Receiver<T>)> {
    let (tx, rx): (SyncSender<T>, Receiver<T>) = sync_channel(QUEUE);
    let counts = Arc::clone(dropped);
    let subscriber = session
        .declare_subscriber(key.to_owned())
        .callback(move |sample| {
            let Some(value) = wire::decode::<T>(&sample.payload().to_bytes()) else {
                counts.malformed.fetch_add(1, Ordering::Relaxed);
                return;
            };
            if let Err(TrySendError::Full(_)) = tx.try_send(value) {
                counts.overflow.fetch_add(1, Ordering::Relaxed);
            }
        })
        .wait()
        .map_err(|e| anyhow!("cannot subscribe to {key}: {e}"))?;
    Ok((subscriber, rx))
}
