//! The Zenoh side of the bridge: the session (mode, endpoints, scouting), the publisher of one
//! direction with its link events, and the subscriber of the other into a one-sample mailbox.
//!
//! Latest-value semantics on both ends: the publisher drops rather than blocks when the link
//! is congested, and the mailbox keeps only the newest sample, counting the ones it replaced
//! before the bridge's loop took them.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::{Context, anyhow, bail};
use plant::runtime::timing::monotonic_ns;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

use super::wire::{self, Pod};

/// Zenoh's own modes the bridge offers.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Talks to other peers directly (the other bridge), listening or connecting.
    Peer,
    /// Connects to a Zenoh router or peer and routes nothing itself.
    Client,
}

impl Mode {
    const fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
        }
    }
}

/// Where the session listens and connects, as the flags gave it.
#[derive(Debug, Clone)]
pub struct SessionPlan {
    pub mode: Mode,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub multicast_scouting: bool,
}

/// Checks one `--listen`/`--connect` value: only TCP is built in, `tcp/HOST:PORT`.
pub fn check_endpoint(flag: &str, endpoint: &str) -> anyhow::Result<()> {
    let Some(address) = endpoint.strip_prefix("tcp/") else {
        bail!("{flag} {endpoint:?}: only tcp/HOST:PORT endpoints are built in");
    };
    let port = address
        .rsplit_once(':')
        .map(|(host, port)| (host, port.parse::<u16>()));
    match port {
        Some((host, Ok(_))) if !host.is_empty() => {}
        _ => bail!("{flag} {endpoint:?}: expected tcp/HOST:PORT with a port in [0, 65535]"),
    }
    zenoh::config::EndPoint::try_from(endpoint.to_owned())
        .map_err(|e| anyhow!("{flag} {endpoint:?}: not a Zenoh endpoint: {e}"))?;
    Ok(())
}

impl SessionPlan {
    /// Refuses a plan that cannot reach anyone: no endpoint, or a client with nothing to
    /// connect to (multicast scouting is off unless asked for).
    pub fn check(&self) -> anyhow::Result<()> {
        for e in &self.listen {
            check_endpoint("--listen", e)?;
        }
        for e in &self.connect {
            check_endpoint("--connect", e)?;
        }
        if self.mode == Mode::Client && self.connect.is_empty() {
            bail!("--mode client needs --connect tcp/HOST:PORT (a router or peer to join)");
        }
        if self.listen.is_empty() && self.connect.is_empty() && !self.multicast_scouting {
            bail!(
                "give --listen tcp/HOST:PORT or --connect tcp/HOST:PORT (multicast scouting is off)"
            );
        }
        Ok(())
    }

    /// Opens the session.
    pub fn open(&self) -> anyhow::Result<zenoh::Session> {
        let mut config = zenoh::Config::default();
        set(&mut config, "mode", &self.mode.as_str())?;
        set(&mut config, "listen/endpoints", &self.listen)?;
        set(&mut config, "connect/endpoints", &self.connect)?;
        set(
            &mut config,
            "scouting/multicast/enabled",
            &self.multicast_scouting,
        )?;
        zenoh::open(config)
            .wait()
            .map_err(|e| anyhow!("cannot open the Zenoh session: {e}"))
    }
}

/// Sets one key of a Zenoh configuration to `value` (written as JSON).
fn set<T: serde::Serialize>(
    config: &mut zenoh::Config,
    key: &str,
    value: &T,
) -> anyhow::Result<()> {
    let text = serde_json::to_string(value)?;
    config
        .insert_json5(key, &text)
        .map_err(|e| anyhow!("Zenoh configuration {key} = {text}: {e}"))
}

/// An eventfd the subscriber's callback writes to wake the bridge's loop.
#[derive(Debug)]
pub struct Wake(OwnedFd);

impl Wake {
    fn new() -> anyhow::Result<Self> {
        // SAFETY: eventfd has no memory preconditions; the descriptor is checked below.
        let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error()).context("cannot create an eventfd");
        }
        // SAFETY: `fd` is a fresh descriptor owned by nobody else.
        Ok(Self(unsafe { OwnedFd::from_raw_fd(fd) }))
    }

    fn notify(&self) {
        let one: u64 = 1;
        // SAFETY: writes 8 bytes from a valid u64; a full counter (EAGAIN) still leaves it
        // readable, which is all the loop needs.
        unsafe { libc::write(self.0.as_raw_fd(), (&one as *const u64).cast(), 8) };
    }

    /// The descriptor to poll.
    pub fn fd(&self) -> i32 {
        self.0.as_raw_fd()
    }

    /// Resets the counter so the descriptor stops being readable.
    pub fn drain(&self) {
        let mut count: u64 = 0;
        // SAFETY: reads at most 8 bytes into a valid u64; EAGAIN (nothing pending) is fine.
        unsafe { libc::read(self.0.as_raw_fd(), (&mut count as *mut u64).cast(), 8) };
    }
}

/// The newest sample from the link, with its arrival time (CLOCK_MONOTONIC ns).
#[derive(Debug)]
pub struct Mailbox<T> {
    slot: Mutex<Option<(T, u64)>>,
    /// Samples of the right size that arrived.
    pub received: AtomicU64,
    /// Samples replaced by a newer one before the loop took them.
    pub superseded: AtomicU64,
    /// Payloads of another size than one sample, dropped.
    pub malformed: AtomicU64,
    pub wake: Wake,
}

impl<T: Pod> Mailbox<T> {
    fn new() -> anyhow::Result<Self> {
        Ok(Self {
            slot: Mutex::new(None),
            received: AtomicU64::new(0),
            superseded: AtomicU64::new(0),
            malformed: AtomicU64::new(0),
            wake: Wake::new()?,
        })
    }

    fn put(&self, bytes: &[u8]) {
        let Some(value) = wire::decode::<T>(bytes) else {
            self.malformed.fetch_add(1, Ordering::Relaxed);
            return;
        };
        self.received.fetch_add(1, Ordering::Relaxed);
        let replaced = self
            .slot
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .replace((value, monotonic_ns()));
        if replaced.is_some() {
            self.superseded.fetch_add(1, Ordering::Relaxed);
        }
        self.wake.notify();
    }

    /// The newest sample not taken yet, and when it arrived.
    pub fn take(&self) -> Option<(T, u64)> {
        self.slot.lock().unwrap_or_else(|p| p.into_inner()).take()
    }
}

/// Subscribes to `key` into a fresh mailbox (the subscriber lives as long as the handle).
pub fn subscribe<T: Pod>(
    session: &zenoh::Session,
    key: &str,
) -> anyhow::Result<(zenoh::pubsub::Subscriber<()>, Arc<Mailbox<T>>)> {
    let mailbox = Arc::new(Mailbox::<T>::new()?);
    let sink = Arc::clone(&mailbox);
    let subscriber = session
        .declare_subscriber(key)
        .callback(move |sample| sink.put(&sample.payload().to_bytes()))
        .wait()
        .map_err(|e| anyhow!("cannot subscribe to {key}: {e}"))?;
    Ok((subscriber, mailbox))
}

/// The other bridge coming and going as our publisher sees it: its subscriber matching ours
/// appears (the link is up and the far side is ready) or disappears (the link or the far
/// bridge went away).
#[derive(Debug, Default)]
pub struct LinkEvents {
    /// (CLOCK_MONOTONIC ns, up) of every change, in order.
    pub changes: Mutex<Vec<(u64, bool)>>,
    pub up: AtomicU64,
    pub down: AtomicU64,
}

impl LinkEvents {
    /// The far side is there now.
    pub fn is_up(&self) -> bool {
        self.up.load(Ordering::Relaxed) > self.down.load(Ordering::Relaxed)
    }
}

/// A latest-value publisher on `key` (congestion: drop; express: not batched) and the events
/// of its matching subscribers.
pub fn publish(
    session: &zenoh::Session,
    key: &str,
) -> anyhow::Result<(zenoh::pubsub::Publisher<'static>, Arc<LinkEvents>)> {
    let publisher = session
        .declare_publisher(key.to_owned())
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .map_err(|e| anyhow!("cannot publish on {key}: {e}"))?;
    let events = Arc::new(LinkEvents::default());
    let sink = Arc::clone(&events);
    publisher
        .matching_listener()
        .callback(move |status| {
            let up = status.matching();
            let counter = if up { &sink.up } else { &sink.down };
            counter.fetch_add(1, Ordering::Relaxed);
            sink.changes
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push((monotonic_ns(), up));
        })
        .background()
        .wait()
        .map_err(|e| anyhow!("cannot watch the subscribers of {key}: {e}"))?;
    Ok((publisher, events))
}
