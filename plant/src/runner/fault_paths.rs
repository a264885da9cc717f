//! Fault injection on the plant's paths: the injector set up before the run, kicks into the
//! backend, and the actuator path's verdict on the command of each tick (the sensor path is in
//! publishing, where every state goes out).

use anyhow::bail;

use super::PlantLoop;
use crate::backend::Backend;
use crate::faults::{FaultInjector, FaultSpec};

/// What the actuator path made of a tick's command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Actuated {
    /// The command to apply instead of the held one; `None` without fault injection.
    pub u: Option<f64>,
    /// The injector dropped the answer that came: the tick is a miss.
    pub dropped: bool,
}

impl<B: Backend> PlantLoop<B> {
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

    /// Kicks due at the state of seq `k`, applied to the backend before it is read.
    pub(super) fn apply_due_kicks(&mut self, k: u64) {
        let Some(f) = self.faults.as_mut() else {
            return;
        };
        while let Some((rod, rate)) = f.due_kick(k) {
            if self.backend.inject_impulse(usize::from(rod), rate) {
                self.counters.fault_kicks += 1;
            }
        }
    }

    /// The actuator path on tick `k`, every tick (so a delay is in periods): the command the
    /// plant would apply now goes in; out comes the one to apply, or nothing (dropped: the
    /// last applied command stays, and the held one goes back to what it was as the tick
    /// began).
    pub(super) fn actuator_path(&mut self, k: u64) -> Actuated {
        let Some(f) = self.faults.as_mut() else {
            return Actuated {
                u: None,
                dropped: false,
            };
        };
        match f.actuate(k, self.held.u) {
            Some(u) => {
                if self.command_delay_periods > 0 {
                    self.counters.fault_commands_delayed += 1;
                }
                Actuated {
                    u: Some(u),
                    dropped: false,
                }
            }
            None if k < self.command_delay_periods => {
                // The delay line filling: nothing was commanded that long ago.
                self.counters.fault_commands_delayed += 1;
                Actuated {
                    u: Some(0.0),
                    dropped: false,
                }
            }
            None => {
                let dropped = self.answer.is_some();
                if dropped {
                    self.held = self.held_at_tick_start;
                }
                Actuated {
                    u: Some(self.last_applied_u),
                    dropped,
                }
            }
        }
    }
}
