//! What the controller process runs on each bus state: the swing-up ([`Controller`]) or the
//! excitation of a calibration run ([`crate::excite_run::ExciteRun`]). The process loop
//! (`runner`) is the same for both: the intake check, the answer, the send, the records.

use bus_types::State;

use crate::Controller;
use crate::answer::{self, Decision};
use crate::state_check::StateCheckConfig;

/// A law the controller loop can run on bus states. Every method is pure and allocation-free
/// (it runs in the steady-state loop).
pub trait BusLaw {
    /// The intake check of the bus states.
    fn state_check(&self) -> StateCheckConfig;
    /// The period the law is tuned for, s.
    fn period_s(&self) -> f64;
    /// The answer to `state`, received at `received_ns`, refused by `check` or computed by the
    /// law (`estimate_velocities`: ignore measured rates).
    fn decide(
        &mut self,
        check: &StateCheckConfig,
        estimate_velocities: bool,
        state: &State,
        received_ns: u64,
    ) -> Decision;
    /// Between states, after the answer to the last one is sent: work the law does ahead for
    /// the next one, off the deadline's path (the swing-up's foresight of its catch).
    fn foresee(&mut self) {}
    /// Whether the answers should now ask the plant to end the run (`SHUTDOWN`).
    fn ends_run(&self) -> bool {
        false
    }
    /// Back to a fresh start: the plant started over, or a new plant came.
    fn reset(&mut self);
    /// What a rehearsal needs, made once off the steady-state path (`None`: this law does not
    /// rehearse).
    fn rehearsal_scratch(&self) -> Option<Self>
    where
        Self: Sized,
    {
        None
    }
    /// Runs the law once more on its last input and puts back all it changed, so that its
    /// code and data are warm when the next state comes (`scratch` from
    /// [`Self::rehearsal_scratch`]).
    fn rehearse(&mut self, _scratch: &mut Self)
    where
        Self: Sized,
    {
    }
    /// After a run that ended as it should: whether the law's own purpose failed (why, in one
    /// line). Off the steady-state path.
    fn verdict(&self) -> Result<(), String> {
        Ok(())
    }
}

impl BusLaw for Controller {
    fn state_check(&self) -> StateCheckConfig {
        self.config().state_check
    }

    fn period_s(&self) -> f64 {
        self.config().period_s
    }

    fn decide(
        &mut self,
        check: &StateCheckConfig,
        estimate_velocities: bool,
        state: &State,
        received_ns: u64,
    ) -> Decision {
        answer::decide(check, self, estimate_velocities, state, received_ns)
    }

    fn reset(&mut self) {
        Controller::reset(self);
    }

    fn foresee(&mut self) {
        Controller::foresee(self);
    }

    fn rehearsal_scratch(&self) -> Option<Self> {
        Some(self.clone())
    }

    fn rehearse(&mut self, scratch: &mut Self) {
        Controller::rehearse(self, scratch);
    }
}
