//! `plant run`: the plant process on the bus.
//!
//! Tick k: take the command answering state k, apply it (on a miss, hold the
//! freshest valid command received, late ones included; in the safe state, brake), integrate one
//! period, publish state k+1. The rules are the driver contract of `bus-types/README.md`. The clock is
//! either real time (absolute deadlines `t0 + k * period`) or lockstep (the plant waits for the
//! answer to state k before it steps). Plant time on the bus is exactly `k as f64 * dt`.
//!
//! [`PlantLoop`] is the loop with its state; one [`PlantLoop::tick`] is one period and can be
//! driven from a test. After [`PlantLoop::new`] the loop allocates nothing and takes no lock:
//! it touches only the bus, the clock, the backend, pre-allocated records and, with
//! `--out-dir`, the lock-free ring to the writer thread that streams its rows to disk
//! ([`crate::runtime::stream`]). What it keeps in memory does not grow with the run, unless a caller
//! asks for every record ([`PlantLoop::keep_records`], `plant replay`).
//!
//! Where it lives: this file holds the flags, the resolved configuration and the process entry
//! points; the loop's impl is split by job under `runner/` (`plant_loop` life and summary,
//! `tick` one period, `pacing` the waits, `intake` commands off the bus, `fault_paths` the
//! injector, `publishing` states onto the bus, `records` what is kept and streamed, `outputs`
//! the files). Its decisions are pure and clock-free, each in its own module with its own unit
//! tests: [`crate::watchdog`] (safe state, lockstep pacing without a controller),
//! [`crate::misses`] (the cause of a missed tick), [`crate::command_intake`] (how a command is
//! sorted).
//!
//! ```text
//! controller run --loop rig1 --wait spin  --cpu 1 --out-dir out &
//! plant run      --loop rig1 --wait event --cpu 0 --out-dir out --clock realtime --duration 20
//! plant run      --loop rig1 --wait spin  --clock lockstep ...   # deterministic, fast
//! ```
//! Either may start first (each waits `--peer-timeout` for the other). The plant ends the run:
//! its last state carries END_OF_RUN, the controller answers it and exits. SIGINT/SIGTERM end
//! either process cleanly (the plant still sends END_OF_RUN); both write what they recorded.
//! A plant killed outright leaves what it streamed: the CSV rows, a summary about a second
//! old with `"outcome": "running"`, and the histogram intervals up to about a second before.
//! Outputs and their layout: [`crate::runtime::timing`]. Exit codes: 0 completed or stopped by a signal,
//! 1 the run failed (lockstep timeout, bus error, an output lost; the other outputs still
//! written), 2 bad flags, an output path that cannot be written (refused before the run, see
//! [`PlantOutputs`]) or no peer.
//!
//! Faults (`--faults FILE` and the flags of [`FaultArgs`]) act at the bus boundary:
//! the sensor path on every state published (a withheld state is not sent; the controller sees
//! a seq gap and the plant counts the tick as a miss without waiting for an answer, also in
//! lockstep), the actuator path on the command applied every tick (a dropped answer is a miss;
//! a delayed command is applied N periods late), kicks through [`Backend::inject_impulse`]
//! before the state of their tick is read. The trajectory keeps the true state.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{anyhow, bail};
use bus_types::{CONTRACT_VERSION, Command, LoopName};

use crate::backend::{Backend, BackendKind, SimBackend};
use crate::fault_cli::FaultArgs;
use crate::faults::{FaultInjector, FaultSpec};
use crate::model::{Model, Params, StateVector};
use crate::rapier_plant::{self, DEFAULT_ENGINE_SUBSTEPS, RapierBackend, RapierPlant};
use crate::recording::Recording;
use crate::runtime::bus::LOCKSTEP_YIELD_AFTER_NS;
use crate::runtime::bus::{BusArgs, PlantEndpoint, WaitMode, shutdown};
use crate::runtime::flags::{RtArgs, within};
use crate::runtime::rt::setup_process;
use crate::runtime::stream::StreamTx;
use crate::runtime::stream::TickRecord;
use crate::runtime::timing::{
    Outcome, PlantCounters, PlantEvent, PlantSummary, Recorder, RtGrant, RunInfo,
};
use crate::simulator::{DEFAULT_SUBSTEPS, Limits, Simulator};
use crate::watchdog::Watchdog;

/// How plant time advances (defined with the run record, which names it).
pub use crate::runtime::clock::ClockMode;

/// Arguments of `plant run`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// The plant behind the loop: our RK4 simulator, or the rapier multibody.
    #[arg(long, value_enum, default_value_t = BackendKind::Sim)]
    pub backend: BackendKind,
    /// Loop name: picks the bus services (`dip/<loop>/...`).
    #[arg(long = "loop", default_value = "default")]
    pub loop_name: String,
    /// Real-time periodic ticks, or lockstep with the controller.
    #[arg(long, value_enum, default_value_t = ClockMode::Realtime)]
    pub clock: ClockMode,
    /// Control rate [1, 100000] Hz (the integration step is exactly 1/rate).
    #[arg(long, default_value_t = 1000.0, value_parser = within(1.0, 100_000.0))]
    pub rate: f64,
    /// Run length [0.001, 86400] s of plant time (rounded to whole periods).
    #[arg(long, default_value_t = 10.0, value_parser = within(0.001, 86_400.0))]
    pub duration: f64,
    /// Real time: each deadline falls this long after a whole period of the monotonic clock,
    /// below one period [0, 1000000] us. Default: a quarter period, off the grid of whole
    /// milliseconds on which the kernel's scheduler tick fires (at 250 Hz its interrupt would
    /// meet every 4th deadline of a 1 kHz loop, and delay it).
    #[arg(long, value_name = "US", value_parser = within(0.0, 1_000_000.0))]
    pub phase_us: Option<f64>,
    /// Initial state "x,x_dot,theta1,theta1_dot,theta2,theta2_dot" (`pi`, `-pi`, `pi/N` allowed;
    /// |x| <= 0.5 m (on the rail), |x_dot| <= 10 m/s, |theta| <= 1000 rad,
    /// |theta_dot| <= 100 rad/s).
    #[arg(long, default_value = "0,0,pi,0,pi,0", allow_hyphen_values = true)]
    pub init: String,
    /// Plant parameters (TOML, Table 1 when absent).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// RK4 sub-steps per period [1, 1000] (`--backend sim`).
    #[arg(long, default_value_t = DEFAULT_SUBSTEPS, value_parser = within(1u32, 1000))]
    pub substeps: u32,
    /// Engine steps per period [1, 1000] (`--backend rapier`).
    #[arg(long, default_value_t = DEFAULT_ENGINE_SUBSTEPS, value_parser = within(1u32, 1000))]
    pub engine_substeps: u32,
    /// Pin the process to this CPU [0, 1023].
    #[arg(long, value_parser = within(0usize, 1023))]
    pub cpu: Option<usize>,
    /// How to wait for commands: busy-poll, or block on the controller's event.
    #[arg(long, value_enum, default_value_t = WaitMode::Event)]
    pub wait: WaitMode,
    /// Consecutive missed periods before the safe state (brake the cart to rest) [1, 1000],
    /// and at most 0.25 s at the rate: a longer watchdog lets a cart without commands reach
    /// the rail before it brakes.
    #[arg(long, default_value_t = 20, value_parser = within(1u64, 1000))]
    pub watchdog_periods: u64,
    /// Count the answer to a state up to this many periods older than the newest one as the
    /// tick's answer [0, 1000], and below --watchdog-periods: for a link whose round trip is
    /// longer than the period (a bridge between hosts). 0: only the answer to the newest state.
    #[arg(long, default_value_t = 0, value_parser = within(0u64, 1000))]
    pub command_max_age: u64,
    /// Seconds to wait for the controller to appear, and (lockstep) for each command
    /// [0.001, 3600].
    #[arg(long, default_value_t = 5.0, value_parser = within(0.001, 3600.0))]
    pub peer_timeout: f64,
    /// Where to write the summary, histograms and trajectory.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    #[command(flatten)]
    pub rt: RtArgs,
    /// Record every state published and every command received to this file (`.diprec`,
    /// see `plant::recording`), for `plant replay`.
    #[arg(long)]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub bus: BusArgs,
    #[command(flatten)]
    pub faults: FaultArgs,
    /// Also measure the transport's floor inside the loop: a bare ping (a state flagged
    /// PROBE) in the middle of every period on the loop's own services, which the controller
    /// echoes at once; its round trip goes in `plant-ticks.csv` (`probe_round_trip_ns`) beside
    /// the loop's own. Needs `--clock realtime --wait spin`.
    #[arg(long)]
    pub probe_floor: bool,
}

/// The range of each `--init` entry: (name, largest magnitude, unit). The cart starts on the
/// rail; the other bounds are those of a believable state, so a start the controller would
/// refuse at once (or one the integrator cannot follow) is refused here instead.
pub const INIT_RANGES: [(&str, f64, &str); 6] = [
    ("x", 0.5, "m"),
    ("x_dot", 10.0, "m/s"),
    ("theta1", 1000.0, "rad"),
    ("theta1_dot", 100.0, "rad/s"),
    ("theta2", 1000.0, "rad"),
    ("theta2_dot", 100.0, "rad/s"),
];

/// Parses "x,x_dot,th1,th1_dot,th2,th2_dot"; each entry a number, `pi`, `-pi` or `[-]pi/N`,
/// within [`INIT_RANGES`].
pub fn parse_init(text: &str) -> anyhow::Result<[f64; 6]> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 6 {
        bail!(
            "--init {text:?}: expected 6 comma-separated values (x,x_dot,theta1,theta1_dot,theta2,theta2_dot), got {}",
            parts.len()
        );
    }
    let mut out = [0.0; 6];
    for (slot, part) in out.iter_mut().zip(&parts) {
        let (sign, body) = match part.strip_prefix('-') {
            Some(rest) => (-1.0, rest),
            None => (1.0, *part),
        };
        let value = if let Some(rest) = body.strip_prefix("pi") {
            if rest.is_empty() {
                std::f64::consts::PI
            } else if let Some(div) = rest.strip_prefix('/') {
                let d: f64 = div
                    .parse()
                    .map_err(|_| anyhow!("--init: cannot read {part:?}"))?;
                std::f64::consts::PI / d
            } else {
                bail!("--init: cannot read {part:?}");
            }
        } else {
            body.parse::<f64>()
                .map_err(|_| anyhow!("--init: cannot read {part:?} as a number"))?
        };
        let value = sign * value;
        if !value.is_finite() {
            bail!("--init: {part:?} is not finite");
        }
        *slot = value;
    }
    for ((value, part), (name, bound, unit)) in out.iter().zip(&parts).zip(INIT_RANGES) {
        if value.abs() > bound {
            bail!(
                "--init: {name} = {part} is out of range: it must be within [-{bound}, {bound}] {unit}"
            );
        }
    }
    Ok(out)
}

mod fault_paths;
mod intake;
mod outputs;
mod pacing;
mod plant_loop;
mod probe;
mod publishing;
mod records;
mod tick;

pub use outputs::{OutDirFiles, PlantOutputs};

/// The loop's settings, resolved from the flags.
#[derive(Debug, Clone)]
pub struct PlantConfig {
    pub loop_name: LoopName,
    pub clock: ClockMode,
    pub rate_hz: f64,
    /// Periods to run; the last state published has seq `ticks` and carries END_OF_RUN.
    pub ticks: u64,
    pub init: [f64; 6],
    pub params: Params,
    pub limits: Limits,
    pub substeps: u32,
    pub wait: WaitMode,
    pub watchdog_periods: u64,
    /// Periods an answer may be older than the newest state and still count.
    pub command_max_age: u64,
    pub peer_timeout: Duration,
    /// Real time: where the deadlines fall within the period ([`schedule_phase_ns`]), ns.
    pub phase_ns: u64,
}

/// The schedule's period at `rate_hz`, ns (rounded, at least 1).
pub fn period_ns_at(rate_hz: f64) -> u64 {
    (1.0e9 / rate_hz).round().max(1.0) as u64
}

/// The phase of the real-time schedule, ns: `--phase-us` (`phase_us`), refused unless below the
/// period, or by default a quarter period past each whole period of the monotonic clock. The
/// kernel's scheduler tick fires on whole milliseconds (every 1, 4 or 10
/// ms as it is built); its interrupt costs a guest tens of microseconds, so a deadline on that
/// grid starts late whenever the two meet. A quarter period keeps the deadline, the answer
/// after it and the in-loop floor at mid-period all clear of the grid at 1 kHz and at every
/// rate whose period divides a millisecond.
pub fn schedule_phase_ns(period_ns: u64, phase_us: Option<f64>) -> anyhow::Result<u64> {
    let Some(us) = phase_us else {
        return Ok(period_ns / 4);
    };
    let ns = (us * 1e3).round();
    if !(ns >= 0.0 && ns < period_ns as f64) {
        bail!(
            "--phase-us {us}: must be below the period, {} us",
            period_ns as f64 / 1e3
        );
    }
    Ok(ns as u64)
}

/// In lockstep, how long an answer may be overdue before the controller's liveness is checked
/// (and again every such interval), ns. Off the steady-state path: a live controller answers in
/// microseconds.
pub const LIVENESS_CHECK_NS: u64 = 20_000_000;

/// Room reserved for [`PlantSummary::events`]; more are counted as lost.
pub const MAX_EVENTS: usize = 256;

/// The longest the watchdog may wait for commands before the safe state, s: at the 2 m/s a
/// swing-up reaches, the cart coasts 0.5 m (the rail's half length) in this time.
pub const MAX_WATCHDOG_S: f64 = 0.25;

/// States whose publish time the loop keeps (by seq modulo this), for the round trip of late
/// commands: 65 s at 1 kHz, 512 KiB, however long the run.
pub const PUBLISHED_WINDOW: usize = 1 << 16;

/// More ticks than this are refused where every tick is kept: what `--record`, `plant replay`
/// and the bench's in-memory records hold per tick is pre-allocated and touched before the loop
/// starts.
pub const MAX_TICKS: u64 = 5_000_000;

/// The whole periods in `seconds` (flag `flag`) at `rate` Hz: 1 to [`MAX_TICKS`], or a
/// one-line error (what a run records per tick is allocated up front).
pub fn ticks_for(flag: &str, seconds: f64, rate: f64) -> anyhow::Result<u64> {
    ticks_within(flag, seconds, rate, MAX_TICKS, "")
}

/// The whole periods in `seconds` at `rate` Hz: 1 to `max`, or a one-line error naming `flag`
/// (and `why`, when there is a reason beyond the range).
fn ticks_within(flag: &str, seconds: f64, rate: f64, max: u64, why: &str) -> anyhow::Result<u64> {
    let ticks = (seconds * rate).round();
    if !(ticks >= 1.0 && ticks <= max as f64) {
        bail!("{flag} {seconds} at {rate} Hz is {ticks} periods; 1 to {max} allowed{why}");
    }
    Ok(ticks as u64)
}

impl PlantConfig {
    /// Resolves and validates the flags.
    pub fn from_args(args: &RunArgs) -> anyhow::Result<Self> {
        let loop_name = LoopName::new(&args.loop_name)
            .map_err(|e| anyhow!("--loop {:?}: {e}", args.loop_name))?;
        if !(args.rate.is_finite() && args.rate > 0.0 && args.rate <= 1.0e6) {
            bail!("--rate {}: must be in (0, 1e6] Hz", args.rate);
        }
        if !(args.duration.is_finite() && args.duration > 0.0) {
            bail!("--duration {}: must be positive", args.duration);
        }
        // A run that streams its records holds nothing per tick: only `--record` bounds it.
        let ticks = if args.record.is_some() {
            ticks_within(
                "--duration",
                args.duration,
                args.rate,
                MAX_TICKS,
                " with --record (it keeps every sample in memory)",
            )?
        } else {
            ticks_within("--duration", args.duration, args.rate, u64::MAX >> 11, "")?
        };
        if args.substeps == 0 {
            bail!("--substeps must be at least 1");
        }
        let watchdog_s = args.watchdog_periods as f64 / args.rate;
        if args.watchdog_periods == 0 || watchdog_s > MAX_WATCHDOG_S {
            bail!(
                "--watchdog-periods {} at --rate {} is {watchdog_s} s without commands before the safe state; 1 period to {MAX_WATCHDOG_S} s allowed",
                args.watchdog_periods,
                args.rate
            );
        }
        if args.command_max_age >= args.watchdog_periods {
            bail!(
                "--command-max-age {} must be below --watchdog-periods {}: answers that old could never keep the watchdog from braking",
                args.command_max_age,
                args.watchdog_periods
            );
        }
        let peer_timeout = Duration::try_from_secs_f64(args.peer_timeout)
            .ok()
            .filter(|d| !d.is_zero())
            .ok_or_else(|| anyhow!("--peer-timeout {}: must be positive", args.peer_timeout))?;
        let params = match &args.params {
            Some(path) => Params::from_file(path)?,
            None => Params::default(),
        };
        params.validate()?;
        let mut cfg = Self {
            loop_name,
            clock: args.clock,
            rate_hz: args.rate,
            ticks,
            init: parse_init(&args.init)?,
            params,
            limits: Limits::default(),
            substeps: args.substeps,
            wait: args.wait,
            watchdog_periods: args.watchdog_periods,
            command_max_age: args.command_max_age,
            peer_timeout,
            phase_ns: 0,
        };
        cfg.phase_ns = schedule_phase_ns(cfg.period_ns(), args.phase_us)?;
        Ok(cfg)
    }

    /// The integration step, s (exactly `1 / rate`).
    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The schedule's period, ns.
    pub fn period_ns(&self) -> u64 {
        period_ns_at(self.rate_hz)
    }

    /// The simulator backend this configuration describes.
    pub fn sim_backend(&self) -> SimBackend {
        SimBackend::new(Simulator::new(
            Model::new(self.params),
            self.limits,
            self.substeps,
            StateVector::from_row_slice(&self.init),
        ))
    }
}

/// The command the plant applies until a fresh one comes.
#[derive(Debug, Clone, Copy)]
struct Held {
    u: f64,
    stage: u32,
    seq: Option<u64>,
    received_ns: u64,
}

/// What one tick ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickStatus {
    /// More ticks to go.
    Running,
    /// The state just published carries END_OF_RUN.
    Ended,
}

/// Why a run stopped early.
#[derive(Debug)]
pub enum StopReason {
    Signal,
    Failed(anyhow::Error),
}

/// The plant loop: backend, bus, watchdog, records.
pub struct PlantLoop<B: Backend> {
    cfg: PlantConfig,
    backend: B,
    bus: PlantEndpoint,
    rec: Recorder,
    counters: PlantCounters,
    /// The record of the newest published state (seq k); the next tick completes it.
    cur: TickRecord,
    /// The command applied over the previous period (what state k reports as applied).
    prev_u: f64,
    /// Publish times of the newest states, at seq modulo the length (a power of two).
    published: Vec<u64>,
    /// Every record, only when a caller asked to read them back (capacity reserved up front).
    kept: Option<Vec<TickRecord>>,
    /// The ring to the writer thread, with `--out-dir`.
    stream: Option<StreamTx>,
    records_closed: bool,
    /// Every sample on the bus, when recording (capacity reserved up front).
    recording: Option<Recording>,
    dt: f64,
    period_ns: u64,
    /// Seq of the newest published state.
    k: u64,
    started: bool,
    ended: bool,
    t0_ns: u64,
    last_wake_ns: u64,
    held: Held,
    /// The valid answer to state k, once taken off the bus.
    answer: Option<Command>,
    /// A refused answer to state k (HOLD, non-finite u).
    rejected: bool,
    /// A command for an older state arrived in this tick's window.
    stale_seen: bool,
    last_command_seq: Option<u64>,
    /// Misses, the safe state and the pace while the controller is gone.
    watchdog: Watchdog,
    shutdown_asked: bool,
    stop: Option<StopReason>,
    ended_ns: u64,
    /// Fault injection on the sensor and actuator paths, when asked for.
    faults: Option<FaultInjector>,
    command_delay_periods: u64,
    /// The sensor path withheld state k: no answer is expected for it.
    state_withheld: bool,
    /// The held command as the tick began, restored when the actuator path drops the answer.
    held_at_tick_start: Held,
    last_applied_u: f64,
    events: Vec<PlantEvent>,
    /// The in-loop floor, with `--probe-floor`.
    probe: Option<probe::Probe>,
}

impl<B: Backend> std::fmt::Debug for PlantLoop<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlantLoop")
            .field("k", &self.k)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

/// Runs `plant run`.
pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let mut cfg = PlantConfig::from_args(&args)?;
    match args.backend {
        BackendKind::Sim => {
            let backend = cfg.sim_backend();
            run_with_backend(&args, cfg, backend)
        }
        BackendKind::Rapier => {
            rapier_plant::check_params(&cfg.params).map_err(anyhow::Error::msg)?;
            if args.engine_substeps == 0 {
                bail!("--engine-substeps must be at least 1");
            }
            // The summary's `substeps` then counts engine steps.
            cfg.substeps = args.engine_substeps;
            let backend = RapierBackend::new(RapierPlant::with_substeps(
                cfg.params,
                cfg.limits,
                cfg.substeps,
                StateVector::from_row_slice(&cfg.init),
            ));
            run_with_backend(&args, cfg, backend)
        }
    }
}

/// Runs the plant process around any [`Backend`] (the simulator, another engine, a driver):
/// the clock, bus, watchdog, safe state and records are the same for all.
pub fn run_with_backend<B: Backend>(
    args: &RunArgs,
    cfg: PlantConfig,
    backend: B,
) -> anyhow::Result<ExitCode> {
    let (_, summary) = execute(args, cfg, backend, false)?;
    match summary.run.outcome {
        Outcome::Completed | Outcome::Signal => Ok(ExitCode::SUCCESS),
        Outcome::Error | Outcome::Running => {
            eprintln!(
                "plant: error: {}",
                summary.run.error.as_deref().unwrap_or("unknown")
            );
            Ok(ExitCode::from(1))
        }
    }
}

/// Runs the loop to its end, writes every output the flags ask for, prints the one-line
/// report, and hands back the loop (for callers that inspect its records, like `plant replay`,
/// which asks for them with `keep_records`).
pub fn execute<B: Backend>(
    args: &RunArgs,
    cfg: PlantConfig,
    backend: B,
    keep_records: bool,
) -> anyhow::Result<(PlantLoop<B>, PlantSummary)> {
    if args.probe_floor {
        probe::check_settings(cfg.clock, cfg.wait)?;
    }
    let faults = args.faults.resolve_within(args.duration)?;
    // Before the bus and the peer: a path that cannot be written is refused now, not after
    // the run, when everything recorded would be lost.
    let mut outputs = PlantOutputs::open(args.out_dir.as_deref(), args.record.as_deref())?;
    shutdown::install();
    let (rt_granted, mlock_granted) = setup_process(args.cpu, args.rt.rt_priority, args.rt.mlock)?;
    let bus = PlantEndpoint::plant(&cfg.loop_name, &args.bus, cfg.wait)?;
    let mut plant = PlantLoop::new(cfg.clone(), backend, bus)?;
    if args.probe_floor {
        plant.attach_probe()?;
    }
    if keep_records {
        plant.keep_records();
    }
    if let Some(spec) = &faults {
        plant.set_faults(spec)?;
    }
    if args.record.is_some() {
        let source = format!(
            "plant run, {} backend, {} clock",
            plant.backend().info().name,
            cfg.clock.as_str()
        );
        plant.enable_recording(&source);
    }
    plant.wait_for_peer()?;
    let info = RunInfo::running(
        cfg.loop_name.as_str(),
        cfg.wait,
        args.cpu,
        RtGrant {
            rt_priority: args.rt.rt_priority,
            rt_priority_granted: rt_granted,
            mlock: args.rt.mlock,
            mlock_granted,
        },
    );
    let template = plant.summary(Outcome::Running, info.clone());
    outputs.start_stream(&mut plant, template)?;
    // One line when the loop starts, so a harness knows the peer was found.
    eprintln!(
        "plant: loop {} running ({}, {} Hz, {} ticks)",
        cfg.loop_name,
        cfg.clock.as_str(),
        cfg.rate_hz,
        cfg.ticks
    );
    let outcome = plant.run();
    let mut summary = plant.summary(outcome, info);
    // The failures are in the summary (and so in the exit code); the records still go out.
    plant.write_outputs(outputs, &mut summary);
    print_report(&summary, faults.as_ref());
    Ok((plant, summary))
}

/// The run's report on stderr: the counters in one line, the events, the faults.
fn print_report(summary: &PlantSummary, faults: Option<&FaultSpec>) {
    let c = &summary.counters;
    eprintln!(
        "plant: {} ({}), loop {}: {} ticks, answered {}, missed {} (none {}, stale {}, refused {}, plant late {}, controller gone {}), late commands {}, aged answers {}, gaps {}, safe-state entries {}, {:.0} steps/s",
        match summary.run.outcome {
            Outcome::Completed => "completed",
            Outcome::Signal => "stopped by signal",
            Outcome::Error => "failed",
            Outcome::Running => "running",
        },
        summary.clock.as_str(),
        summary.run.loop_name,
        c.ticks,
        c.answered,
        c.missed,
        c.missed_no_command,
        c.missed_stale_command,
        c.missed_rejected,
        c.missed_tick_late,
        c.missed_peer_absent,
        c.late_commands,
        c.aged_answers,
        c.command_seq_gaps,
        c.safe_state_entries,
        summary.steps_per_s
    );
    if c.bad_version_commands > 0 {
        eprintln!(
            "plant: warning: {} commands carried another contract version (this plant speaks {CONTRACT_VERSION}) and were not applied: build the controller against the same bus-types",
            c.bad_version_commands
        );
    }
    for e in &summary.events {
        eprintln!(
            "plant: event at seq {} ({:.3} s): {:?}",
            e.seq, e.t_s, e.kind
        );
    }
    if let Some(spec) = faults {
        let e = &spec.encoders;
        let encoders = if e.is_ideal() {
            String::new()
        } else {
            format!(
                ", encoders {} rad and {} m per count{}",
                e.angle_step_rad,
                e.cart_step_m,
                if e.positions_only {
                    ", positions only (VELOCITIES_VALID off)"
                } else {
                    ""
                }
            )
        };
        eprintln!(
            "plant: faults: states withheld {} (misses {}), states altered {}, commands dropped {}, ticks on a delayed command {}, kicks {}{encoders}",
            c.fault_states_dropped,
            c.missed_state_dropped,
            c.fault_states_altered,
            c.fault_commands_dropped,
            c.fault_commands_delayed,
            c.fault_kicks
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn init_accepts_numbers_and_pi() {
        let v = parse_init("0.1, -0.2, pi, 0, -pi/2, 1e-3").unwrap();
        assert_eq!(
            v,
            [
                0.1,
                -0.2,
                std::f64::consts::PI,
                0.0,
                -std::f64::consts::FRAC_PI_2,
                1e-3
            ]
        );
        assert!(parse_init("1,2,3").is_err());
        assert!(parse_init("0,0,pie,0,0,0").is_err());
        assert!(parse_init("0,0,inf,0,0,0").is_err());
        // Each entry has a range: the cart on the rail, the rest believable.
        assert!(parse_init("0.5,-10,1000,-100,-1000,100").is_ok());
        for bad in [
            "-0.51,0,pi,0,pi,0",
            "0,10.5,pi,0,pi,0",
            "0,0,1e300,0,pi,0",
            "0,0,pi,-101,pi,0",
            "0,0,pi,0,-1001,0",
            "0,0,pi,0,pi,1e200",
        ] {
            let e = parse_init(bad).unwrap_err().to_string();
            assert!(
                e.starts_with("--init: ") && e.contains("out of range"),
                "{e}"
            );
        }
    }

    /// `plant run`'s flags parsed as the command line gives them.
    fn run_args(words: &[&str]) -> RunArgs {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            run: RunArgs,
        }
        let argv = ["plant", "--loop", "a"].iter().chain(words);
        <Cli as clap::Parser>::try_parse_from(argv).unwrap().run
    }

    #[test]
    fn the_schedule_keeps_a_quarter_period_off_the_whole_periods_unless_told() {
        let at = |words: &[&str]| PlantConfig::from_args(&run_args(words)).map(|c| c.phase_ns);
        assert_eq!(at(&[]).unwrap(), 250_000);
        assert_eq!(at(&["--rate", "4000"]).unwrap(), 62_500);
        assert_eq!(at(&["--phase-us", "0"]).unwrap(), 0);
        assert_eq!(at(&["--phase-us", "999.5"]).unwrap(), 999_500);
        let e = at(&["--phase-us", "1000"]).unwrap_err().to_string();
        assert_eq!(e, "--phase-us 1000: must be below the period, 1000 us");
        let e = at(&["--rate", "2000", "--phase-us", "600"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("must be below the period, 500 us"), "{e}");
    }

    #[test]
    fn only_a_recorded_run_is_bounded_by_what_it_keeps_in_memory() {
        // A day at 1 kHz: 86.4 million periods, streamed.
        let day = run_args(&["--duration", "86400"]);
        assert_eq!(PlantConfig::from_args(&day).unwrap().ticks, 86_400_000);
        let recorded = run_args(&["--duration", "86400", "--record", "/nonexistent/r.diprec"]);
        let e = PlantConfig::from_args(&recorded).unwrap_err().to_string();
        assert!(
            e.contains("--duration 86400") && e.contains("--record"),
            "{e}"
        );
        let short = run_args(&["--duration", "10", "--record", "/nonexistent/r.diprec"]);
        assert_eq!(PlantConfig::from_args(&short).unwrap().ticks, 10_000);
    }
}
