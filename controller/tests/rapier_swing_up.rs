//! The controller against the second plant: the default preset swings up the rapier multibody
//! (an engine that knows nothing of our equations), in process, at the preset's rate, as it
//! swings up the RK4 simulator.

use controller::{Config, Controller, Measurement};
use plant::model::{Model, Params, StateVector};
use plant::rapier_plant::RapierPlant;
use plant::simulator::{DEFAULT_SUBSTEPS, Limits, Simulator};

/// Upright from when to the end of a 20 s run (None if not upright at the end), max |x|, and the
/// end-stop hits.
fn swing_up(
    mut state: impl FnMut() -> StateVector,
    mut step: impl FnMut(f64, f64) -> u64,
) -> (Option<f64>, f64, u64) {
    let config = Config::preset("default").unwrap();
    let dt = config.period_s;
    let mut controller = Controller::new(config).unwrap();
    let mut upright_since: Option<f64> = None;
    let mut max_x: f64 = 0.0;
    let mut hits = 0;
    for k in 0..(20.0 / dt).round() as usize {
        let t = k as f64 * dt;
        let s = state();
        let out = controller.step(&Measurement {
            t,
            x: [s[0], s[1], s[2], s[3], s[4], s[5]],
            velocities_valid: true,
        });
        hits = step(out.u, dt);
        max_x = max_x.max(s[0].abs());
        let up = controller::judge::upright(&[s[0], s[1], s[2], s[3], s[4], s[5]]);
        upright_since = if up { upright_since.or(Some(t)) } else { None };
    }
    (upright_since, max_x, hits)
}

#[test]
fn default_preset_swings_up_the_rapier_plant() {
    let start = StateVector::from(plant::model::HANGING);
    let plant = std::cell::RefCell::new(RapierPlant::new(
        Params::default(),
        Limits::default(),
        start,
    ));
    let rapier = swing_up(
        || *plant.borrow().state(),
        |u, dt| {
            let mut p = plant.borrow_mut();
            p.step(u, dt);
            p.end_stop_hits()
        },
    );
    let sim = std::cell::RefCell::new(Simulator::new(
        Model::default(),
        Limits::default(),
        DEFAULT_SUBSTEPS,
        start,
    ));
    let rk4 = swing_up(
        || *sim.borrow().state(),
        |u, dt| {
            let mut s = sim.borrow_mut();
            s.step(u, dt);
            s.end_stop_hits()
        },
    );
    println!("(upright from, max |x|, end-stop hits): rapier {rapier:?}, RK4 simulator {rk4:?}");
    let since = rapier
        .0
        .expect("the rapier plant is not upright at the end");
    // Measured (default preset of 7905c1e): upright from 7.695 s, max |x| 0.343 m; on the RK4
    // simulator 7.700 s and 0.342 m. The swing-up's timing is sensitive to small trajectory
    // differences (an earlier tuning gave 8.2 s against 11.2 s), hence the margin.
    assert!(since < 14.0, "upright only from {since} s");
    assert_eq!(rapier.2, 0, "the cart hit an end stop");
}
