//! The real-time part of `bench transports`: every transport in each wake-up mode it has,
//! paced by the clock ([`super::paced`]) with the State alone as the frame, the floor first;
//! iceoryx2 loops side by side at the same rate; and a sweep of rising rates per transport
//! and wake-up, with the highest rate whose misses stay under a stated share.

use std::collections::BTreeMap;

use plant::runtime::flags::within;

use super::link::{ReadMode, Transport};
use super::orchestrate::{self, LoopOutcome, LoopSpec, RunSettings};
use super::report::{
    HighestClean, RateSweep, RealtimeCase, RealtimeReport, RealtimeScale, Reference, SweepPoint,
};
use crate::WaitMode;
use crate::stats::Ratios;

/// Fewest ticks a real-time run may have (a tenth of them is the warm-up).
const MIN_TICKS: u64 = 10;

/// The real-time flags of `bench transports`.
#[derive(Debug, Clone, clap::Args)]
pub struct RealtimeArgs {
    /// Seconds of every real-time case and side-by-side run [0, 3600] (0: no real-time part,
    /// no sweep).
    #[arg(long, default_value_t = 2.0, value_parser = within(0.0, 3600.0))]
    pub realtime_s: f64,
    /// Rate of the real-time cases and side-by-side runs, Hz [1, 100000].
    #[arg(long, default_value_t = 1000.0, value_parser = within(1.0, 100_000.0))]
    pub realtime_hz: f64,
    /// Seconds per point of the rate sweep [0, 600] (0: no sweep).
    #[arg(long, default_value_t = 0.5, value_parser = within(0.0, 600.0))]
    pub sweep_s: f64,
    /// Rates of the sweep, Hz, each [1, 100000].
    #[arg(long, value_delimiter = ',', default_value = "1000,2000,5000,10000,20000",
          value_parser = within(1.0, 100_000.0))]
    pub sweep_rates: Vec<f64>,
    /// Largest share of missed ticks at which a sweep point is clean [0, 1].
    #[arg(long, default_value_t = 0.001, value_parser = within(0.0, 1.0))]
    pub clean_miss_share: f64,
}

fn ticks(seconds: f64, rate_hz: f64) -> u64 {
    (seconds * rate_hz).round() as u64
}

/// Refuses durations too short for [`MIN_TICKS`] at their rates, before anything runs.
pub fn validate(a: &RealtimeArgs) -> anyhow::Result<()> {
    let check = |flag: &str, seconds: f64, rate: f64| {
        let n = ticks(seconds, rate);
        if seconds > 0.0 && n < MIN_TICKS {
            anyhow::bail!(
                "{flag} {seconds}: {n} ticks at {rate} Hz; give at least {MIN_TICKS} ticks, or 0 (off)"
            );
        }
        Ok(())
    };
    check("--realtime-s", a.realtime_s, a.realtime_hz)?;
    if a.realtime_s > 0.0 {
        for &rate in &a.sweep_rates {
            check("--sweep-s", a.sweep_s, rate)?;
        }
    }
    Ok(())
}

/// The in-process runs, one per tick count (every count the run needs, computed once).
#[derive(Default)]
struct References(BTreeMap<u64, Reference>);

impl References {
    fn get(&mut self, steps: u64) -> anyhow::Result<&Reference> {
        Ok(match self.0.entry(steps) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => e.insert(super::reference(steps)?),
        })
    }
}

/// The transports and wake-ups of the real-time part, the floor first.
fn modes(transports: &[Transport], waits: &[WaitMode]) -> Vec<(Transport, WaitMode)> {
    let mut out = Vec::new();
    let mut sorted = transports.to_vec();
    sorted.sort_by_key(|t| (*t != Transport::Shm, *t));
    sorted.dedup();
    for t in sorted {
        for &w in waits {
            if (w == WaitMode::Spin || t.can_block()) && !out.contains(&(t, w)) {
                out.push((t, w));
            }
        }
    }
    out
}

fn spec(transport: Transport, wait: WaitMode) -> LoopSpec {
    LoopSpec {
        transport,
        wait,
        payload: 0,
        read: ReadMode::Full,
    }
}

fn case_of(
    spec: &LoopSpec,
    rate_hz: f64,
    outcome: anyhow::Result<LoopOutcome>,
    r: &Reference,
) -> RealtimeCase {
    let mut case = RealtimeCase {
        transport: spec.transport,
        wait: spec.wait,
        rate_hz,
        outcome: "ok".into(),
        error: None,
        figures: None,
        round_trip: None,
        controller_time: None,
        law: None,
        vs_floor: None,
        payload_mismatches: None,
        matches_reference: None,
    };
    match outcome {
        Err(e) => {
            case.outcome = "error".into();
            case.error = Some(format!("{e:#}"));
        }
        Ok(o) => {
            let missed = o
                .plant
                .realtime
                .as_ref()
                .is_none_or(|f| f.misses + f.warmup_misses > 0);
            case.matches_reference = (!missed).then(|| super::matches(r, &o));
            case.figures = o.plant.realtime;
            case.round_trip = Some(o.plant.round_trip);
            case.controller_time = Some(o.plant.controller_time);
            case.law = Some(o.controller.law);
            case.payload_mismatches = Some(o.controller.payload_mismatches);
        }
    }
    case
}

/// Runs one real-time loop of `seconds` at `rate_hz`.
fn run_case(
    s: &LoopSpec,
    seconds: f64,
    rate_hz: f64,
    base: &RunSettings,
    refs: &mut References,
) -> anyhow::Result<RealtimeCase> {
    let n = ticks(seconds, rate_hz);
    let reference = refs.get(n)?.clone();
    eprintln!(
        "bench transports: real time {} {} at {rate_hz} Hz, {n} ticks",
        s.transport.as_str(),
        s.wait.as_str()
    );
    if let Some(why) = super::skip_reason(s) {
        let mut case = case_of(s, rate_hz, Err(anyhow::anyhow!("{why}")), &reference);
        case.outcome = "skipped".into();
        return Ok(case);
    }
    let outcome = orchestrate::run_loops("rt", &[*s], &settings(base, n, rate_hz))
        .and_then(|mut v| v.pop().ok_or_else(|| anyhow::anyhow!("no outcome")));
    Ok(case_of(s, rate_hz, outcome, &reference))
}

fn settings(base: &RunSettings, ticks: u64, rate_hz: f64) -> RunSettings {
    RunSettings {
        steps: ticks,
        warmup: ticks / 10,
        rate_hz: Some(rate_hz),
        ..*base
    }
}

/// Puts each case's round trip beside the floor's (the `shm` case of the same rate).
fn add_floor_ratios(cases: &mut [RealtimeCase]) {
    let floors: Vec<_> = cases
        .iter()
        .filter(|c| c.transport == Transport::Shm)
        .filter_map(|c| Some((c.rate_hz, c.round_trip?)))
        .collect();
    for case in cases.iter_mut() {
        let floor = floors.iter().find(|(rate, _)| *rate == case.rate_hz);
        if let (Some((_, floor)), Some(rt)) = (floor, &case.round_trip) {
            case.vs_floor = Some(Ratios::of(rt, floor));
        }
    }
}

/// `n` iceoryx2 loops side by side at the rate.
fn run_scale(
    n: usize,
    wait: WaitMode,
    a: &RealtimeArgs,
    base: &RunSettings,
    refs: &mut References,
) -> anyhow::Result<RealtimeScale> {
    let ticks = ticks(a.realtime_s, a.realtime_hz);
    let reference = refs.get(ticks)?.clone();
    eprintln!(
        "bench transports: real time, {n} iceoryx2 loop(s) side by side at {} Hz, {}",
        a.realtime_hz,
        wait.as_str()
    );
    let s = spec(Transport::Iox, wait);
    let outcome = orchestrate::run_loops(
        "rtscale",
        &vec![s; n],
        &settings(base, ticks, a.realtime_hz),
    );
    let mut report = RealtimeScale {
        loops: n,
        wait,
        rate_hz: a.realtime_hz,
        outcome: "ok".into(),
        error: None,
        per_loop: Vec::new(),
        total_misses: None,
        worst_loop_misses: None,
    };
    match outcome {
        Err(e) => {
            report.outcome = "error".into();
            report.error = Some(format!("{e:#}"));
        }
        Ok(outcomes) => {
            report.per_loop = outcomes
                .into_iter()
                .map(|o| case_of(&s, a.realtime_hz, Ok(o), &reference))
                .collect();
            let misses = report
                .per_loop
                .iter()
                .map(|c| c.figures.as_ref().map_or(0, |f| f.misses));
            report.total_misses = Some(misses.clone().sum());
            report.worst_loop_misses = misses.max();
        }
    }
    Ok(report)
}

/// Every mode at every rate; the highest clean rate of each mode.
fn run_sweep(
    modes: &[(Transport, WaitMode)],
    a: &RealtimeArgs,
    base: &RunSettings,
    refs: &mut References,
) -> anyhow::Result<RateSweep> {
    let mut rates = a.sweep_rates.clone();
    rates.sort_by(f64::total_cmp);
    rates.dedup();
    let mut points = Vec::new();
    for &(t, w) in modes {
        for &rate in &rates {
            let case = run_case(&spec(t, w), a.sweep_s, rate, base, refs)?;
            points.push(sweep_point(case, a.clean_miss_share));
        }
    }
    add_floor_ratios_to_points(&mut points);
    let highest_clean = modes
        .iter()
        .map(|&(transport, wait)| HighestClean {
            transport,
            wait,
            rate_hz: points
                .iter()
                .filter(|p| p.case.transport == transport && p.case.wait == wait && p.clean)
                .map(|p| p.case.rate_hz)
                .max_by(f64::total_cmp),
        })
        .collect();
    Ok(RateSweep {
        seconds_per_point: a.sweep_s,
        rates_hz: rates,
        max_miss_share: a.clean_miss_share,
        points,
        highest_clean,
    })
}

/// A point is clean when it ran, every payload was right and its misses are at most
/// `max_share` of its ticks.
pub fn sweep_point(case: RealtimeCase, max_share: f64) -> SweepPoint {
    let miss_share = case
        .figures
        .as_ref()
        .filter(|f| f.ticks > 0)
        .map(|f| f.misses as f64 / f.ticks as f64);
    let clean = case.outcome == "ok"
        && case.payload_mismatches == Some(0)
        && case.matches_reference != Some(false)
        && miss_share.is_some_and(|s| s <= max_share);
    SweepPoint {
        case,
        miss_share,
        clean,
    }
}

fn add_floor_ratios_to_points(points: &mut [SweepPoint]) {
    let mut cases: Vec<RealtimeCase> = points.iter().map(|p| p.case.clone()).collect();
    add_floor_ratios(&mut cases);
    for (p, c) in points.iter_mut().zip(cases) {
        p.case.vs_floor = c.vs_floor;
    }
}

/// Runs the real-time part; `None` when `--realtime-s` is 0.
pub fn run(
    a: &RealtimeArgs,
    transports: &[Transport],
    waits: &[WaitMode],
    loops: &[usize],
    scale_wait: WaitMode,
    base: &RunSettings,
) -> anyhow::Result<Option<RealtimeReport>> {
    if a.realtime_s <= 0.0 {
        return Ok(None);
    }
    let mut refs = References::default();
    let modes = modes(transports, waits);
    let mut cases = Vec::new();
    for &(t, w) in &modes {
        cases.push(run_case(
            &spec(t, w),
            a.realtime_s,
            a.realtime_hz,
            base,
            &mut refs,
        )?);
    }
    add_floor_ratios(&mut cases);
    let mut scale = Vec::new();
    for &n in loops.iter().filter(|&&n| n > 0) {
        scale.push(run_scale(n, scale_wait, a, base, &mut refs)?);
    }
    let sweep = if a.sweep_s > 0.0 && !a.sweep_rates.is_empty() {
        Some(run_sweep(&modes, a, base, &mut refs)?)
    } else {
        None
    };
    let n = ticks(a.realtime_s, a.realtime_hz);
    Ok(Some(RealtimeReport {
        seconds: a.realtime_s,
        rate_hz: a.realtime_hz,
        warmup_ticks: n / 10,
        cases,
        scale,
        sweep,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_floor_comes_first_and_only_spins() {
        let m = modes(
            &[Transport::Udp, Transport::Shm, Transport::Iox],
            &[WaitMode::Spin, WaitMode::Event],
        );
        assert_eq!(m[0], (Transport::Shm, WaitMode::Spin));
        assert_eq!(m.len(), 5);
        assert!(!m.contains(&(Transport::Shm, WaitMode::Event)));
    }

    #[test]
    fn too_short_a_run_is_refused_and_zero_is_off() {
        let mut a = RealtimeArgs {
            realtime_s: 0.005,
            realtime_hz: 1000.0,
            sweep_s: 0.5,
            sweep_rates: vec![1000.0],
            clean_miss_share: 0.001,
        };
        let e = validate(&a).unwrap_err().to_string();
        assert!(e.starts_with("--realtime-s 0.005: 5 ticks"), "{e}");
        a.realtime_s = 0.0;
        a.sweep_s = 0.001;
        assert!(validate(&a).is_ok(), "no sweep without the real-time part");
        a.realtime_s = 1.0;
        assert!(
            validate(&a)
                .unwrap_err()
                .to_string()
                .starts_with("--sweep-s")
        );
    }

    #[test]
    fn a_clean_point_ran_right_and_missed_at_most_its_share() {
        let figures = |misses| super::super::paced::RealtimeFigures {
            rate_hz: 1000.0,
            period_ns: 1_000_000,
            ticks: 1000,
            answered: 1000 - misses,
            misses,
            withheld: 0,
            overruns: 0,
            warmup_misses: 0,
            wake_lateness: Default::default(),
            answer_lateness: Default::default(),
        };
        let case = |misses, outcome: &str| RealtimeCase {
            transport: Transport::Iox,
            wait: WaitMode::Spin,
            rate_hz: 1000.0,
            outcome: outcome.into(),
            error: None,
            figures: Some(figures(misses)),
            round_trip: None,
            controller_time: None,
            law: None,
            vs_floor: None,
            payload_mismatches: Some(0),
            matches_reference: None,
        };
        assert!(sweep_point(case(1, "ok"), 0.001).clean);
        assert!(!sweep_point(case(2, "ok"), 0.001).clean);
        assert!(!sweep_point(case(0, "error"), 0.001).clean);
        assert_eq!(sweep_point(case(2, "ok"), 0.001).miss_share, Some(0.002));
    }
}
