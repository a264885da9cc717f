//! The transport floor: iceoryx2 ping-pong between two pinned processes through the loop's own
//! endpoints ([`plant::runtime::bus::Endpoint`]: the loop's payloads, [`bus_types::State`] out and
//! [`bus_types::Command`] back, its QoS and its wake-up), with nothing else on either side.
//!
//! The ping side is the harness's own thread on the plant's core, paced like the plant (the
//! periodic schedule of [`crate::floor_periodic`] with `clock_nanosleep`); at each tick it
//! publishes a State and waits (spin: busy-poll `receive()`; event: block on the pong's
//! iceoryx2 event) for the Command that answers it, until the next deadline. The pong side is
//! this binary's hidden `__pong` subcommand on the controller's core: it waits for a State the
//! same way, and answers with a Command carrying the echoes and its own timestamps, like the
//! controller does, minus the control law. The round trip, both one-way latencies and the ping
//! side's tick lateness (the OS floor with the transport running) come from those timestamps.

use std::os::unix::process::CommandExt as _;
use std::path::PathBuf;
use std::process::{Child, Command as Process, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use bus_types::{Command, LoopName, State, StateFlags};
use hdrhistogram::Histogram;
use iceoryx2::prelude::ZeroCopySend;
use plant::runtime::bus::{ControllerEndpoint, Endpoint, PlantEndpoint};
use serde::{Deserialize, Serialize};

use crate::WaitMode;
use crate::floor_periodic::{self, MonotonicClock, PeriodicSummary, SleepMethod};
use crate::harness::{Namespace, Reaped};
use crate::stats::{self, Stats};
use plant::runtime::timing::monotonic_ns;

/// The floor's loop name: its services are named like a loop's (`dip/bench-floor/...`), in the
/// run's own iceoryx2 namespace.
const FLOOR_LOOP: &str = "bench-floor";

/// How long either side waits for its peer to appear, or the pong for a ping, before giving up.
const PEER_TIMEOUT: Duration = Duration::from_secs(10);

/// Waits for the next sample until `deadline_ns` as the loop does (spin: busy-poll; event:
/// block on the peer's event, then poll). `None` when the deadline passed first.
#[inline]
fn receive_until<Tx, Rx>(side: &Endpoint<Tx, Rx>, deadline_ns: u64) -> anyhow::Result<Option<Rx>>
where
    Tx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
    Rx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
{
    loop {
        if let Some(v) = side.try_receive()? {
            return Ok(Some(v));
        }
        let now = monotonic_ns();
        if now >= deadline_ns {
            return Ok(None);
        }
        match side.wait_mode() {
            WaitMode::Spin => core::hint::spin_loop(),
            WaitMode::Event => {
                side.wait_event(Duration::from_nanos(deadline_ns - now))?;
            }
        }
    }
}

/// Settings of one ping-pong floor run.
#[derive(Debug, Clone)]
pub struct PingPongConfig {
    pub wait: WaitMode,
    pub rate_hz: f64,
    pub warmup_ticks: u64,
    pub ticks: u64,
    pub ping_cpu: Option<usize>,
    pub pong_cpu: Option<usize>,
    pub rt_priority: Option<i32>,
    pub mlock: bool,
}

/// What the ping side recorded (warm-up excluded).
#[derive(Debug, Clone)]
pub struct PingPongRecord {
    pub round_trip: Histogram<u64>,
    pub ping_to_pong: Histogram<u64>,
    pub pong_to_ping: Histogram<u64>,
    /// Pings whose answer did not arrive before the next tick.
    pub lost: u64,
    /// The ping side's own periodic record (its lateness is the OS floor under the transport).
    pub ping_ticks: floor_periodic::PeriodicRecord,
    /// What the pong process said about its real-time settings.
    pub pong_stderr: String,
}

/// The report entry of a ping-pong floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PingPongSummary {
    pub wait: WaitMode,
    pub ping_cpu: Option<usize>,
    pub pong_cpu: Option<usize>,
    pub payload_out_bytes: usize,
    pub payload_back_bytes: usize,
    pub rate_hz: f64,
    pub pings: u64,
    pub lost: u64,
    pub round_trip: Stats,
    pub ping_to_pong: Stats,
    pub pong_to_ping: Stats,
    /// The ping side's tick lateness and misses: the periodic floor with the transport running.
    pub ping_ticks: PeriodicSummary,
}

impl PingPongRecord {
    /// The report entry.
    pub fn summary(&self, cfg: &PingPongConfig) -> PingPongSummary {
        PingPongSummary {
            wait: cfg.wait,
            ping_cpu: cfg.ping_cpu,
            pong_cpu: cfg.pong_cpu,
            payload_out_bytes: size_of::<State>(),
            payload_back_bytes: size_of::<Command>(),
            rate_hz: cfg.rate_hz,
            pings: self.ping_ticks.ticks,
            lost: self.lost,
            round_trip: Stats::of(&self.round_trip),
            ping_to_pong: Stats::of(&self.ping_to_pong),
            pong_to_ping: Stats::of(&self.pong_to_ping),
            ping_ticks: self.ping_ticks.summary(
                SleepMethod::for_wait(cfg.wait),
                cfg.ping_cpu,
                cfg.warmup_ticks,
            ),
        }
    }
}

fn spawn_pong(scope: &Namespace, cfg: &PingPongConfig) -> anyhow::Result<Child> {
    let mut cmd = Process::new(crate::harness::binaries::running_exe()?);
    cmd.arg0("bench");
    cmd.arg("__pong")
        .args(scope.args())
        .arg("--wait")
        .arg(cfg.wait.as_str());
    if let Some(cpu) = cfg.pong_cpu {
        cmd.arg("--cpu").arg(cpu.to_string());
    }
    if let Some(p) = cfg.rt_priority {
        cmd.arg("--rt-priority").arg(p.to_string());
    }
    if cfg.mlock {
        cmd.arg("--mlock");
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    cmd.spawn().context("cannot spawn the pong process")
}

/// Runs the ping-pong floor: spawns the pong, pings from this thread, reaps the pong.
pub fn measure(cfg: &PingPongConfig) -> anyhow::Result<PingPongRecord> {
    let scope = Namespace::new("pp")?;
    let ping = PlantEndpoint::plant(&LoopName::new(FLOOR_LOOP)?, &scope.bus_args(), cfg.wait)?;
    let mut child = Reaped::new(spawn_pong(&scope, cfg)?, "pong");
    let started = Instant::now();
    while !ping.peer_present() {
        if let Some(status) = child.try_wait()? {
            bail!(
                "the pong process exited early ({status}): {}",
                child.stderr_text()
            );
        }
        if started.elapsed() > PEER_TIMEOUT {
            bail!("the pong process did not appear within {PEER_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(1));
    }

    let _pin = crate::environment::PinGuard::pin(cfg.ping_cpu)?;
    let period_ns = (1e9 / cfg.rate_hz).round() as u64;
    let mut round_trip = stats::histogram();
    let mut ping_to_pong = stats::histogram();
    let mut pong_to_ping = stats::histogram();
    let mut lost = 0u64;
    let mut error: Option<anyhow::Error> = None;
    let warmup = cfg.warmup_ticks;
    let method = SleepMethod::for_wait(cfg.wait);
    let mut clock = MonotonicClock(method);
    let ping_ticks =
        floor_periodic::run_periodic(&mut clock, period_ns, warmup, cfg.ticks, |k, deadline| {
            if error.is_some() {
                return;
            }
            let mut state = State::zeroed();
            state.seq = k;
            state.t_sampled_ns = monotonic_ns();
            state.t_published_ns = monotonic_ns();
            if let Err(e) = ping.send(state) {
                error = Some(e);
                return;
            }
            let next_deadline = deadline + period_ns;
            loop {
                match receive_until(&ping, next_deadline) {
                    Ok(Some(cmd)) if cmd.seq == k => {
                        let back = monotonic_ns();
                        if k >= warmup {
                            stats::record(&mut round_trip, back - state.t_published_ns);
                            stats::record(
                                &mut ping_to_pong,
                                cmd.t_state_received_ns.saturating_sub(state.t_published_ns),
                            );
                            stats::record(
                                &mut pong_to_ping,
                                back.saturating_sub(cmd.t_published_ns),
                            );
                        }
                        break;
                    }
                    Ok(Some(_stale)) => continue,
                    Ok(None) => {
                        if k >= warmup {
                            lost += 1;
                        }
                        break;
                    }
                    Err(e) => {
                        error = Some(e);
                        break;
                    }
                }
            }
        });
    drop(_pin);
    // Tell the pong to stop, then reap it.
    let mut end = State::zeroed();
    end.flags = StateFlags::END_OF_RUN;
    end.seq = u64::MAX;
    let _ = ping.send(end);
    let status = child.wait_timeout(Duration::from_secs(5))?;
    let pong_stderr = child.stderr_text();
    if let Some(e) = error {
        return Err(e.context("ping-pong floor failed"));
    }
    if !status.is_some_and(|s| s.success()) {
        bail!("the pong process failed ({status:?}): {pong_stderr}");
    }
    drop(ping);
    drop(scope);
    Ok(PingPongRecord {
        round_trip,
        ping_to_pong,
        pong_to_ping,
        lost,
        ping_ticks,
        pong_stderr,
    })
}

/// Arguments of the hidden `bench __pong` subcommand.
#[derive(Debug, clap::Args)]
pub struct PongArgs {
    #[arg(long)]
    pub iox_prefix: String,
    #[arg(long)]
    pub iox_root: PathBuf,
    #[arg(long, value_enum)]
    pub wait: WaitMode,
    #[arg(long)]
    pub cpu: Option<usize>,
    #[arg(long)]
    pub rt_priority: Option<i32>,
    #[arg(long)]
    pub mlock: bool,
}

/// The pong process: answer every State with a Command until END_OF_RUN (or until no ping
/// came for its peer timeout). Says on stderr what real-time settings it was granted.
pub fn pong_main(args: PongArgs) -> anyhow::Result<()> {
    if let Some(cpu) = args.cpu {
        crate::rt::pin_to_cpu(cpu)?;
    }
    let rt = args.rt_priority.map(crate::rt::try_rt_priority);
    let ml = args.mlock.then(crate::rt::try_mlock_all);
    eprintln!("pong: rt_priority_granted={rt:?} mlock_granted={ml:?}");
    let scope = Namespace::borrowed(args.iox_prefix, args.iox_root);
    let pong =
        ControllerEndpoint::controller(&LoopName::new(FLOOR_LOOP)?, &scope.bus_args(), args.wait)?;
    let mut last_ping = Instant::now();
    loop {
        let deadline = monotonic_ns() + 100_000_000;
        match receive_until(&pong, deadline)? {
            Some(state) => {
                let received = monotonic_ns();
                if state.flags & StateFlags::END_OF_RUN != 0 {
                    return Ok(());
                }
                pong.send(plant::runtime::bus::echo(&state, received))?;
                last_ping = Instant::now();
            }
            None => {
                if last_ping.elapsed() > PEER_TIMEOUT {
                    bail!("no ping for {PEER_TIMEOUT:?}; giving up");
                }
            }
        }
    }
}
