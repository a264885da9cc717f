//! `controller run`: the controller process on the bus.
//!
//! Per state: take it off the bus, decide the answer ([`answer::decide`], pure: the check of
//! [`StateCheckConfig::check`] (contract version, finite, in range, fresh), [`Controller::step`],
//! the guard on its output (finite, within the actuator limit), the counting), publish the
//! command with its timestamps. A refused state gets a HOLD command (u = 0), never a guess. The
//! run ends after answering the state that carries END_OF_RUN.
//!
//! When states stop for `--state-timeout`, the loop asks iceoryx2 whether the plant is still
//! alive. A dead plant is counted and forgotten: the law is reset and the next plant on the loop
//! (a restart) is a fresh start. Nothing is published while no state comes.
//!
//! [`ControllerLoop`] holds the loop's state; [`ControllerLoop::handle_next`] handles one state
//! and can be driven from a test. After [`ControllerLoop::new`] the loop allocates nothing and
//! takes no lock.
//!
//! With `--out-dir`, a writer thread replaces `controller-summary.json` about once a second
//! with the counters so far and `"outcome": "running"` (no metrics: the whole-run histograms
//! stay in the loop until the end), and appends the loop's histogram intervals to
//! `controller-histograms.hlog` about once a second ([`plant::runtime::intervals`]), so a controller
//! killed outright leaves both. The loop hands it a [`Progress`] snapshot over a small
//! pre-allocated ring ([`plant::runtime::stream::NoteTx`]) and its filled histograms over another, and
//! does no I/O itself; the final summary replaces the periodic one at the end.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, anyhow, bail};
use bus_types::{CONTRACT_VERSION, Command, CommandFlags, LoopName, Stage, State, StateFlags};
use plant::runtime::bus::LOCKSTEP_YIELD_AFTER_NS;
use plant::runtime::bus::{BusArgs, ControllerEndpoint, WaitMode, shutdown};
use plant::runtime::flags::{RtArgs, within};
use plant::runtime::intervals::IntervalTx;
use plant::runtime::output::OutputError;
use plant::runtime::rt::setup_process;
use plant::runtime::stream::{NoteTx, Writer};
use plant::runtime::summary;
use plant::runtime::timing::{
    ControllerCounters, ControllerSummary, Metric, Outcome, Recorder, Role, RtGrant, RunInfo,
    monotonic_ns,
};

use crate::bus_law::BusLaw;
use crate::state_check::StateCheckConfig;
use crate::{Config, Controller};

mod outputs;
pub use outputs::ControllerOutputs;
use outputs::print_report;

/// Arguments of `controller run`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Loop name: picks the bus services (`dip/<loop>/...`).
    #[arg(long = "loop", default_value = "default")]
    pub loop_name: String,
    /// Controller preset (`default`, `paper`) or a preset file.
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// The rig as the controller believes it: a parameter file (the plant's keys, friction and
    /// drive included) that replaces the preset's model whole: a key it leaves out means what
    /// it means for the plant (Table 1, no friction, an ideal drive), not the preset's belief.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// Ignore measured velocities and estimate them from the positions.
    #[arg(long)]
    pub estimate_velocities: bool,
    #[command(flatten)]
    pub process: ProcessArgs,
}

/// The flags every controller process on the bus takes (`controller run`, `controller excite`).
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// How to wait for states: busy-poll, or block on the plant's event.
    #[arg(long, value_enum, default_value_t = WaitMode::Spin)]
    pub wait: WaitMode,
    /// Pin the process to this CPU [0, 1023].
    #[arg(long, value_parser = within(0usize, 1023))]
    pub cpu: Option<usize>,
    /// Seconds to wait for the plant to appear, and for each state once running
    /// [0.001, 3600].
    #[arg(long, default_value_t = 5.0, value_parser = within(0.001, 3600.0))]
    pub peer_timeout: f64,
    /// Seconds without a state before the plant's liveness is checked (and, in real time, a
    /// state outage is counted). Longer than the host stalls of a shared VM (up to ~150 ms
    /// seen): the query allocates inside iceoryx2, so it should not run on every stall.
    /// [0.001, 3600]
    #[arg(long, default_value_t = 0.25, value_parser = within(0.001, 3600.0))]
    pub state_timeout: f64,
    /// Where to write the summary and histograms.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// In real time, rehearse the law this long before the next state is due (one period
    /// after the last), so that its code and data are warm when the state comes; every
    /// command stays as it was [0, 1000000] us (0: off).
    #[arg(long, value_name = "US", default_value_t = 0.0, value_parser = within(0.0, 1e6))]
    pub rehearse_us: f64,
    #[command(flatten)]
    pub rt: RtArgs,
    #[command(flatten)]
    pub bus: BusArgs,
}

impl ProcessArgs {
    /// What [`serve`] needs to run a law for loop `loop_name`.
    pub fn flags<'a>(
        &'a self,
        loop_name: &'a LoopName,
        estimate_velocities: bool,
    ) -> ProcessFlags<'a> {
        ProcessFlags {
            loop_name,
            wait: self.wait,
            cpu: self.cpu,
            peer_timeout: self.peer_timeout,
            state_timeout: self.state_timeout,
            out_dir: self.out_dir.as_deref(),
            rehearse_lead: Duration::from_secs_f64(self.rehearse_us * 1e-6),
            estimate_velocities,
            rt_priority: self.rt.rt_priority,
            mlock: self.rt.mlock,
            bus: &self.bus,
        }
    }
}

/// The default `--state-timeout`.
pub const DEFAULT_STATE_TIMEOUT: Duration = Duration::from_millis(250);

/// What handling one state ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handled {
    /// A command was published for a state.
    Answered { seq: u64, end_of_run: bool },
    /// Nothing arrived (non-blocking poll only).
    Nothing,
}

/// The loop's counters at one moment, for the periodic summary.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    pub counters: ControllerCounters,
    pub first_seq: Option<u64>,
    pub last_seq: Option<u64>,
    pub last_stage: u32,
    pub plant_period_s: Option<f64>,
    pub started_ns: u64,
    pub now_ns: u64,
}

impl Progress {
    /// Folds the snapshot into `summary` (the summary before the run, metrics empty).
    pub fn update(&self, summary: &mut ControllerSummary) {
        summary.run.outcome = Outcome::Running;
        summary.run.started_ns = self.started_ns;
        summary.run.ended_ns = self.now_ns;
        summary.counters = self.counters;
        summary.first_seq = self.first_seq;
        summary.last_seq = self.last_seq;
        summary.last_stage = self.last_stage;
        summary.plant_period_s = self.plant_period_s;
    }
}

/// The controller loop: bus, law (the swing-up unless told another), guards, records.
pub struct ControllerLoop<L: BusLaw = Controller> {
    bus: ControllerEndpoint,
    controller: L,
    estimate_velocities: bool,
    peer_timeout: Duration,
    state_timeout_ns: u64,
    check: StateCheckConfig,
    rec: Recorder,
    counters: ControllerCounters,
    first_seq: Option<u64>,
    /// Plant time of the first state and of the newest one (the plant's period, seen).
    first_time_s: f64,
    last_time_s: f64,
    last_seq: Option<u64>,
    last_stage: u32,
    /// The last command sent: its seq, and when its state and it were published (to measure
    /// command -> plant and the round trip from the plant's report in the next state).
    last_sent: Option<(u64, u64, u64)>,
    last_state_ns: u64,
    /// The newest state came from a lockstep plant.
    lockstep: bool,
    started_ns: u64,
    /// No state for `--state-timeout` (cleared by the next state).
    quiet: bool,
    /// The plant was found dead in this quiet stretch.
    plant_lost: bool,
    next_liveness_check_ns: u64,
    /// The ring to the periodic summary's writer, when there is one.
    progress: Option<NoteTx<Progress>>,
    /// The law's rehearsal: its scratch, when to rehearse (ns before the next state is due),
    /// the law's period (ns), and the arrival of the state last rehearsed after.
    scratch: Option<L>,
    rehearse_lead_ns: u64,
    period_ns: u64,
    rehearsed_after_ns: u64,
}

impl<L: BusLaw> std::fmt::Debug for ControllerLoop<L> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControllerLoop")
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl<L: BusLaw> ControllerLoop<L> {
    /// Builds the loop around `controller` (the actuator limit is the controller's own).
    pub fn new(
        bus: ControllerEndpoint,
        controller: L,
        estimate_velocities: bool,
        peer_timeout: Duration,
    ) -> Self {
        let check = controller.state_check();
        let period_ns = (controller.period_s() * 1e9).round() as u64;
        Self {
            bus,
            controller,
            estimate_velocities,
            peer_timeout,
            state_timeout_ns: DEFAULT_STATE_TIMEOUT.as_nanos() as u64,
            check,
            rec: Recorder::new(),
            counters: ControllerCounters::default(),
            first_seq: None,
            first_time_s: 0.0,
            last_time_s: 0.0,
            last_seq: None,
            last_stage: Stage::Idle as u32,
            last_sent: None,
            last_state_ns: 0,
            lockstep: false,
            started_ns: 0,
            quiet: false,
            plant_lost: false,
            next_liveness_check_ns: 0,
            progress: None,
            scratch: None,
            rehearse_lead_ns: 0,
            period_ns,
            rehearsed_after_ns: 0,
        }
    }

    /// Rehearses the law `lead` before each state is due in real time (zero: never).
    pub fn set_rehearsal(&mut self, lead: Duration) {
        self.rehearse_lead_ns = lead.as_nanos() as u64;
        self.scratch = if self.rehearse_lead_ns > 0 {
            // A blocked wait for the rehearsal ends up to the timer slack late (50 us for a
            // normal thread), which is as late as the state itself: measured, 11 rehearsals in
            // 797 states in event mode. So this thread's timed waits keep to the nanosecond.
            // SAFETY: PR_SET_TIMERSLACK takes a plain integer and touches no memory of ours.
            unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
            self.controller.rehearsal_scratch()
        } else {
            None
        };
    }

    /// When the next rehearsal is due, ns on the monotonic clock: in real time, after a state
    /// and not yet rehearsed after it, `--rehearse-us` before the plant's period (as seen on
    /// the bus, else the law's) has passed since it came.
    fn rehearsal_due_ns(&self) -> Option<u64> {
        if self.scratch.is_none()
            || self.lockstep
            || self.last_seq.is_none()
            || self.rehearsed_after_ns == self.last_state_ns
        {
            return None;
        }
        let period = self
            .plant_period_s()
            .map_or(self.period_ns, |p| (p * 1e9) as u64);
        Some(self.last_state_ns + period.saturating_sub(self.rehearse_lead_ns))
    }

    /// Rehearses the law if it is due at `now`; returns when the next one is due otherwise.
    fn rehearse_if_due(&mut self, now: u64) -> Option<u64> {
        let due = self.rehearsal_due_ns()?;
        if now < due {
            return Some(due);
        }
        if let Some(scratch) = &mut self.scratch {
            self.controller.rehearse(scratch);
            self.counters.rehearsals += 1;
        }
        self.rehearsed_after_ns = self.last_state_ns;
        None
    }

    /// Sends the counters to the writer behind `tx` about once a second from now on.
    pub fn attach_progress(&mut self, tx: NoteTx<Progress>) {
        self.progress = Some(tx);
    }

    /// Streams the histograms' intervals to the log behind `tx` from now on (the log's time
    /// counts from the loop's start).
    pub fn attach_intervals(&mut self, tx: IntervalTx) {
        self.rec.attach_intervals(tx);
        self.rec.begin_intervals(self.started_ns);
    }

    /// Closes the rings to the writer (the histogram log gets its last interval): it writes
    /// what it was sent and ends.
    pub fn close_progress(&mut self) {
        self.progress = None;
        self.rec.finish_intervals(monotonic_ns());
    }

    /// Sends the counters so far, once per interval. Allocation-free.
    fn send_progress(&mut self, now_ns: u64) {
        if !self.progress.as_ref().is_some_and(|p| p.due(now_ns)) {
            return;
        }
        let progress = Progress {
            counters: self.counters,
            first_seq: self.first_seq,
            last_seq: self.last_seq,
            last_stage: self.last_stage,
            plant_period_s: self.plant_period_s(),
            started_ns: self.started_ns,
            now_ns,
        };
        if let Some(p) = &mut self.progress {
            p.push_due(now_ns, progress);
        }
    }

    /// Sets how long the bus may stay quiet before the plant's liveness is checked.
    pub fn set_state_timeout(&mut self, timeout: Duration) {
        self.state_timeout_ns = timeout.as_nanos().max(1) as u64;
    }

    /// The law.
    pub fn law(&self) -> &L {
        &self.controller
    }

    /// The counters so far.
    pub fn counters(&self) -> &ControllerCounters {
        &self.counters
    }

    /// The timing records so far.
    pub fn recorder(&self) -> &Recorder {
        &self.rec
    }

    /// Waits for the plant (`--peer-timeout`).
    pub fn wait_for_peer(&mut self) -> anyhow::Result<()> {
        self.bus
            .wait_for_peer(self.peer_timeout, shutdown::flag())?;
        self.started_ns = monotonic_ns();
        self.last_state_ns = self.started_ns;
        Ok(())
    }

    /// Handles one state that was taken off the bus at `received_ns`: notes it, decides the
    /// answer ([`answer::decide`]) and sends it, then records its timings. Allocation-free.
    pub fn handle(&mut self, state: &State, received_ns: u64) -> anyhow::Result<Handled> {
        let flags = self.note_arrival(state, received_ns);
        // What the plant's report in this state is about (the send below replaces it).
        let reported = self.last_sent;
        let decision =
            self.controller
                .decide(&self.check, self.estimate_velocities, state, received_ns);
        // A state refused for what it says is not acted on, its flags included.
        let flags = if decision.distrusts_flags() {
            0
        } else {
            self.lockstep = flags & StateFlags::LOCKSTEP != 0;
            flags
        };
        let end_of_run = flags & StateFlags::END_OF_RUN != 0;
        let t_computed_ns = monotonic_ns();
        let mut command = decision.command(state, received_ns, t_computed_ns);
        if self.controller.ends_run() {
            command.flags |= CommandFlags::SHUTDOWN;
        }
        let sent_ns = self.send(command, state.t_published_ns, received_ns, end_of_run)?;
        // The answer is out: the counting and the law's histogram (its buckets are cold after
        // an idle wait) need not delay it.
        decision.count(&mut self.counters);
        if decision.law_ran() {
            self.rec
                .record_span(Metric::ControlLaw, received_ns, t_computed_ns);
            self.controller.foresee();
        }
        // After the answer is out: the histograms are cold after an idle wait, and their
        // cache misses need not delay it. Before the interval may close, so that it holds
        // every span of this state.
        self.record_arrival(state, received_ns, reported);
        // Before the progress note: a summary on disk then promises the intervals before it.
        self.rec.rotate_due(sent_ns);
        self.send_progress(sent_ns);
        Ok(Handled::Answered {
            seq: state.seq,
            end_of_run,
        })
    }

    /// Notes the arrival of `state` at `received_ns`: counted, seq tracked. Returns its flags
    /// (none for another contract's state).
    fn note_arrival(&mut self, state: &State, received_ns: u64) -> u32 {
        self.counters.states_received += 1;
        self.last_state_ns = received_ns;
        self.quiet = false;
        self.plant_lost = false;
        // Another contract's sample means nothing here but that it came: its flags (an
        // END_OF_RUN), its seq (a restart) and its report are not ours to act on.
        let ours = state.contract_version == CONTRACT_VERSION;
        let flags = if ours { state.flags } else { 0 };
        if ours {
            self.track_seq(state);
        }
        flags
    }

    /// Records the timings `state` brought: its own way here, and the plant's report of the
    /// command `reported` (the one sent before it), for a state of this contract.
    fn record_arrival(
        &mut self,
        state: &State,
        received_ns: u64,
        reported: Option<(u64, u64, u64)>,
    ) {
        if state.contract_version == CONTRACT_VERSION {
            self.record_plant_report(state, reported);
        }
        self.rec
            .record_span(Metric::StateToController, state.t_published_ns, received_ns);
    }

    /// Stamps and sends `command`, answering a state published at `state_published_ns` and
    /// received at `received_ns` (`end_of_run`: the state ends the run), and records the
    /// cycle's timing; returns when it was sent.
    fn send(
        &mut self,
        mut command: Command,
        state_published_ns: u64,
        received_ns: u64,
        end_of_run: bool,
    ) -> anyhow::Result<u64> {
        command.t_published_ns = monotonic_ns();
        self.bus.send(command)?;
        self.last_sent = Some((command.seq, state_published_ns, command.t_published_ns));
        self.counters.commands_published += 1;
        self.last_stage = command.stage;
        self.rec
            .record_span(Metric::ControllerCycle, received_ns, command.t_published_ns);
        if end_of_run {
            self.counters.end_of_run = true;
        }
        Ok(command.t_published_ns)
    }

    /// Counts gaps in `state`'s seq, and starts the law over when the plant does.
    fn track_seq(&mut self, state: &State) {
        match self.last_seq {
            Some(last) if state.seq > last + 1 => {
                self.counters.state_seq_gaps += state.seq - last - 1;
            }
            Some(last) if state.seq <= last => {
                // A plant that starts over (restart, new run on the same loop): so does the law.
                self.counters.state_seq_regressions += 1;
                self.controller.reset();
            }
            _ => {}
        }
        if self.first_seq.is_none() || matches!(self.last_seq, Some(l) if state.seq <= l) {
            self.first_seq = Some(state.seq);
            self.first_time_s = state.plant_time_s;
        }
        self.last_seq = Some(state.seq);
        self.last_time_s = state.plant_time_s;
    }

    /// Command -> plant and the round trip of the command `reported` (its seq, when its state
    /// and it were published), from the plant's report of it in `state` (when it applied that
    /// command and says when it received it).
    fn record_plant_report(&mut self, state: &State, reported: Option<(u64, u64, u64)>) {
        let Some((seq, state_published, command_published)) = reported else {
            return;
        };
        let flags = state.flags;
        let received = state.t_command_received_ns;
        if state.command_seq_applied == seq && received != 0 && flags & StateFlags::SAFE_STATE == 0
        {
            self.rec
                .record_span(Metric::CommandToPlant, command_published, received);
            self.rec
                .record_span(Metric::RoundTrip, state_published, received);
        }
    }

    /// Handles the newest state if one is waiting; returns at once otherwise. A ping of the
    /// plant's in-loop floor is echoed at once and taken for nothing else. Allocation-free.
    pub fn try_handle(&mut self) -> anyhow::Result<Handled> {
        match self.bus.try_receive()? {
            Some(state) => {
                let received_ns = monotonic_ns();
                if is_ping(&state) {
                    self.bus
                        .send(plant::runtime::bus::echo(&state, received_ns))?;
                    self.counters.probes_echoed += 1;
                    return Ok(Handled::Nothing);
                }
                self.handle(&state, received_ns)
            }
            None => Ok(Handled::Nothing),
        }
    }

    /// Waits for the next state (spin or event, per `--wait`) and handles it. Fails when no
    /// state came for `--peer-timeout`; returns `Nothing` when a signal asked to stop.
    pub fn handle_next(&mut self) -> anyhow::Result<Handled> {
        let timeout_ns = self.peer_timeout.as_nanos() as u64;
        loop {
            if let Handled::Answered { seq, end_of_run } = self.try_handle()? {
                return Ok(Handled::Answered { seq, end_of_run });
            }
            if shutdown::requested() {
                return Ok(Handled::Nothing);
            }
            let now = monotonic_ns();
            let quiet = now.saturating_sub(self.last_state_ns);
            if quiet >= self.state_timeout_ns {
                self.on_quiet_bus(now);
            }
            let rehearsal = self.rehearse_if_due(now);
            if quiet >= timeout_ns {
                bail!(
                    "no state from the plant for {:.1} s (--peer-timeout); last seq {}",
                    self.peer_timeout.as_secs_f64(),
                    self.last_seq.map_or_else(
                        || "none (the plant was lost, or sent none)".into(),
                        |k| k.to_string()
                    )
                );
            }
            match self.bus.wait_mode() {
                // A lockstep plant keeps no deadline: once the state is overdue, give the core
                // away between polls so a plant sharing it can run. Real time: pure spin.
                WaitMode::Spin if self.lockstep && quiet >= LOCKSTEP_YIELD_AFTER_NS => {
                    std::thread::yield_now();
                }
                WaitMode::Spin => core::hint::spin_loop(),
                WaitMode::Event => {
                    // Bounded slices so a signal is seen soon even if the wait is retried, and,
                    // in real time, a wake-up iceoryx2 lost (the wait clears it when it times
                    // out) costs at most two periods, not a whole slice.
                    let slice = (timeout_ns - quiet).min(50_000_000);
                    let slice = if self.lockstep {
                        slice
                    } else {
                        slice.min(2 * self.period_ns.max(1))
                    };
                    let slice = rehearsal.map_or(slice, |due| slice.min(due.saturating_sub(now)));
                    self.bus.wait_event(Duration::from_nanos(slice.max(1)))?;
                }
            }
        }
    }

    /// No state for `--state-timeout`: count the outage once, and (at most once per
    /// `--state-timeout`) ask iceoryx2 whether the plant is alive. Off the steady-state path.
    fn on_quiet_bus(&mut self, now: u64) {
        // The periodic summary and the histogram log go on while no state comes (outages, a
        // lost plant).
        self.rec.rotate_due(now);
        self.send_progress(now);
        if !self.quiet {
            self.quiet = true;
            // A lockstep plant keeps no pace, so its pauses are not outages.
            if !self.lockstep {
                self.counters.state_outages += 1;
            }
        }
        if self.plant_lost || now < self.next_liveness_check_ns {
            return;
        }
        self.next_liveness_check_ns = now + self.state_timeout_ns;
        if !self.bus.peer_alive() {
            self.plant_lost = true;
            self.counters.plant_losses += 1;
            // The next plant on the loop is a fresh start, not a continuation.
            self.controller.reset();
            let last = self.last_seq.take();
            eprintln!(
                "controller: the plant is gone (its node is dead or closed) after seq {}; waiting up to {:.1} s (--peer-timeout) for a plant",
                last.map_or_else(|| "none".into(), |k| k.to_string()),
                self.peer_timeout.as_secs_f64()
            );
        }
    }

    /// Handles states until END_OF_RUN, a signal or an error.
    pub fn run(&mut self) -> (Outcome, Option<String>) {
        loop {
            match self.handle_next() {
                Ok(Handled::Answered {
                    end_of_run: true, ..
                }) => return (Outcome::Completed, None),
                Ok(Handled::Answered { .. }) => {}
                Ok(Handled::Nothing) => return (Outcome::Signal, None),
                Err(e) => return (Outcome::Error, Some(format!("{e:#}"))),
            }
        }
    }

    /// The plant's period as seen on the bus (plant time over seq since the first state, or
    /// since the last restart), s; `None` before two states.
    pub fn plant_period_s(&self) -> Option<f64> {
        match (self.first_seq, self.last_seq) {
            (Some(first), Some(last)) if last > first => {
                Some((self.last_time_s - self.first_time_s) / (last - first) as f64)
            }
            _ => None,
        }
    }

    /// The summary of the run so far.
    pub fn summary(&self, preset: &str, mut run: RunInfo) -> ControllerSummary {
        run.started_ns = self.started_ns;
        run.ended_ns = monotonic_ns();
        ControllerSummary {
            role: Role::Controller,
            contract_version: CONTRACT_VERSION,
            run,
            preset: preset.to_owned(),
            estimate_velocities: self.estimate_velocities,
            first_seq: self.first_seq,
            plant_period_s: self.plant_period_s(),
            controller_period_s: self.controller.period_s(),
            last_seq: self.last_seq,
            last_stage: self.last_stage,
            counters: self.counters,
            metrics: self.rec.stats(),
        }
    }

    /// Waits for the writer to finish the histogram log (its last interval included), then
    /// writes the summary (whole or not at all), which says the run failed when the log was
    /// lost. Returns the failures.
    pub fn write_outputs(
        &mut self,
        files: ControllerOutputs,
        summary: &mut ControllerSummary,
    ) -> Vec<OutputError> {
        // The periodic writer ends before the final summary, which must be the last one written.
        self.close_progress();
        let mut failures = files.writer.map(Writer::finish).unwrap_or_default();
        summary::write_final_summary(files.summary, summary, &mut failures);
        failures
    }
}

/// The flags of a controller process on the bus, whatever its law.
#[derive(Debug, Clone, Copy)]
pub struct ProcessFlags<'a> {
    pub loop_name: &'a LoopName,
    pub wait: WaitMode,
    pub cpu: Option<usize>,
    /// `--peer-timeout` and `--state-timeout`, s.
    pub peer_timeout: f64,
    pub state_timeout: f64,
    pub out_dir: Option<&'a Path>,
    /// `--rehearse-us` (zero: off).
    pub rehearse_lead: Duration,
    pub estimate_velocities: bool,
    pub rt_priority: Option<i32>,
    pub mlock: bool,
    pub bus: &'a BusArgs,
}

/// A ping of the plant's in-loop floor (`plant run --probe-floor`): flagged so, in this
/// contract. (Another contract's state is refused whatever its flags.)
fn is_ping(state: &State) -> bool {
    state.contract_version == CONTRACT_VERSION && state.flags & StateFlags::PROBE != 0
}

/// The loop name of `--loop`, checked.
pub fn loop_name(name: &str) -> anyhow::Result<LoopName> {
    LoopName::new(name).map_err(|e| anyhow!("--loop {name:?}: {e}"))
}

/// Runs `law` as a controller process on the bus: the files of `--out-dir` opened first (a
/// directory that cannot be written is refused before the bus and the peer), the process set
/// up, the plant waited for, states answered until the end of the run; then the outputs and
/// the report. `preset` names the law in the summary, `what` in the start message; a law's
/// [`BusLaw::verdict`] against the run makes its outcome an error.
pub fn serve<L: BusLaw>(
    flags: &ProcessFlags,
    preset: &str,
    what: &str,
    law: L,
) -> anyhow::Result<ControllerSummary> {
    let mut outputs = flags.out_dir.map(ControllerOutputs::open).transpose()?;
    shutdown::install();
    let (rt_granted, mlock_granted) = setup_process(flags.cpu, flags.rt_priority, flags.mlock)?;
    let bus = ControllerEndpoint::controller(flags.loop_name, flags.bus, flags.wait)?;
    let mut ctl = ControllerLoop::new(
        bus,
        law,
        flags.estimate_velocities,
        Duration::from_secs_f64(flags.peer_timeout),
    );
    ctl.set_state_timeout(Duration::from_secs_f64(flags.state_timeout));
    ctl.set_rehearsal(flags.rehearse_lead);
    ctl.wait_for_peer()?;
    let mut info = RunInfo::running(
        flags.loop_name.as_str(),
        flags.wait,
        flags.cpu,
        RtGrant {
            rt_priority: flags.rt_priority,
            rt_priority_granted: rt_granted,
            mlock: flags.mlock,
            mlock_granted,
        },
    );
    if let Some(files) = &mut outputs {
        let template = ctl.summary(preset, info.clone());
        files.start_stream(&mut ctl, template)?;
    }
    eprintln!("controller: loop {} running ({what})", flags.loop_name);
    (info.outcome, info.error) = ctl.run();
    if info.outcome == Outcome::Completed
        && let Err(why) = ctl.law().verdict()
    {
        (info.outcome, info.error) = (Outcome::Error, Some(why));
    }
    let mut summary = ctl.summary(preset, info);
    if let Some(files) = outputs {
        // The failures are in the summary, and so in the report and the exit code.
        ctl.write_outputs(files, &mut summary);
    }
    print_report(&summary);
    Ok(summary)
}

/// The exit code of a controller process that ran: 0 completed or stopped by a signal, 1
/// failed (the cause printed).
pub fn exit_code(summary: &ControllerSummary) -> ExitCode {
    match summary.run.outcome {
        Outcome::Completed | Outcome::Signal => ExitCode::SUCCESS,
        Outcome::Error | Outcome::Running => {
            eprintln!(
                "controller: error: {}",
                summary.run.error.as_deref().unwrap_or("unknown")
            );
            ExitCode::from(1)
        }
    }
}

/// Runs `controller run`.
pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let loop_name = loop_name(&args.loop_name)?;
    let config = Config::load_with_model(&args.preset, args.model.as_deref())
        .with_context(|| format!("--preset {:?}", args.preset))?;
    let controller = Controller::new(config)?;
    let flags = args.process.flags(&loop_name, args.estimate_velocities);
    let what = format!("preset {}", args.preset);
    let summary = serve(&flags, &args.preset, &what, controller)?;
    if let Some(seen) = summary.plant_period_s {
        let tuned = summary.controller_period_s;
        if (seen - tuned).abs() > 0.01 * tuned {
            eprintln!(
                "controller: warning: the plant's period is {:.6} s but preset {:?} is tuned for {tuned:.6} s; match --rate to the preset",
                seen, args.preset
            );
        }
    }
    Ok(exit_code(&summary))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ping_is_a_probe_flagged_state_of_this_contract_only() {
        let mut s = State::zeroed();
        assert!(!is_ping(&s));
        s.flags = StateFlags::PROBE | StateFlags::SIMULATED;
        assert!(is_ping(&s));
        // Another contract's state is refused as such, whatever its flags say.
        s.contract_version = CONTRACT_VERSION + 1;
        assert!(!is_ping(&s));
    }
}
