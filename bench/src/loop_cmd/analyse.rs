//! The loop's figures from what its processes wrote, pure: the per-tick analysis, the budget,
//! the histograms the bench writes.

use std::collections::BTreeMap;

use anyhow::Context;
use hdrhistogram::Histogram;
use plant::runtime::timing::{self, Metric, Stats};

use super::collect::Written;
use super::orchestrate::MeasuredFloors;
use super::paired::Pair;
use crate::report::{Budget, LoopFigures, Warmup};
use crate::stats;

/// Where each figure of [`LoopFigures`] comes from.
fn sources() -> BTreeMap<String, String> {
    let mut sources = BTreeMap::new();
    for k in [
        "tick_lateness",
        "tick_interval",
        "tick_interval_jitter",
        "round_trip",
    ] {
        sources.insert(
            k.to_owned(),
            "plant-ticks.csv (warm-up excluded)".to_owned(),
        );
    }
    for k in ["state_to_controller", "control_law", "controller_cycle"] {
        sources.insert(
            k.to_owned(),
            "controller-histograms.hlog (whole run)".to_owned(),
        );
    }
    for k in ["command_to_plant", "plant_step"] {
        sources.insert(k.to_owned(), "plant-histograms.hlog (whole run)".to_owned());
    }
    sources
}

/// The loop's figures: the per-tick ones (warm-up excluded), the rest from the processes'
/// histogram logs (whole run).
pub fn loop_figures(per_tick: &PerTick, written: &Written) -> LoopFigures {
    let h = &written.histograms;
    LoopFigures {
        ticks: per_tick.ticks,
        tick_lateness: Stats::of(&per_tick.lateness),
        tick_interval: Stats::of(&per_tick.interval),
        tick_interval_jitter: Stats::of(&per_tick.jitter),
        state_to_controller: h.controller_stats(Metric::StateToController),
        command_to_plant: h.plant_stats(Metric::CommandToPlant),
        round_trip: Stats::of(&per_tick.round_trip),
        control_law: h.controller_stats(Metric::ControlLaw),
        controller_cycle: h.controller_stats(Metric::ControllerCycle),
        plant_step: h.plant_stats(Metric::PlantStep),
        sources: sources(),
    }
}

/// The deadline budget: shares of the period and the misses by cause.
pub fn budget(
    per_tick: &PerTick,
    figures: &LoopFigures,
    period_ns: u64,
    deadline_ns: u64,
) -> Budget {
    let share = |ns: u64| ns as f64 / period_ns as f64;
    let misses = per_tick.misses_tick_late + per_tick.misses_missing + per_tick.misses_late;
    Budget {
        period_ns,
        deadline_ns,
        control_law_share_p50: share(figures.control_law.p50),
        control_law_share_p99: share(figures.control_law.p99),
        round_trip_share_p50: share(figures.round_trip.p50),
        round_trip_share_p99: share(figures.round_trip.p99),
        misses,
        misses_tick_late: per_tick.misses_tick_late,
        misses_command_missing: per_tick.misses_missing,
        misses_command_late: per_tick.misses_late,
        miss_share: if per_tick.ticks == 0 {
            0.0
        } else {
            misses as f64 / per_tick.ticks as f64
        },
        ticks_overrun: per_tick.overrun,
    }
}

/// What the warm-up is excluded from and what it is part of.
pub fn warmup(seconds: f64, ticks: u64) -> Warmup {
    Warmup {
        seconds,
        ticks,
        excluded_from: [
            "tick_lateness",
            "tick_interval",
            "tick_interval_jitter",
            "round_trip",
            "budget",
            "floors",
        ]
        .map(String::from)
        .to_vec(),
        included_in: [
            "state_to_controller",
            "command_to_plant",
            "control_law",
            "controller_cycle",
            "plant_step",
        ]
        .map(String::from)
        .to_vec(),
    }
}

/// The histograms the bench writes beside the processes' logs: the loop's (warm-up excluded
/// where [`warmup`] says so) and the floors', by tag.
pub fn histograms(
    per_tick: &PerTick,
    written: &Written,
    floors: &MeasuredFloors,
) -> BTreeMap<String, Histogram<u64>> {
    let mut histograms = BTreeMap::new();
    histograms.insert("loop_tick_lateness".to_owned(), per_tick.lateness.clone());
    histograms.insert("loop_tick_interval".to_owned(), per_tick.interval.clone());
    histograms.insert(
        "loop_tick_interval_jitter".to_owned(),
        per_tick.jitter.clone(),
    );
    histograms.insert("loop_round_trip".to_owned(), per_tick.round_trip.clone());
    for (tag, metric, map) in [
        (
            "loop_state_to_controller",
            timing::Metric::StateToController,
            &written.histograms.controller,
        ),
        (
            "loop_control_law",
            timing::Metric::ControlLaw,
            &written.histograms.controller,
        ),
        (
            "loop_command_to_plant",
            timing::Metric::CommandToPlant,
            &written.histograms.plant,
        ),
    ] {
        if let Some(h) = map.get(metric.name()) {
            histograms.insert(tag.to_owned(), h.clone());
        }
    }
    let floor = [
        ("floor_periodic_lateness", &floors.periodic.lateness),
        ("floor_periodic_interval", &floors.periodic.interval),
        ("floor_pingpong_round_trip", &floors.pingpong.round_trip),
        ("floor_pingpong_ping_to_pong", &floors.pingpong.ping_to_pong),
        ("floor_pingpong_pong_to_ping", &floors.pingpong.pong_to_ping),
        (
            "floor_pingpong_ping_lateness",
            &floors.pingpong.ping_ticks.lateness,
        ),
    ];
    for (tag, h) in floor {
        histograms.insert(tag.to_owned(), h.clone());
    }
    histograms
}

/// What the per-tick file says, warm-up excluded.
#[derive(Debug)]
pub struct PerTick {
    pub ticks: u64,
    pub lateness: Histogram<u64>,
    pub interval: Histogram<u64>,
    pub jitter: Histogram<u64>,
    pub round_trip: Histogram<u64>,
    pub lateness_series: Vec<u64>,
    pub misses_tick_late: u64,
    pub misses_missing: u64,
    pub misses_late: u64,
    pub overrun: u64,
    /// With the in-loop floor (`--probe-floor`): per answered tick whose probe came back,
    /// the loop's round trip and the probe's (and the controller's turn in each, when the
    /// file has its stamps), in tick order; and the answered ticks whose probe did not come
    /// back.
    pub probe_pairs: Vec<Pair>,
    pub probes_missing: u64,
}

/// Analyses `plant-ticks.csv` ([`timing::TICKS_HEADER`]): rows with `seq >= 1 + warmup`
/// (row 0 is the initial state, before any tick) and a deadline are ticks. A tick misses its
/// deadline when the command answering its state was not received by `deadline_ns` after the
/// tick's own deadline; the cause is the tick itself (it started `deadline_ns` or more late),
/// a missing command, or a late one.
pub fn analyse_ticks(
    csv: &str,
    warmup_ticks: u64,
    period_ns: u64,
    deadline_ns: u64,
) -> anyhow::Result<PerTick> {
    let mut lines = csv.lines();
    let header = lines.next().context("the per-tick file is empty")?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let col = |name: &str| {
        cols.iter()
            .position(|c| *c == name)
            .with_context(|| format!("the per-tick file has no column {name:?}"))
    };
    // Older files have no probe column, nor the controller's stamps; a run without the probe
    // writes 0 in it.
    let optional = |name: &str| cols.iter().position(|c| *c == name);
    let c_probe = optional("probe_round_trip_ns");
    let c_turns = [
        optional("state_received_ns"),
        optional("command_published_ns"),
        optional("probe_received_ns"),
        optional("probe_echoed_ns"),
    ];
    let (c_seq, c_deadline, c_wake, c_pub, c_recv, c_cseq) = (
        col("seq")?,
        col("deadline_ns")?,
        col("wake_ns")?,
        col("state_published_ns")?,
        col("command_received_ns")?,
        col("command_seq")?,
    );
    let mut out = PerTick {
        ticks: 0,
        lateness: stats::histogram(),
        interval: stats::histogram(),
        jitter: stats::histogram(),
        round_trip: stats::histogram(),
        lateness_series: Vec::new(),
        misses_tick_late: 0,
        misses_missing: 0,
        misses_late: 0,
        overrun: 0,
        probe_pairs: Vec::new(),
        probes_missing: 0,
    };
    let mut previous_wake: Option<u64> = None;
    for (i, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let get = |c: usize| -> anyhow::Result<i128> {
            f.get(c)
                .and_then(|v| v.trim().parse::<i128>().ok())
                .with_context(|| format!("per-tick file, line {}: bad field {c}", i + 2))
        };
        let seq = get(c_seq)? as u64;
        let deadline = get(c_deadline)? as u64;
        let wake = get(c_wake)? as u64;
        let published = get(c_pub)? as u64;
        let received = get(c_recv)? as u64;
        let command_seq = get(c_cseq)?;
        let probe = c_probe.map(get).transpose()?.unwrap_or(0) as u64;
        let mut stamps = [0u64; 4];
        for (stamp, c) in stamps.iter_mut().zip(c_turns) {
            *stamp = c.map(get).transpose()?.unwrap_or(0) as u64;
        }
        if seq == 0 || deadline == 0 {
            previous_wake = Some(wake);
            continue;
        }
        if seq <= warmup_ticks {
            previous_wake = Some(wake);
            continue;
        }
        out.ticks += 1;
        let lateness = wake.saturating_sub(deadline);
        stats::record(&mut out.lateness, lateness);
        out.lateness_series.push(lateness);
        if lateness >= period_ns {
            out.overrun += 1;
        }
        if let Some(prev) = previous_wake {
            let interval = wake.saturating_sub(prev);
            stats::record(&mut out.interval, interval);
            stats::record(&mut out.jitter, interval.abs_diff(period_ns));
        }
        previous_wake = Some(wake);
        let answered = received > 0 && command_seq == seq as i128;
        if answered {
            let round_trip = received.saturating_sub(published);
            stats::record(&mut out.round_trip, round_trip);
            match probe {
                0 => out.probes_missing += 1,
                p => out.probe_pairs.push(Pair {
                    loop_round_trip: round_trip,
                    probe_round_trip: p,
                    loop_turn: turn(stamps[0], stamps[1]),
                    probe_turn: turn(stamps[2], stamps[3]),
                }),
            }
        }
        if lateness >= deadline_ns {
            out.misses_tick_late += 1;
        } else if !answered {
            out.misses_missing += 1;
        } else if received > deadline + deadline_ns {
            out.misses_late += 1;
        }
    }
    Ok(out)
}

/// The controller's turn from its stamps `taken` and `sent`, when both were written.
fn turn(taken: u64, sent: u64) -> Option<u64> {
    (taken > 0 && sent >= taken).then(|| sent - taken)
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 1_000_000;

    /// A per-tick file of `n` ticks, every answer 5 us after its state, with `edit` applied.
    fn ticks_csv(n: u64, edit: impl Fn(u64, &mut [i128; 13])) -> String {
        let mut out = String::from(timing::TICKS_HEADER);
        out.push('\n');
        let t0 = 1_000_000_000u64;
        for seq in 0..=n {
            let deadline = t0 + seq * P;
            let wake = deadline + 50_000;
            let published = wake + 2_000;
            let mut row = [
                seq as i128,
                deadline as i128,
                wake as i128,
                published as i128,
                (published + 5_000) as i128,
                seq as i128,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            ];
            edit(seq, &mut row);
            let fields: Vec<String> = row.iter().map(|v| v.to_string()).collect();
            out.push_str(&fields.join(","));
            out.push('\n');
        }
        out
    }

    #[test]
    fn an_on_time_run_has_no_misses_and_exact_figures() {
        let t = analyse_ticks(&ticks_csv(1000, |_, _| {}), 100, P, P).unwrap();
        assert_eq!(t.ticks, 900);
        let l = Stats::of(&t.lateness);
        assert!(l.p50.abs_diff(50_000) <= 50 && l.max.abs_diff(50_000) <= 50);
        let r = Stats::of(&t.round_trip);
        assert_eq!(r.n, 900);
        assert!(r.min.abs_diff(5_000) <= 5 && r.max.abs_diff(5_000) <= 5);
        assert_eq!(t.misses_tick_late + t.misses_missing + t.misses_late, 0);
    }

    #[test]
    fn a_skipped_tick_and_bad_answers_are_counted_with_their_causes() {
        let csv = ticks_csv(1000, |seq, row| match seq {
            // The plant woke 1.5 periods late for tick 500: a miss caused by the tick.
            500 => {
                row[2] = row[1] + (P + P / 2) as i128;
                row[3] = row[2] + 1_000;
                row[4] = row[3] + 5_000;
            }
            // No answer to state 600.
            600 => {
                row[4] = 0;
                row[5] = -1;
            }
            // The answer to state 700 came 1.2 periods after the tick's deadline.
            700 => row[4] = row[1] + (P + P / 5) as i128,
            _ => {}
        });
        let t = analyse_ticks(&csv, 10, P, P).unwrap();
        assert_eq!(t.ticks, 990);
        assert_eq!(t.misses_tick_late, 1);
        assert_eq!(t.misses_missing, 1);
        assert_eq!(t.misses_late, 1);
        assert_eq!(t.overrun, 1);
        // The skipped tick is recorded with its true lateness, not dropped.
        assert_eq!(t.lateness.len(), 990);
        assert_eq!(Stats::of(&t.round_trip).n, 989);
    }

    #[test]
    fn probed_ticks_pair_up_with_the_controllers_turns_when_stamped() {
        let csv = ticks_csv(10, |seq, row| {
            if seq % 2 == 0 {
                return;
            }
            // The probe: 3 us round trip, echoed 20 ns after it came; the loop's answer left
            // 400 ns after its state came.
            row[7] = 3_000;
            if seq < 9 {
                row[8] = row[3] + 2_000;
                row[9] = row[8] + 400;
                row[10] = row[1] - 500_000;
                row[11] = row[10] + 1_500;
                row[12] = row[11] + 20;
            }
        });
        let t = analyse_ticks(&csv, 0, P, P).unwrap();
        assert_eq!((t.probe_pairs.len(), t.probes_missing), (5, 5));
        let stamped: Vec<&Pair> = t
            .probe_pairs
            .iter()
            .filter(|p| p.loop_turn.is_some())
            .collect();
        assert_eq!(stamped.len(), 4, "tick 9 has no stamps");
        for p in stamped {
            assert_eq!((p.loop_round_trip, p.probe_round_trip), (5_000, 3_000));
            assert_eq!((p.loop_turn, p.probe_turn), (Some(400), Some(20)));
        }
    }

    #[test]
    fn warm_up_ticks_are_excluded() {
        let csv = ticks_csv(100, |seq, row| {
            if seq <= 20 {
                row[2] = row[1] + 5 * P as i128;
            }
        });
        let t = analyse_ticks(&csv, 20, P, P).unwrap();
        assert_eq!(t.ticks, 80);
        assert_eq!(t.overrun, 0);
    }

    #[test]
    fn a_file_without_a_needed_column_is_refused() {
        let err = analyse_ticks("seq,wake_ns\n1,2\n", 0, P, P).unwrap_err();
        assert!(err.to_string().contains("deadline_ns"), "{err}");
    }
}
