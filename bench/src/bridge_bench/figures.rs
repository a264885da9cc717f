//! What one run of the benchmark measured, read from the files its processes wrote, and the
//! terminal table of all runs.

use std::path::Path;

use anyhow::Context;

use plant::runtime::summary::PlantEventKind;
use plant::runtime::timing::{self, PlantSummary, Role};
use serde::Serialize;

use crate::bridge::summary::{BridgeSide, BridgeSummary, summary_path};
use crate::swingup::{judge, read_trajectory};

/// The bridges' counts of one run (both sides added), when it had bridges.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct BridgeCounts {
    /// Samples a newer one replaced before they were forwarded (latest value).
    pub superseded: u64,
    /// Samples the delay line dropped (it was full).
    pub delay_overflow: u64,
    pub link_up: u64,
    pub link_down: u64,
}

/// A lockstep run: its speed, and whether it ended where the local run ended, to the bit.
#[derive(Debug, Clone, Serialize)]
pub struct Lockstep {
    pub steps_per_s: f64,
    pub final_state: [f64; 6],
    pub same_bits_as_local: bool,
}

/// A real-time swing-up.
#[derive(Debug, Clone, Serialize)]
pub struct Realtime {
    pub success: bool,
    pub upright_time_s: Option<f64>,
    pub round_trip_p50_us: f64,
    pub round_trip_p99_us: f64,
    /// Ticks without the answer to their state in time (late answers count here), of `ticks`.
    pub missed: u64,
    pub ticks: u64,
    pub late_commands: u64,
    /// The plant's `--command-max-age` (periods), and the ticks answered by a command for
    /// an older state within it (counted in the answered ticks, not in `missed`).
    pub command_max_age: u64,
    pub aged_answers: u64,
    pub max_consecutive_misses: u64,
    pub safe_state_entries: u64,
    pub end_stop_hits: u64,
    pub bridges: Option<BridgeCounts>,
    /// Against the local run of the same invocation (none for the local run itself).
    pub over_local: Option<OverLocal>,
}

/// A real-time run across the pair against the local loop run in the same invocation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct OverLocal {
    /// Round trip p50 and p99 minus the local run's, µs.
    pub added_round_trip_p50_us: f64,
    pub added_round_trip_p99_us: f64,
    /// Missed ticks beyond the local run's (its floor on this machine), % of the ticks.
    pub misses_beyond_local_pct: f64,
}

impl OverLocal {
    /// `rt` against `local`.
    pub fn of(rt: &Realtime, local: &Realtime) -> Self {
        let rate = |r: &Realtime| r.missed as f64 / r.ticks.max(1) as f64;
        Self {
            added_round_trip_p50_us: rt.round_trip_p50_us - local.round_trip_p50_us,
            added_round_trip_p99_us: rt.round_trip_p99_us - local.round_trip_p99_us,
            misses_beyond_local_pct: 100.0 * (rate(rt) - rate(local)),
        }
    }
}

/// One row of the table: the local loop (`delay_ms` None) or the loop across the pair.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub delay_ms: Option<f64>,
    pub lockstep: Lockstep,
    pub realtime: Realtime,
}

/// The cut: the link taken down mid-run in namespace B and brought back.
#[derive(Debug, Clone, Serialize)]
pub struct Cut {
    pub down_ms: f64,
    /// The newest state's seq when the link went down, and when it came back up.
    pub down_at_seq: u64,
    pub up_at_seq: u64,
    /// The first safe-state entry at or after the cut, and the first exit after it (seq).
    pub braked_at_seq: Option<u64>,
    pub resumed_at_seq: Option<u64>,
    pub watchdog_periods: u64,
    /// The safe state came at most `watchdog_periods` (and one period of slack) after the cut.
    pub braked_within_watchdog: bool,
    /// The cart in the safe state (from the brake to the resume): its largest |position|
    /// and its smallest speed, against the rail's half length.
    pub cart_max_abs_in_safe_state_m: Option<f64>,
    pub cart_min_speed_in_safe_state_m_s: Option<f64>,
    pub rail_half_length_m: f64,
    pub realtime: Realtime,
}

/// The plant's summary in `dir`.
pub fn plant_summary(dir: &Path) -> anyhow::Result<PlantSummary> {
    let path = timing::summary_path(dir, Role::Plant);
    timing::read_json(&path).with_context(|| format!("cannot read {}", path.display()))
}

/// The lockstep figures of the plant in `dir`, against the local run's final state.
pub fn lockstep(dir: &Path, local: Option<&[f64; 6]>) -> anyhow::Result<Lockstep> {
    let p = plant_summary(dir)?;
    let bits = |x: &[f64; 6]| x.map(f64::to_bits);
    Ok(Lockstep {
        steps_per_s: p.steps_per_s,
        final_state: p.final_state,
        same_bits_as_local: local.is_none_or(|l| bits(l) == bits(&p.final_state)),
    })
}

/// The real-time figures of the plant in `plant_dir` (and of the bridges in `dir`, if any).
pub fn realtime(plant_dir: &Path, bridges_dir: Option<&Path>) -> anyhow::Result<Realtime> {
    let p = plant_summary(plant_dir)?;
    let rows = read_trajectory(&timing::trajectory_path(plant_dir))?;
    let verdict = judge(
        &rows,
        1.0 / p.rate_hz,
        plant::Limits::default().rail_half_length,
        p.counters.end_stop_hits,
    );
    let rt = p.metrics.get("round_trip").copied().unwrap_or_default();
    let c = &p.counters;
    Ok(Realtime {
        success: verdict.success,
        upright_time_s: verdict.upright_time_s,
        round_trip_p50_us: rt.p50 as f64 / 1e3,
        round_trip_p99_us: rt.p99 as f64 / 1e3,
        missed: c.missed,
        ticks: c.ticks,
        late_commands: c.late_commands,
        command_max_age: p.command_max_age,
        aged_answers: c.aged_answers,
        max_consecutive_misses: c.max_consecutive_misses,
        safe_state_entries: c.safe_state_entries,
        end_stop_hits: c.end_stop_hits,
        bridges: bridges_dir.map(bridge_counts).transpose()?,
        over_local: None,
    })
}

fn bridge_counts(dir: &Path) -> anyhow::Result<BridgeCounts> {
    let mut sum = BridgeCounts::default();
    for side in [BridgeSide::Plant, BridgeSide::Controller] {
        let sub = dir.join(format!("bridge-{}", side.as_str()));
        let path = summary_path(&sub, side);
        let s: BridgeSummary =
            timing::read_json(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let c = s.counters;
        sum.superseded += c.in_superseded;
        sum.delay_overflow += c.in_delay_overflow;
        sum.link_up += c.link_up;
        sum.link_down += c.link_down;
    }
    Ok(sum)
}

/// The first safe-state entry at or after `from_seq` and the first exit after that entry.
pub fn brake_and_resume(p: &PlantSummary, from_seq: u64) -> (Option<u64>, Option<u64>) {
    let entered = p
        .events
        .iter()
        .find(|e| e.seq >= from_seq && e.kind == PlantEventKind::SafeStateEntered)
        .map(|e| e.seq);
    let left = entered.and_then(|at| {
        p.events
            .iter()
            .find(|e| e.seq > at && e.kind == PlantEventKind::SafeStateLeft)
            .map(|e| e.seq)
    });
    (entered, left)
}

/// The cart's largest |position| and smallest speed over states `from..to` of the plant's
/// trajectory in `dir` (none when the range holds no state).
pub fn cart_between(dir: &Path, from: u64, to: u64) -> anyhow::Result<Option<(f64, f64)>> {
    let rows = read_trajectory(&timing::trajectory_path(dir))?;
    let (from, to) = (from as usize, (to as usize).min(rows.len()));
    Ok(rows.get(from..to).filter(|r| !r.is_empty()).map(|r| {
        r.iter().fold((0.0f64, f64::INFINITY), |(x, v), row| {
            (x.max(row.x[0].abs()), v.min(row.x[1].abs()))
        })
    }))
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:.digits$}"))
}

/// The terminal table of the rows, and the cut's lines.
pub fn table(rows: &[Row], cut: Option<&Cut>) -> String {
    let mut out = String::from(
        "one-way delay | lockstep steps/s | same bits | 1 kHz swing-up | upright s | round trip p50/p99 us | added p50/p99 us | missed (late) | age, aged answers | beyond local | max miss run | safe-state entries\n",
    );
    for r in rows {
        let rt = &r.realtime;
        let (added, beyond) = rt.over_local.map_or(("-".into(), "-".into()), |o| {
            (
                format!(
                    "{:+.0} / {:+.0}",
                    o.added_round_trip_p50_us, o.added_round_trip_p99_us
                ),
                format!("{:+.2} %", o.misses_beyond_local_pct),
            )
        });
        out += &format!(
            "{:>13} | {:>16.0} | {:>9} | {:>14} | {:>9} | {:>21} | {:>16} | {:>13} | {:>17} | {:>12} | {:>12} | {}\n",
            r.delay_ms.map_or("local".into(), |d| format!("{d} ms")),
            r.lockstep.steps_per_s,
            if r.lockstep.same_bits_as_local {
                "yes"
            } else {
                "NO"
            },
            if rt.success { "success" } else { "failed" },
            opt(rt.upright_time_s, 2),
            format!("{:.0} / {:.0}", rt.round_trip_p50_us, rt.round_trip_p99_us),
            added,
            format!("{} ({})", rt.missed, rt.late_commands),
            format!("{}, {}", rt.command_max_age, rt.aged_answers),
            beyond,
            rt.max_consecutive_misses,
            rt.safe_state_entries,
        );
    }
    if let Some(c) = cut {
        out += &cut_lines(c);
    }
    out
}

fn cut_lines(c: &Cut) -> String {
    let seq = |s: Option<u64>| s.map_or("-".into(), |s| s.to_string());
    let bridges = c.realtime.bridges.unwrap_or_default();
    format!(
        "link cut {:.0} ms (namespace B's end down at seq {}, up at seq {}):\n  \
         safe state at seq {} ({} the {}-period watchdog), resumed at seq {}\n  \
         cart in the safe state: |x| <= {} m (rail +-{} m), slowest {} m/s; end-stop hits {}\n  \
         safe-state entries {}, link down/up seen by the bridges {}/{}; swing-up {}\n",
        c.down_ms,
        c.down_at_seq,
        c.up_at_seq,
        seq(c.braked_at_seq),
        if c.braked_within_watchdog {
            "within"
        } else {
            "NOT within"
        },
        c.watchdog_periods,
        seq(c.resumed_at_seq),
        opt(c.cart_max_abs_in_safe_state_m, 3),
        c.rail_half_length_m,
        opt(c.cart_min_speed_in_safe_state_m_s, 3),
        c.realtime.end_stop_hits,
        c.realtime.safe_state_entries,
        bridges.link_down,
        bridges.link_up,
        if c.realtime.success {
            "success"
        } else {
            "failed"
        },
    )
}
