//! Percentile summaries and histogram helpers.
//!
//! Every figure of the harness is an HdrHistogram of nanoseconds (the same bounds and precision
//! as the plant's and controller's own recorders, [`plant::runtime::timing`]), summarised as
//! [`Stats`]: n, min, p50, p90, p99, p99.9, max (and the mean).

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

pub use plant::runtime::timing::Stats;
use plant::runtime::timing::{HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG};

/// A fresh histogram with the workspace's bounds: 1 ns ..= 60 s, 3 significant figures.
pub fn histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(1, HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG)
        .expect("histogram bounds are valid");
    // Back every page now, not at the first new extreme inside a measured loop (as the
    // plant's and controller's recorders do).
    h.clear();
    h
}

/// Records `value_ns`, clamped into the histogram's range (never dropped).
#[inline]
pub fn record(h: &mut Histogram<u64>, value_ns: u64) {
    h.saturating_record(value_ns.clamp(1, HISTOGRAM_MAX_NS));
}

/// The summary of a list of values (ns), through a histogram as everywhere else.
pub fn stats_of_values(values: impl IntoIterator<Item = u64>) -> Stats {
    let mut h = histogram();
    for v in values {
        record(&mut h, v);
    }
    Stats::of(&h)
}

/// Order statistics of a set of values (empty sets give `None`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub n: usize,
    pub min: f64,
    /// Quartiles by linear interpolation between order statistics.
    pub q1: f64,
    pub median: f64,
    pub q3: f64,
    pub max: f64,
}

impl Spread {
    /// The spread of the finite values in `values`.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            let pos = q * (v.len() - 1) as f64;
            let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
            v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
        };
        Some(Self {
            n: v.len(),
            min: v[0],
            q1: at(0.25),
            median: at(0.5),
            q3: at(0.75),
            max: v[v.len() - 1],
        })
    }
}

/// One figure beside its floor: `ratio = figure / floor` for p50, p99 and p99.9
/// (`None` where the floor is 0 or either side is empty).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Ratios {
    pub p50: Option<f64>,
    pub p99: Option<f64>,
    pub p999: Option<f64>,
}

impl Ratios {
    /// `ours / floor`, percentile by percentile.
    pub fn of(ours: &Stats, floor: &Stats) -> Self {
        let r = |a: u64, b: u64| (ours.n > 0 && floor.n > 0 && b > 0).then(|| a as f64 / b as f64);
        Self {
            p50: r(ours.p50, floor.p50),
            p99: r(ours.p99, floor.p99),
            p999: r(ours.p999, floor.p999),
        }
    }
}

/// Formats ns as microseconds with a precision that suits the magnitude.
pub fn fmt_us(ns: u64) -> String {
    let us = ns as f64 / 1000.0;
    if us < 10.0 {
        format!("{us:.2}")
    } else if us < 1000.0 {
        format!("{us:.1}")
    } else {
        format!("{us:.0}")
    }
}

/// Formats an optional ratio as `1.23x` (or `-`).
pub fn fmt_ratio(r: Option<f64>) -> String {
    r.map_or_else(|| "-".to_owned(), |r| format!("{r:.2}x"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spread_interpolates_the_quartiles_between_order_statistics() {
        let s = Spread::of([4.0, 1.0, 3.0, 2.0, 5.0, f64::NAN]).expect("values");
        assert_eq!(s.n, 5);
        assert_eq!(
            (s.min, s.q1, s.median, s.q3, s.max),
            (1.0, 2.0, 3.0, 4.0, 5.0)
        );
        let even = Spread::of([1.0, 2.0, 3.0, 4.0]).expect("values");
        assert_eq!((even.q1, even.median, even.q3), (1.75, 2.5, 3.25));
        assert!(Spread::of([f64::NAN]).is_none());
    }

    #[test]
    fn percentiles_of_one_to_a_thousand_are_exact() {
        // Below 2048 a 3-significant-figure histogram holds every integer exactly.
        let s = stats_of_values(1..=1000);
        assert_eq!(s.n, 1000);
        assert_eq!(s.min, 1);
        assert_eq!(s.p50, 500);
        assert_eq!(s.p90, 900);
        assert_eq!(s.p99, 990);
        assert_eq!(s.p999, 999);
        assert_eq!(s.max, 1000);
        assert!((s.mean - 500.5).abs() < 1e-9);
    }

    #[test]
    fn percentiles_of_large_values_are_within_the_histogram_precision() {
        // 1 us .. 10 ms in 1 us steps: p99 is 9.9 ms, to 0.1 %.
        let s = stats_of_values((1..=10_000).map(|k| k * 1000));
        assert_eq!(s.n, 10_000);
        let close = |got: u64, want: u64| (got as f64 - want as f64).abs() <= want as f64 * 1e-3;
        assert!(close(s.p50, 5_000_000), "{}", s.p50);
        assert!(close(s.p99, 9_900_000), "{}", s.p99);
        assert!(close(s.p999, 9_990_000), "{}", s.p999);
        assert!(close(s.max, 10_000_000), "{}", s.max);
    }

    #[test]
    fn a_skewed_distribution_puts_the_tail_in_the_tail() {
        // 990 samples of 100 ns and 10 of 1 ms: p99 is still 100 ns, p99.9 is 1 ms.
        let values = std::iter::repeat_n(100, 990).chain(std::iter::repeat_n(1_000_000, 10));
        let s = stats_of_values(values);
        assert_eq!(s.p50, 100);
        assert_eq!(s.p99, 100);
        assert!((s.p999 as f64 - 1e6).abs() <= 1e3, "{}", s.p999);
    }

    #[test]
    fn empty_input_gives_zeros_and_no_ratio() {
        let s = stats_of_values([]);
        assert_eq!(s, Stats::default());
        assert_eq!(Ratios::of(&s, &s), Ratios::default());
    }

    #[test]
    fn ratios_divide_percentile_by_percentile() {
        let ours = stats_of_values(std::iter::repeat_n(300, 10));
        let floor = stats_of_values(std::iter::repeat_n(200, 10));
        let r = Ratios::of(&ours, &floor);
        assert_eq!(r.p50, Some(1.5));
        assert_eq!(fmt_ratio(r.p99), "1.50x");
    }
}
