//! The plant loop's life around its ticks: built, started (state 0), run to the END_OF_RUN
//! state, summed up; and what a caller may read of it.

use anyhow::{anyhow, bail};
use bus_types::{CONTRACT_VERSION, Stage, StateFlags};

use super::{
    ClockMode, Held, MAX_EVENTS, PUBLISHED_WINDOW, PlantConfig, PlantLoop, StopReason, TickRecord,
    TickStatus,
};
use crate::backend::Backend;
use crate::runtime::bus::{PlantEndpoint, WaitMode, shutdown};
use crate::runtime::rt;
use crate::runtime::timing::{
    Outcome, PlantCounters, PlantEvent, PlantSummary, Recorder, Role, RunInfo, monotonic_ns,
};
use crate::watchdog::Watchdog;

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
        let watchdog_periods = cfg.watchdog_periods;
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
            watchdog: Watchdog::new(watchdog_periods),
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
            events: Vec::with_capacity(MAX_EVENTS),
            probe: None,
        })
    }

    /// The events so far.
    pub fn events(&self) -> &[PlantEvent] {
        &self.events
    }

    /// Ends the run before the state of seq `k` is published when the backend is not healthy
    /// (a simulated state that is not finite): the controller never sees it, and the records
    /// before it are kept.
    pub(super) fn check_health(&self, k: u64) -> Result<(), StopReason> {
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
        self.watchdog.in_safe_state()
    }

    /// Waits for the controller (`--peer-timeout`).
    pub fn wait_for_peer(&self) -> anyhow::Result<()> {
        self.bus
            .wait_for_peer(self.cfg.peer_timeout, shutdown::flag())
    }

    /// The start of the schedule's period that holds `now` (its deadlines fall
    /// [`PlantConfig::phase_ns`] after whole periods of the monotonic clock).
    pub(super) fn period_start(&self, now: u64) -> u64 {
        period_start(now, self.period_ns, self.cfg.phase_ns)
    }

    pub(super) fn deadline(&self, k: u64) -> u64 {
        self.t0_ns + k * self.period_ns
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
            ClockMode::Realtime => self.period_start(now) + 2 * self.period_ns,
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
            clock: self.cfg.clock,
            rate_hz: self.cfg.rate_hz,
            period_ns: self.period_ns,
            phase_ns: match self.cfg.clock {
                ClockMode::Realtime => self.cfg.phase_ns,
                ClockMode::Lockstep => 0,
            },
            substeps: self.cfg.substeps,
            watchdog_periods: self.cfg.watchdog_periods,
            command_max_age: self.cfg.command_max_age,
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
}

/// The latest instant at or before `now` of the grid `k * period_ns + phase_ns` (the grid's
/// first instant when `now` precedes it).
pub fn period_start(now: u64, period_ns: u64, phase_ns: u64) -> u64 {
    now.saturating_sub(phase_ns) / period_ns * period_ns + phase_ns
}

#[cfg(test)]
mod tests {
    use super::period_start;

    #[test]
    fn a_period_starts_on_the_phased_grid_at_or_before_now() {
        const MS: u64 = 1_000_000;
        // On the grid itself, and anywhere up to the next point.
        assert_eq!(
            period_start(7 * MS + 250_000, MS, 250_000),
            7 * MS + 250_000
        );
        assert_eq!(
            period_start(8 * MS + 249_999, MS, 250_000),
            7 * MS + 250_000
        );
        assert_eq!(
            period_start(8 * MS + 250_000, MS, 250_000),
            8 * MS + 250_000
        );
        // No phase: whole periods.
        assert_eq!(period_start(8 * MS + 5, MS, 0), 8 * MS);
        // Before the grid's first point: that point.
        assert_eq!(period_start(100, MS, 250_000), 250_000);
    }
}
