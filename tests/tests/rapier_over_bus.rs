//! The second plant over the bus: `plant run --backend rapier` in lockstep with the controller
//! swings up, and reproduces the in-process loop on the same rapier plant bit for bit (the bus
//! adds transport, never arithmetic, whichever backend is behind the seam).

use controller::{Config, Controller, Measurement};
use plant::model::{Params, StateVector};
use plant::rapier_plant::RapierPlant;
use plant::simulator::Limits;
use tests::{Fixture, plant_summary, trajectory};

const DURATION_S: f64 = 15.0;

/// `(x_k, u_k)` for k = 0..N, and the final state, from the in-process loop.
fn in_process() -> (Vec<([f64; 6], f64)>, [f64; 6]) {
    let config = Config::load("default").expect("default preset");
    let dt = config.period_s;
    let mut controller = Controller::new(config).expect("controller");
    let start = StateVector::from(plant::model::HANGING);
    let mut plant = RapierPlant::new(Params::default(), Limits::default(), start);
    let mut rows = Vec::new();
    for k in 0..(DURATION_S / dt).round() as usize {
        let s = plant.state();
        let x = [s[0], s[1], s[2], s[3], s[4], s[5]];
        let u = controller
            .step(&Measurement {
                t: k as f64 * dt,
                x,
                velocities_valid: true,
            })
            .u;
        rows.push((x, u));
        plant.step(u, dt);
    }
    let s = plant.state();
    (rows, [s[0], s[1], s[2], s[3], s[4], s[5]])
}

#[test]
fn lockstep_swing_up_of_the_rapier_plant_over_the_bus_matches_the_in_process_loop() {
    let (reference, final_state) = in_process();

    let fx = Fixture::new("rapier");
    fx.run_lockstep(
        DURATION_S,
        &["--backend", "rapier"],
        &["--preset", "default"],
    );

    let p = plant_summary(&fx.out_dir("p"));
    assert_eq!(p.backend, "rapier");
    assert_eq!(p.counters.missed, 0);
    let rows = trajectory(&fx.out_dir("p"));
    assert_eq!(
        rows.len(),
        reference.len() + 1,
        "bus rows: the states 0..=N"
    );
    for (k, (bus, (x, u))) in rows.iter().zip(&reference).enumerate() {
        for (i, (b, l)) in bus.x.iter().zip(x).enumerate() {
            assert_eq!(
                b.to_bits(),
                l.to_bits(),
                "state[{i}] at step {k}: bus {b} vs in-process {l}"
            );
        }
        assert_eq!(bus.u.to_bits(), u.to_bits(), "u at step {k}");
    }
    assert_eq!(rows.last().unwrap().x, final_state);

    // Swung up: upright over the last 2 s, rail never touched.
    let upright_at_end = rows[rows.len() - 2000..]
        .iter()
        .all(|r| controller::judge::upright(&r.x));
    assert!(upright_at_end, "rods not upright over the last 2 s");
    assert_eq!(p.counters.end_stop_hits, 0);
}

#[test]
fn rig_parameters_are_refused_by_the_rapier_backend_before_any_work() {
    let fx = Fixture::new("rapierrig");
    let name = fx.loop_name("a");
    let params = fx.dir.join("rig.toml");
    std::fs::write(&params, "m2 = 0.15\njoint1_viscous = 0.001\n").unwrap();
    let params = params.to_str().unwrap();
    let input = fx.dir.join("u.csv");
    std::fs::write(&input, "t,u\n0,1\n").unwrap();
    let expected = "the rapier backend does not model joint1_viscous (= 0.001); use --backend sim";
    let run = fx
        .plant(&name, "p", &["--backend", "rapier", "--params", params])
        .output()
        .expect("plant run");
    let simulate_on = |backend: &str| {
        std::process::Command::new(tests::bin("plant"))
            .args(["simulate", "--backend", backend, "--init", "0,0,3,0,3,0"])
            .arg("--input")
            .arg(&input)
            .arg("--out")
            .arg(fx.dir.join("traj.csv"))
            .args(["--params", params])
            .output()
            .expect("plant simulate")
    };
    let simulate = simulate_on("rapier");
    for (what, out) in [("plant run", &run), ("plant simulate", &simulate)] {
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{what}: {err}");
        assert_eq!(err.lines().count(), 1, "{what}: {err}");
        assert!(err.contains(expected), "{what}: {err}");
    }
    // Refused before any work: the plant opened nothing on its bus.
    assert!(fx.shm_files().is_empty(), "{:?}", fx.shm_files());
    assert_eq!(std::fs::read_dir(&fx.ns.root).unwrap().count(), 0);
    assert!(
        !fx.dir.join("traj.csv").exists(),
        "simulate wrote a trajectory"
    );
    // The same file on the simulator is fine.
    let out = simulate_on("sim");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
