//! How the plant sorts a command taken off the bus, by the driver contract of
//! `bus-types/README.md`: the answer to the newest state (or, over a link slower than the
//! period, to one at most the stated age older), a late one, or one it refuses. Pure: the
//! command, the newest state's seq, the held command's seq and the age in, a verdict out.

use bus_types::{CONTRACT_VERSION, Command, CommandFlags};

/// What a command is to the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sorted {
    /// Another contract version: not read further.
    BadVersion,
    /// For a state not yet published: not read further.
    Unexpected,
    /// For an older state: the tick stays a miss, but a late command newer than the held one
    /// (and usable: no HOLD, a finite `u`) replaces it, since it is the freshest the plant has.
    Late { replaces_held: bool },
    /// The answer, with HOLD: refused.
    Hold,
    /// The answer, with a non-finite `u`: refused.
    NonFinite,
    /// The answer, applied; `shutdown` when it asks the plant to end the run. `aged`: it
    /// answers an older state within the accepted age.
    Answer { shutdown: bool, aged: bool },
}

impl Sorted {
    /// Whether the command counts for the seq gaps and the timing histograms (it is of this
    /// contract and answers a state the plant published).
    pub fn is_read(self) -> bool {
        !matches!(self, Sorted::BadVersion | Sorted::Unexpected)
    }
}

/// Sorts `c` while the newest published state is `k`, the held command answered `held_seq`
/// (`None`: none yet) and answers to states up to `max_age` periods older than `k` count (0:
/// only the answer to `k`). An aged answer must be newer than the held command: the same
/// command taken twice answers one period, not two.
pub fn sort(c: &Command, k: u64, held_seq: Option<u64>, max_age: u64) -> Sorted {
    if c.contract_version != CONTRACT_VERSION {
        return Sorted::BadVersion;
    }
    if c.seq > k {
        return Sorted::Unexpected;
    }
    let hold = c.flags & CommandFlags::HOLD != 0;
    let newer = held_seq.is_none_or(|held| c.seq > held);
    let aged = c.seq < k;
    if aged && (k - c.seq > max_age || !newer) {
        return Sorted::Late {
            replaces_held: newer && !hold && c.u.is_finite(),
        };
    }
    if hold {
        Sorted::Hold
    } else if !c.u.is_finite() {
        Sorted::NonFinite
    } else {
        Sorted::Answer {
            shutdown: c.flags & CommandFlags::SHUTDOWN != 0,
            aged,
        }
    }
}

/// The command seqs skipped between the newest seen (`last`) and `seq`.
pub fn seq_gap(last: Option<u64>, seq: u64) -> u64 {
    match last {
        Some(last) if seq > last + 1 => seq - last - 1,
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(seq: u64, u: f64, flags: u32) -> Command {
        let mut c = Command::zeroed();
        c.contract_version = CONTRACT_VERSION;
        c.seq = seq;
        c.u = u;
        c.flags = flags;
        c
    }

    #[test]
    fn the_answer_to_the_newest_state_is_applied_or_refused() {
        assert_eq!(
            sort(&command(7, 1.0, 0), 7, Some(6), 0),
            Sorted::Answer {
                shutdown: false,
                aged: false
            }
        );
        assert_eq!(
            sort(&command(7, 1.0, CommandFlags::SHUTDOWN), 7, Some(6), 0),
            Sorted::Answer {
                shutdown: true,
                aged: false
            }
        );
        assert_eq!(
            sort(&command(7, 1.0, CommandFlags::HOLD), 7, Some(6), 0),
            Sorted::Hold
        );
        assert_eq!(
            sort(&command(7, f64::NAN, 0), 7, Some(6), 0),
            Sorted::NonFinite
        );
        assert_eq!(
            sort(&command(7, f64::INFINITY, 0), 7, None, 0),
            Sorted::NonFinite
        );
        // A duplicate of the answer (the same seq again) is the answer again.
        assert_eq!(
            sort(&command(7, 2.0, 0), 7, Some(7), 0),
            Sorted::Answer {
                shutdown: false,
                aged: false
            }
        );
    }

    #[test]
    fn a_stale_command_replaces_the_held_one_only_when_newer_and_usable() {
        let late = |replaces_held| Sorted::Late { replaces_held };
        assert_eq!(sort(&command(5, 1.0, 0), 7, Some(4), 0), late(true));
        assert_eq!(sort(&command(5, 1.0, 0), 7, None, 0), late(true));
        // A duplicate of the held command, or an older one, replaces nothing.
        assert_eq!(sort(&command(5, 1.0, 0), 7, Some(5), 0), late(false));
        assert_eq!(sort(&command(3, 1.0, 0), 7, Some(5), 0), late(false));
        // Newer but unusable.
        assert_eq!(
            sort(&command(6, 1.0, CommandFlags::HOLD), 7, Some(5), 0),
            late(false)
        );
        assert_eq!(sort(&command(6, f64::NAN, 0), 7, Some(5), 0), late(false));
    }

    #[test]
    fn within_the_age_the_answer_to_an_older_state_counts_once() {
        let aged = Sorted::Answer {
            shutdown: false,
            aged: true,
        };
        // A link with a round trip of two periods: the answer to state 5 while 7 is the newest.
        assert_eq!(sort(&command(5, 1.0, 0), 7, Some(4), 2), aged);
        assert_eq!(sort(&command(5, 1.0, 0), 7, None, 2), aged);
        // Older than the age: late, as with no age.
        assert_eq!(
            sort(&command(4, 1.0, 0), 7, Some(3), 2),
            Sorted::Late {
                replaces_held: true
            }
        );
        // Taken already (the held one), or older than it: it answers no second period.
        assert_eq!(
            sort(&command(5, 1.0, 0), 7, Some(5), 2),
            Sorted::Late {
                replaces_held: false
            }
        );
        assert_eq!(
            sort(&command(5, 1.0, 0), 7, Some(6), 2),
            Sorted::Late {
                replaces_held: false
            }
        );
        // Within the age, refused as the answer to k would be.
        assert_eq!(
            sort(&command(6, 1.0, CommandFlags::HOLD), 7, Some(5), 2),
            Sorted::Hold
        );
        assert_eq!(
            sort(&command(6, f64::NAN, 0), 7, Some(5), 2),
            Sorted::NonFinite
        );
        // The answer to k itself is never aged.
        assert_eq!(
            sort(&command(7, 1.0, 0), 7, Some(5), 2),
            Sorted::Answer {
                shutdown: false,
                aged: false
            }
        );
    }

    #[test]
    fn commands_of_another_contract_or_from_the_future_are_not_read() {
        let mut other = command(7, 1.0, 0);
        other.contract_version = CONTRACT_VERSION + 1;
        assert_eq!(sort(&other, 7, None, 0), Sorted::BadVersion);
        assert!(!Sorted::BadVersion.is_read());
        assert_eq!(sort(&command(8, 1.0, 0), 7, None, 0), Sorted::Unexpected);
        assert!(!Sorted::Unexpected.is_read());
        assert!(
            Sorted::Late {
                replaces_held: false
            }
            .is_read()
        );
        assert!(Sorted::Hold.is_read());
    }

    #[test]
    fn gaps_count_the_seqs_skipped() {
        assert_eq!(seq_gap(None, 9), 0);
        assert_eq!(seq_gap(Some(3), 4), 0);
        assert_eq!(seq_gap(Some(3), 3), 0);
        assert_eq!(seq_gap(Some(3), 1), 0);
        assert_eq!(seq_gap(Some(3), 7), 3);
    }
}
