//! `bench bridge`: one loop across two hosts over Zenoh.
//!
//! iceoryx2 is host-local. On each host a bridge joins the local loop's services and forwards
//! them to the Zenoh key expressions `dip/<loop>/state` and `dip/<loop>/command`:
//!
//! * `--side plant` (beside the plant): it is the controller of the local bus. Local states go
//!   out on `dip/<loop>/state`; commands off `dip/<loop>/command` are published locally.
//! * `--side controller` (beside the controller): it is the plant of the local bus, the
//!   other way round.
//!
//! The payloads cross as the contract's bytes ([`wire`]): every field, `seq` and the
//! timestamps included, arrives unchanged, so a lockstep run across the bridge is bit for bit
//! the local one. Latest-value semantics as on the bus: the Zenoh publisher drops instead of
//! blocking on a congested link, and the far end keeps only the newest sample ([`link`]).
//!
//! Start-up, so that no sample is lost before both ends listen: the controller-side bridge
//! offers the plant at once, but subscribes to the link's states only once its controller is
//! on the bus and the plant side's command subscriber is seen; the plant-side bridge appears
//! on its bus (so the plant starts) only once that state subscriber is seen. A link that goes
//! leaves the bridges on their buses without samples: the plant's watchdog brakes as for a
//! dead controller, and the loop resumes when the link (or a new bridge) comes back.
//!
//! Zenoh and its runtime live in the bench crate only, behind its feature `bridge`: the plant
//! and controller binaries never link them.

pub mod forward;
pub mod link;
pub mod observe;
pub mod summary;
pub mod wire;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use bus_types::{Command, LoopName, State};
use plant::runtime::bus::{
    BusArgs, ControllerEndpoint, Endpoint, PlantEndpoint, WaitMode, shutdown,
};
use plant::runtime::flags::within;
use plant::runtime::output::OutputFile;
use plant::runtime::summary::{Outcome, RtGrant, RunInfo, write_final_summary};
use plant::runtime::timing::monotonic_ns;

use zenoh::Wait;

use forward::{Forwarder, Sample};
use link::{LinkEvents, Mailbox, Mode, SessionPlan};
use summary::{BridgeCounters, BridgeSide, BridgeSummary, LinkEvent};

/// `bench bridge`'s flags.
#[derive(Debug, Clone, clap::Args)]
pub struct BridgeArgs {
    /// Loop name: the local bus services and the Zenoh keys `dip/<loop>/...`.
    #[arg(long = "loop", default_value = "default")]
    pub loop_name: LoopName,
    /// Which end of the loop runs on this host: `plant` (states out, commands in) or
    /// `controller` (commands out, states in).
    #[arg(long, value_enum)]
    pub side: BridgeSide,
    /// Listen for the other bridge on this endpoint, `tcp/HOST:PORT` (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Connect to the other bridge (or a Zenoh router) at `tcp/HOST:PORT` (repeatable);
    /// retried until it answers.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh mode: `peer` (bridges talk directly) or `client` (through a router).
    #[arg(long, value_enum, default_value_t = Mode::Peer)]
    pub mode: Mode,
    /// Find peers by UDP multicast scouting too (off: only the endpoints given).
    #[arg(long)]
    pub multicast_scouting: bool,
    /// How to wait for the local peer: `event` (sleep on its notifications) or `spin`.
    #[arg(long, value_enum, default_value_t = WaitMode::Event)]
    pub wait: WaitMode,
    /// One-way delay added to every sample off the link, ms [0, 1000] (for tests of a slow
    /// link; 0: none).
    #[arg(long, default_value_t = 0.0, value_parser = within(0.0, 1000.0))]
    pub delay_ms: f64,
    /// Directory of `bridge-<side>-summary.json` (written at exit; none when absent).
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    #[command(flatten)]
    pub bus: BusArgs,
}

/// Runs the bridge until SIGINT/SIGTERM; exit 0 then, 1 when the run failed after it began.
pub fn run(args: BridgeArgs) -> anyhow::Result<ExitCode> {
    let plan = SessionPlan {
        mode: args.mode,
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        multicast_scouting: args.multicast_scouting,
    };
    plan.check()?;
    let summary_file = match &args.out_dir {
        Some(dir) => Some(OutputFile::create(&summary::summary_path(dir, args.side))?),
        None => None,
    };
    shutdown::install();
    let session = plan.open()?;
    let _queryable = answer_queries(&session, &args.loop_name, args.side)?;
    let mut counters = BridgeCounters::default();
    let mut run = RunInfo::running(args.loop_name.as_str(), args.wait, None, RtGrant::default());
    run.started_ns = monotonic_ns();
    let (result, events) = match args.side {
        BridgeSide::Plant => plant_side(&args, &session, &mut counters),
        BridgeSide::Controller => controller_side(&args, &session, &mut counters),
    };
    run.ended_ns = monotonic_ns();
    let failed = result.as_ref().err().map(|e| format!("{e:#}"));
    run.outcome = if failed.is_some() {
        Outcome::Error
    } else {
        Outcome::Signal
    };
    run.error = failed.clone();
    counters.link_up = events.up.load(Ordering::Relaxed);
    counters.link_down = events.down.load(Ordering::Relaxed);
    let changes = events
        .changes
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .iter()
        .map(|&(t_ns, up)| LinkEvent { t_ns, up })
        .collect();
    let names = args.loop_name.services();
    let mut summary = BridgeSummary {
        run,
        side: args.side,
        mode: args.mode,
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        multicast_scouting: args.multicast_scouting,
        state_key: names.state,
        command_key: names.command,
        delay_ms: args.delay_ms,
        counters,
        events: changes,
    };
    let _ = session.close();
    eprintln!("bench bridge: {}", one_line(&summary));
    let mut failures = Vec::new();
    if let Some(file) = summary_file {
        write_final_summary(file, &mut summary, &mut failures);
    }
    if let Some(e) = failed {
        eprintln!("bench bridge: error: {e}");
        return Ok(ExitCode::from(1));
    }
    Ok(if failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn one_line(s: &BridgeSummary) -> String {
    let c = &s.counters;
    format!(
        "side {}: out {} (seq gaps {}, put errors {}), in {} of {} (superseded {}, malformed {}, delay overflow {}), link up {} down {}",
        s.side.as_str(),
        c.out_forwarded,
        c.out_seq_gaps,
        c.out_put_errors,
        c.in_forwarded,
        c.in_received,
        c.in_superseded,
        c.in_malformed,
        c.in_delay_overflow,
        c.link_up,
        c.link_down
    )
}

/// `dip/<loop>/bridge/<side>`: the key a bridge answers queries on, with its side's name (a
/// remote observer's query proves its subscriptions have reached the bridge).
pub fn bridge_key(loop_name: &LoopName, side: &str) -> String {
    format!("dip/{}/bridge/{side}", loop_name.as_str())
}

fn answer_queries(
    session: &zenoh::Session,
    loop_name: &LoopName,
    side: BridgeSide,
) -> anyhow::Result<zenoh::query::Queryable<()>> {
    let key = bridge_key(loop_name, side.as_str());
    let reply_key = key.clone();
    session
        .declare_queryable(key.clone())
        .callback(move |query| {
            let _ = query.reply(reply_key.clone(), side.as_str()).wait();
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot answer queries on {key}: {e}"))
}

/// Waits until `ready()` holds, polling every millisecond; false when a signal came first.
fn wait_for(mut ready: impl FnMut() -> bool) -> bool {
    while !ready() {
        if shutdown::requested() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    true
}

/// Forwards between `bus` and the link until a signal, the subscriber's counts copied into
/// `counters` however it ends.
fn forward<In: Sample, Out: Sample>(
    args: &BridgeArgs,
    bus: &Endpoint<In, Out>,
    publisher: &zenoh::pubsub::Publisher<'static>,
    mailbox: &Mailbox<In>,
    counters: &mut BridgeCounters,
) -> anyhow::Result<()> {
    let mut forwarder = Forwarder {
        bus,
        wait: args.wait,
        publisher,
        mailbox,
        delay_ns: (args.delay_ms * 1e6).round() as u64,
        counters,
    };
    let result = forwarder.run();
    forwarder.sync_mailbox_counters();
    result
}

/// Publishes on `key` and runs `body` with the publisher and its link events; the events
/// come back however `body` ended (none when the publisher could not be declared).
fn publishing(
    session: &zenoh::Session,
    key: &str,
    body: impl FnOnce(&zenoh::pubsub::Publisher<'static>, &LinkEvents) -> anyhow::Result<()>,
) -> (anyhow::Result<()>, Arc<LinkEvents>) {
    match link::publish(session, key) {
        Ok((publisher, events)) => (body(&publisher, &events), events),
        Err(e) => (Err(e), Arc::default()),
    }
}

/// Beside the plant: the plant's controller on this bus.
fn plant_side(
    args: &BridgeArgs,
    session: &zenoh::Session,
    counters: &mut BridgeCounters,
) -> (anyhow::Result<()>, Arc<LinkEvents>) {
    let names = args.loop_name.services();
    publishing(session, &names.state, |publisher, events| {
        let (_subscriber, mailbox) = link::subscribe::<Command>(session, &names.command)?;
        // The far side subscribes to states only once its controller listens.
        if !wait_for(|| events.is_up()) {
            return Ok(());
        }
        let bus = ControllerEndpoint::controller(&args.loop_name, &args.bus, args.wait)?;
        forward(args, &bus, publisher, &mailbox, counters)
    })
}

/// Beside the controller: the controller's plant on this bus.
fn controller_side(
    args: &BridgeArgs,
    session: &zenoh::Session,
    counters: &mut BridgeCounters,
) -> (anyhow::Result<()>, Arc<LinkEvents>) {
    let names = args.loop_name.services();
    publishing(session, &names.command, |publisher, events| {
        let bus = PlantEndpoint::plant(&args.loop_name, &args.bus, args.wait)?;
        // States may flow once both the local controller and the far command subscriber are
        // there: every state then has a taker, and every answer a way back.
        if !wait_for(|| bus.peer_present() && events.is_up()) {
            return Ok(());
        }
        let (_subscriber, mailbox) = link::subscribe::<State>(session, &names.state)?;
        forward(args, &bus, publisher, &mailbox, counters)
    })
}
