//! `plant run` never publishes a state that is not finite: the run fails before it, naming the
//! state, and what was recorded up to then is written.

use tests::{Fixture, Options, TIMEOUT, plant_summary, trajectory};

#[test]
fn a_state_that_stops_being_finite_fails_the_run_before_it_is_published() {
    let fx = Fixture::new("nonfinite");
    let name = fx.loop_name("a");
    // Every input within its range, yet beyond what the integrator follows: rods of 1 um under
    // 100 m/s^2, one RK4 step per 0.1 s period. The rates explode within three steps.
    let params = fx.dir.join("tiny-rods.toml");
    std::fs::write(&params, "l1 = 1e-6\nl2 = 1e-6\ng = 100\n").unwrap();
    let mut lp = fx.launch(
        &name,
        fx.plant_opts("p")
            .lockstep(5.0)
            .spin()
            .args(["--rate", "10", "--substeps", "1", "--watchdog-periods", "2"])
            .args(["--init", "0,0,3,0,3,0", "--params"])
            .args([params.as_os_str()]),
        fx.controller_opts("c").spin(),
    );
    let status = lp.plant.wait_within(TIMEOUT).unwrap();
    lp.controller.signal(libc::SIGTERM);
    let _ = lp.controller.wait_within(TIMEOUT);
    let err = lp.plant.stderr_text();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains("state 3 (t = 0.3") && err.contains("simulated state is not finite"),
        "{err}"
    );
    let p = plant_summary(&fx.out_dir("p"));
    assert_eq!(p.run.outcome, plant::runtime::timing::Outcome::Error);
    assert_eq!(p.counters.states_published, 3);
    let rows = trajectory(&fx.out_dir("p"));
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[0].x, [0.0, 0.0, 3.0, 0.0, 3.0, 0.0]);
    assert!(rows.iter().all(|r| r.x.iter().all(|v| v.is_finite())));
}
