//! The planner on a rig the controller is told: where the unplanned catch of rod 1 throws the
//! cart into the rail guard, the planned one holds.

use controller::campaign::{self, RigRanges};
use controller::{Config, closed_loop};

#[test]
fn on_a_told_rig_the_planned_centring_keeps_the_catch_off_the_rail() {
    // A training rig (seed 17, number 76): long rod 1, short rod 2, a 15 ms drive.
    let case = campaign::rig_random_cases(77, 17, &RigRanges::RIG, true)
        .pop()
        .unwrap();
    let config = Config::preset("default").unwrap();
    let mut unplanned = case.run_config(&config);
    unplanned.controller.planner.when = controller::preset::PlanWhen::Never;
    let planned = case.run_config(&config);
    assert!(planned.controller.model_given);

    let guards = |s: &closed_loop::Summary| {
        s.transitions
            .iter()
            .filter(|t| t.to == "rail_guard")
            .count()
    };
    let before = closed_loop::run(&unplanned).unwrap().summary;
    let after = closed_loop::run(&planned).unwrap().summary;
    assert!(
        guards(&before) > 0,
        "the unplanned catch no longer meets the guard"
    );
    assert_eq!(guards(&after), 0);
    assert!(case.judge(&after), "{:?}", after.upright_time_s);
    assert!(after.upright_time_s < before.upright_time_s);
}
