//! `plant run`: the plant process on the bus.
//!
//! Tick k (DESIGN.md's loop): take the command answering state k, apply it (on a miss, hold the
//! freshest valid command received, late ones included; in the safe state, brake), integrate one
//! period, publish state k+1. The rules are the driver contract of `bus-types/README.md`. The clock is
//! either real time (absolute deadlines `t0 + k * period`) or lockstep (the plant waits for the
//! answer to state k before it steps). Plant time on the bus is exactly `k as f64 * dt`.
//!
//! [`PlantLoop`] is the loop with its state; one [`PlantLoop::tick`] is one period and can be
//! driven from a test. After [`PlantLoop::new`] the loop allocates nothing and takes no lock:
//! it touches only the bus, the clock, the backend, pre-allocated records and, with
//! `--out-dir`, the lock-free ring to the writer thread that streams its rows to disk
//! ([`crate::runtime::stream`]). What it keeps in memory does not grow with the run, unless a
//! caller asks for every record ([`PlantLoop::keep_records`], `plant replay`).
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
//! Outputs and their layout: [`crate::runtime::timing`]. Exit codes: 0 completed or stopped by a
//! signal, 1 the run failed (lockstep timeout, bus error, an output lost; the other outputs still
//! written), 2 bad flags, an output path that cannot be written (refused before the run, see
//! [`PlantOutputs`]) or no peer.
//!
//! Faults (issue 6, `--faults FILE` and the flags of [`FaultArgs`]) act at the bus boundary:
//! the sensor path on every state published (a withheld state is not sent; the controller sees
//! a seq gap and the plant counts the tick as a miss without waiting for an answer, also in
//! lockstep), the actuator path on the command applied every tick (a dropped answer is a miss;
//! a delayed command is applied N periods late), kicks through [`Backend::inject_impulse`]
//! before the state of their tick is read. The trajectory keeps the true state.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, anyhow, bail};
use bus_types::{CONTRACT_VERSION, Command, CommandFlags, LoopName, Stage, State, StateFlags};

use crate::backend::{Backend, BackendKind, Reading, SimBackend};
use crate::fault_cli::FaultArgs;
use crate::faults::{FaultInjector, FaultSpec, Sensed};
use crate::model::{Model, Params, StateVector};
use crate::rapier_plant::{self, DEFAULT_ENGINE_SUBSTEPS, RapierBackend, RapierPlant};
use crate::recording::{Entry, Recording, RecordingHeader};
use crate::runtime::bus::{BusArgs, LOCKSTEP_YIELD_AFTER_NS, PlantEndpoint, WaitMode, shutdown};
use crate::runtime::flags::within;
use crate::runtime::output::{self, OutputError, OutputFile, StreamFile};
use crate::runtime::rt::{self, setup_process};
use crate::runtime::stream::{self, Progress, Row, StreamFiles, StreamTx, TickRecord, Writer};
use crate::runtime::timing::{
    self, Metric, Outcome, PlantCounters, PlantEvent, PlantEventKind, PlantSummary, Recorder, Role,
    RunInfo, monotonic_ns,
};
use crate::simulator::{DEFAULT_SUBSTEPS, Limits, Simulator};

/// How plant time advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockMode {
    /// Absolute-deadline periodic ticks at `--rate`.
    Realtime,
    /// Step only once the command answering the current state has arrived.
    Lockstep,
}

impl ClockMode {
    /// The flag value.
    pub const fn as_str(self) -> &'static str {
        match self {
            ClockMode::Realtime => "realtime",
            ClockMode::Lockstep => "lockstep",
        }
    }
}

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
    /// Initial state "x,x_dot,theta1,theta1_dot,theta2,theta2_dot" (`pi`, `-pi`, `pi/N` allowed).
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
    /// Seconds to wait for the controller to appear, and (lockstep) for each command
    /// [0.001, 3600].
    #[arg(long, default_value_t = 5.0, value_parser = within(0.001, 3600.0))]
    pub peer_timeout: f64,
    /// Where to write the summary, histograms and trajectory.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Ask for SCHED_FIFO at this priority [1, 99] (carries on when not granted).
    #[arg(long, value_parser = within(1, 99))]
    pub rt_priority: Option<i32>,
    /// Lock memory with mlockall (carries on when not granted).
    #[arg(long)]
    pub mlock: bool,
    /// Record every state published and every command received to this file (`.diprec`,
    /// see `plant::recording`), for `plant replay`.
    #[arg(long)]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub bus: BusArgs,
    #[command(flatten)]
    pub faults: FaultArgs,
}

/// Parses "x,x_dot,th1,th1_dot,th2,th2_dot"; each entry a number, `pi`, `-pi` or `[-]pi/N`.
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
    Ok(out)
}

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
    pub peer_timeout: Duration,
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

/// More ticks than this are refused: what `--record` and `plant replay` keep per tick is
/// pre-allocated and touched before the loop starts.
pub const MAX_TICKS: u64 = 5_000_000;

/// The whole periods in `seconds` (flag `flag`) at `rate` Hz: 1 to [`MAX_TICKS`], or a
/// one-line error (what a run records per tick is allocated up front).
pub fn ticks_for(flag: &str, seconds: f64, rate: f64) -> anyhow::Result<u64> {
    let ticks = (seconds * rate).round();
    if !(ticks >= 1.0 && ticks <= MAX_TICKS as f64) {
        bail!("{flag} {seconds} at {rate} Hz is {ticks} periods; 1 to {MAX_TICKS} allowed");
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
        let ticks = ticks_for("--duration", args.duration, args.rate)?;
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
        let peer_timeout = Duration::try_from_secs_f64(args.peer_timeout)
            .ok()
            .filter(|d| !d.is_zero())
            .ok_or_else(|| anyhow!("--peer-timeout {}: must be positive", args.peer_timeout))?;
        let params = match &args.params {
            Some(path) => Params::from_file(path)?,
            None => Params::default(),
        };
        params.validate()?;
        Ok(Self {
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
            peer_timeout,
        })
    }

    /// The integration step, s (exactly `1 / rate`).
    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The schedule's period, ns.
    pub fn period_ns(&self) -> u64 {
        (1.0e9 / self.rate_hz).round().max(1.0) as u64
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
    consecutive_misses: u64,
    safe: bool,
    fresh_in_safe: u64,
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
    /// The controller is gone (found by iceoryx2 liveness); in lockstep the plant then ticks at
    /// its period's pace until a command answers again.
    controller_lost: bool,
    lost_since_ns: u64,
    /// The next paced deadline while the controller is gone (lockstep).
    paced_next_ns: u64,
    events: Vec<PlantEvent>,
}

impl<B: Backend> std::fmt::Debug for PlantLoop<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlantLoop")
            .field("k", &self.k)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl<B: Backend> PlantLoop<B> {
    /// Builds the loop and allocates every record it will write.
    pub fn new(cfg: PlantConfig, backend: B, bus: PlantEndpoint) -> anyhow::Result<Self> {
        if cfg.clock == ClockMode::Lockstep && !backend.info().simulated {
            bail!(
                "--clock lockstep needs a simulated backend; {} runs in real time",
                backend.info().name
            );
        }
        // Filled, not just reserved: the pages are touched here, not in the loop.
        let window = (cfg.ticks as usize + 1)
            .next_power_of_two()
            .min(PUBLISHED_WINDOW);
        let published = vec![0; window];
        Ok(Self {
            dt: cfg.dt(),
            period_ns: cfg.period_ns(),
            cfg,
            backend,
            bus,
            rec: Recorder::new(),
            counters: PlantCounters::default(),
            cur: TickRecord::default(),
            prev_u: f64::NAN,
            published,
            kept: None,
            stream: None,
            records_closed: false,
            recording: None,
            k: 0,
            started: false,
            ended: false,
            t0_ns: 0,
            last_wake_ns: 0,
            held: Held {
                u: 0.0,
                stage: Stage::Idle as u32,
                seq: None,
                received_ns: 0,
            },
            answer: None,
            rejected: false,
            stale_seen: false,
            last_command_seq: None,
            consecutive_misses: 0,
            safe: false,
            fresh_in_safe: 0,
            shutdown_asked: false,
            stop: None,
            ended_ns: 0,
            faults: None,
            command_delay_periods: 0,
            state_withheld: false,
            held_at_tick_start: Held {
                u: 0.0,
                stage: Stage::Idle as u32,
                seq: None,
                received_ns: 0,
            },
            last_applied_u: 0.0,
            controller_lost: false,
            lost_since_ns: 0,
            paced_next_ns: 0,
            events: Vec::with_capacity(MAX_EVENTS),
        })
    }

    /// Logs `kind` at the current tick (into room reserved up front: no allocation).
    fn event(&mut self, kind: PlantEventKind) {
        if self.events.len() < self.events.capacity() {
            let event = PlantEvent {
                seq: self.k,
                t_s: self.k as f64 * self.dt,
                kind,
            };
            self.events.push(event);
            if let Some(s) = &mut self.stream {
                s.push_event(event);
            }
        } else {
            self.counters.events_lost += 1;
        }
    }

    /// The events so far.
    pub fn events(&self) -> &[PlantEvent] {
        &self.events
    }

    /// No answer, and iceoryx2 says the controller is gone.
    fn lose_controller(&mut self, now: u64) {
        self.controller_lost = true;
        self.lost_since_ns = now;
        self.paced_next_ns = now + self.period_ns;
        self.counters.controller_losses += 1;
        self.event(PlantEventKind::ControllerLost);
    }

    /// Injects the faults of `spec` from the start (allocates the injector here, not in the
    /// loop). Kill faults are the spawning harness's job and are refused here.
    pub fn set_faults(&mut self, spec: &FaultSpec) -> anyhow::Result<()> {
        if self.started {
            bail!("faults must be set before the loop starts");
        }
        if spec.kill.is_some() {
            bail!("fault kill: carried out by the harness that spawns the processes");
        }
        if !spec.kicks.is_empty() && !self.backend.info().simulated {
            bail!(
                "fault kicks need a backend that can inject impulses; {} cannot",
                self.backend.info().name
            );
        }
        self.faults = Some(FaultInjector::new(spec, self.dt)?);
        self.command_delay_periods = u64::from(spec.command_delay_periods);
        Ok(())
    }

    /// Ends the run before the state of seq `k` is published when the backend is not healthy
    /// (a simulated state that is not finite): the controller never sees it, and the records
    /// before it are kept.
    fn check_health(&self, k: u64) -> Result<(), StopReason> {
        let health = self.backend.health();
        if health.ok {
            return Ok(());
        }
        Err(StopReason::Failed(anyhow!(
            "state {k} (t = {} s): {}",
            k as f64 * self.dt,
            health.fault.unwrap_or("the plant reports a fault")
        )))
    }

    /// Kicks due at the state of seq `k`, applied to the backend before it is read.
    fn apply_due_kicks(&mut self, k: u64) {
        let Some(f) = self.faults.as_mut() else {
            return;
        };
        while let Some((rod, rate)) = f.due_kick(k) {
            if self.backend.inject_impulse(usize::from(rod), rate) {
                self.counters.fault_kicks += 1;
            }
        }
    }

    /// Records every published state and received command from now on. Room for two commands
    /// per tick is reserved here, so recording never allocates in the loop; beyond that,
    /// entries are counted as lost rather than stored.
    pub fn enable_recording(&mut self, source: &str) {
        let header = RecordingHeader::new(self.cfg.loop_name.as_str(), self.dt, source);
        let capacity = 3 * (self.cfg.ticks as usize + 1);
        self.recording = Some(Recording::with_capacity(header, capacity));
    }

    /// The recording, if enabled.
    pub fn recording(&self) -> Option<&Recording> {
        self.recording.as_ref()
    }

    fn record(&mut self, entry: Entry) {
        if let Some(rec) = &mut self.recording {
            if rec.entries.len() < rec.entries.capacity() {
                rec.entries.push(entry);
            } else {
                self.counters.recording_lost += 1;
            }
        }
    }

    /// Keeps every per-tick record in memory for [`PlantLoop::records`] (room for the whole
    /// run is allocated and touched here). Only for callers that compare the records after the
    /// run; the files get them streamed either way.
    pub fn keep_records(&mut self) {
        let mut kept = vec![TickRecord::default(); self.cfg.ticks as usize + 1];
        kept.clear();
        self.kept = Some(kept);
    }

    /// Streams every finished record from now on to the writer behind `tx`.
    pub fn attach_stream(&mut self, mut tx: StreamTx) {
        if let Some(intervals) = tx.take_intervals() {
            self.rec.attach_intervals(intervals);
        }
        self.stream = Some(tx);
    }

    /// The per-tick records finished so far (all of them once the run is over), when
    /// [`PlantLoop::keep_records`] was asked for; empty otherwise.
    pub fn records(&self) -> &[TickRecord] {
        self.kept.as_deref().unwrap_or(&[])
    }

    /// The record of state `seq` is final: hands it to the writer and the kept records, and
    /// starts the next one. A full ring loses the row in real time (the loop never waits for
    /// the disk); lockstep has no deadline and waits for room, so its files are complete.
    fn finish_record(&mut self, seq: u64) {
        let record = self.cur;
        if let Some(kept) = &mut self.kept
            && kept.len() < kept.capacity()
        {
            kept.push(record);
        }
        if let Some(s) = &mut self.stream {
            let row = Row { seq, record };
            while !s.push_row(row) {
                if self.cfg.clock == ClockMode::Realtime || s.writer_gone() {
                    self.counters.records_lost += 1;
                    break;
                }
                std::thread::yield_now();
            }
        }
        self.prev_u = record.u;
        self.cur = TickRecord::default();
    }

    /// After the loop: hands over the newest record (waiting a little for room, the loop is
    /// over) and the last histogram interval, and closes the rings, so the writer drains them
    /// and ends.
    fn close_records(&mut self) {
        if std::mem::replace(&mut self.records_closed, true) {
            return;
        }
        let end_ns = if self.ended_ns > 0 {
            self.ended_ns
        } else {
            monotonic_ns()
        };
        self.rec.finish_intervals(end_ns);
        let record = self.cur;
        if let Some(kept) = &mut self.kept
            && kept.len() < kept.capacity()
        {
            kept.push(record);
        }
        if let Some(mut s) = self.stream.take() {
            let row = Row {
                seq: self.k,
                record,
            };
            let until = monotonic_ns() + 1_000_000_000;
            while !s.push_row(row) {
                if s.writer_gone() || monotonic_ns() >= until {
                    self.counters.records_lost += 1;
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }

    /// Sends the counters so far to the writer's periodic summary, once per interval.
    fn send_progress(&mut self, now_ns: u64) {
        if !self.stream.as_ref().is_some_and(|s| s.progress_due(now_ns)) {
            return;
        }
        let mut counters = self.counters;
        counters.end_stop_hits = self.backend.health().end_stop_hits;
        let progress = Progress {
            counters,
            seq: self.k,
            x: self.cur.x,
            started_ns: self.t0_ns,
            now_ns,
        };
        if let Some(s) = &mut self.stream {
            s.push_progress(progress);
        }
    }

    /// The configuration.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// The counters so far.
    pub fn counters(&self) -> &PlantCounters {
        &self.counters
    }

    /// The timing records so far.
    pub fn recorder(&self) -> &Recorder {
        &self.rec
    }

    /// Seq of the newest published state.
    pub fn seq(&self) -> u64 {
        self.k
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The plant is in its safe state.
    pub fn in_safe_state(&self) -> bool {
        self.safe
    }

    /// Waits for the controller (`--peer-timeout`).
    pub fn wait_for_peer(&self) -> anyhow::Result<()> {
        self.bus
            .wait_for_peer(self.cfg.peer_timeout, shutdown::flag())
    }

    fn deadline(&self, k: u64) -> u64 {
        self.t0_ns + k * self.period_ns
    }

    /// The flags of a published state: the backend's, then the loop's. Every state goes out
    /// through here, so this is the one place the sensor path's encoders clear
    /// VELOCITIES_VALID when they measure positions only.
    fn state_flags(&self, reading: &Reading, missed: bool) -> u32 {
        let mut flags = reading.flags;
        if self
            .faults
            .as_ref()
            .is_some_and(|f| f.encoders().positions_only)
        {
            flags &= !StateFlags::VELOCITIES_VALID;
        }
        if self.cfg.clock == ClockMode::Lockstep {
            flags |= StateFlags::LOCKSTEP;
        }
        if missed {
            flags |= StateFlags::COMMAND_MISSED;
        }
        if self.safe {
            flags |= StateFlags::SAFE_STATE;
        }
        flags
    }

    fn publish(&mut self, reading: &Reading, flags: u32, wake_ns: u64) -> anyhow::Result<()> {
        let k = self.k;
        let t_sampled = monotonic_ns();
        let mut state = State::zeroed();
        state.contract_version = CONTRACT_VERSION;
        state.flags = flags;
        state.seq = k;
        state.plant_time_s = k as f64 * self.dt;
        state.t_sampled_ns = t_sampled;
        state.x = reading.x;
        // The sensor path: the bus sees the faulted sample (the log keeps the truth).
        let mut withheld = false;
        if let Some(f) = self.faults.as_mut() {
            match f.sense(k, &StateVector::from_column_slice(&reading.x)) {
                Sensed::Publish { tick, x } => {
                    let mut sensed = [0.0; 6];
                    sensed.copy_from_slice(x.as_slice());
                    if sensed != reading.x {
                        self.counters.fault_states_altered += 1;
                    }
                    state.x = sensed;
                    // The time the sample was taken: older than seq's time when delayed.
                    state.plant_time_s = tick as f64 * self.dt;
                }
                // The last state always goes out: it ends the controller's run.
                Sensed::Drop => withheld = flags & StateFlags::END_OF_RUN == 0,
            }
        }
        self.state_withheld = withheld;
        if k > 0 {
            // What the drive was given: the command within the actuator's limit.
            let u_max = self.cfg.limits.u_max;
            state.u_applied = self.prev_u.clamp(-u_max, u_max);
            state.command_seq_applied = if self.safe {
                u64::MAX
            } else {
                self.held.seq.unwrap_or(u64::MAX)
            };
            state.t_command_received_ns = self.held.received_ns;
        }
        state.t_published_ns = monotonic_ns();
        if withheld {
            self.counters.fault_states_dropped += 1;
        } else {
            self.bus.send(state)?;
            self.record(Entry::State(state));
            self.counters.states_published += 1;
        }
        let deadline_ns = if self.cfg.clock == ClockMode::Realtime {
            self.deadline(k)
        } else {
            0
        };
        let mask = self.published.len() - 1;
        self.published[k as usize & mask] = state.t_published_ns;
        let record = &mut self.cur;
        record.x = reading.x;
        record.flags = flags;
        record.wake_ns = wake_ns;
        record.published_ns = state.t_published_ns;
        record.deadline_ns = deadline_ns;
        Ok(())
    }

    /// Publishes state 0 (at `t0`, the first deadline, in real time).
    pub fn start(&mut self) -> anyhow::Result<()> {
        if self.started {
            bail!("the plant loop was already started");
        }
        self.started = true;
        let now = monotonic_ns();
        // Real time starts on a whole period a little ahead, so state 0 is on the schedule too;
        // lockstep has no schedule and starts now (its steps per second count from here).
        self.t0_ns = match self.cfg.clock {
            ClockMode::Realtime => (now / self.period_ns + 2) * self.period_ns,
            ClockMode::Lockstep => now,
        };
        self.rec.begin_intervals(self.t0_ns);
        // No commands are taken before state 0 exists: any waiting now would be stale.
        let wake = if self.cfg.clock == ClockMode::Realtime {
            match self.cfg.wait {
                WaitMode::Spin => {
                    while monotonic_ns() < self.t0_ns && !shutdown::requested() {
                        core::hint::spin_loop();
                    }
                }
                WaitMode::Event => {
                    rt::sleep_until(self.t0_ns);
                }
            }
            monotonic_ns()
        } else {
            now
        };
        self.last_wake_ns = wake;
        self.apply_due_kicks(0);
        let reading = self.backend.read();
        let flags = self.state_flags(&reading, false)
            | if self.cfg.ticks == 0 {
                StateFlags::END_OF_RUN
            } else {
                0
            };
        self.publish(&reading, flags, wake)?;
        if self.cfg.clock == ClockMode::Realtime && self.cfg.ticks > 0 {
            self.await_first_answer();
        }
        Ok(())
    }

    /// Real time: the schedule starts once the controller has answered state 0 (at most
    /// `--peer-timeout`), so a controller still connecting to the plant's ports does not cost
    /// the first ticks and a trip into the safe state; the rig sits at rest meanwhile, as it
    /// would with no controller at all.
    fn await_first_answer(&mut self) {
        let until = monotonic_ns() + self.cfg.peer_timeout.as_nanos() as u64;
        loop {
            self.collect();
            let now = monotonic_ns();
            if self.answer.is_some()
                || self.rejected
                || self.state_withheld
                || shutdown::requested()
                || now >= until
            {
                break;
            }
            match self.cfg.wait {
                WaitMode::Spin => core::hint::spin_loop(),
                WaitMode::Event => {
                    let slice = Duration::from_nanos((until - now).min(50_000_000));
                    if self.bus.wait_event(slice).is_err() {
                        break;
                    }
                }
            }
        }
        // The schedule from here on: state 0 stands at the start of the current period.
        let now = monotonic_ns();
        self.t0_ns = now / self.period_ns * self.period_ns;
        self.last_wake_ns = now;
        self.cur.deadline_ns = self.t0_ns;
    }

    /// Sleeps (or spins) until `deadline_ns`, taking commands off the bus meanwhile in spin
    /// mode; in event mode it waits for the controller's event first, then sleeps.
    fn wait_until(&mut self, deadline_ns: u64) {
        match self.cfg.wait {
            WaitMode::Spin => loop {
                self.collect();
                if monotonic_ns() >= deadline_ns || shutdown::requested() {
                    return;
                }
                core::hint::spin_loop();
            },
            WaitMode::Event => {
                loop {
                    self.collect();
                    if self.answer.is_some() || shutdown::requested() {
                        break;
                    }
                    let now = monotonic_ns();
                    if now >= deadline_ns {
                        return;
                    }
                    if let Err(e) = self.bus.wait_event(Duration::from_nanos(deadline_ns - now)) {
                        self.fail(e);
                        return;
                    }
                }
                if !shutdown::requested() {
                    rt::sleep_until(deadline_ns);
                }
            }
        }
    }

    fn fail(&mut self, e: anyhow::Error) {
        if self.stop.is_none() {
            self.stop = Some(StopReason::Failed(e));
        }
    }

    /// Takes every command off the bus (latest value: at most one is waiting) and sorts it:
    /// the answer to state k, a late one, or one that is refused.
    #[inline]
    fn collect(&mut self) {
        loop {
            let command = match self.bus.try_receive() {
                Ok(Some(c)) => c,
                Ok(None) => return,
                Err(e) => {
                    self.fail(e);
                    return;
                }
            };
            let received_ns = monotonic_ns();
            self.counters.commands_received += 1;
            self.take_command(command, received_ns);
        }
    }

    fn take_command(&mut self, c: Command, received_ns: u64) {
        self.record(Entry::Command(c));
        if c.contract_version != CONTRACT_VERSION {
            self.counters.bad_version_commands += 1;
            return;
        }
        if c.seq > self.k {
            self.counters.unexpected_commands += 1;
            return;
        }
        if let Some(last) = self.last_command_seq
            && c.seq > last + 1
        {
            self.counters.command_seq_gaps += c.seq - last - 1;
        }
        self.last_command_seq = Some(self.last_command_seq.map_or(c.seq, |l| l.max(c.seq)));
        // Timing of every command answering a state we published, late ones included, so the
        // late tail is in the histograms (no coordinated omission).
        self.rec
            .record_span(Metric::CommandToPlant, c.t_published_ns, received_ns);
        if self.k - c.seq < self.published.len() as u64 {
            let mask = self.published.len() - 1;
            let state_published = self.published[c.seq as usize & mask];
            self.rec
                .record_span(Metric::RoundTrip, state_published, received_ns);
        } else {
            self.counters.round_trips_unmeasured += 1;
        }
        self.rec.record_span(
            Metric::StateToController,
            c.t_state_published_ns,
            c.t_state_received_ns,
        );
        self.rec
            .record_span(Metric::ControlLaw, c.t_state_received_ns, c.t_computed_ns);
        if c.seq < self.k {
            // Late: the tick stays a miss, but (per the driver contract) a late command newer
            // than the held one replaces it, since it is the freshest the plant has.
            self.counters.late_commands += 1;
            self.stale_seen = true;
            let newer = self.held.seq.is_none_or(|held| c.seq > held);
            if newer && c.flags & CommandFlags::HOLD == 0 && c.u.is_finite() {
                self.held = Held {
                    u: c.u,
                    stage: c.stage,
                    seq: Some(c.seq),
                    received_ns,
                };
            }
            return;
        }
        // c.seq == k: the answer.
        let record = &mut self.cur;
        record.command_received_ns = received_ns;
        record.command_seq = Some(c.seq);
        if c.flags & CommandFlags::HOLD != 0 {
            self.counters.hold_commands += 1;
            self.rejected = true;
            return;
        }
        if !c.u.is_finite() {
            self.counters.non_finite_commands += 1;
            self.rejected = true;
            return;
        }
        if c.flags & CommandFlags::SHUTDOWN != 0 {
            self.shutdown_asked = true;
        }
        self.held = Held {
            u: c.u,
            stage: c.stage,
            seq: Some(c.seq),
            received_ns,
        };
        self.answer = Some(c);
    }

    /// Waits for the answer to state k (lockstep), at most `--peer-timeout`.
    fn wait_for_answer(&mut self) {
        let timeout_ns = self.cfg.peer_timeout.as_nanos() as u64;
        let started = monotonic_ns();
        let mut next_liveness_check = started + LIVENESS_CHECK_NS;
        loop {
            self.collect();
            // A withheld state has no answer coming: the tick is a miss, not a wait.
            if self.answer.is_some() || self.rejected || self.stop.is_some() || self.state_withheld
            {
                return;
            }
            if shutdown::requested() {
                return;
            }
            let now = monotonic_ns();
            if now >= next_liveness_check {
                next_liveness_check = now + LIVENESS_CHECK_NS;
                if !self.bus.peer_alive() {
                    // A dead controller answers nothing: plant time goes on at its own pace.
                    self.lose_controller(now);
                    return;
                }
            }
            if now - started >= timeout_ns {
                self.fail(anyhow!(
                    "lockstep: no command answering state {} within {:.1} s (--peer-timeout); is the controller alive?",
                    self.k,
                    self.cfg.peer_timeout.as_secs_f64()
                ));
                return;
            }
            match self.cfg.wait {
                // Lockstep has no deadline to keep: once the answer is overdue, give the core
                // away between polls, so a peer sharing it (two cores, other load) can run.
                WaitMode::Spin if now - started >= LOCKSTEP_YIELD_AFTER_NS => {
                    std::thread::yield_now();
                }
                WaitMode::Spin => core::hint::spin_loop(),
                WaitMode::Event => {
                    // Bounded slices: a signal that iceoryx2 retries past is still seen soon.
                    let slice = (timeout_ns - (now - started)).min(50_000_000);
                    if let Err(e) = self.bus.wait_event(Duration::from_nanos(slice)) {
                        self.fail(e);
                        return;
                    }
                }
            }
        }
    }

    /// Lockstep without a controller: one period of wall time per tick (so the watchdog, the
    /// brake and a restart take the time they would on a rig), taking commands meanwhile.
    /// Fails once none has answered for `--peer-timeout`.
    fn wait_paced(&mut self) {
        let now = monotonic_ns();
        // After a stall, carry on from now rather than race through the missed periods.
        let deadline = self.paced_next_ns.max(now);
        self.paced_next_ns = deadline + self.period_ns;
        self.wait_until(deadline);
        let now = monotonic_ns();
        if self.answer.is_none()
            && now - self.lost_since_ns >= self.cfg.peer_timeout.as_nanos() as u64
        {
            self.fail(anyhow!(
                "lockstep: the controller is gone (since seq {}) and none answered within {:.1} s (--peer-timeout)",
                self.events
                    .iter()
                    .rev()
                    .find(|e| e.kind == PlantEventKind::ControllerLost)
                    .map_or(self.k, |e| e.seq),
                self.cfg.peer_timeout.as_secs_f64()
            ));
        }
    }

    /// One period: wait for the answer to state k (lockstep) or for the next deadline (real
    /// time), apply the command, integrate, publish state k+1. Allocation-free.
    pub fn tick(&mut self) -> Result<TickStatus, StopReason> {
        if !self.started {
            return Err(StopReason::Failed(anyhow!("tick before start")));
        }
        if self.ended {
            return Ok(TickStatus::Ended);
        }
        let k = self.k;
        let wake_ns = match self.cfg.clock {
            ClockMode::Lockstep if self.controller_lost => {
                self.wait_paced();
                monotonic_ns()
            }
            ClockMode::Lockstep => {
                self.wait_for_answer();
                monotonic_ns()
            }
            ClockMode::Realtime => {
                let deadline = self.deadline(k + 1);
                self.wait_until(deadline);
                let wake = monotonic_ns();
                self.collect();
                let lateness = wake.saturating_sub(deadline);
                self.rec.record(Metric::TickLateness, lateness);
                self.rec
                    .record_span(Metric::TickInterval, self.last_wake_ns, wake);
                if lateness >= self.period_ns {
                    self.counters.ticks_overrun += 1;
                }
                wake
            }
        };
        self.last_wake_ns = wake_ns;
        if let Some(stop) = self.stop.take() {
            return Err(stop);
        }
        let signal = shutdown::requested();

        // The actuator path, every tick (so a delay is in periods): the command the plant
        // would apply now goes in; out comes the one to apply, or nothing (dropped).
        let mut answered = self.answer.is_some();
        let mut command_dropped = false;
        let mut faulted_u = None;
        if let Some(f) = self.faults.as_mut() {
            match f.actuate(k, self.held.u) {
                Some(u) => {
                    if self.command_delay_periods > 0 {
                        self.counters.fault_commands_delayed += 1;
                    }
                    faulted_u = Some(u);
                }
                None if k < self.command_delay_periods => {
                    // The delay line filling: nothing was commanded that long ago.
                    self.counters.fault_commands_delayed += 1;
                    faulted_u = Some(0.0);
                }
                None => {
                    if answered {
                        command_dropped = true;
                        answered = false;
                        self.held = self.held_at_tick_start;
                    }
                    faulted_u = Some(self.last_applied_u);
                }
            }
        }

        // The watchdog.
        if answered {
            if self.controller_lost {
                self.controller_lost = false;
                self.event(PlantEventKind::ControllerBack);
            }
            self.counters.answered += 1;
            self.consecutive_misses = 0;
            if self.safe {
                self.fresh_in_safe += 1;
                if self.fresh_in_safe >= self.cfg.watchdog_periods {
                    self.safe = false;
                    self.event(PlantEventKind::SafeStateLeft);
                }
            }
        } else {
            self.counters.missed += 1;
            if command_dropped {
                self.counters.fault_commands_dropped += 1;
            } else if self.state_withheld {
                self.counters.missed_state_dropped += 1;
            } else if self.rejected {
                self.counters.missed_rejected += 1;
            } else if self.stale_seen {
                self.counters.missed_stale_command += 1;
            } else if self.controller_lost {
                self.counters.missed_peer_absent += 1;
            } else if self.cfg.clock == ClockMode::Realtime
                && self.cur.published_ns >= self.deadline(k + 1)
            {
                self.counters.missed_tick_late += 1;
            } else {
                self.counters.missed_no_command += 1;
            }
            self.consecutive_misses += 1;
            // Leaving the safe state needs as many answers as the watchdog's limit, with no
            // outage in between that would trip it again; a single late answer (a host stall)
            // does not start the count over.
            if self.consecutive_misses >= self.cfg.watchdog_periods {
                self.fresh_in_safe = 0;
            }
            self.counters.max_consecutive_misses = self
                .counters
                .max_consecutive_misses
                .max(self.consecutive_misses);
            if !self.safe && self.consecutive_misses >= self.cfg.watchdog_periods {
                self.safe = true;
                self.counters.safe_state_entries += 1;
                self.event(PlantEventKind::SafeStateEntered);
            }
            // Real time needs no liveness query: the watchdog brakes whatever the cause, and
            // the query (iceoryx2 lists its nodes) would allocate in the loop.
        }

        let (u, stage) = if self.safe {
            self.counters.safe_state_ticks += 1;
            let reading = Reading {
                x: self.cur.x,
                flags: 0,
            };
            (
                self.backend.safe_state_command(&reading, self.dt),
                Stage::Idle as u32,
            )
        } else {
            (faulted_u.unwrap_or(self.held.u), self.held.stage)
        };
        self.last_applied_u = u;
        self.cur.u = u;
        self.cur.stage = stage;
        self.backend.write(u);
        self.backend.advance(self.dt);
        self.apply_due_kicks(k + 1);
        let reading = self.backend.read();
        self.check_health(k + 1)?;
        if reading.flags & StateFlags::ACTUATOR_SATURATED != 0 {
            self.counters.saturated_ticks += 1;
        }
        self.counters.ticks += 1;
        self.k = k + 1;
        self.finish_record(k);
        self.answer = None;
        self.rejected = false;
        self.stale_seen = false;
        self.held_at_tick_start = self.held;

        let last = self.k >= self.cfg.ticks || signal || self.shutdown_asked;
        let mut flags = self.state_flags(&reading, !answered);
        if last {
            flags |= StateFlags::END_OF_RUN;
        }
        if let Err(e) = self.publish(&reading, flags, wake_ns) {
            return Err(StopReason::Failed(e));
        }
        self.rec
            .record_span(Metric::PlantStep, wake_ns, self.cur.published_ns);
        // Before the progress note: a summary on disk then promises the intervals before it.
        self.rec.rotate_due(wake_ns);
        self.send_progress(wake_ns);
        if last {
            self.ended = true;
            if signal {
                return Err(StopReason::Signal);
            }
            return Ok(TickStatus::Ended);
        }
        Ok(TickStatus::Running)
    }

    /// After the END_OF_RUN state: waits briefly for its answer so the record is complete
    /// (one period in real time, `--peer-timeout` in lockstep; not a tick, not counted).
    pub fn collect_final_answer(&mut self) {
        let limit_ns = match self.cfg.clock {
            ClockMode::Realtime => self.period_ns.max(1_000_000),
            ClockMode::Lockstep => (self.cfg.peer_timeout.as_nanos() as u64).min(1_000_000_000),
        };
        let until = monotonic_ns() + limit_ns;
        while self.answer.is_none()
            && !self.rejected
            && !self.state_withheld
            && monotonic_ns() < until
        {
            self.collect();
            if self.answer.is_none() && self.cfg.wait == WaitMode::Event {
                let now = monotonic_ns();
                if now < until
                    && self
                        .bus
                        .wait_event(Duration::from_nanos(until - now))
                        .is_err()
                {
                    break;
                }
            }
        }
        if let Some(c) = self.answer.take() {
            self.cur.u = c.u;
            self.cur.stage = c.stage;
        }
        self.ended_ns = monotonic_ns();
        self.close_records();
    }

    /// Runs from start to the END_OF_RUN state. Errors and signals end the run early; the
    /// records up to then are kept.
    pub fn run(&mut self) -> Outcome {
        if let Err(e) = self.start() {
            self.stop = Some(StopReason::Failed(e));
            self.ended_ns = monotonic_ns();
            self.close_records();
            return Outcome::Error;
        }
        let outcome = loop {
            match self.tick() {
                Ok(TickStatus::Running) => {}
                Ok(TickStatus::Ended) => break Outcome::Completed,
                Err(StopReason::Signal) => break Outcome::Signal,
                Err(StopReason::Failed(e)) => {
                    self.stop = Some(StopReason::Failed(e));
                    break Outcome::Error;
                }
            }
        };
        if outcome != Outcome::Error {
            self.collect_final_answer();
        } else {
            self.ended_ns = monotonic_ns();
            self.close_records();
        }
        outcome
    }

    /// The error that ended the run, if any.
    pub fn error(&self) -> Option<String> {
        match &self.stop {
            Some(StopReason::Failed(e)) => Some(format!("{e:#}")),
            _ => None,
        }
    }

    /// The summary of the run so far.
    pub fn summary(&self, outcome: Outcome, run: RunInfo) -> PlantSummary {
        let mut run = run;
        run.outcome = outcome;
        run.error = self.error();
        run.started_ns = self.t0_ns;
        run.ended_ns = if self.ended_ns > 0 {
            self.ended_ns
        } else {
            monotonic_ns()
        };
        let elapsed_s = (run.ended_ns.saturating_sub(run.started_ns)) as f64 / 1e9;
        let mut counters = self.counters;
        counters.end_stop_hits = self.backend.health().end_stop_hits;
        PlantSummary {
            role: Role::Plant,
            contract_version: CONTRACT_VERSION,
            run,
            clock: self.cfg.clock.as_str().to_owned(),
            rate_hz: self.cfg.rate_hz,
            period_ns: self.period_ns,
            substeps: self.cfg.substeps,
            watchdog_periods: self.cfg.watchdog_periods,
            backend: self.backend.info().name.to_owned(),
            last_seq: self.k,
            plant_time_s: self.k as f64 * self.dt,
            final_state: self.cur.x,
            counters,
            metrics: self.rec.stats(),
            steps_per_s: if elapsed_s > 0.0 {
                counters.ticks as f64 / elapsed_s
            } else {
                0.0
            },
            events: self.events.clone(),
        }
    }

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
        summary.run.add_failures(&failures);
        if let Err(e) = files.summary.write(|w| timing::write_json_to(w, &*summary)) {
            summary.run.add_failures(std::slice::from_ref(&e));
            failures.push(e);
        }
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
    let faults = args.faults.resolve()?;
    // Before the bus and the peer: a path that cannot be written is refused now, not after
    // the run, when everything recorded would be lost.
    let mut outputs = PlantOutputs::open(args.out_dir.as_deref(), args.record.as_deref())?;
    shutdown::install();
    let (rt_granted, mlock_granted) = setup_process(args.cpu, args.rt_priority, args.mlock)?;
    let bus = PlantEndpoint::plant(&cfg.loop_name, &args.bus, cfg.wait)?;
    let mut plant = PlantLoop::new(cfg.clone(), backend, bus)?;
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
    let info = RunInfo {
        loop_name: cfg.loop_name.as_str().to_owned(),
        wait: cfg.wait.as_str().to_owned(),
        cpu: args.cpu,
        rt_priority: args.rt_priority,
        rt_priority_granted: rt_granted,
        mlock: args.mlock,
        mlock_granted,
        pid: std::process::id(),
        started_ns: 0,
        ended_ns: 0,
        outcome: Outcome::Running,
        error: None,
    };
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
        "plant: {} ({}), loop {}: {} ticks, answered {}, missed {} (none {}, stale {}, refused {}, plant late {}, controller gone {}), late commands {}, gaps {}, safe-state entries {}, {:.0} steps/s",
        match summary.run.outcome {
            Outcome::Completed => "completed",
            Outcome::Signal => "stopped by signal",
            Outcome::Error => "failed",
            Outcome::Running => "running",
        },
        summary.clock,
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
    }
}
