//! Pacing: when a tick of the plant loop wakes (an absolute deadline in real time, the answer
//! in lockstep, one period of wall time per tick while a lockstep controller is gone), and the
//! waits for the first and the last answer around the ticks.

use std::time::Duration;

use anyhow::anyhow;

use super::{ClockMode, LIVENESS_CHECK_NS, LOCKSTEP_YIELD_AFTER_NS, PlantLoop, StopReason};
use crate::backend::Backend;
use crate::runtime::bus::{WaitMode, shutdown};
use crate::runtime::rt;
use crate::runtime::timing::{Metric, PlantEventKind, monotonic_ns};

impl<B: Backend> PlantLoop<B> {
    /// Waits until tick `k` may run and returns when it woke: on the next deadline in real
    /// time (with the tick's lateness and interval recorded), on the answer in lockstep, or on
    /// the paced deadline while the controller is gone.
    pub(super) fn pace(&mut self, k: u64) -> u64 {
        match self.cfg.clock {
            ClockMode::Lockstep if self.watchdog.controller_lost() => {
                self.wait_paced();
                monotonic_ns()
            }
            ClockMode::Lockstep => {
                self.wait_for_answer();
                monotonic_ns()
            }
            ClockMode::Realtime => {
                let deadline = self.deadline(k + 1);
                self.schedule_probe(deadline);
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
        }
    }

    /// No answer, and iceoryx2 says the controller is gone.
    pub(super) fn lose_controller(&mut self, now: u64) {
        self.watchdog.lose_controller(now, self.period_ns);
        self.counters.controller_losses += 1;
        self.event(PlantEventKind::ControllerLost);
    }

    /// Real time: the schedule starts once the controller has answered state 0 (at most
    /// `--peer-timeout`), so a controller still connecting to the plant's ports does not cost
    /// the first ticks and a trip into the safe state; the rig sits at rest meanwhile, as it
    /// would with no controller at all.
    pub(super) fn await_first_answer(&mut self) {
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
        self.t0_ns = self.period_start(now);
        self.last_wake_ns = now;
        self.cur.deadline_ns = self.t0_ns;
    }

    /// Sleeps (or spins) until `deadline_ns`, taking commands off the bus meanwhile in spin
    /// mode; in event mode it waits for the controller's event first, then sleeps.
    pub(super) fn wait_until(&mut self, deadline_ns: u64) {
        match self.cfg.wait {
            WaitMode::Spin => loop {
                self.collect();
                let now = monotonic_ns();
                if now >= deadline_ns || shutdown::requested() {
                    return;
                }
                self.probe_if_due(now, deadline_ns);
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

    pub(super) fn fail(&mut self, e: anyhow::Error) {
        if self.stop.is_none() {
            self.stop = Some(StopReason::Failed(e));
        }
    }

    /// Waits for the answer to state k (lockstep), at most `--peer-timeout`.
    pub(super) fn wait_for_answer(&mut self) {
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
    pub(super) fn wait_paced(&mut self) {
        let now = monotonic_ns();
        // After a stall, carry on from now rather than race through the missed periods.
        let deadline = self
            .watchdog
            .paced_deadline(now, self.period_ns)
            .unwrap_or(now);
        self.wait_until(deadline);
        let now = monotonic_ns();
        let timeout_ns = self.cfg.peer_timeout.as_nanos() as u64;
        if self.answer.is_none() && self.watchdog.lost_for_at_least(now, timeout_ns) {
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
}
