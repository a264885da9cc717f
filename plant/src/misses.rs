//! Why a tick went without a fresh command: the plant's seven miss causes, decided from what
//! the tick saw (pure: no bus, no clock; the times it compares are passed in).
//!
//! One cause per missed tick, the first that applies in the order of [`MissCause`]: a cause the
//! plant made itself (a fault it injected) before one the controller made, and a late plant
//! before the plain absence of a command.

use crate::runtime::timing::PlantCounters;

/// What one tick saw of its answer, for a tick that got none it could apply.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TickFacts {
    /// The actuator path's fault injection dropped the answer that came.
    pub command_dropped: bool,
    /// The sensor path's fault injection withheld the state: no answer was expected.
    pub state_withheld: bool,
    /// The answer came but was refused (HOLD, a non-finite `u`).
    pub rejected: bool,
    /// A command for an older state came in the tick's window.
    pub stale_seen: bool,
    /// The controller is known to be gone (lockstep liveness).
    pub controller_lost: bool,
    /// Real time: when the state that opened the tick was published, and the deadline that
    /// closed it, ns; `None` in lockstep, which has no deadline.
    pub published_and_deadline_ns: Option<(u64, u64)>,
}

/// Why a tick was missed, in the order the causes are tried.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissCause {
    /// The answer came and the fault injector dropped it.
    CommandDropped,
    /// The fault injector withheld the state, so nothing could answer it.
    StateWithheld,
    /// The answer was a HOLD or carried a non-finite `u`.
    Rejected,
    /// Only a command for an older state came.
    StaleCommand,
    /// The controller is gone.
    PeerAbsent,
    /// The plant published the state at or after the deadline it should have been answered by.
    TickLate,
    /// Nothing came.
    NoCommand,
}

impl MissCause {
    /// Every cause, in the order they are tried.
    pub const ALL: [MissCause; 7] = [
        MissCause::CommandDropped,
        MissCause::StateWithheld,
        MissCause::Rejected,
        MissCause::StaleCommand,
        MissCause::PeerAbsent,
        MissCause::TickLate,
        MissCause::NoCommand,
    ];

    /// The cause of a missed tick with `facts`.
    pub fn of(facts: &TickFacts) -> Self {
        if facts.command_dropped {
            MissCause::CommandDropped
        } else if facts.state_withheld {
            MissCause::StateWithheld
        } else if facts.rejected {
            MissCause::Rejected
        } else if facts.stale_seen {
            MissCause::StaleCommand
        } else if facts.controller_lost {
            MissCause::PeerAbsent
        } else if facts
            .published_and_deadline_ns
            .is_some_and(|(published, deadline)| published >= deadline)
        {
            MissCause::TickLate
        } else {
            MissCause::NoCommand
        }
    }

    /// Counts one miss of this cause in `counters` (its own counter only; `missed` is the
    /// caller's).
    pub fn count(self, counters: &mut PlantCounters) {
        let counter = match self {
            MissCause::CommandDropped => &mut counters.fault_commands_dropped,
            MissCause::StateWithheld => &mut counters.missed_state_dropped,
            MissCause::Rejected => &mut counters.missed_rejected,
            MissCause::StaleCommand => &mut counters.missed_stale_command,
            MissCause::PeerAbsent => &mut counters.missed_peer_absent,
            MissCause::TickLate => &mut counters.missed_tick_late,
            MissCause::NoCommand => &mut counters.missed_no_command,
        };
        *counter += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Facts that make exactly `cause` (and every cause after it) apply.
    fn facts_for(cause: MissCause) -> TickFacts {
        let from = MissCause::ALL.iter().position(|c| *c == cause).unwrap();
        let on = |c: MissCause| MissCause::ALL.iter().position(|x| *x == c).unwrap() >= from;
        TickFacts {
            command_dropped: on(MissCause::CommandDropped),
            state_withheld: on(MissCause::StateWithheld),
            rejected: on(MissCause::Rejected),
            stale_seen: on(MissCause::StaleCommand),
            controller_lost: on(MissCause::PeerAbsent),
            published_and_deadline_ns: if on(MissCause::TickLate) {
                Some((2_000_000, 2_000_000))
            } else {
                Some((1_000_000, 2_000_000))
            },
        }
    }

    #[test]
    fn each_cause_wins_over_every_later_one() {
        for cause in MissCause::ALL {
            assert_eq!(MissCause::of(&facts_for(cause)), cause, "{cause:?}");
        }
    }

    #[test]
    fn nothing_seen_is_no_command() {
        assert_eq!(MissCause::of(&TickFacts::default()), MissCause::NoCommand);
    }

    #[test]
    fn a_plant_late_only_in_real_time_and_only_at_or_past_the_deadline() {
        let late = |published: u64| TickFacts {
            published_and_deadline_ns: Some((published, 5_000)),
            ..TickFacts::default()
        };
        assert_eq!(MissCause::of(&late(4_999)), MissCause::NoCommand);
        assert_eq!(MissCause::of(&late(5_000)), MissCause::TickLate);
        assert_eq!(MissCause::of(&late(9_000)), MissCause::TickLate);
        // Lockstep has no deadline: however late, a silent tick is no command.
        assert_eq!(
            MissCause::of(&TickFacts {
                published_and_deadline_ns: None,
                ..TickFacts::default()
            }),
            MissCause::NoCommand
        );
    }

    #[test]
    fn each_cause_moves_its_own_counter_only() {
        let mut seen = Vec::new();
        for cause in MissCause::ALL {
            let mut c = PlantCounters::default();
            cause.count(&mut c);
            let moved = [
                c.fault_commands_dropped,
                c.missed_state_dropped,
                c.missed_rejected,
                c.missed_stale_command,
                c.missed_peer_absent,
                c.missed_tick_late,
                c.missed_no_command,
            ];
            assert_eq!(moved.iter().sum::<u64>(), 1, "{cause:?}");
            assert_eq!(c.missed, 0, "missed is the caller's to count");
            seen.push(moved.iter().position(|n| *n == 1).unwrap());
        }
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), 7, "seven causes, seven counters");
    }
}
