//! The loop against its in-loop floor (`bench loop --probe-floor`), tick by tick, pure.
//!
//! Each tick's record holds the loop's round trip and the probe's: a bare ping in the middle of
//! the same period over the loop's own endpoint types, between the same two processes (see
//! `plant run --probe-floor`). The two are a few hundred microseconds apart, so a host whose
//! cost of moving a cache line between cores changes from one second to the next changes both
//! alike, and the ratio of their p50s is the loop's own cost over the transport's. The run is
//! cut into `slices` stretches of consecutive ticks, each with its own ratio; their spread
//! says how far the ratio can be trusted.

use serde::{Deserialize, Serialize};

use crate::stats::{self, Spread, Stats};

/// One stretch of consecutive paired ticks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairedSlice {
    pub ticks: u64,
    pub loop_round_trip_p50_ns: u64,
    pub probe_round_trip_p50_ns: u64,
    /// `loop / probe` (`None` when the probe's p50 is 0).
    pub ratio: Option<f64>,
}

/// The report's `paired_floor` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairedFloor {
    /// Answered ticks whose probe came back (the pairs), and answered ticks whose probe did
    /// not (its echo missed a quarter period: left out of both sides).
    pub pairs: u64,
    pub probes_missing: u64,
    /// Over the pairs: the loop's round trip and the probe's.
    pub loop_round_trip: Stats,
    pub probe_round_trip: Stats,
    /// `loop / probe` p50 over all the pairs.
    pub ratio_p50: Option<f64>,
    /// The pairs cut into stretches of consecutive ticks, in tick order.
    pub slices: Vec<PairedSlice>,
    /// The spread of the slices' ratios.
    pub ratio_over_slices: Option<Spread>,
}

fn ratio(a: u64, b: u64) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

/// The figures of `pairs` (the loop's and the probe's round trip per tick, in tick order),
/// cut into `slices` stretches (at least one tick each); `None` without a pair.
pub fn paired_floor(pairs: &[(u64, u64)], probes_missing: u64, slices: u32) -> Option<PairedFloor> {
    if pairs.is_empty() {
        return None;
    }
    let stats_of = |part: &[(u64, u64)]| {
        let (mut l, mut p) = (stats::histogram(), stats::histogram());
        for &(a, b) in part {
            stats::record(&mut l, a);
            stats::record(&mut p, b);
        }
        (Stats::of(&l), Stats::of(&p))
    };
    let (loop_round_trip, probe_round_trip) = stats_of(pairs);
    let n = (slices.max(1) as usize).min(pairs.len());
    let slices: Vec<PairedSlice> = (0..n)
        .map(|k| {
            let part = &pairs[k * pairs.len() / n..(k + 1) * pairs.len() / n];
            let (l, p) = stats_of(part);
            PairedSlice {
                ticks: part.len() as u64,
                loop_round_trip_p50_ns: l.p50,
                probe_round_trip_p50_ns: p.p50,
                ratio: ratio(l.p50, p.p50),
            }
        })
        .collect();
    Some(PairedFloor {
        pairs: pairs.len() as u64,
        probes_missing,
        ratio_p50: ratio(loop_round_trip.p50, probe_round_trip.p50),
        loop_round_trip,
        probe_round_trip,
        ratio_over_slices: Spread::of(slices.iter().filter_map(|s| s.ratio)),
        slices,
    })
}

impl PairedFloor {
    /// The report's lines.
    pub fn lines(&self) -> String {
        let mut out = format!(
            "in-loop floor (--probe-floor, tick by tick): loop round trip p50 {} us against the probe's {} us: {}, over {} ticks ({} probes missing)\n",
            stats::fmt_us(self.loop_round_trip.p50),
            stats::fmt_us(self.probe_round_trip.p50),
            self.ratio_p50.map_or("-".into(), |r| format!("{r:.3}x")),
            self.pairs,
            self.probes_missing
        );
        if let Some(s) = &self.ratio_over_slices {
            out += &format!(
                "  over {} slices of the run: median {:.3}x, quartiles {:.3}x .. {:.3}x, range {:.3}x .. {:.3}x\n",
                s.n, s.median, s.q1, s.q3, s.min, s.max
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ratio_follows_the_probe_of_the_same_ticks() {
        // The host's level doubles halfway: the loop is 1.25x its floor in both halves.
        let pairs: Vec<(u64, u64)> = (0..1000)
            .map(|k| {
                if k < 500 {
                    (2_500, 2_000)
                } else {
                    (5_000, 4_000)
                }
            })
            .collect();
        let p = paired_floor(&pairs, 3, 2).expect("pairs");
        assert_eq!((p.pairs, p.probes_missing), (1000, 3));
        assert_eq!(p.slices.len(), 2);
        for s in &p.slices {
            assert_eq!(s.ticks, 500);
            assert!((s.ratio.expect("ratio") - 1.25).abs() < 0.01, "{s:?}");
        }
        let spread = p.ratio_over_slices.expect("spread");
        assert!(spread.max - spread.min < 0.01);
        assert!(p.lines().contains("2 slices"));
    }

    #[test]
    fn slices_never_outnumber_the_pairs_and_none_without_pairs() {
        assert!(paired_floor(&[], 0, 10).is_none());
        let p = paired_floor(&[(3, 2), (3, 2), (3, 2)], 0, 10).expect("pairs");
        assert_eq!(p.slices.len(), 3);
        assert_eq!(p.slices.iter().map(|s| s.ticks).sum::<u64>(), 3);
    }
}
