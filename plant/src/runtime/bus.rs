//! The iceoryx2 bus of one loop, shared by the plant and the controller processes.
//!
//! One [`Endpoint`] per process: it publishes one sample type and subscribes to the other,
//! with "latest value" QoS (subscriber buffer 1, history 0, safe overflow: a slow peer never
//! blocks the other; a dropped sample shows up as a sequence gap). After each sample the
//! endpoint notifies the peer's event service, so a peer may block (`--wait event`) instead of
//! polling; when the peer polls, it has no listener and the notification costs nothing.
//!
//! Services use `ipc::Service`, whose ports are single-threaded: sending and receiving take no
//! lock. Our code allocates nothing per sample; iceoryx2 0.10 does, once per `send`: its
//! `loan_uninit` boxes a small per-sample state (an `Rc`) that is freed when the sample goes
//! out (a thread-cache hit in glibc malloc; the `steady_state_alloc` test pins the count).
//! iceoryx2 also allocates when a peer's ports come or go (connection updates). Every service allows one publisher, so a second plant (or controller) on the same loop
//! fails at start instead of interleaving samples.

use std::os::unix::fs::DirBuilderExt;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, anyhow, bail};
use bus_types::{Command, CommandFlags, LoopName, ServiceNames, State};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

/// The iceoryx2 service flavour of every loop: inter-process, single-threaded ports (no locks).
pub type Ipc = ipc::Service;

/// Subscribers allowed per pub-sub service: the peer plus observers (a recorder, a monitor).
const MAX_SUBSCRIBERS: usize = 8;
/// The largest subscriber buffer a pub-sub service admits. The loop's own subscribers keep a
/// buffer of 1 (the latest value); a recording observer asks for this many, so it takes every
/// sample while it keeps up within this many periods, and drops the oldest (safe overflow)
/// rather than slowing the publisher when it does not.
pub(crate) const SUBSCRIBER_MAX_BUFFER: usize = 4096;
/// Listeners allowed per event service: the peer plus observers.
const MAX_LISTENERS: usize = 8;

/// How a process waits for its peer's samples.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum WaitMode {
    /// Busy-poll the subscriber: lowest latency, burns the core.
    Spin,
    /// Block on the peer's iceoryx2 event between polls.
    Event,
}

/// What ended a wait for the peer's notification.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The peer notified.
    Notified,
    /// The timeout passed (or there is no listener: spin mode).
    TimedOut,
    /// A signal interrupted the wait.
    Interrupted,
}

/// Waits at most `timeout` for `fd` to be readable, with `ppoll`: a high-resolution timer,
/// where a socket's or listener's own receive timeout counts in jiffies (a 1 ms wait can last
/// 8 ms). [`Wake::Notified`] means readable. Allocation-free.
pub fn poll_readable(fd: i32, timeout: Duration) -> std::io::Result<Wake> {
    let mut pollfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let timeout = libc::timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
        tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
    };
    // SAFETY: one valid pollfd and a valid timespec, both on the stack for the call.
    let ready = unsafe { libc::ppoll(&mut pollfd, 1, &timeout, std::ptr::null()) };
    if ready < 0 {
        let err = std::io::Error::last_os_error();
        if err.raw_os_error() == Some(libc::EINTR) {
            return Ok(Wake::Interrupted);
        }
        return Err(err);
    }
    Ok(if ready == 0 {
        Wake::TimedOut
    } else {
        Wake::Notified
    })
}

impl WaitMode {
    /// The flag value.
    pub const fn as_str(self) -> &'static str {
        match self {
            WaitMode::Spin => "spin",
            WaitMode::Event => "event",
        }
    }
}

/// In lockstep with `--wait spin`, how long a waiter spins before it yields between polls, ns.
pub const LOCKSTEP_YIELD_AFTER_NS: u64 = 20_000;

/// Where the bus's files live, shared by both processes of a loop.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct BusArgs {
    /// iceoryx2 `global.prefix` of every file of this loop (both processes must agree).
    #[arg(long = "iox-prefix", value_name = "PREFIX")]
    pub iox_prefix: Option<String>,
    /// iceoryx2 root directory (both processes must agree); created owner-only when absent.
    #[arg(long = "iox-root", value_name = "DIR")]
    pub iox_root: Option<PathBuf>,
    /// Accept an iceoryx2 root directory that another user owns or may write to (whoever
    /// controls it can read and replace the loop's files).
    #[arg(long = "iox-trust-root")]
    pub iox_trust_root: bool,
}

/// The iceoryx2 configuration for `args`: defaults, with the prefix and root path replaced.
pub fn iox_config(args: &BusArgs) -> anyhow::Result<Config> {
    let mut config = Config::default();
    if let Some(prefix) = &args.iox_prefix {
        if prefix.is_empty()
            || !prefix
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            bail!("--iox-prefix {prefix:?}: use only letters, digits, '_' and '-'");
        }
        config.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| anyhow!("--iox-prefix {prefix:?} is not a valid file name: {e:?}"))?;
    }
    if let Some(root) = &args.iox_root {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(root)
            .with_context(|| format!("cannot create --iox-root {}", root.display()))?;
        let text = root
            .to_str()
            .ok_or_else(|| anyhow!("--iox-root {} is not UTF-8", root.display()))?;
        let path = Path::new(text.as_bytes())
            .map_err(|e| anyhow!("--iox-root {text:?} is not a valid path: {e:?}"))?;
        config.global.set_root_path(&path);
    }
    if !args.iox_trust_root {
        check_root(&config)?;
    }
    Ok(config)
}

/// Refuses an iceoryx2 root directory that another user owns or can write to: they could
/// read, replace or delete the loop's files (iceoryx2 itself checks neither). An absent root
/// is fine: iceoryx2 creates it owner-only.
fn check_root(config: &Config) -> anyhow::Result<()> {
    use std::os::unix::fs::MetadataExt;
    let text = config.global.root_path().to_string();
    let root = std::path::PathBuf::from(text.trim_end_matches('/'));
    let meta = match std::fs::symlink_metadata(&root) {
        Ok(meta) => meta,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => bail!("cannot inspect the iceoryx2 root {}: {e}", root.display()),
    };
    // SAFETY: geteuid has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    if !meta.is_dir() {
        bail!(
            "the iceoryx2 root {} is not a directory (a symlink or a file); use --iox-root DIR",
            root.display()
        );
    }
    if meta.uid() != me || meta.mode() & 0o022 != 0 {
        bail!(
            "the iceoryx2 root {} is owned by uid {} with mode {:o} (you are uid {me}): another user could replace the loop's files; use --iox-root DIR of your own, or --iox-trust-root to accept it",
            root.display(),
            meta.uid(),
            meta.mode() & 0o7777
        );
    }
    Ok(())
}

/// Which side of the loop an endpoint is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Publishes [`State`], subscribes to [`Command`].
    Plant,
    /// Publishes [`Command`], subscribes to [`State`].
    Controller,
}

impl Side {
    const fn name(self) -> &'static str {
        match self {
            Side::Plant => "plant",
            Side::Controller => "controller",
        }
    }
    const fn peer_name(self) -> &'static str {
        match self {
            Side::Plant => "controller",
            Side::Controller => "plant",
        }
    }
}

/// One process's ports on the bus of one loop: publish `Tx`, subscribe to `Rx`.
///
/// Field order is drop order: ports go before their services and the node.
pub struct Endpoint<
    Tx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
    Rx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
> {
    publisher: Publisher<Ipc, Tx, ()>,
    subscriber: Subscriber<Ipc, Rx, ()>,
    notifier: Notifier<Ipc>,
    listener: Option<Listener<Ipc>>,
    /// The listener's descriptor, read once (iceoryx2 locks to hand it out).
    listener_fd: Option<i32>,
    tx_service: PubSubFactory<Ipc, Tx, ()>,
    rx_service: PubSubFactory<Ipc, Rx, ()>,
    side: Side,
    loop_name: LoopName,
    node: Node<Ipc>,
}

/// The answer of a bare ping-pong to `state`, taken off the bus at `received_ns`: its seq and
/// the echoes of its timestamps, flagged [`CommandFlags::PROBE`], no law in between (the
/// floor's pong and the in-loop probe's).
pub fn echo(state: &State, received_ns: u64) -> Command {
    let mut cmd = Command::zeroed();
    cmd.seq = state.seq;
    cmd.flags = CommandFlags::PROBE;
    cmd.t_state_sampled_ns = state.t_sampled_ns;
    cmd.t_state_published_ns = state.t_published_ns;
    cmd.t_state_received_ns = received_ns;
    cmd.t_computed_ns = crate::runtime::timing::monotonic_ns();
    cmd.t_published_ns = cmd.t_computed_ns;
    cmd
}

/// The plant's endpoint.
pub type PlantEndpoint = Endpoint<State, Command>;
/// The controller's endpoint.
pub type ControllerEndpoint = Endpoint<Command, State>;

impl<Tx, Rx> std::fmt::Debug for Endpoint<Tx, Rx>
where
    Tx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
    Rx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Endpoint")
            .field("side", &self.side)
            .field("loop", &self.loop_name.as_str())
            .finish_non_exhaustive()
    }
}

pub(crate) fn pubsub<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    node: &Node<Ipc>,
    name: &str,
) -> anyhow::Result<PubSubFactory<Ipc, T, ()>> {
    let service_name =
        ServiceName::new(name).map_err(|e| anyhow!("{name:?} is not a service name: {e:?}"))?;
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(SUBSCRIBER_MAX_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .max_publishers(1)
        .max_subscribers(MAX_SUBSCRIBERS)
        .open_or_create()
        .map_err(|e| anyhow!("cannot open or create service {name:?}: {e:?}"))
}

fn event(
    node: &Node<Ipc>,
    name: &str,
) -> anyhow::Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>> {
    let service_name =
        ServiceName::new(name).map_err(|e| anyhow!("{name:?} is not a service name: {e:?}"))?;
    node.service_builder(&service_name)
        .event()
        .max_notifiers(1)
        .max_listeners(MAX_LISTENERS)
        .open_or_create()
        .map_err(|e| anyhow!("cannot open or create event service {name:?}: {e:?}"))
}

/// A node named `<role>/<loop>` on the bus of `args`.
pub(crate) fn create_node(
    role: &str,
    loop_name: &LoopName,
    args: &BusArgs,
) -> anyhow::Result<Node<Ipc>> {
    let config = iox_config(args)?;
    let node_name = format!("{role}/{}", loop_name.as_str());
    let node_name = NodeName::new(&node_name)
        .map_err(|e| anyhow!("{node_name:?} is not a node name: {e:?}"))?;
    // Our own handler (see `shutdown`) turns SIGINT/SIGTERM into a flag the loops poll, so a
    // signal ends the run cleanly wherever the loop is waiting; iceoryx2's handler would only
    // be seen by iceoryx2's own wait calls.
    let builder = NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled);
    let node = create_within(builder, NODE_CREATION_LIMIT).map_err(|e| match e {
        Some(e) => anyhow!("cannot create the iceoryx2 node: {e:?}"),
        None => anyhow!(
            "iceoryx2 node creation did not finish within {} s: its global management file {} may be damaged (truncated by someone); remove it when no loop with this prefix runs",
            NODE_CREATION_LIMIT.as_secs(),
            global_mgmt_files(&config)
        ),
    })?;
    harden_global_mgmt(&config);
    Ok(node)
}

/// How long node creation may take; it takes milliseconds, but iceoryx2 retries forever on a
/// damaged global management file.
pub const NODE_CREATION_LIMIT: Duration = Duration::from_secs(10);

/// Creates the node on a helper thread and gives up after `limit` (`Err(None)`): a process
/// stuck in iceoryx2's retry loop then still ends with a message (the thread dies with it).
fn create_within(
    builder: NodeBuilder,
    limit: Duration,
) -> Result<Node<Ipc>, Option<iceoryx2::node::NodeCreationFailure>> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("iox-node".into())
        .spawn(move || {
            let _ = tx.send(builder.create::<Ipc>());
        })
        .map_err(|_| None)?;
    match rx.recv_timeout(limit) {
        Ok(result) => result.map_err(Some),
        Err(_) => Err(None),
    }
}

/// The shared-memory files of iceoryx2's global management for `config`'s prefix.
fn global_mgmt_files(config: &Config) -> String {
    let files: Vec<String> = global_mgmt_paths(config)
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    if files.is_empty() {
        format!("/dev/shm/{}*global_mgmt", config.global.prefix)
    } else {
        files.join(", ")
    }
}

/// The global management files in `/dev/shm` of `config`'s prefix (iceoryx2 names them
/// `<prefix><hash>_node...global_mgmt`).
fn global_mgmt_paths(config: &Config) -> Vec<PathBuf> {
    let prefix = config.global.prefix.to_string();
    std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.starts_with(&prefix) && name.ends_with("global_mgmt")
        })
        .map(|e| e.path())
        .collect()
}

/// iceoryx2 creates its global management file writable by everyone; whoever truncates it
/// hangs every later node of the prefix. Ours becomes owner-only (the loop's processes run as
/// one user); a file of another user's is left alone.
fn harden_global_mgmt(config: &Config) {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    // SAFETY: geteuid has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    for path in global_mgmt_paths(config) {
        if let Ok(meta) = std::fs::metadata(&path)
            && meta.uid() == me
            && meta.mode() & 0o077 != 0
        {
            let _ = std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600));
        }
    }
}

impl<Tx, Rx> Endpoint<Tx, Rx>
where
    Tx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
    Rx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
{
    fn open(
        side: Side,
        loop_name: &LoopName,
        args: &BusArgs,
        wait: WaitMode,
    ) -> anyhow::Result<Self> {
        let ServiceNames {
            state,
            command,
            state_event,
            command_event,
        } = loop_name.services();
        let (tx_name, rx_name, tx_event_name, rx_event_name) = match side {
            Side::Plant => (state, command, state_event, command_event),
            Side::Controller => (command, state, command_event, state_event),
        };
        let (tx_name, rx_name) = (tx_name.as_str(), rx_name.as_str());
        let (tx_event_name, rx_event_name) = (tx_event_name.as_str(), rx_event_name.as_str());
        let node = create_node(side.name(), loop_name, args)?;
        let tx_service = pubsub::<Tx>(&node, tx_name)?;
        let rx_service = pubsub::<Rx>(&node, rx_name)?;
        // Subscriber and listener first: once our publisher is visible, the peer may send, and
        // (history 0) a sample sent before our subscriber exists would be lost. A monitor
        // subscribing to our samples therefore never makes us look present too early.
        let subscriber = rx_service
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(|e| anyhow!("cannot subscribe to {rx_name:?}: {e:?}"))?;
        let listener = match wait {
            WaitMode::Spin => None,
            WaitMode::Event => Some(
                event(&node, rx_event_name)?
                    .listener_builder()
                    .create()
                    .map_err(|e| anyhow!("cannot listen on {rx_event_name:?}: {e:?}"))?,
            ),
        };
        // SAFETY: the descriptor belongs to the listener, which lives as long as the endpoint;
        // it is only polled, never closed or read here.
        let listener_fd = listener
            .as_ref()
            .map(|l| unsafe { l.file_descriptor().native_handle() });
        let another = || {
            format!(
                "is another {} running on loop {:?}?",
                side.name(),
                loop_name.as_str()
            )
        };
        let publisher = tx_service
            .publisher_builder()
            .create()
            .map_err(|e| anyhow!("cannot publish on {tx_name:?} ({e:?}): {}", another()))?;
        let notifier = event(&node, tx_event_name)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("cannot notify on {tx_event_name:?} ({e:?}): {}", another()))?;
        Ok(Self {
            publisher,
            subscriber,
            notifier,
            listener,
            listener_fd,
            tx_service,
            rx_service,
            side,
            loop_name: loop_name.clone(),
            node,
        })
    }

    /// Publishes `value` (copied into a loaned shared-memory sample) and notifies the peer.
    /// Allocation-free.
    #[inline]
    pub fn send(&self, value: Tx) -> anyhow::Result<()> {
        self.publish_unnotified(value)?;
        self.notifier
            .notify()
            .map_err(|e| anyhow!("cannot notify the peer: {e:?}"))?;
        Ok(())
    }

    /// Publishes `value` without notifying the peer: what a driver that forgets its ready
    /// event does (the conformance suite's own tests need one). Allocation-free.
    #[inline]
    pub fn publish_unnotified(&self, value: Tx) -> anyhow::Result<()> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow!("cannot loan a sample: {e:?}"))?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| anyhow!("cannot send a sample: {e:?}"))?;
        Ok(())
    }

    /// The newest sample from the peer, if one arrived since the last call. Allocation-free.
    #[inline]
    pub fn try_receive(&self) -> anyhow::Result<Option<Rx>> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| anyhow!("cannot receive: {e:?}"))?;
        Ok(sample.map(|s| *s.payload()))
    }

    /// Waits at most `timeout` for the peer's notification (event mode), or returns at once
    /// (spin mode). Returns false when a signal interrupted the wait. Allocation-free.
    ///
    /// The listener's own timed wait sets `SO_RCVTIMEO`, which the kernel counts in jiffies: a
    /// 1 ms wait can last 8 ms, and a plant waiting for an answer that never comes would tick
    /// that late. `ppoll` on the listener's descriptor sleeps on a high-resolution timer
    /// instead; the notifications that woke it are then drained without blocking.
    #[inline]
    pub fn wait_event(&self, timeout: Duration) -> anyhow::Result<bool> {
        Ok(self.wait_notification(timeout)? != Wake::Interrupted)
    }

    /// [`Self::wait_event`], saying what ended the wait ([`Wake::TimedOut`] at once in spin
    /// mode). Allocation-free.
    #[inline]
    pub fn wait_notification(&self, timeout: Duration) -> anyhow::Result<Wake> {
        let (Some(listener), Some(fd)) = (&self.listener, self.listener_fd) else {
            return Ok(Wake::TimedOut);
        };
        let woke = poll_readable(fd, timeout)
            .map_err(|err| anyhow!("cannot wait for the peer's event: {err}"))?;
        if woke == Wake::Interrupted {
            return Ok(woke);
        }
        // Taken after a timeout too: iceoryx2's listener marks its notifications taken before it
        // empties its socket, so one sent in between is emptied unseen while its notifier, finding
        // the mark set, sends no more; only taking the notifications again clears the mark, or
        // the descriptor would stay quiet for the rest of the run.
        let taken = listener.try_wait(|_| {});
        if woke == Wake::TimedOut {
            return Ok(woke);
        }
        match taken {
            Ok(_) => Ok(Wake::Notified),
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {
                Ok(Wake::Interrupted)
            }
            Err(e) => bail!("cannot take the peer's event: {e:?}"),
        }
    }

    /// The descriptor that becomes readable when the peer notifies (event mode only), for a
    /// process that waits on it beside descriptors of its own; after it is readable,
    /// [`Self::wait_notification`] with a zero timeout takes the notifications.
    pub fn listener_fd(&self) -> Option<i32> {
        self.listener_fd
    }

    /// The wait mode this endpoint was opened with.
    pub fn wait_mode(&self) -> WaitMode {
        if self.listener.is_some() {
            WaitMode::Event
        } else {
            WaitMode::Spin
        }
    }

    /// The peer has its ports up: someone subscribes to what we publish and someone
    /// publishes what we subscribe to.
    pub fn peer_present(&self) -> bool {
        self.tx_service.dynamic_config().number_of_subscribers() > 0
            && self.rx_service.dynamic_config().number_of_publishers() > 0
    }

    /// The peer is alive: the ports of dead nodes (iceoryx2's node liveness: a killed
    /// process's node is seen as dead) are removed first, then the peer's ports are counted.
    /// Touches the file system; call it on a quiet bus, not every period.
    pub fn peer_alive(&self) -> bool {
        let _ = self.node.try_cleanup_dead_nodes();
        self.peer_present()
    }

    /// Waits until the peer is present, at most `timeout`; `stop` (a signal) ends the wait.
    pub fn wait_for_peer(&self, timeout: Duration, stop: &AtomicBool) -> anyhow::Result<()> {
        let started = std::time::Instant::now();
        loop {
            if self.peer_present() {
                return Ok(());
            }
            if stop.load(Ordering::Relaxed) {
                bail!(
                    "interrupted while waiting for the {}",
                    self.side.peer_name()
                );
            }
            if started.elapsed() >= timeout {
                bail!(
                    "no {} appeared on loop {:?} within {:.1} s (--peer-timeout); start `{} run --loop {}` with the same --iox-prefix/--iox-root",
                    self.side.peer_name(),
                    self.loop_name.as_str(),
                    timeout.as_secs_f64(),
                    self.side.peer_name(),
                    self.loop_name.as_str()
                );
            }
            // Dead peers' ports would look present; cleaning them lets a restart be seen.
            let _ = self.node.try_cleanup_dead_nodes();
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// The iceoryx2 node (for liveness queries).
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }
}

impl PlantEndpoint {
    /// Opens the plant's ports of `loop_name`.
    pub fn plant(loop_name: &LoopName, args: &BusArgs, wait: WaitMode) -> anyhow::Result<Self> {
        Self::open(Side::Plant, loop_name, args, wait)
    }
}

impl ControllerEndpoint {
    /// Opens the controller's ports of `loop_name`.
    pub fn controller(
        loop_name: &LoopName,
        args: &BusArgs,
        wait: WaitMode,
    ) -> anyhow::Result<Self> {
        Self::open(Side::Controller, loop_name, args, wait)
    }
}

pub use super::observer::{LoopObserver, Observer};

/// SIGINT/SIGTERM as a flag: the loops poll it and shut down cleanly, writing what they recorded.
pub mod shutdown {
    use std::sync::atomic::{AtomicBool, Ordering};

    static REQUESTED: AtomicBool = AtomicBool::new(false);

    extern "C" fn on_signal(_signal: libc::c_int) {
        REQUESTED.store(true, Ordering::Relaxed);
    }

    /// Installs the handler for SIGINT and SIGTERM, without SA_RESTART so a blocking sleep or
    /// wait returns early with EINTR.
    pub fn install() {
        for signal in [libc::SIGINT, libc::SIGTERM] {
            // SAFETY: a zeroed sigaction is valid; the handler only stores to an atomic, which
            // is async-signal-safe.
            unsafe {
                let mut action: libc::sigaction = core::mem::zeroed();
                action.sa_sigaction = on_signal as *const () as usize;
                libc::sigemptyset(&mut action.sa_mask);
                action.sa_flags = 0;
                libc::sigaction(signal, &action, core::ptr::null_mut());
            }
        }
    }

    /// The flag the handler sets.
    pub fn flag() -> &'static AtomicBool {
        &REQUESTED
    }

    /// A termination signal arrived.
    #[inline]
    pub fn requested() -> bool {
        REQUESTED.load(Ordering::Relaxed)
    }
}
