//! The verdict of one case and the rates of a campaign, from what the processes wrote: pure,
//! so every rule has a unit test.

use std::collections::BTreeMap;

use controller::closed_loop;
use controller::judge;
use plant::Limits;
use plant::runtime::timing::{ControllerSummary, PlantEventKind, PlantSummary};

use super::collect::Written;
use super::orchestrate::{Ran, Reference};
use super::{
    CaseResult, ClassRate, FaultCase, FaultClass, KillFigures, KillTarget, REALTIME_KILL_SLACK,
};
use crate::swingup::{SwingupSummary, TrajRow};

/// The result of one case (all but its wall time): the swing-up judged on the bus run's
/// trajectory (by the case's own deadline and hold where it says so), the kill's targets, and
/// the agreement with the in-process reference.
pub fn case_result(
    case: &FaultCase,
    ran: &Ran,
    written: &Written,
    reference: Option<&Reference>,
) -> CaseResult {
    let summary = &written.plant;
    let rows = &written.rows;
    let judged = crate::swingup::judge(
        rows,
        1.0 / summary.rate_hz,
        Limits::default().rail_half_length,
        summary.counters.end_stop_hits,
    );
    let process_success = match &case.reference {
        Some(r) if case.judged_by_case => r.judge(&as_closed_loop_summary(&judged, rows)),
        _ => judged.success,
    };
    let kill = judge_kill(
        case,
        summary,
        rows,
        written.controller.as_ref(),
        ran,
        &judged,
    );
    let c = summary.counters;
    CaseResult {
        id: case.id.clone(),
        success: process_success && kill.passed,
        upright_time_s: judged.upright_time_s,
        max_abs_x_m: judged.max_abs_x_m,
        rail_touched: judged.rail_touched,
        safe_state_entries: c.safe_state_entries,
        recovery_s: match case.kill {
            Some(_) => kill.recovery_s,
            None => case.fault_at_s.and_then(|at| recovery_time(rows, at)),
        },
        missed: c.missed,
        states_withheld: c.fault_states_dropped,
        commands_dropped: c.fault_commands_dropped,
        kicks: c.fault_kicks,
        kill: kill.figures,
        in_process_success: reference.map(|r| r.success),
        // From the CSV, not the JSON summary: its floats parse back exactly.
        in_process_identical: reference
            .map(|r| rows.last().is_some_and(|last| last.x == r.final_state)),
        wall_s: 0.0,
    }
}

/// The success rate of each class, in the order of `classes`.
pub fn class_rates(classes: &[FaultClass], results: &[CaseResult]) -> Vec<ClassRate> {
    let mut by_class: BTreeMap<FaultClass, (u64, u64, u64)> = BTreeMap::new();
    for r in results {
        let e = by_class.entry(r.id.class).or_default();
        e.0 += 1;
        e.1 += u64::from(r.success);
        e.2 += u64::from(r.in_process_success.is_some_and(|s| s != r.success));
    }
    classes
        .iter()
        .filter_map(|class| {
            by_class.get(class).map(|&(n, ok, dis)| ClassRate {
                class: *class,
                cases: n,
                successes: ok,
                success_rate: ok as f64 / n as f64,
                in_process_disagreements: dis,
            })
        })
        .collect()
}

/// The recovery time: from `at` to the start of the final stretch in the upright band, if that
/// stretch lasts to the end of the run.
pub fn recovery_time(rows: &[TrajRow], at: f64) -> Option<f64> {
    let up = |r: &TrajRow| judge::upright(&r.x);
    let last_down = rows.iter().rposition(|r| !up(r));
    match last_down {
        None => Some(0.0),
        Some(i) if i + 1 >= rows.len() => None,
        Some(i) => Some((rows[i + 1].t - at).max(0.0)),
    }
}

/// The bus run in the in-process loop's terms, for [`Case::judge`]: the verdicts from
/// [`judge`], and whether the rods stayed in the upright band from the upright time to the
/// last state. What only the in-process loop records (stage times, chattering, transitions)
/// is left empty; the judge does not read it.
pub fn as_closed_loop_summary(judged: &SwingupSummary, rows: &[TrajRow]) -> closed_loop::Summary {
    let up = |r: &TrajRow| judge::upright(&r.x);
    let held_from_upright = judged
        .upright_time_s
        .is_some_and(|t| rows.iter().filter(|r| r.t >= t).all(up));
    closed_loop::Summary {
        success: judged.success,
        upright_time_s: judged.upright_time_s,
        held_from_upright,
        max_abs_x_m: judged.max_abs_x_m,
        max_abs_u: judged.max_abs_u,
        stage_times_s: BTreeMap::new(),
        rail_touched: judged.rail_touched,
        end_stop_hits: judged.end_stop_hits,
        held_at_end: judged.held_at_end,
        duration_s: judged.duration_s,
        final_state: judged.final_state,
        chattering: BTreeMap::new(),
        transitions: Vec::new(),
        transitions_total: 0,
    }
}

/// What a kill case showed, beyond the swing-up's own verdict.
#[derive(Debug, Default)]
pub struct KillOutcome {
    /// Every target of the kill was met.
    pub passed: bool,
    pub figures: KillFigures,
    pub recovery_s: Option<f64>,
}

/// Judges a kill case against the targets of a fault campaign. A killed controller: the plant
/// brakes within the watchdog limit and the cart comes to rest inside the rail before a new controller takes
/// over. A killed plant: the controller finds it gone, answers nothing unasked, and finishes
/// the replacement's run.
pub fn judge_kill(
    case: &FaultCase,
    summary: &PlantSummary,
    rows: &[TrajRow],
    controller: Option<&ControllerSummary>,
    ran: &Ran,
    judged: &SwingupSummary,
) -> KillOutcome {
    let (kill_seq, plant_outage_s) = (ran.kill_seq, ran.plant_outage_s);
    let Some(kill) = case.kill else {
        return KillOutcome {
            passed: true,
            ..KillOutcome::default()
        };
    };
    let rail = Limits::default().rail_half_length;
    match kill.target {
        KillTarget::Controller => {
            let find = |kind, from: u64| {
                summary
                    .events
                    .iter()
                    .find(move |e| e.kind == kind && e.seq >= from)
            };
            // Lockstep: the plant found the loss itself, at the exact tick. Real time asks no
            // liveness question: the loss is the harness's kill, give or take the ticks the
            // signal takes to land.
            let (lost_seq, slack) = match find(PlantEventKind::ControllerLost, 0) {
                Some(l) => (Some(l.seq), 0),
                None => (kill_seq, REALTIME_KILL_SLACK),
            };
            let from = lost_seq.unwrap_or(u64::MAX);
            let entered = find(PlantEventKind::SafeStateEntered, from);
            let back = find(PlantEventKind::ControllerBack, from)
                .or_else(|| find(PlantEventKind::SafeStateLeft, from));
            let safe_after_periods = lost_seq.zip(entered).map(|(l, e)| e.seq - l + 1);
            let cart_stopped = entered.map(|e| {
                let until = back.map_or(rows.len() as u64, |b| b.seq);
                rows.iter()
                    .enumerate()
                    .filter(|(k, _)| (e.seq..=until).contains(&(*k as u64)))
                    .any(|(_, r)| r.x[1].abs() < 1e-9 && r.x[0].abs() < rail)
            });
            let dt = 1.0 / summary.rate_hz;
            let lost_t = lost_seq.map(|k| k as f64 * dt);
            KillOutcome {
                passed: safe_after_periods.is_some_and(|n| n <= summary.watchdog_periods + slack)
                    && cart_stopped == Some(true)
                    && back.is_some(),
                figures: KillFigures {
                    kill_seq: lost_seq,
                    safe_after_periods,
                    cart_stopped,
                    outage_s: lost_t.zip(back).map(|(l, b)| b.t_s - l),
                    plant_losses: None,
                },
                recovery_s: lost_t.and_then(|t| recovery_time(rows, t)),
            }
        }
        KillTarget::Plant => {
            let plant_losses = controller.map(|c| c.counters.plant_losses);
            // The controller only ever answers states: as many commands as states received.
            let answered_only = controller.is_some_and(|c| {
                c.counters.commands_published == c.counters.states_received && c.counters.end_of_run
            });
            KillOutcome {
                passed: plant_losses.is_some_and(|n| n >= 1) && answered_only,
                figures: KillFigures {
                    kill_seq,
                    safe_after_periods: None,
                    cart_stopped: None,
                    outage_s: plant_outage_s,
                    plant_losses,
                },
                // From the kill: the gap without a plant, then the new plant's swing-up.
                recovery_s: plant_outage_s
                    .zip(judged.upright_time_s)
                    .map(|(a, b)| a + b),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::faults_cmd::make_case;
    use crate::swingup::judge;

    #[test]
    fn the_bus_side_of_a_rig_case_is_judged_by_its_deadline_and_hold() {
        use crate::swingup::TrajRow;
        let dt = 0.01;
        let row = |k: usize, th: f64| TrajRow {
            t: k as f64 * dt,
            x: [0.0, 0.0, th, 0.0, th, 0.0],
            u: 0.0,
            stage: 0,
        };
        let reference = make_case(FaultClass::Rig, 1).unwrap().reference.unwrap();
        let verdict = |rows: &[TrajRow]| {
            let judged = judge(rows, dt, 0.5, 0);
            reference.judge(&as_closed_loop_summary(&judged, rows))
        };
        // Upright from 2 s to the end of 20 s: passes.
        let early: Vec<TrajRow> = (0..=2000)
            .map(|k| row(k, if k < 200 { 3.0 } else { 0.0 }))
            .collect();
        assert!(verdict(&early));
        // Upright only from 13 s: a swing-up, but past the rig's 12 s deadline.
        let late: Vec<TrajRow> = (0..=2000)
            .map(|k| row(k, if k < 1300 { 3.0 } else { 0.0 }))
            .collect();
        assert!(judge(&late, dt, 0.5, 0).success && !verdict(&late));
        // Upright from 2 s, out of the band for 0.1 s at 10 s, back to the end: not held.
        let dropped: Vec<TrajRow> = (0..=2000)
            .map(|k| {
                row(
                    k,
                    if k < 200 || (1000..1010).contains(&k) {
                        3.0
                    } else {
                        0.0
                    },
                )
            })
            .collect();
        assert!(judge(&dropped, dt, 0.5, 0).success && !verdict(&dropped));
    }

    #[test]
    fn recovery_is_measured_from_the_fault_to_the_final_upright_stretch() {
        let row = |t: f64, th: f64| crate::swingup::TrajRow {
            t,
            x: [0.0, 0.0, th, 0.0, th, 0.0],
            u: 0.0,
            stage: 0,
        };
        let rows = vec![row(0.0, 0.0), row(1.0, 0.3), row(2.0, 0.0), row(3.0, 0.0)];
        assert_eq!(recovery_time(&rows, 0.5), Some(1.5));
        assert_eq!(recovery_time(&rows[2..], 0.5), Some(0.0));
        assert_eq!(recovery_time(&rows[..2], 0.5), None);
    }
}
