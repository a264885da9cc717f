//! How the plant sorts a command taken off the bus, by the driver contract of
//! `bus-types/README.md`: the answer to the newest state, a late one, or one it refuses. Pure:
//! the command, the newest state's seq and the held command's seq in, a verdict out.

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
    /// The answer, applied; `shutdown` when it asks the plant to end the run.
    Answer { shutdown: bool },
}

impl Sorted {
    /// Whether the command counts for the seq gaps and the timing histograms (it is of this
    /// contract and answers a state the plant published).
    pub fn is_read(self) -> bool {
        !matches!(self, Sorted::BadVersion | Sorted::Unexpected)
    }
}

/// Sorts `c` while the newest published state is `k` and the held command answered
/// `held_seq` (`None`: none yet).
pub fn sort(c: &Command, k: u64, held_seq: Option<u64>) -> Sorted {
    if c.contract_version != CONTRACT_VERSION {
        return Sorted::BadVersion;
    }
    if c.seq > k {
        return Sorted::Unexpected;
    }
    let hold = c.flags & CommandFlags::HOLD != 0;
    if c.seq < k {
        let newer = held_seq.is_none_or(|held| c.seq > held);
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
            sort(&command(7, 1.0, 0), 7, Some(6)),
            Sorted::Answer { shutdown: false }
        );
        assert_eq!(
            sort(&command(7, 1.0, CommandFlags::SHUTDOWN), 7, Some(6)),
            Sorted::Answer { shutdown: true }
        );
        assert_eq!(
            sort(&command(7, 1.0, CommandFlags::HOLD), 7, Some(6)),
            Sorted::Hold
        );
        assert_eq!(
            sort(&command(7, f64::NAN, 0), 7, Some(6)),
            Sorted::NonFinite
        );
        assert_eq!(
            sort(&command(7, f64::INFINITY, 0), 7, None),
            Sorted::NonFinite
        );
        // A duplicate of the answer (the same seq again) is the answer again.
        assert_eq!(
            sort(&command(7, 2.0, 0), 7, Some(7)),
            Sorted::Answer { shutdown: false }
        );
    }

    #[test]
    fn a_stale_command_replaces_the_held_one_only_when_newer_and_usable() {
        let late = |replaces_held| Sorted::Late { replaces_held };
        assert_eq!(sort(&command(5, 1.0, 0), 7, Some(4)), late(true));
        assert_eq!(sort(&command(5, 1.0, 0), 7, None), late(true));
        // A duplicate of the held command, or an older one, replaces nothing.
        assert_eq!(sort(&command(5, 1.0, 0), 7, Some(5)), late(false));
        assert_eq!(sort(&command(3, 1.0, 0), 7, Some(5)), late(false));
        // Newer but unusable.
        assert_eq!(
            sort(&command(6, 1.0, CommandFlags::HOLD), 7, Some(5)),
            late(false)
        );
        assert_eq!(sort(&command(6, f64::NAN, 0), 7, Some(5)), late(false));
    }

    #[test]
    fn commands_of_another_contract_or_from_the_future_are_not_read() {
        let mut other = command(7, 1.0, 0);
        other.contract_version = CONTRACT_VERSION + 1;
        assert_eq!(sort(&other, 7, None), Sorted::BadVersion);
        assert!(!Sorted::BadVersion.is_read());
        assert_eq!(sort(&command(8, 1.0, 0), 7, None), Sorted::Unexpected);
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
