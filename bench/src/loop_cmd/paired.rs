//! The loop against its in-loop floor (`bench loop --probe-floor`), tick by tick, pure.
//!
//! Each tick's record holds the loop's round trip and the probe's: a bare ping in the middle of
//! the same period over the loop's own endpoint types, between the same two processes (see
//! `plant run --probe-floor`). The two are a few hundred microseconds apart, so a host whose
//! cost of moving a cache line between cores changes from one second to the next changes both
//! alike, and the ratio of their p50s is the loop's own cost over the transport's. The run is
//! cut into `slices` stretches of consecutive ticks, each with its own ratio; their spread
//! says how far the ratio can be trusted.
//!
//! Each round trip splits at the controller's own stamps (when it took the sample, when it
//! sent the answer) into the bus's two ways and the controller's turn in between. The probe's
//! turn is a bare echo; the loop's is the law's. So the loop's round trip without its turn,
//! against the probe's without its own, is the loop's transport against the floor's, and the
//! turn is what the loop adds on top.

use serde::{Deserialize, Serialize};

use crate::stats::{self, Spread, Stats};

/// One paired tick, ns: the loop's round trip and the probe's, and of each the controller's
/// turn (sample taken to answer sent, its own stamps; `None` when the file has no stamps).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pair {
    pub loop_round_trip: u64,
    pub probe_round_trip: u64,
    pub loop_turn: Option<u64>,
    pub probe_turn: Option<u64>,
}

impl Pair {
    /// The round trips alone (no stamps of the controller's).
    pub fn round_trips(loop_round_trip: u64, probe_round_trip: u64) -> Self {
        Self {
            loop_round_trip,
            probe_round_trip,
            loop_turn: None,
            probe_turn: None,
        }
    }

    /// The loop's and the probe's round trip without the controller's turn, when both turns
    /// were stamped.
    fn transports(&self) -> Option<(u64, u64)> {
        Some((
            self.loop_round_trip.saturating_sub(self.loop_turn?),
            self.probe_round_trip.saturating_sub(self.probe_turn?),
        ))
    }
}

/// One stretch of consecutive paired ticks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairedSlice {
    pub ticks: u64,
    pub loop_round_trip_p50_ns: u64,
    pub probe_round_trip_p50_ns: u64,
    /// `loop / probe` (`None` when the probe's p50 is 0).
    pub ratio: Option<f64>,
    /// The same without the controller's turns (`None` without its stamps).
    pub transport_ratio: Option<f64>,
}

/// The round trips split at the controller's stamps, over the pairs that have them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairedLegs {
    /// Pairs whose both turns were stamped.
    pub pairs: u64,
    /// The controller's turn: for the loop, the law and its intake (state taken to command
    /// sent); for the probe, the bare echo.
    pub loop_turn: Stats,
    pub probe_turn: Stats,
    /// Each round trip without its turn: the bus's two ways.
    pub loop_transport: Stats,
    pub probe_transport: Stats,
    /// `loop_transport / probe_transport` p50.
    pub transport_ratio_p50: Option<f64>,
    /// The slices' transport ratios.
    pub transport_ratio_over_slices: Option<Spread>,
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
    /// The round trips split into the bus's ways and the controller's turn (`None` when no
    /// pair has the controller's stamps).
    pub legs: Option<PairedLegs>,
}

fn ratio(a: u64, b: u64) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

/// The figures of `pairs` (in tick order), cut into `slices` stretches (at least one tick
/// each); `None` without a pair.
pub fn paired_floor(pairs: &[Pair], probes_missing: u64, slices: u32) -> Option<PairedFloor> {
    if pairs.is_empty() {
        return None;
    }
    let (loop_round_trip, probe_round_trip) = stats_of(
        pairs
            .iter()
            .map(|p| (p.loop_round_trip, p.probe_round_trip)),
    );
    let n = (slices.max(1) as usize).min(pairs.len());
    let slices: Vec<PairedSlice> = (0..n)
        .map(|k| {
            let part = &pairs[k * pairs.len() / n..(k + 1) * pairs.len() / n];
            let (l, p) = stats_of(part.iter().map(|p| (p.loop_round_trip, p.probe_round_trip)));
            let transports = stats_of_some(part.iter().filter_map(Pair::transports));
            PairedSlice {
                ticks: part.len() as u64,
                loop_round_trip_p50_ns: l.p50,
                probe_round_trip_p50_ns: p.p50,
                ratio: ratio(l.p50, p.p50),
                transport_ratio: transports.and_then(|(l, p)| ratio(l.p50, p.p50)),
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
        legs: legs(pairs, &slices),
        slices,
    })
}

/// The split figures over the pairs that have both turns stamped.
fn legs(pairs: &[Pair], slices: &[PairedSlice]) -> Option<PairedLegs> {
    let turns = pairs
        .iter()
        .filter_map(|p| Some((p.loop_turn?, p.probe_turn?)));
    let (loop_turn, probe_turn) = stats_of_some(turns)?;
    let (loop_transport, probe_transport) =
        stats_of_some(pairs.iter().filter_map(Pair::transports))?;
    Some(PairedLegs {
        pairs: loop_turn.n,
        transport_ratio_p50: ratio(loop_transport.p50, probe_transport.p50),
        loop_turn,
        probe_turn,
        loop_transport,
        probe_transport,
        transport_ratio_over_slices: Spread::of(slices.iter().filter_map(|s| s.transport_ratio)),
    })
}

/// The stats of the two sides of `values`.
fn stats_of(values: impl Iterator<Item = (u64, u64)>) -> (Stats, Stats) {
    let (mut a, mut b) = (stats::histogram(), stats::histogram());
    for (x, y) in values {
        stats::record(&mut a, x);
        stats::record(&mut b, y);
    }
    (Stats::of(&a), Stats::of(&b))
}

/// As [`stats_of`]; `None` when `values` is empty.
fn stats_of_some(values: impl Iterator<Item = (u64, u64)>) -> Option<(Stats, Stats)> {
    let mut values = values.peekable();
    values.peek()?;
    Some(stats_of(values))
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
        if let Some(l) = &self.legs {
            out += &format!(
                "  the controller's turn (sample taken to answer sent) p50 {} us, the echo's {} us; without it the loop's round trip p50 is {} us against the probe's {} us: {}",
                stats::fmt_us(l.loop_turn.p50),
                stats::fmt_us(l.probe_turn.p50),
                stats::fmt_us(l.loop_transport.p50),
                stats::fmt_us(l.probe_transport.p50),
                l.transport_ratio_p50
                    .map_or("-".into(), |r| format!("{r:.3}x")),
            );
            if let Some(s) = &l.transport_ratio_over_slices {
                out += &format!(
                    " (slices: median {:.3}x, range {:.3}x .. {:.3}x)",
                    s.median, s.min, s.max
                );
            }
            out.push('\n');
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
        let pairs: Vec<Pair> = (0..1000)
            .map(|k| {
                if k < 500 {
                    Pair::round_trips(2_500, 2_000)
                } else {
                    Pair::round_trips(5_000, 4_000)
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
        assert!(p.legs.is_none(), "no stamps, no split");
    }

    #[test]
    fn the_split_takes_each_turn_out_of_its_own_round_trip() {
        // The loop's bus ways cost what the probe's do; its turn (the law) adds 400 ns.
        let pairs: Vec<Pair> = (0..100)
            .map(|k| Pair {
                loop_round_trip: 2_420 + k % 3,
                probe_round_trip: 2_020 + k % 3,
                loop_turn: Some(420),
                probe_turn: Some(20),
            })
            .collect();
        let p = paired_floor(&pairs, 0, 4).expect("pairs");
        assert!((p.ratio_p50.expect("ratio") - 1.2).abs() < 0.01);
        let l = p.legs.as_ref().expect("stamped");
        assert_eq!(l.pairs, 100);
        assert_eq!((l.loop_turn.p50, l.probe_turn.p50), (420, 20));
        assert!((l.transport_ratio_p50.expect("ratio") - 1.0).abs() < 0.01);
        let spread = l.transport_ratio_over_slices.expect("slices");
        assert_eq!(spread.n, 4);
        assert!(p.lines().contains("the controller's turn"));
    }

    #[test]
    fn pairs_without_stamps_are_left_out_of_the_split_only() {
        let mut pairs = vec![Pair::round_trips(3_000, 2_000); 10];
        pairs[4].loop_turn = Some(500);
        pairs[4].probe_turn = Some(10);
        let p = paired_floor(&pairs, 0, 1).expect("pairs");
        assert_eq!(p.pairs, 10);
        assert_eq!(p.legs.expect("one stamped").pairs, 1);
    }

    #[test]
    fn slices_never_outnumber_the_pairs_and_none_without_pairs() {
        assert!(paired_floor(&[], 0, 10).is_none());
        let p = paired_floor(&[Pair::round_trips(3, 2); 3], 0, 10).expect("pairs");
        assert_eq!(p.slices.len(), 3);
        assert_eq!(p.slices.iter().map(|s| s.ticks).sum::<u64>(), 3);
    }
}
