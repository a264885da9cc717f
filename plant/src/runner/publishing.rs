//! Publishing a state: its flags, the sensor path's faults, the report of the command
//! applied, the send, and the record of the tick.

use bus_types::{CONTRACT_VERSION, State, StateFlags};

use super::{ClockMode, PlantLoop, StopReason};
use crate::backend::{Backend, Reading};
use crate::faults::Sensed;
use crate::model::StateVector;
use crate::recording::Entry;
use crate::runtime::timing::{Metric, monotonic_ns};

impl<B: Backend> PlantLoop<B> {
    /// The flags of a published state: the backend's, then the loop's. Every state goes out
    /// through here, so this is the one place the sensor path's encoders clear
    /// VELOCITIES_VALID when they measure positions only.
    pub(super) fn state_flags(&self, reading: &Reading, missed: bool) -> u32 {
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
        if self.watchdog.in_safe_state() {
            flags |= StateFlags::SAFE_STATE;
        }
        flags
    }

    pub(super) fn publish(
        &mut self,
        reading: &Reading,
        flags: u32,
        wake_ns: u64,
    ) -> anyhow::Result<()> {
        let k = self.k;
        let t_sampled = monotonic_ns();
        let mut state = State::zeroed();
        state.contract_version = CONTRACT_VERSION;
        state.flags = flags;
        state.seq = k;
        state.plant_time_s = k as f64 * self.dt;
        state.t_sampled_ns = t_sampled;
        state.x = reading.x;
        let withheld = self.sensor_path(reading, &mut state);
        self.state_withheld = withheld;
        if k > 0 {
            // What the drive was given: the command within the actuator's limit.
            let u_max = self.cfg.limits.u_max;
            state.u_applied = self.prev_u.clamp(-u_max, u_max);
            state.command_seq_applied = if self.watchdog.in_safe_state() {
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

    /// The sensor path's faults on state `state.seq`: the bus sees the faulted sample (the log
    /// keeps the truth). True when the state is withheld; the last state always goes out, as
    /// it ends the controller's run.
    fn sensor_path(&mut self, reading: &Reading, state: &mut State) -> bool {
        let Some(f) = self.faults.as_mut() else {
            return false;
        };
        match f.sense(state.seq, &StateVector::from_column_slice(&reading.x)) {
            Sensed::Publish { tick, x } => {
                let mut sensed = [0.0; 6];
                sensed.copy_from_slice(x.as_slice());
                if sensed != reading.x {
                    self.counters.fault_states_altered += 1;
                }
                state.x = sensed;
                // The time the sample was taken: older than seq's time when delayed.
                state.plant_time_s = tick as f64 * self.dt;
                false
            }
            Sensed::Drop => state.flags & StateFlags::END_OF_RUN == 0,
        }
    }

    /// Publishes the state `reading` that ends a tick woken at `wake_ns` (`missed`: the tick
    /// had no fresh command; `last`: it carries END_OF_RUN), then the tick's own timing and,
    /// once per interval, the histograms and the progress note.
    pub(super) fn publish_tick(
        &mut self,
        reading: &Reading,
        missed: bool,
        last: bool,
        wake_ns: u64,
    ) -> Result<(), StopReason> {
        let mut flags = self.state_flags(reading, missed);
        if last {
            flags |= StateFlags::END_OF_RUN;
        }
        self.publish(reading, flags, wake_ns)
            .map_err(StopReason::Failed)?;
        self.rec
            .record_span(Metric::PlantStep, wake_ns, self.cur.published_ns);
        // Before the progress note: a summary on disk then promises the intervals before it.
        self.rec.rotate_due(wake_ns);
        self.send_progress(wake_ns);
        Ok(())
    }
}
