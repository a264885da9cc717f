//! The swing-up over the bus, in lockstep, against the in-process closed loop.
//!
//! Both runs evaluate `u_k = controller(x_k at t = k dt)` and integrate one period with `u_k`
//! held, with the same simulator, preset and initial state, so every command and every state
//! must agree bit for bit: the bus adds transport, never arithmetic.

use controller::closed_loop::{self, RunConfig};
use tests::{Fixture, controller_summary, plant_summary, trajectory};

// Long enough for the preset to swing up and hold (it balances after about 16 s).
const DURATION_S: f64 = 30.0;

fn in_process(initial: [f64; 6]) -> closed_loop::RunResult {
    let mut cfg = RunConfig::new(controller::Config::load("default").expect("default preset"));
    cfg.duration_s = DURATION_S;
    cfg.initial = initial;
    cfg.record = true;
    closed_loop::run(&cfg).expect("in-process run")
}

#[test]
fn lockstep_swing_up_over_the_bus_is_bit_identical_to_the_in_process_loop() {
    let initial = plant::model::HANGING;
    let reference = in_process(initial);

    let fx = Fixture::new("swingup");
    fx.run_lockstep(
        DURATION_S,
        &["--init", "0,0,pi,0,pi,0"],
        &["--preset", "default"],
    );

    let p = plant_summary(&fx.out_dir("p"));
    let c = controller_summary(&fx.out_dir("c"));
    assert_eq!(p.counters.missed, 0);
    assert_eq!(c.counters.hold_commands, 0);
    let rows = trajectory(&fx.out_dir("p"));
    let steps = reference.trajectory.len();
    assert_eq!(rows.len(), steps + 1, "bus rows: the states 0..=N");
    for (k, (bus, local)) in rows.iter().zip(&reference.trajectory).enumerate() {
        assert_eq!(bus.t.to_bits(), local.t.to_bits(), "t at step {k}");
        for i in 0..6 {
            assert_eq!(
                bus.x[i].to_bits(),
                local.x[i].to_bits(),
                "state[{i}] at step {k}: bus {} vs in-process {}",
                bus.x[i],
                local.x[i]
            );
        }
        assert_eq!(
            bus.u.to_bits(),
            local.u.to_bits(),
            "u at step {k}: bus {} vs in-process {}",
            bus.u,
            local.u
        );
        assert_eq!(bus.stage, local.stage as u32, "stage at step {k}");
    }
    // The final state (after the last command) agrees too.
    let last = rows.last().unwrap();
    assert_eq!(last.x, reference.summary.final_state);
    // (The JSON summary is not compared bit for bit: serde_json's default float parser may
    // be off by one ulp; the CSV is parsed with Rust's exact parser.)

    // And the swing-up succeeded: upright at the end, rail never touched.
    assert!(
        reference.summary.success,
        "in-process run failed: {:?}",
        reference.summary
    );
    let upright_at_end = rows[rows.len() - 2000..]
        .iter()
        .all(|r| controller::judge::upright(&r.x));
    assert!(upright_at_end, "rods not upright over the last 2 s");
    assert!(rows.iter().all(|r| r.x[0].abs() < 0.5), "rail touched");
    assert_eq!(p.counters.end_stop_hits, 0);
    assert_eq!(c.last_stage, bus_types::Stage::Balance as u32);
}

#[test]
fn estimated_velocities_over_the_bus_match_the_in_process_loop_bit_for_bit() {
    // The controller ignores the measured rates and runs its observer on the positions, as
    // the in-process loop does with `estimate_velocities`.
    let seconds = 3.0;
    let mut cfg = RunConfig::new(controller::Config::load("default").expect("default preset"));
    cfg.duration_s = seconds;
    cfg.estimate_velocities = true;
    cfg.record = true;
    let reference = closed_loop::run(&cfg).expect("in-process run");

    let fx = Fixture::new("estimate");
    fx.run_lockstep(seconds, &[], &["--estimate-velocities"]);
    let c = controller_summary(&fx.out_dir("c"));
    assert!(c.estimate_velocities);
    assert_eq!(c.plant_period_s, Some(0.001));
    let rows = trajectory(&fx.out_dir("p"));
    assert_eq!(rows.len(), reference.trajectory.len() + 1);
    for (k, (bus, local)) in rows.iter().zip(&reference.trajectory).enumerate() {
        assert_eq!(bus.u.to_bits(), local.u.to_bits(), "u at step {k}");
        assert_eq!(bus.x, local.x, "state at step {k}");
    }
}
