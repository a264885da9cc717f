//! The cache floor: what a wait does to memory touched before it. On the controller's core a
//! working set of the law's order of size is read, the thread then waits the way the controller
//! waits for a state (spinning on the clock, or asleep), and the same bytes are read again,
//! timed. Beside it, the same re-read back to back. The law runs right after such a wait, so
//! its time in the loop is bounded below by what this re-read costs beyond its hot figure:
//! whatever evicts the bytes during the wait (the host, other tenants of the core) is not the
//! law's code.

use std::time::Duration;

use hdrhistogram::Histogram;
use plant::runtime::timing::monotonic_ns;
use serde::{Deserialize, Serialize};

use crate::WaitMode;
use crate::stats::{self, Stats};

/// Bytes read: about what one step of the law touches (its state, gains and model).
pub const WORKING_SET_BYTES: usize = 16 * 1024;

/// The stride of the read: one load per cache line.
const LINE_BYTES: usize = 64;

/// The most samples of each gap (a sample costs one gap).
pub const MAX_SAMPLES: u64 = 2000;

/// The gap the law's data sees between its last use and the next state: the rehearsal's lead
/// when the law rehearses (a lead of a period or more rehearses nothing), else one period.
pub fn law_gap_ns(period_ns: u64, rehearse_us: f64) -> u64 {
    let lead_ns = (rehearse_us * 1e3).round() as u64;
    if lead_ns > 0 && lead_ns < period_ns {
        lead_ns
    } else {
        period_ns
    }
}

/// Settings of one cache floor run.
#[derive(Debug, Clone)]
pub struct CacheFloorConfig {
    pub cpu: Option<usize>,
    pub wait: WaitMode,
    /// The waits measured (ns), each after its own touch of the working set.
    pub gaps_ns: Vec<u64>,
    pub samples: u64,
}

/// The re-read after one gap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GapFigures {
    pub gap_ns: u64,
    pub reread: Stats,
}

/// The report entry of the cache floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CacheFloorSummary {
    pub cpu: Option<usize>,
    /// How the thread waited: `spin` (busy-polling the clock) or `event` (asleep).
    pub wait: WaitMode,
    pub working_set_bytes: usize,
    pub samples: u64,
    /// The re-read right after a read.
    pub back_to_back: Stats,
    /// The re-read after each gap.
    pub after_gap: Vec<GapFigures>,
}

impl CacheFloorSummary {
    /// The re-read after the gap closest to `gap_ns`.
    pub fn after(&self, gap_ns: u64) -> Option<&Stats> {
        self.after_gap
            .iter()
            .min_by_key(|g| g.gap_ns.abs_diff(gap_ns))
            .map(|g| &g.reread)
    }
}

/// One load per line of `bytes`, summed so that no load can be left out.
#[inline(never)]
fn read_lines(bytes: &[u64]) -> u64 {
    bytes
        .iter()
        .step_by(LINE_BYTES / size_of::<u64>())
        .fold(0u64, |a, &w| a.wrapping_add(w))
}

/// Waits `gap_ns` as the controller would: spinning on the clock, or asleep.
fn wait_for(wait: WaitMode, gap_ns: u64) {
    match wait {
        WaitMode::Spin => {
            let end = monotonic_ns() + gap_ns;
            while monotonic_ns() < end {
                core::hint::spin_loop();
            }
        }
        WaitMode::Event => std::thread::sleep(Duration::from_nanos(gap_ns)),
    }
}

/// The re-read's time after each touch and `gap_ns` of waiting (0: back to back).
fn measure_gap(set: &[u64], wait: WaitMode, gap_ns: u64, samples: u64) -> Histogram<u64> {
    let mut h = stats::histogram();
    for _ in 0..samples {
        std::hint::black_box(read_lines(std::hint::black_box(set)));
        if gap_ns > 0 {
            wait_for(wait, gap_ns);
        }
        let t0 = monotonic_ns();
        std::hint::black_box(read_lines(std::hint::black_box(set)));
        stats::record(&mut h, monotonic_ns() - t0);
    }
    h
}

/// Runs the cache floor on `cfg.cpu` (this thread, pinned for the run).
pub fn measure(cfg: &CacheFloorConfig) -> anyhow::Result<CacheFloorSummary> {
    let _pin = crate::environment::PinGuard::pin(cfg.cpu)?;
    // Written once, so every page is backed before the first timed read.
    let set = vec![1u64; WORKING_SET_BYTES / size_of::<u64>()];
    let samples = cfg.samples.clamp(1, MAX_SAMPLES);
    let back_to_back = Stats::of(&measure_gap(&set, cfg.wait, 0, samples));
    let after_gap = cfg
        .gaps_ns
        .iter()
        .map(|&gap_ns| GapFigures {
            gap_ns,
            reread: Stats::of(&measure_gap(&set, cfg.wait, gap_ns, samples)),
        })
        .collect();
    Ok(CacheFloorSummary {
        cpu: cfg.cpu,
        wait: cfg.wait,
        working_set_bytes: WORKING_SET_BYTES,
        samples,
        back_to_back,
        after_gap,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_read_loads_one_word_per_line() {
        let mut set = vec![0u64; 64];
        for (i, w) in set.iter_mut().enumerate() {
            *w = i as u64;
        }
        // Words 0, 8, 16, ... 56: one per 64-byte line.
        assert_eq!(read_lines(&set), (0..8).map(|k| k * 8).sum::<u64>());
    }

    #[test]
    fn the_law_s_gap_is_the_rehearsal_s_lead_inside_a_period() {
        assert_eq!(law_gap_ns(1_000_000, 0.0), 1_000_000);
        assert_eq!(law_gap_ns(1_000_000, 50.0), 50_000);
        assert_eq!(law_gap_ns(1_000_000, 1000.0), 1_000_000);
    }

    #[test]
    fn a_floor_reports_every_gap_and_picks_the_nearest() {
        let s = measure(&CacheFloorConfig {
            cpu: None,
            wait: WaitMode::Spin,
            gaps_ns: vec![1_000, 20_000],
            samples: 5,
        })
        .unwrap();
        assert_eq!(s.samples, 5);
        assert_eq!(s.back_to_back.n, 5);
        assert_eq!(s.after_gap.len(), 2);
        assert!(s.after_gap.iter().all(|g| g.reread.n == 5));
        assert_eq!(s.after(15_000).map(|r| r.n), Some(5));
        assert!(std::ptr::eq(
            s.after(15_000).unwrap(),
            &s.after_gap[1].reread
        ));
        assert!(std::ptr::eq(s.after(0).unwrap(), &s.after_gap[0].reread));
    }
}
