//! `bench loop --slices N`: the ping-pong floor and the loop in alternating slices of one run.
//!
//! A long floor run followed by a long loop run compares two stretches of a shared host: the
//! host's mood changes between them, so the ratio of the two p50s moves from run to run by more
//! than the loop's own cost. Here each slice measures the floors and then the loop, each for
//! `--seconds / N` (fresh processes, the warm-up excluded), and the report gives the ratio of
//! every slice and its spread over the slices: a ratio is trustworthy to the width of that
//! spread.

use std::path::Path;

use anyhow::bail;
use serde::{Deserialize, Serialize};

use super::{LoopOptions, run_once};
use crate::WaitMode;
use crate::floor_cache::law_gap_ns;
use crate::stats::{Spread, fmt_us};

/// The fewest ticks a slice may have: below this its p50 is no figure.
const MIN_SLICE_TICKS: f64 = 100.0;

/// What one slice measured, ns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Slice {
    /// The loop's round trip p50 and the ping-pong floor's, same slice.
    pub loop_round_trip_p50_ns: u64,
    pub floor_round_trip_p50_ns: u64,
    /// `loop / floor` (`None` when the floor measured nothing).
    pub ratio: Option<f64>,
    /// The control law's time inside the loop, p50 and p99.
    pub control_law_p50_ns: u64,
    pub control_law_p99_ns: u64,
    /// Ticks the loop missed in the slice (after its warm-up).
    pub misses: u64,
    /// The cache floor's re-read p99 after the gap the law's data sees (the rehearsal's lead
    /// when it rehearses, else one period), same slice.
    #[serde(default)]
    pub cache_reread_p99_ns: Option<u64>,
    /// The law floor's p99 (the law after the loop's wait, with no bus), same slice.
    #[serde(default)]
    pub law_floor_p99_ns: Option<u64>,
}

/// Ranks of `v` from 0, ties sharing their mean rank.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
    let mut out = vec![0.0; v.len()];
    let mut k = 0;
    while k < order.len() {
        let mut end = k;
        while end + 1 < order.len() && v[order[end + 1]] == v[order[k]] {
            end += 1;
        }
        for &i in &order[k..=end] {
            out[i] = (k + end) as f64 / 2.0;
        }
        k = end + 1;
    }
    out
}

/// Spearman's rank correlation of `a` with `b` (Pearson's on their ranks); `None` under 3
/// pairs or when either side is constant.
pub fn rank_correlation(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() || a.len() < 3 {
        return None;
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let mean = (a.len() - 1) as f64 / 2.0;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - mean) * (y - mean);
        saa += (x - mean) * (x - mean);
        sbb += (y - mean) * (y - mean);
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}

/// The report of a sliced run (`slices.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlicesReport {
    pub command: String,
    pub rate_hz: f64,
    pub wait: WaitMode,
    pub slice_seconds: f64,
    pub warmup_seconds: f64,
    pub slices: Vec<Slice>,
    /// Over the slices: `loop / floor` round trip p50, the two p50s themselves (ns), and the
    /// law's p50 and p99 in the loop (ns).
    pub ratio: Option<Spread>,
    pub loop_round_trip_p50_ns: Option<Spread>,
    pub floor_round_trip_p50_ns: Option<Spread>,
    pub control_law_p50_ns: Option<Spread>,
    pub control_law_p99_ns: Option<Spread>,
    #[serde(default)]
    pub cache_reread_p99_ns: Option<Spread>,
    #[serde(default)]
    pub law_floor_p99_ns: Option<Spread>,
    /// Spearman's rank correlation over the slices of the law's p50 in the loop with the
    /// floor's round trip p50: near 1 when the law is slow in the slices where the bare
    /// transport is slow too (the host, not the law's own code; `None` below 3 slices).
    pub law_vs_floor_rank_correlation: Option<f64>,
}

impl SlicesReport {
    /// The report of `slices` (pure).
    pub fn of(rate_hz: f64, wait: WaitMode, opts: &LoopOptions, slices: Vec<Slice>) -> Self {
        let spread = |f: fn(&Slice) -> Option<f64>| Spread::of(slices.iter().filter_map(f));
        Self {
            command: "loop --slices".into(),
            rate_hz,
            wait,
            slice_seconds: opts.seconds,
            warmup_seconds: opts.warmup,
            ratio: spread(|s| s.ratio),
            loop_round_trip_p50_ns: spread(|s| Some(s.loop_round_trip_p50_ns as f64)),
            floor_round_trip_p50_ns: spread(|s| Some(s.floor_round_trip_p50_ns as f64)),
            control_law_p50_ns: spread(|s| Some(s.control_law_p50_ns as f64)),
            control_law_p99_ns: spread(|s| Some(s.control_law_p99_ns as f64)),
            cache_reread_p99_ns: spread(|s| s.cache_reread_p99_ns.map(|v| v as f64)),
            law_floor_p99_ns: spread(|s| s.law_floor_p99_ns.map(|v| v as f64)),
            law_vs_floor_rank_correlation: rank_correlation(
                &slices
                    .iter()
                    .map(|s| s.control_law_p50_ns as f64)
                    .collect::<Vec<_>>(),
                &slices
                    .iter()
                    .map(|s| s.floor_round_trip_p50_ns as f64)
                    .collect::<Vec<_>>(),
            ),
            slices,
        }
    }

    /// The terminal table: one row per slice, then the spread.
    pub fn table(&self) -> String {
        let mut out = format!(
            "bench loop --slices: {} slices of {} s (+ {} s warm-up each) at {} Hz, {}\n\
             slice  loop rt p50  floor rt p50  loop/floor  law p50  law p99  re-read p99  law floor p99  misses\n",
            self.slices.len(),
            self.slice_seconds,
            self.warmup_seconds,
            self.rate_hz,
            self.wait.as_str()
        );
        for (k, s) in self.slices.iter().enumerate() {
            out += &format!(
                "{k:5}  {:>11}  {:>12}  {:>10}  {:>7}  {:>7}  {:>11}  {:>13}  {:>6}\n",
                fmt_us(s.loop_round_trip_p50_ns),
                fmt_us(s.floor_round_trip_p50_ns),
                s.ratio.map_or("-".into(), |r| format!("{r:.3}x")),
                fmt_us(s.control_law_p50_ns),
                fmt_us(s.control_law_p99_ns),
                s.cache_reread_p99_ns.map_or("-".into(), fmt_us),
                s.law_floor_p99_ns.map_or("-".into(), fmt_us),
                s.misses
            );
        }
        let line = |name: &str, s: &Option<Spread>, unit: fn(f64) -> String| match s {
            Some(s) => format!(
                "{name}: median {}, quartiles {} .. {}, range {} .. {}\n",
                unit(s.median),
                unit(s.q1),
                unit(s.q3),
                unit(s.min),
                unit(s.max)
            ),
            None => format!("{name}: -\n"),
        };
        let us = |ns: f64| format!("{} us", fmt_us(ns.round() as u64));
        out += &line("round trip loop/floor p50", &self.ratio, |r| {
            format!("{r:.3}x")
        });
        out += &line("loop round trip p50", &self.loop_round_trip_p50_ns, us);
        out += &line("floor round trip p50", &self.floor_round_trip_p50_ns, us);
        out += &line("law p50 in the loop", &self.control_law_p50_ns, us);
        out += &line("law p99 in the loop", &self.control_law_p99_ns, us);
        out += &line(
            "cache floor re-read p99 (the law's gap)",
            &self.cache_reread_p99_ns,
            us,
        );
        out += &line(
            "law floor p99 (after the loop's wait, no bus)",
            &self.law_floor_p99_ns,
            us,
        );
        if let Some(rho) = self.law_vs_floor_rank_correlation {
            out +=
                &format!("law p50 against floor p50 over the slices: rank correlation {rho:.2}\n");
        }
        out
    }
}

/// The options of one slice: `--seconds` shared out; refused up front when a slice would be
/// too short to give a p50.
pub fn slice_options(opts: &LoopOptions, rate: f64, n: u32) -> anyhow::Result<LoopOptions> {
    let seconds = opts.seconds / f64::from(n);
    if seconds * rate < MIN_SLICE_TICKS {
        bail!(
            "--slices {n}: {seconds} s per slice is {:.0} ticks at {rate} Hz; give each slice \
             at least {MIN_SLICE_TICKS} ticks (more --seconds or fewer slices)",
            seconds * rate
        );
    }
    Ok(LoopOptions {
        seconds,
        ..opts.clone()
    })
}

/// Runs the slices one after the other, each into `out_dir/slice-K`.
pub fn run(
    opts: &LoopOptions,
    rate: f64,
    wait: WaitMode,
    n: u32,
    out_dir: &Path,
) -> anyhow::Result<SlicesReport> {
    let each = slice_options(opts, rate, n)?;
    let mut slices = Vec::with_capacity(n as usize);
    for k in 0..n {
        eprintln!("bench loop: slice {} of {n} (floors, then the loop)", k + 1);
        let dir = out_dir.join(format!("slice-{k:03}"));
        let run = run_once(&each, rate, wait, &dir, false, false)?;
        let r = &run.report;
        slices.push(Slice {
            loop_round_trip_p50_ns: r.loop_figures.round_trip.p50,
            floor_round_trip_p50_ns: r.floors.pingpong.round_trip.p50,
            ratio: r.ratios.round_trip_vs_pingpong.p50,
            control_law_p50_ns: r.loop_figures.control_law.p50,
            control_law_p99_ns: r.loop_figures.control_law.p99,
            misses: r.budget.misses,
            cache_reread_p99_ns: r
                .floors
                .cache
                .as_ref()
                .and_then(|c| c.after(law_gap_ns(r.settings.period_ns, each.rehearse_us)))
                .map(|st| st.p99),
            law_floor_p99_ns: r.floors.law.as_ref().map(|l| l.after_wait.p99),
        });
    }
    Ok(SlicesReport::of(rate, wait, &each, slices))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rank_correlation_follows_order_not_size_and_shares_ties() {
        let a = [1.0, 2.0, 3.0, 4.0];
        let rho = |b: &[f64]| rank_correlation(&a, b).expect("defined");
        assert!((rho(&[10.0, 20.0, 300.0, 4000.0]) - 1.0).abs() < 1e-12);
        assert!((rho(&[4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert_eq!(ranks(&[5.0, 1.0, 5.0]), vec![1.5, 0.0, 1.5]);
        assert!(rank_correlation(&a, &[1.0, 1.0, 1.0, 1.0]).is_none());
        assert!(rank_correlation(&a[..2], &a[..2]).is_none());
    }
}
