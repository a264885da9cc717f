//! The plant's watchdog: when missed periods put the plant in its safe state (brake the cart to
//! rest), when fresh answers take it out, and how a lockstep plant paces itself while its
//! controller is gone. Pure: no bus, no clock; every time is a `u64` of nanoseconds the caller
//! passes in, so a test drives it with a fake clock.
//!
//! * `periods` consecutive misses enter the safe state.
//! * Leaving it takes `periods` answers with no outage of `periods` misses in between; a
//!   single late answer (a host stall) does not start the count over.
//! * A controller found gone (lockstep only: real time brakes on the misses alone) makes the
//!   plant tick at its own period from then on; the first answer brings it back.

/// What an answered tick changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Answered {
    /// The controller had been found gone and answers again.
    pub controller_back: bool,
    /// The answer was the last one the safe state waited for.
    pub safe_state_left: bool,
}

/// What the plant drives over the next period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// The safe state: the backend's brake, stage Idle.
    Brake,
    /// A command: the one the actuator path gave, or the held one.
    Apply { u: f64, stage: u32 },
}

/// The controller was found gone at `since_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Lost {
    since_ns: u64,
    /// The next paced deadline, ns.
    next_ns: u64,
}

/// The watchdog's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Watchdog {
    periods: u64,
    consecutive_misses: u64,
    safe: bool,
    fresh_in_safe: u64,
    lost: Option<Lost>,
}

impl Watchdog {
    /// A watchdog that trips after `periods` consecutive misses (at least 1).
    pub fn new(periods: u64) -> Self {
        Self {
            periods: periods.max(1),
            consecutive_misses: 0,
            safe: false,
            fresh_in_safe: 0,
            lost: None,
        }
    }

    /// The plant is in its safe state.
    pub fn in_safe_state(&self) -> bool {
        self.safe
    }

    /// Misses since the last answer.
    pub fn consecutive_misses(&self) -> u64 {
        self.consecutive_misses
    }

    /// The controller is known to be gone.
    pub fn controller_lost(&self) -> bool {
        self.lost.is_some()
    }

    /// A tick answered by a fresh command.
    pub fn answered(&mut self) -> Answered {
        let controller_back = self.lost.take().is_some();
        self.consecutive_misses = 0;
        let mut safe_state_left = false;
        if self.safe {
            self.fresh_in_safe += 1;
            if self.fresh_in_safe >= self.periods {
                self.safe = false;
                safe_state_left = true;
            }
        }
        Answered {
            controller_back,
            safe_state_left,
        }
    }

    /// A tick without a fresh command; true when it entered the safe state.
    pub fn missed(&mut self) -> bool {
        self.consecutive_misses += 1;
        let tripped = self.consecutive_misses >= self.periods;
        if tripped {
            // An outage as long as the watchdog: the answers counted towards leaving are void.
            self.fresh_in_safe = 0;
        }
        if tripped && !self.safe {
            self.safe = true;
            return true;
        }
        false
    }

    /// What to drive over the next period: the brake in the safe state, else the actuator
    /// path's command (`faulted_u`, when fault injection is on) or the held one.
    pub fn drive(&self, held_u: f64, held_stage: u32, faulted_u: Option<f64>) -> Drive {
        if self.safe {
            Drive::Brake
        } else {
            Drive::Apply {
                u: faulted_u.unwrap_or(held_u),
                stage: held_stage,
            }
        }
    }

    /// The controller was found gone at `now_ns`: the plant paces itself at `period_ns` from
    /// here until an answer comes.
    pub fn lose_controller(&mut self, now_ns: u64, period_ns: u64) {
        self.lost = Some(Lost {
            since_ns: now_ns,
            next_ns: now_ns + period_ns,
        });
    }

    /// While the controller is gone: the deadline of this tick, one period after the last
    /// (after a stall, from `now_ns` rather than racing through the missed periods); `None`
    /// while it is not gone.
    pub fn paced_deadline(&mut self, now_ns: u64, period_ns: u64) -> Option<u64> {
        let lost = self.lost.as_mut()?;
        let deadline = lost.next_ns.max(now_ns);
        lost.next_ns = deadline + period_ns;
        Some(deadline)
    }

    /// While the controller is gone: it has been gone for `timeout_ns` or more at `now_ns`.
    pub fn lost_for_at_least(&self, now_ns: u64, timeout_ns: u64) -> bool {
        self.lost
            .is_some_and(|l| now_ns.saturating_sub(l.since_ns) >= timeout_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: u64 = 1_000_000;

    /// Drives `wd` through `pattern` ('a' answered, 'm' missed); returns the ticks (0-based)
    /// at which the safe state was entered and left.
    fn drive(wd: &mut Watchdog, pattern: &str) -> (Vec<usize>, Vec<usize>) {
        let (mut entered, mut left) = (Vec::new(), Vec::new());
        for (i, c) in pattern.chars().enumerate() {
            match c {
                'a' => {
                    if wd.answered().safe_state_left {
                        left.push(i);
                    }
                }
                'm' => {
                    if wd.missed() {
                        entered.push(i);
                    }
                }
                _ => unreachable!(),
            }
        }
        (entered, left)
    }

    #[test]
    fn enters_the_safe_state_at_the_nth_consecutive_miss_and_brakes() {
        let mut wd = Watchdog::new(3);
        let (entered, _) = drive(&mut wd, "ammamm");
        assert!(
            entered.is_empty(),
            "two misses, an answer, two misses: no trip"
        );
        assert!(!wd.in_safe_state());
        assert_eq!(wd.drive(0.5, 2, None), Drive::Apply { u: 0.5, stage: 2 });
        assert_eq!(
            wd.drive(0.5, 2, Some(-1.0)),
            Drive::Apply { u: -1.0, stage: 2 }
        );
        let (entered, _) = drive(&mut wd, "m");
        assert_eq!(entered, vec![0]);
        assert!(wd.in_safe_state());
        assert_eq!(wd.consecutive_misses(), 3);
        assert_eq!(wd.drive(0.5, 2, Some(-1.0)), Drive::Brake);
        // Further misses stay in it without entering again.
        let (entered, _) = drive(&mut wd, "mmmm");
        assert!(entered.is_empty());
        assert!(wd.in_safe_state());
    }

    #[test]
    fn leaves_after_as_many_answers_as_the_watchdog_and_a_single_miss_does_not_restart() {
        let mut wd = Watchdog::new(4);
        let (entered, left) = drive(&mut wd, "mmmm" /* trips at 3 */);
        assert_eq!((entered, left), (vec![3], vec![]));
        // Two answers, one stray miss, two answers: four answers, left at the fourth.
        let (entered, left) = drive(&mut wd, "aamaa");
        assert_eq!((entered, left), (vec![], vec![4]));
        assert!(!wd.in_safe_state());
    }

    #[test]
    fn an_outage_as_long_as_the_watchdog_voids_the_answers_counted() {
        let mut wd = Watchdog::new(2);
        drive(&mut wd, "mm");
        assert!(wd.in_safe_state());
        // One answer, then two misses (a second outage): the count starts over.
        let (entered, left) = drive(&mut wd, "amm");
        assert_eq!(
            (entered, left),
            (vec![], vec![]),
            "already safe: no new entry"
        );
        let (_, left) = drive(&mut wd, "a");
        assert!(left.is_empty(), "one answer since the outage is not enough");
        let (_, left) = drive(&mut wd, "a");
        assert_eq!(left, vec![0]);
    }

    #[test]
    fn a_watchdog_of_one_trips_on_every_first_miss() {
        let mut wd = Watchdog::new(1);
        let (entered, left) = drive(&mut wd, "mamam");
        assert_eq!((entered, left), (vec![0, 2, 4], vec![1, 3]));
    }

    #[test]
    fn a_lost_controller_paces_the_plant_until_an_answer_brings_it_back() {
        let mut wd = Watchdog::new(3);
        assert_eq!(wd.paced_deadline(5, PERIOD), None, "not lost: no pacing");
        // Found gone at t = 10 ms: one period per tick from then on, on a fake clock.
        let t0 = 10 * PERIOD;
        wd.lose_controller(t0, PERIOD);
        assert!(wd.controller_lost());
        let mut now = t0;
        for i in 1..=3 {
            let deadline = wd.paced_deadline(now, PERIOD).unwrap();
            assert_eq!(deadline, t0 + i * PERIOD);
            now = deadline; // the wait ends on time
            wd.missed();
        }
        assert!(
            wd.in_safe_state(),
            "the misses while gone trip the watchdog"
        );
        // A stall of 50 periods: the next deadline is now, not a burst of overdue ones.
        now += 50 * PERIOD;
        assert_eq!(wd.paced_deadline(now, PERIOD), Some(now));
        assert_eq!(wd.paced_deadline(now, PERIOD), Some(now + PERIOD));
        // The peer timeout counts from the loss.
        let timeout = 100 * PERIOD;
        assert!(!wd.lost_for_at_least(t0 + timeout - 1, timeout));
        assert!(wd.lost_for_at_least(t0 + timeout, timeout));
        // A fresh answer: the controller is back, the safe state waits for two more.
        let back = wd.answered();
        assert_eq!(
            back,
            Answered {
                controller_back: true,
                safe_state_left: false
            }
        );
        assert!(!wd.controller_lost());
        assert!(!wd.lost_for_at_least(u64::MAX, 0));
        assert_eq!(wd.paced_deadline(now, PERIOD), None);
        let (_, left) = drive(&mut wd, "aa");
        assert_eq!(left, vec![1]);
        assert_eq!(wd.drive(0.25, 3, None), Drive::Apply { u: 0.25, stage: 3 });
    }

    #[test]
    fn real_time_misses_brake_without_any_loss() {
        // Real time never declares the controller gone (the liveness query would allocate):
        // the misses alone brake.
        let mut wd = Watchdog::new(20);
        let (entered, _) = drive(&mut wd, &"m".repeat(25));
        assert_eq!(entered, vec![19]);
        assert!(!wd.controller_lost());
        assert_eq!(wd.drive(1.0, 1, None), Drive::Brake);
    }
}
