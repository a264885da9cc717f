//! The plant's trajectory as the bench reads it, and the swing-up's verdict on it.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, anyhow, bail};
use bus_types::Stage;
use controller::closed_loop::stage_name;
use controller::judge::Judge;
use plant::runtime::timing::{self, Metric, Stats};

use super::collect::Written;
use super::{Clock, SwingupArgs, SwingupSummary};
use crate::WaitMode;

/// One trajectory row (`plant-trajectory.csv`).
#[derive(Debug, Clone, Copy)]
pub struct TrajRow {
    pub t: f64,
    pub x: [f64; 6],
    pub u: f64,
    pub stage: u32,
}

/// Reads `plant-trajectory.csv` ([`timing::TRAJECTORY_HEADER`]).
pub fn read_trajectory(path: &Path) -> anyhow::Result<Vec<TrajRow>> {
    let text = plant::input_file::read_to_string(path, plant::input_file::DATA_LIMIT)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let mut rows = Vec::new();
    // A streamed file may end in a cut line (the plant was killed): only whole lines count.
    for (i, line) in timing::complete_lines(&text).enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| anyhow!("{} line {}: {e}", path.display(), i + 1))?;
        if v.len() < 9 {
            bail!("{} line {}: expected 9 fields", path.display(), i + 1);
        }
        rows.push(TrajRow {
            t: v[0],
            x: [v[1], v[2], v[3], v[4], v[5], v[6]],
            u: v[7],
            stage: v[8] as u32,
        });
    }
    Ok(rows)
}

/// The outcome figures of a trajectory, by the rules of `controller simulate`
/// ([`controller::closed_loop`]: upright band, hold times, rail).
pub fn judge(
    rows: &[TrajRow],
    dt: f64,
    rail_half_length: f64,
    end_stop_hits: u64,
) -> SwingupSummary {
    let mut max_u = 0.0f64;
    let mut judge = Judge::new(rail_half_length);
    let mut stage_steps: BTreeMap<String, u64> = BTreeMap::new();
    // The last row is the END_OF_RUN state: its command was not applied.
    let applied = rows.len().saturating_sub(1);
    for (k, r) in rows.iter().enumerate() {
        if k < applied {
            max_u = max_u.max(r.u.abs());
            let name = Stage::from_wire(r.stage).map_or("unknown", stage_name);
            *stage_steps.entry(name.to_owned()).or_default() += 1;
        }
        judge.sample(r.t, &r.x);
    }
    let end_t = rows.last().map_or(0.0, |r| r.t);
    let verdict = judge.verdict(end_t, end_stop_hits);
    SwingupSummary {
        success: verdict.success,
        upright_time_s: verdict.upright_time_s,
        max_abs_x_m: verdict.max_abs_x_m,
        max_abs_u: max_u,
        stage_times_s: stage_steps
            .into_iter()
            .map(|(k, n)| (k, n as f64 * dt))
            .collect(),
        rail_touched: verdict.rail_touched,
        end_stop_hits,
        held_at_end: verdict.held_at_end,
        duration_s: end_t,
        final_state: rows.last().map_or([0.0; 6], |r| r.x),
        steps_per_s: 0.0,
        clock: Clock::Realtime,
        wait: WaitMode::Event,
        rate_hz: 1.0 / dt,
        missed: 0,
        safe_state_entries: 0,
        round_trip: Stats::default(),
        control_law: Stats::default(),
        tick_lateness: Stats::default(),
        plant_cpu: 0,
        controller_cpu: 0,
        rt_priority_granted: false,
        mlock_granted: false,
        floors: None,
        files: BTreeMap::new(),
    }
}

/// The swing-up's summary: the trajectory judged, with the loop's own figures from the
/// processes' summaries and histograms (the floors are the caller's).
pub fn summarise(args: &SwingupArgs, wait: WaitMode, written: &Written) -> SwingupSummary {
    let (ps, cs) = (&written.plant, &written.controller);
    let mut summary = judge(
        &written.rows,
        1.0 / args.rate,
        plant::Limits::default().rail_half_length,
        ps.counters.end_stop_hits,
    );
    let h = &written.histograms;
    summary.steps_per_s = ps.steps_per_s;
    summary.clock = args.clock;
    summary.wait = wait;
    summary.missed = ps.counters.missed;
    summary.safe_state_entries = ps.counters.safe_state_entries;
    summary.round_trip = h.plant_stats(Metric::RoundTrip);
    summary.control_law = h.controller_stats(Metric::ControlLaw);
    summary.tick_lateness = h.plant_stats(Metric::TickLateness);
    summary.plant_cpu = args.plant_cpu;
    summary.controller_cpu = args.controller_cpu;
    summary.rt_priority_granted = ps.run.rt.rt_priority_granted && cs.run.rt.rt_priority_granted;
    summary.mlock_granted = ps.run.rt.mlock_granted && cs.run.rt.mlock_granted;
    summary
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: f64, x: f64, th1: f64, th2: f64, stage: u32) -> TrajRow {
        TrajRow {
            t,
            x: [x, 0.0, th1, 0.0, th2, 0.0],
            u: 1.0,
            stage,
        }
    }

    #[test]
    fn judge_finds_the_upright_time_and_stage_times() {
        let dt = 0.01;
        let rows: Vec<TrajRow> = (0..=1000)
            .map(|k| {
                let t = k as f64 * dt;
                if t < 2.0 {
                    row(t, 0.1, 3.0, 3.0, 1)
                } else {
                    // 2 pi is upright after wrapping.
                    row(t, -0.2, std::f64::consts::TAU, 0.01, 3)
                }
            })
            .collect();
        let s = judge(&rows, dt, 0.5, 0);
        assert!(s.success);
        assert!((s.upright_time_s.unwrap() - 2.0).abs() < 1e-9);
        assert!((s.max_abs_x_m - 0.2).abs() < 1e-12);
        assert!((s.stage_times_s["swing_rod1"] - 2.0).abs() < 1e-9);
        assert!((s.stage_times_s["balance"] - 8.0).abs() < 1e-9);
    }

    #[test]
    fn touching_the_rail_is_no_success() {
        let rows: Vec<TrajRow> = (0..=1000)
            .map(|k| row(k as f64 * 0.01, 0.5, 0.0, 0.0, 3))
            .collect();
        let s = judge(&rows, 0.01, 0.5, 0);
        assert!(s.rail_touched && !s.success);
    }
}
