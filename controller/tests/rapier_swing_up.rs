//! The controller against the second plant: the default preset swings up the rapier multibody
//! (an engine that knows nothing of our equations), in process, at the preset's rate, as it
//! swings up the RK4 simulator: the same in-process loop on either backend.

use controller::Config;
use controller::closed_loop::{self, RunConfig, Summary};
use plant::model::{Params, StateVector};
use plant::rapier_plant::{RapierBackend, RapierPlant};
use plant::simulator::Limits;

fn brief(s: &Summary) -> (Option<f64>, bool, f64, u64) {
    (
        s.upright_time_s,
        s.held_at_end,
        s.max_abs_x_m,
        s.end_stop_hits,
    )
}

#[test]
fn default_preset_swings_up_the_rapier_plant() {
    let rc = RunConfig::new(Config::preset("default").unwrap());
    let plant = RapierPlant::new(
        Params::default(),
        Limits::default(),
        StateVector::from(plant::model::HANGING),
    );
    let rapier = closed_loop::run_on(&rc, RapierBackend::new(plant))
        .unwrap()
        .summary;
    let rk4 = closed_loop::run(&rc).unwrap().summary;
    println!(
        "(upright from, held at the end, max |x|, end-stop hits): rapier {:?}, RK4 simulator {:?}",
        brief(&rapier),
        brief(&rk4)
    );
    let since = rapier
        .upright_time_s
        .expect("the rapier plant is never upright for 5 s");
    // The swing-up's timing is sensitive to small trajectory differences (an earlier tuning
    // gave 8.2 s on one engine against 11.2 s on the other), hence the margin.
    assert!(since < 14.0, "upright only from {since} s");
    assert!(
        rapier.held_at_end,
        "the rapier plant is not upright at the end"
    );
    assert_eq!(rapier.end_stop_hits, 0, "the cart hit an end stop");
}
