//! `plant run` never publishes a state that is not finite: the run fails before it, naming the
//! state, and what was recorded up to then is written.

use tests::{Fixture, Options, TIMEOUT, plant_summary, trajectory};

#[test]
fn a_state_that_stops_being_finite_fails_the_run_before_it_is_published() {
    let fx = Fixture::new("nonfinite");
    let name = fx.loop_name("a");
    // A rod rate whose square overflows: the first step cannot be finite.
    let mut lp = fx.launch(
        &name,
        fx.plant_opts("p")
            .lockstep(1.0)
            .spin()
            .args(["--init", "0,0,0,1e200,0,0"]),
        fx.controller_opts("c").spin(),
    );
    let status = lp.plant.wait_within(TIMEOUT).unwrap();
    lp.controller.signal(libc::SIGTERM);
    let _ = lp.controller.wait_within(TIMEOUT);
    let err = lp.plant.stderr_text();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains("state 1 (t = 0.001 s): simulated state is not finite"),
        "{err}"
    );
    let p = plant_summary(&fx.out_dir("p"));
    assert_eq!(p.run.outcome, plant::runtime::timing::Outcome::Error);
    assert_eq!(p.counters.states_published, 1);
    let rows = trajectory(&fx.out_dir("p"));
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0].x, [0.0, 0.0, 0.0, 1e200, 0.0, 0.0]);
}
