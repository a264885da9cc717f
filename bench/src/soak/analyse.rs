//! The soak's accounting, pure: the plant's miss causes, the invariants between both
//! processes' counters and the plant's files, the timing rows.

use std::collections::BTreeMap;

use plant::runtime::timing::{ControllerSummary, PlantCounters, PlantSummary, Role, Stats};
use serde::Serialize;

use super::report::{Check, ControllerPart, Invariant, PlantPart, TIMING_ROWS};

/// The numeric counters of a summary as `(name, value)`, in name order (from their serde
/// form, so a counter added to the plant or the controller is listed without a change here).
pub fn counter_fields<T: Serialize>(counters: &T) -> Vec<(String, u64)> {
    match serde_json::to_value(counters) {
        Ok(serde_json::Value::Object(map)) => map
            .into_iter()
            .filter_map(|(k, v)| v.as_u64().map(|n| (k, n)))
            .collect(),
        _ => Vec::new(),
    }
}

/// Whether a plant counter is one cause of `missed` (every `missed_*`, and the answers the
/// actuator-path fault dropped).
pub fn is_miss_cause(name: &str) -> bool {
    name.starts_with("missed_") || name == "fault_commands_dropped"
}

/// The miss causes of the plant's counters, `(name, count)`.
pub fn miss_causes(c: &PlantCounters) -> Vec<(String, u64)> {
    counter_fields(c)
        .into_iter()
        .filter(|(k, _)| is_miss_cause(k))
        .collect()
}

/// The accounting invariants between the plant's counters, the controller's, and the plant's
/// files, for `planned` ticks.
pub fn invariants(planned: u64, p: &PlantPart, c: &ControllerPart) -> Vec<Invariant> {
    let mut out = Vec::new();
    let mut add = |name: &str, values: String, status: Check| {
        out.push(Invariant {
            name: name.to_owned(),
            values,
            status,
        });
    };
    plant_invariants(planned, p, &mut add);
    controller_invariants(p, c, &mut add);
    out
}

/// How an invariant is added: its name, the numbers compared, whether it held.
type Add<'a> = dyn FnMut(&str, String, Check) + 'a;

/// The plant's own accounting: its counters against each other and against its files.
fn plant_invariants(planned: u64, p: &PlantPart, add: &mut Add<'_>) {
    let pc = &p.counters;
    add(
        "plant answered + missed == ticks",
        format!("{} + {} == {}", pc.answered, pc.missed, pc.ticks),
        Check::of(pc.answered + pc.missed == pc.ticks),
    );
    let causes = miss_causes(pc);
    let terms: Vec<String> = causes.iter().map(|(_, n)| n.to_string()).collect();
    add(
        "plant missed == sum of its causes",
        format!("{} == {}", pc.missed, terms.join(" + ")),
        Check::of(pc.missed == causes.iter().map(|(_, n)| n).sum::<u64>()),
    );
    add(
        "plant ticks == planned ticks",
        format!("{} == {planned}", pc.ticks),
        Check::of(pc.ticks == planned),
    );
    add(
        "plant states_published == ticks + 1",
        format!("{} == {} + 1", pc.states_published, pc.ticks),
        Check::of(pc.states_published == pc.ticks + 1),
    );
    match p.trajectory_rows {
        Some(rows) => add(
            "plant-trajectory.csv rows == ticks + 1",
            format!("{rows} == {} + 1", pc.ticks),
            Check::of(rows == pc.ticks + 1),
        ),
        None => add(
            "plant-trajectory.csv rows == ticks + 1",
            "file not read".into(),
            Check::Violated,
        ),
    }
    match (p.ticks_rows, p.ticks_seq_in_order) {
        (Some(rows), Some(in_order)) => add(
            "plant-ticks.csv rows == ticks + 1, seq 0..=ticks in order",
            format!(
                "{rows} == {} + 1, {}",
                pc.ticks,
                if in_order { "in order" } else { "NOT in order" }
            ),
            Check::of(rows == pc.ticks + 1 && in_order),
        ),
        _ => add(
            "plant-ticks.csv rows == ticks + 1, seq 0..=ticks in order",
            "file not read".into(),
            Check::Violated,
        ),
    }
}

/// The controller's accounting, and the counters of both processes against each other.
fn controller_invariants(p: &PlantPart, c: &ControllerPart, add: &mut Add<'_>) {
    let pc = &p.counters;
    let cc = &c.counters;
    let name = "controller states_received + state_seq_gaps == last_seq - first_seq + 1";
    match (c.first_seq, c.last_seq) {
        _ if cc.state_seq_regressions > 0 => add(
            name,
            format!(
                "{} regressions: counted from the last restart only",
                cc.state_seq_regressions
            ),
            Check::NotApplicable,
        ),
        (Some(first), Some(last)) => add(
            name,
            format!(
                "{} + {} == {last} - {first} + 1",
                cc.states_received, cc.state_seq_gaps
            ),
            Check::of(last >= first && cc.states_received + cc.state_seq_gaps == last - first + 1),
        ),
        _ => add(name, "no state received".into(), Check::Violated),
    }
    add(
        "controller commands_published == states_received",
        format!("{} == {}", cc.commands_published, cc.states_received),
        Check::of(cc.commands_published == cc.states_received),
    );
    add(
        "plant answered <= controller commands_published",
        format!("{} <= {}", pc.answered, cc.commands_published),
        Check::of(pc.answered <= cc.commands_published),
    );
    add(
        "plant commands_received <= controller commands_published",
        format!("{} <= {}", pc.commands_received, cc.commands_published),
        Check::of(pc.commands_received <= cc.commands_published),
    );
    add(
        "controller states_received <= plant states_published",
        format!("{} <= {}", cc.states_received, pc.states_published),
        Check::of(cc.states_received <= pc.states_published),
    );
    add(
        "controller answered END_OF_RUN, last_seq == plant last_seq",
        format!(
            "end_of_run {}, {} == {}",
            cc.end_of_run,
            c.last_seq
                .map_or_else(|| "none".to_owned(), |s| s.to_string()),
            p.last_seq
        ),
        Check::of(cc.end_of_run && c.last_seq == Some(p.last_seq)),
    );
}

/// The percentiles of [`TIMING_ROWS`], each from the summary of the process that observes it.
pub fn timing_rows(
    plant: Option<&PlantSummary>,
    controller: Option<&ControllerSummary>,
) -> BTreeMap<String, Stats> {
    let mut timing = BTreeMap::new();
    for (name, role) in TIMING_ROWS {
        let metrics = match role {
            Role::Plant => plant.map(|s| &s.metrics),
            Role::Controller => controller.map(|s| &s.metrics),
        };
        if let Some(st) = metrics.and_then(|m| m.get(name)) {
            timing.insert(name.to_owned(), *st);
        }
    }
    timing
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant::runtime::timing::{ControllerCounters, Outcome};

    fn parts(ticks: u64) -> (PlantPart, ControllerPart) {
        let p = PlantPart {
            outcome: Outcome::Completed,
            error: None,
            last_seq: ticks,
            steps_per_s: 1000.0,
            rt_priority_granted: false,
            mlock_granted: false,
            counters: PlantCounters {
                ticks,
                states_published: ticks + 1,
                commands_received: ticks - 2,
                answered: ticks - 3,
                missed: 3,
                missed_no_command: 2,
                missed_stale_command: 1,
                ..PlantCounters::default()
            },
            trajectory_rows: Some(ticks + 1),
            ticks_rows: Some(ticks + 1),
            ticks_seq_in_order: Some(true),
        };
        let c = ControllerPart {
            outcome: Outcome::Completed,
            error: None,
            first_seq: Some(0),
            last_seq: Some(ticks),
            rt_priority_granted: false,
            mlock_granted: false,
            counters: ControllerCounters {
                states_received: ticks - 1,
                commands_published: ticks - 1,
                states_answered: ticks - 1,
                state_seq_gaps: 2,
                end_of_run: true,
                ..ControllerCounters::default()
            },
        };
        (p, c)
    }

    #[test]
    fn consistent_counters_pass_every_invariant() {
        let (p, c) = parts(1000);
        let checks = invariants(1000, &p, &c);
        assert!(checks.len() >= 10);
        assert!(checks.iter().all(|c| c.status == Check::Ok), "{checks:#?}");
    }

    #[test]
    fn each_broken_count_violates_its_invariant() {
        let violated = |p: &PlantPart, c: &ControllerPart| -> Vec<String> {
            invariants(1000, p, c)
                .into_iter()
                .filter(|i| i.status == Check::Violated)
                .map(|i| i.name)
                .collect()
        };
        let (mut p, c) = parts(1000);
        p.counters.missed_stale_command = 0;
        assert_eq!(violated(&p, &c), ["plant missed == sum of its causes"]);
        let (mut p, c) = parts(1000);
        p.trajectory_rows = Some(1000);
        assert_eq!(violated(&p, &c), ["plant-trajectory.csv rows == ticks + 1"]);
        let (p, mut c) = parts(1000);
        c.counters.state_seq_gaps = 1;
        assert_eq!(
            violated(&p, &c),
            ["controller states_received + state_seq_gaps == last_seq - first_seq + 1"]
        );
        let (p, mut c) = parts(1000);
        c.counters.commands_published = 990;
        assert_eq!(
            violated(&p, &c),
            [
                "controller commands_published == states_received",
                "plant answered <= controller commands_published",
                "plant commands_received <= controller commands_published",
            ]
        );
        let (p, c) = parts(1000);
        assert_eq!(
            invariants(1001, &p, &c)
                .into_iter()
                .filter(|i| i.status == Check::Violated)
                .map(|i| i.name)
                .collect::<Vec<_>>(),
            ["plant ticks == planned ticks"]
        );
        // A regression makes the seq accounting not applicable, not violated.
        let (p, mut c) = parts(1000);
        c.counters.state_seq_regressions = 1;
        c.counters.state_seq_gaps = 0;
        let checks = invariants(1000, &p, &c);
        assert!(checks.iter().all(|c| c.status != Check::Violated));
        assert!(checks.iter().any(|c| c.status == Check::NotApplicable));
    }
}
