//! One period of the plant loop, in its parts: pacing ([`PlantLoop::pace`]), the actuator
//! path's faults, the watchdog with the cause of a miss, the backend step, publishing. The
//! decisions are the pure [`crate::watchdog`] and [`crate::misses`]; this is their shell.

use anyhow::anyhow;
use bus_types::{Stage, StateFlags};

use super::{ClockMode, PlantLoop, StopReason, TickStatus};
use crate::backend::{Backend, Reading};
use crate::misses::{MissCause, TickFacts};
use crate::runtime::bus::shutdown;
use crate::runtime::timing::PlantEventKind;
use crate::watchdog::Drive;

impl<B: Backend> PlantLoop<B> {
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
        let wake_ns = self.pace(k);
        self.last_wake_ns = wake_ns;
        if let Some(stop) = self.stop.take() {
            return Err(stop);
        }
        let signal = shutdown::requested();
        let actuated = self.actuator_path(k);
        let answered = self.answer.is_some() && !actuated.dropped;
        // An answer within the command age answers this tick as the answer to k would.
        self.counters.aged_answers += u64::from(answered && self.answer.is_some_and(|c| c.seq < k));
        self.watch(k, answered, actuated.dropped);
        let reading = self.step_backend(k, actuated.u)?;
        self.k = k + 1;
        self.finish_record(k);
        self.answer = None;
        self.rejected = false;
        self.stale_seen = false;
        self.held_at_tick_start = self.held;

        let last = self.k >= self.cfg.ticks || signal || self.shutdown_asked;
        self.publish_tick(&reading, !answered, last, wake_ns)?;
        if last {
            self.ended = true;
            if signal {
                return Err(StopReason::Signal);
            }
            return Ok(TickStatus::Ended);
        }
        Ok(TickStatus::Running)
    }

    /// The watchdog's verdict on tick `k` (`answered`: a fresh command came and was not
    /// dropped), with its counters and events; a miss is counted under its cause.
    pub(super) fn watch(&mut self, k: u64, answered: bool, command_dropped: bool) {
        if answered {
            let changed = self.watchdog.answered();
            if changed.controller_back {
                self.event(PlantEventKind::ControllerBack);
            }
            self.counters.answered += 1;
            if changed.safe_state_left {
                self.event(PlantEventKind::SafeStateLeft);
            }
            return;
        }
        self.counters.missed += 1;
        let facts = TickFacts {
            command_dropped,
            state_withheld: self.state_withheld,
            rejected: self.rejected,
            stale_seen: self.stale_seen,
            controller_lost: self.watchdog.controller_lost(),
            published_and_deadline_ns: (self.cfg.clock == ClockMode::Realtime)
                .then(|| (self.cur.published_ns, self.deadline(k + 1))),
        };
        MissCause::of(&facts).count(&mut self.counters);
        let entered = self.watchdog.missed();
        self.counters.max_consecutive_misses = self
            .counters
            .max_consecutive_misses
            .max(self.watchdog.consecutive_misses());
        if entered {
            self.counters.safe_state_entries += 1;
            self.event(PlantEventKind::SafeStateEntered);
        }
        // Real time needs no liveness query: the watchdog brakes whatever the cause, and the
        // query (iceoryx2 lists its nodes) would allocate in the loop.
    }

    /// Drives the backend over period `k` (the brake in the safe state, else the actuator
    /// path's command `faulted_u` or the held one), applies the kicks due at `k + 1` and reads
    /// state `k + 1`; fails when the backend is no longer healthy.
    pub(super) fn step_backend(
        &mut self,
        k: u64,
        faulted_u: Option<f64>,
    ) -> Result<Reading, StopReason> {
        let (u, stage) = match self.watchdog.drive(self.held.u, self.held.stage, faulted_u) {
            Drive::Brake => {
                self.counters.safe_state_ticks += 1;
                let reading = Reading {
                    x: self.cur.x,
                    flags: 0,
                };
                (
                    self.backend.safe_state_command(&reading, self.dt),
                    Stage::Idle as u32,
                )
            }
            Drive::Apply { u, stage } => (u, stage),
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
        Ok(reading)
    }
}
