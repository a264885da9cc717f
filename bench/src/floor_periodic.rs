//! The OS floor: a bare periodic loop with the plant's sleep method, and nothing else.
//!
//! Each tick `k` has the absolute deadline `start + k * period` on `CLOCK_MONOTONIC`. The loop
//! waits for it (`clock_nanosleep(TIMER_ABSTIME)` like the plant, or a busy spin on the clock),
//! and records the **lateness** `wake - deadline` against that absolute schedule, never the
//! interval between wake-ups (which hides constant lateness; it is recorded beside it).
//!
//! No tick is dropped (coordinated omission): after a stall the loop does not skip ahead, it
//! serves every scheduled tick, at once if its deadline has passed, so each late tick is
//! recorded with its true lateness. A tick that starts a whole period or more after its
//! deadline is **missed** (it could not be served within its period), the same definition as
//! the plant's `ticks_overrun`.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

use crate::stats::{self, Stats};

/// How the loop waits for a deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SleepMethod {
    /// `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`, as the plant does.
    Sleep,
    /// Busy-poll `clock_gettime` until the deadline (burns the core).
    Spin,
}

impl SleepMethod {
    /// The plant's way of waiting for its next tick in each wake-up mode: in spin mode it
    /// busy-polls the bus until the deadline, in event mode it blocks, then sleeps.
    pub const fn for_wait(wait: crate::WaitMode) -> Self {
        match wait {
            crate::WaitMode::Spin => SleepMethod::Spin,
            crate::WaitMode::Event => SleepMethod::Sleep,
        }
    }
}

/// A clock the loop can read and wait on; the real one and test doubles.
pub trait TickClock {
    /// Now, ns.
    fn now(&mut self) -> u64;
    /// Returns at or after `deadline_ns`.
    fn wait_until(&mut self, deadline_ns: u64);
}

/// `CLOCK_MONOTONIC` with one of the [`SleepMethod`]s.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock(pub SleepMethod);

impl TickClock for MonotonicClock {
    #[inline]
    fn now(&mut self) -> u64 {
        plant::runtime::timing::monotonic_ns()
    }

    #[inline]
    fn wait_until(&mut self, deadline_ns: u64) {
        match self.0 {
            SleepMethod::Sleep => {
                // A signal cuts the sleep short; sleep again (the harness ends runs by count).
                while !crate::rt::sleep_until(deadline_ns) {}
            }
            SleepMethod::Spin => {
                while plant::runtime::timing::monotonic_ns() < deadline_ns {
                    core::hint::spin_loop();
                }
            }
        }
    }
}

/// What one periodic run recorded (warm-up ticks excluded).
#[derive(Debug, Clone)]
pub struct PeriodicRecord {
    pub period_ns: u64,
    /// Ticks recorded (after the warm-up).
    pub ticks: u64,
    /// Recorded ticks that started a whole period or more after their deadline.
    pub missed: u64,
    /// Wake-up minus absolute deadline, ns, one value per recorded tick.
    pub lateness: Histogram<u64>,
    /// Interval between consecutive wake-ups, ns.
    pub interval: Histogram<u64>,
    /// `|interval - period|`, ns.
    pub interval_jitter: Histogram<u64>,
    /// Lateness of every recorded tick in order (for the lateness-over-time plot).
    pub lateness_series: Vec<u64>,
}

/// Runs `warmup_ticks + ticks` ticks of `period_ns` on `clock`, recording the last `ticks`.
/// `on_tick(k)` runs after each wake-up (the ping-pong floor does its exchange there; the
/// bare floor passes a no-op).
pub fn run_periodic<C: TickClock>(
    clock: &mut C,
    period_ns: u64,
    warmup_ticks: u64,
    ticks: u64,
    mut on_tick: impl FnMut(u64, u64),
) -> PeriodicRecord {
    let mut rec = PeriodicRecord {
        period_ns,
        ticks: 0,
        missed: 0,
        lateness: stats::histogram(),
        interval: stats::histogram(),
        interval_jitter: stats::histogram(),
        lateness_series: Vec::with_capacity(ticks as usize),
    };
    let start = clock.now() + period_ns;
    let mut previous_wake: Option<u64> = None;
    for k in 0..warmup_ticks + ticks {
        let deadline = start + k * period_ns;
        clock.wait_until(deadline);
        let wake = clock.now();
        on_tick(k, deadline);
        if k >= warmup_ticks {
            let lateness = wake.saturating_sub(deadline);
            stats::record(&mut rec.lateness, lateness);
            rec.lateness_series.push(lateness);
            rec.ticks += 1;
            if lateness >= period_ns {
                rec.missed += 1;
            }
            if let Some(prev) = previous_wake {
                let interval = wake.saturating_sub(prev);
                stats::record(&mut rec.interval, interval);
                stats::record(&mut rec.interval_jitter, interval.abs_diff(period_ns));
            }
        }
        previous_wake = Some(wake);
    }
    rec
}

/// The summary of a periodic floor as it goes into the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeriodicSummary {
    pub method: SleepMethod,
    pub cpu: Option<usize>,
    pub rate_hz: f64,
    pub period_ns: u64,
    pub warmup_ticks: u64,
    pub ticks: u64,
    pub missed: u64,
    pub miss_share: f64,
    pub lateness: Stats,
    pub interval: Stats,
    pub interval_jitter: Stats,
}

impl PeriodicRecord {
    /// The report entry.
    pub fn summary(
        &self,
        method: SleepMethod,
        cpu: Option<usize>,
        warmup_ticks: u64,
    ) -> PeriodicSummary {
        PeriodicSummary {
            method,
            cpu,
            rate_hz: 1e9 / self.period_ns as f64,
            period_ns: self.period_ns,
            warmup_ticks,
            ticks: self.ticks,
            missed: self.missed,
            miss_share: if self.ticks == 0 {
                0.0
            } else {
                self.missed as f64 / self.ticks as f64
            },
            lateness: Stats::of(&self.lateness),
            interval: Stats::of(&self.interval),
            interval_jitter: Stats::of(&self.interval_jitter),
        }
    }
}

/// Runs the bare periodic floor on the calling thread, pinned to `cpu` (the thread's previous
/// affinity is restored afterwards).
pub fn measure(
    method: SleepMethod,
    cpu: Option<usize>,
    period_ns: u64,
    warmup_ticks: u64,
    ticks: u64,
) -> anyhow::Result<PeriodicRecord> {
    let _pin = crate::environment::PinGuard::pin(cpu)?;
    let mut clock = MonotonicClock(method);
    Ok(run_periodic(
        &mut clock,
        period_ns,
        warmup_ticks,
        ticks,
        |_, _| {},
    ))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A simulated clock: each wait lands `lateness(k)` after the deadline of the `k`-th wait.
    pub(crate) struct FakeClock<F: FnMut(u64) -> u64> {
        pub now: u64,
        pub waits: u64,
        pub lateness: F,
    }

    impl<F: FnMut(u64) -> u64> TickClock for FakeClock<F> {
        fn now(&mut self) -> u64 {
            self.now
        }
        fn wait_until(&mut self, deadline_ns: u64) {
            let target = deadline_ns + (self.lateness)(self.waits);
            self.now = self.now.max(target);
            self.waits += 1;
        }
    }

    const P: u64 = 1_000_000;

    #[test]
    fn an_on_time_loop_has_no_misses_and_constant_lateness() {
        let mut clock = FakeClock {
            now: 5,
            waits: 0,
            lateness: |_| 70_000,
        };
        let rec = run_periodic(&mut clock, P, 10, 1000, |_, _| {});
        assert_eq!(rec.ticks, 1000);
        assert_eq!(rec.missed, 0);
        let s = Stats::of(&rec.lateness);
        // Equal values land in one histogram bucket (3 significant figures).
        assert_eq!(rec.lateness_series.iter().min(), Some(&70_000));
        assert_eq!(rec.lateness_series.iter().max(), Some(&70_000));
        assert!(s.min.abs_diff(70_000) <= 70 && s.max.abs_diff(70_000) <= 70);
        // The interval hides the constant lateness; that is why it is not the headline.
        let i = Stats::of(&rec.interval);
        assert_eq!(i.n, 1000);
        assert!(i.min.abs_diff(P) <= P / 1000 && i.max.abs_diff(P) <= P / 1000);
    }

    #[test]
    fn a_tick_skipped_on_purpose_is_counted_as_a_miss() {
        // Tick 500 (after 10 warm-up ticks) wakes 1.5 periods late: it is missed; tick 501
        // is then served at once, 0.5 periods late, not missed. No tick is dropped.
        let mut clock = FakeClock {
            now: 0,
            waits: 0,
            lateness: |k| if k == 510 { P + P / 2 } else { 1_000 },
        };
        let rec = run_periodic(&mut clock, P, 10, 1000, |_, _| {});
        assert_eq!(rec.ticks, 1000);
        assert_eq!(rec.missed, 1);
        assert_eq!(rec.lateness_series[500], P + P / 2);
        assert_eq!(rec.lateness_series[501], P / 2);
        assert_eq!(rec.lateness.len(), 1000);
    }

    #[test]
    fn a_long_stall_misses_every_tick_it_covers() {
        // A 4.2-period stall: the stalled tick and the three after it start >= 1 period late.
        let mut clock = FakeClock {
            now: 0,
            waits: 0,
            lateness: |k| if k == 100 { 4 * P + P / 5 } else { 0 },
        };
        let rec = run_periodic(&mut clock, P, 0, 200, |_, _| {});
        assert_eq!(rec.missed, 4);
        assert_eq!(rec.ticks, 200);
    }

    #[test]
    fn warm_up_ticks_are_not_recorded() {
        let mut clock = FakeClock {
            now: 0,
            waits: 0,
            lateness: |k| if k < 5 { 10 * P } else { 0 },
        };
        let rec = run_periodic(&mut clock, P, 50, 100, |_, _| {});
        assert_eq!(rec.ticks, 100);
        assert_eq!(rec.missed, 0);
    }
}
