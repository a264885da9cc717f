//! The controller's answer to one state, decided without the bus or the clock: the intake
//! check ([`StateCheckConfig::check`], at the receive time passed in), the law, the guard on
//! its output, and what each outcome counts. `controller run` wraps it with the receive, the
//! timestamps and the send.

use bus_types::{Command, CommandFlags, HoldReason, Stage, State, StateFlags};
use plant::runtime::timing::ControllerCounters;

use crate::state_check::{Refusal, StateCheckConfig};
use crate::{ControlOutput, Controller, Measurement};

/// What the controller answers a state with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// HOLD with `u = 0`: the state was refused (`refusal`), or the law gave no usable
    /// command (`refusal` is `None`, the reason [`HoldReason::ControllerFault`]).
    Hold {
        reason: HoldReason,
        refusal: Option<Refusal>,
    },
    /// The law's command, within the actuator limit.
    Command {
        u: f64,
        stage: Stage,
        velocities_estimated: bool,
    },
}

/// The measurement the law gets from `state`: measured rates are used unless the plant says
/// they are invalid or `estimate_velocities` asks to ignore them.
pub fn measurement(state: &State, estimate_velocities: bool) -> Measurement {
    let measured = state.flags & StateFlags::VELOCITIES_VALID != 0;
    Measurement {
        t: state.plant_time_s,
        x: state.x,
        velocities_valid: measured && !estimate_velocities,
    }
}

/// Decides the answer to `state`, received at `received_ns`: refused by `check`, or run
/// through `controller`'s law (which is then stepped) and guarded by [`guard`].
pub fn decide(
    check: &StateCheckConfig,
    controller: &mut Controller,
    estimate_velocities: bool,
    state: &State,
    received_ns: u64,
) -> Decision {
    match check.check(state, received_ns) {
        Err(refusal) => refused(refusal),
        Ok(()) => {
            let u_max = controller.config().u_max;
            guard(
                &controller.step(&measurement(state, estimate_velocities)),
                u_max,
            )
        }
    }
}

/// The HOLD answering a state refused for `refusal`.
pub fn refused(refusal: Refusal) -> Decision {
    Decision::Hold {
        reason: refusal.hold_reason(),
        refusal: Some(refusal),
    }
}

/// The guard between the law and the bus: a non-finite output becomes a HOLD (the plant never
/// gets a non-finite command from us), a finite one is clamped to `u_max`. [`Controller::step`]
/// already clamps and zeroes a non-finite result, so with it both are no-ops; the guard holds
/// for any law.
pub fn guard(out: &ControlOutput, u_max: f64) -> Decision {
    if !out.u.is_finite() {
        return Decision::Hold {
            reason: HoldReason::ControllerFault,
            refusal: None,
        };
    }
    Decision::Command {
        u: out.u.clamp(-u_max, u_max),
        stage: out.stage,
        velocities_estimated: out.velocities_estimated,
    }
}

impl Decision {
    /// The law ran for this state (its time goes into the control-law histogram).
    pub fn law_ran(&self) -> bool {
        !matches!(
            self,
            Decision::Hold {
                refusal: Some(_),
                ..
            }
        )
    }

    /// The state was refused for what it says (another contract, a non-finite or out-of-range
    /// value), so its flags are not acted on either: an END_OF_RUN in it does not end the run.
    /// A stale state is only old: its flags stand.
    pub fn distrusts_flags(&self) -> bool {
        matches!(
            self,
            Decision::Hold {
                refusal: Some(Refusal::BadVersion | Refusal::NonFinite | Refusal::OutOfRange),
                ..
            }
        )
    }

    /// Counts the decision: a refusal under its cause, every HOLD, every state answered.
    pub fn count(&self, c: &mut ControllerCounters) {
        match self {
            Decision::Hold { refusal, .. } => {
                match refusal {
                    Some(Refusal::BadVersion) => c.bad_version_states += 1,
                    Some(Refusal::NonFinite) => c.non_finite_states += 1,
                    Some(Refusal::OutOfRange) => c.out_of_range_states += 1,
                    Some(Refusal::Stale) => c.stale_states += 1,
                    None => {}
                }
                c.hold_commands += 1;
            }
            Decision::Command { .. } => c.states_answered += 1,
        }
    }

    /// The command answering `state` (received at `received_ns`, decided by
    /// `t_computed_ns`); `t_published_ns` is the sender's to stamp.
    pub fn command(&self, state: &State, received_ns: u64, t_computed_ns: u64) -> Command {
        let mut command = Command::zeroed();
        command.seq = state.seq;
        command.t_state_sampled_ns = state.t_sampled_ns;
        command.t_state_published_ns = state.t_published_ns;
        command.t_state_received_ns = received_ns;
        command.t_computed_ns = t_computed_ns;
        match *self {
            Decision::Hold { reason, .. } => {
                command.flags = CommandFlags::HOLD;
                command.hold_reason = reason as u32;
                command.u = 0.0;
                command.stage = Stage::Idle as u32;
            }
            Decision::Command {
                u,
                stage,
                velocities_estimated,
            } => {
                command.u = u;
                command.stage = stage as u32;
                if velocities_estimated {
                    command.flags |= CommandFlags::VELOCITIES_ESTIMATED;
                }
            }
        }
        command
    }
}

#[cfg(test)]
mod tests {
    use bus_types::CONTRACT_VERSION;

    use super::*;

    /// A real-time state `seq` hanging at rest, sampled at 1 s, velocities measured.
    fn state(seq: u64) -> State {
        let mut s = State::zeroed();
        s.contract_version = CONTRACT_VERSION;
        s.seq = seq;
        s.plant_time_s = seq as f64 * 1e-3;
        s.flags = StateFlags::VELOCITIES_VALID;
        s.x = plant::model::HANGING;
        s.t_sampled_ns = 1_000_000_000;
        s.t_published_ns = 1_000_001_000;
        s
    }

    const FRESH_NS: u64 = 1_000_010_000;

    fn decide_one(s: &State, received_ns: u64) -> (Decision, ControllerCounters) {
        let mut ctl = Controller::default();
        let check = ctl.config().state_check;
        let d = decide(&check, &mut ctl, false, s, received_ns);
        let mut c = ControllerCounters::default();
        d.count(&mut c);
        (d, c)
    }

    #[test]
    fn a_good_state_is_answered_by_the_law_within_the_limit() {
        let s = state(3);
        let (d, c) = decide_one(&s, FRESH_NS);
        let Decision::Command { u, .. } = d else {
            panic!("answered: {d:?}");
        };
        assert!(u.is_finite() && u.abs() <= Controller::default().config().u_max);
        assert!(d.law_ran());
        assert_eq!((c.states_answered, c.hold_commands), (1, 0));
        let cmd = d.command(&s, FRESH_NS, FRESH_NS + 5);
        assert_eq!(cmd.seq, 3);
        assert_eq!(cmd.flags & CommandFlags::HOLD, 0);
        assert_eq!(cmd.t_state_sampled_ns, s.t_sampled_ns);
        assert_eq!(cmd.t_state_published_ns, s.t_published_ns);
        assert_eq!(cmd.t_state_received_ns, FRESH_NS);
        assert_eq!(cmd.t_computed_ns, FRESH_NS + 5);
        assert_eq!(cmd.t_published_ns, 0, "the sender stamps it");
    }

    #[test]
    fn the_law_gives_the_same_answer_as_a_direct_step() {
        let s = state(0);
        let mut direct = Controller::default();
        let out = direct.step(&measurement(&s, false));
        let (d, _) = decide_one(&s, FRESH_NS);
        assert_eq!(
            d,
            Decision::Command {
                u: out.u,
                stage: out.stage,
                velocities_estimated: out.velocities_estimated
            }
        );
    }

    #[test]
    fn each_refusal_holds_with_its_reason_and_its_counter() {
        let mut other = state(1);
        other.contract_version = CONTRACT_VERSION + 1;
        let mut nan = state(1);
        nan.x[2] = f64::NAN;
        let mut far = state(1);
        far.x[0] = 50.0;
        let fresh = state(1);
        let cases = [
            (other, FRESH_NS, HoldReason::ContractVersion),
            (nan, FRESH_NS, HoldReason::NonFinite),
            (far, FRESH_NS, HoldReason::OutOfRange),
            // Received 10 s after it was sampled, in real time.
            (fresh, 11_000_000_000, HoldReason::Stale),
        ];
        for (s, received, reason) in cases {
            let (d, c) = decide_one(&s, received);
            assert!(
                matches!(d, Decision::Hold { reason: r, refusal: Some(_) } if r == reason),
                "{reason:?}: {d:?}"
            );
            assert!(!d.law_ran());
            // What a state says is distrusted whole; a stale one is only old.
            assert_eq!(
                d.distrusts_flags(),
                reason != HoldReason::Stale,
                "{reason:?}"
            );
            let refused =
                c.bad_version_states + c.non_finite_states + c.out_of_range_states + c.stale_states;
            assert_eq!((refused, c.hold_commands, c.states_answered), (1, 1, 0));
            let cmd = d.command(&s, received, received);
            assert_eq!(cmd.flags, CommandFlags::HOLD);
            assert_eq!(cmd.hold_reason, reason as u32);
            assert_eq!((cmd.u, cmd.stage), (0.0, Stage::Idle as u32));
        }
    }

    #[test]
    fn a_stale_lockstep_state_is_not_refused() {
        let mut s = state(1);
        s.flags |= StateFlags::LOCKSTEP;
        let (d, _) = decide_one(&s, 11_000_000_000);
        assert!(matches!(d, Decision::Command { .. }), "{d:?}");
    }

    #[test]
    fn estimated_velocities_are_flagged_on_the_command() {
        let mut s = state(1);
        s.flags &= !StateFlags::VELOCITIES_VALID;
        let (d, _) = decide_one(&s, FRESH_NS);
        let cmd = d.command(&s, FRESH_NS, FRESH_NS);
        assert_ne!(cmd.flags & CommandFlags::VELOCITIES_ESTIMATED, 0);
        assert!(!measurement(&state(1), true).velocities_valid);
        assert!(measurement(&state(1), false).velocities_valid);
    }

    #[test]
    fn the_guard_holds_a_non_finite_output_and_clamps_a_large_one() {
        let out = |u| ControlOutput {
            u,
            stage: Stage::Balance,
            velocities_estimated: false,
        };
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let d = guard(&out(bad), 10.0);
            assert_eq!(
                d,
                Decision::Hold {
                    reason: HoldReason::ControllerFault,
                    refusal: None
                }
            );
            assert!(d.law_ran());
            let mut c = ControllerCounters::default();
            d.count(&mut c);
            assert_eq!((c.hold_commands, c.states_answered), (1, 0));
        }
        assert_eq!(
            guard(&out(25.0), 10.0),
            Decision::Command {
                u: 10.0,
                stage: Stage::Balance,
                velocities_estimated: false
            }
        );
        assert_eq!(
            guard(&out(-25.0), 10.0),
            Decision::Command {
                u: -10.0,
                stage: Stage::Balance,
                velocities_estimated: false
            }
        );
    }
}
