//! Tests that fail if the physics were wrong: conservation, equilibria, linearisation,
//! frequencies, symmetry, integrator order and accuracy, end stops, parameter files.

use std::f64::consts::PI;

use nalgebra::Matrix6;
use plant::integrator::integrate;
use plant::model::{Model, Params, StateVector};
use plant::simulator::{DEFAULT_DT, DEFAULT_SUBSTEPS, Limits, Simulator};

fn run(
    model: &Model,
    s0: StateVector,
    u: f64,
    seconds: f64,
    dt: f64,
    substeps: u32,
) -> StateVector {
    let steps = (seconds / dt).round() as usize;
    (0..steps).fold(s0, |s, _| integrate(model, &s, u, dt, substeps))
}

/// Energetic starts: both rods far from either equilibrium, fast.
fn large_angle_starts() -> [StateVector; 3] {
    [
        StateVector::new(0.0, 0.0, 2.0, 0.0, -1.0, 0.0),
        StateVector::new(0.1, 0.3, PI / 2.0, 5.0, 0.0, -8.0),
        StateVector::new(0.0, -0.5, 3.0, -10.0, 1.0, 12.0),
    ]
}

#[test]
fn energy_is_conserved_with_zero_input() {
    let model = Model::default();
    for s0 in large_angle_starts() {
        let e0 = model.energy(&s0);
        let scale = model.kinetic_energy(&s0)
            + model.coefficients().g * (model.coefficients().p1 + model.coefficients().p2);
        let mut s = s0;
        let mut worst: f64 = 0.0;
        for _ in 0..10_000 {
            s = integrate(&model, &s, 0.0, DEFAULT_DT, DEFAULT_SUBSTEPS);
            worst = worst.max((model.energy(&s) - e0).abs() / scale);
        }
        // Measured: about 1e-11 relative over 10 s (DEFAULT_DT, DEFAULT_SUBSTEPS).
        assert!(worst < 1e-9, "relative energy drift {worst:e} from {s0:?}");
    }
}

#[test]
fn energy_conservation_catches_the_papers_sign_typo() {
    // Integrating the printed eq (8), with +b th1'^2 sin(th1 - th2) on its left-hand side,
    // must visibly break conservation; the same harness on the model must not.
    let model = Model::default();
    let c = *model.coefficients();
    let printed = |s: &StateVector| {
        let (th1, w1, th2, w2) = (s[2], s[3], s[4], s[5]);
        let off = c.b * (th1 - th2).cos();
        let f1 = c.p1 * c.g * th1.sin() - c.b * w2 * w2 * (th1 - th2).sin();
        let f2 = c.p2 * c.g * th2.sin() - c.b * w1 * w1 * (th1 - th2).sin();
        let det = c.a * c.d - off * off;
        StateVector::new(
            s[1],
            0.0,
            w1,
            (c.d * f1 - off * f2) / det,
            w2,
            (c.a * f2 - off * f1) / det,
        )
    };
    let s0 = large_angle_starts()[0];
    let h = 1e-4;
    let mut s = s0;
    for _ in 0..100_000 {
        let k1 = printed(&s);
        let k2 = printed(&(s + k1 * (h / 2.0)));
        let k3 = printed(&(s + k2 * (h / 2.0)));
        let k4 = printed(&(s + k3 * h));
        s += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
    }
    let drift_printed = (model.energy(&s) - model.energy(&s0)).abs();
    let drift_model = (model.energy(&run(&model, s0, 0.0, 10.0, h, 1)) - model.energy(&s0)).abs();
    assert!(
        drift_printed > 1e-3,
        "printed eq (8) drift {drift_printed:e} J"
    );
    assert!(drift_model < 1e-9, "model drift {drift_model:e} J");
}

#[test]
fn upright_and_hanging_are_equilibria() {
    let model = Model::default();
    for (th1, th2) in [(0.0, 0.0), (PI, PI), (0.0, PI), (PI, 0.0)] {
        let d = model.derivative(&StateVector::new(0.3, 0.0, th1, 0.0, th2, 0.0), 0.0);
        assert!(
            d.abs().max() < 1e-12,
            "not an equilibrium at ({th1}, {th2}): {d}"
        );
    }
    // And a small tilt is not one: gravity acts.
    let d = model.derivative(&StateVector::new(0.0, 0.0, 0.01, 0.0, 0.0, 0.0), 0.0);
    assert!(d[3].abs() > 0.1);
}

fn jacobian(model: &Model, s: &StateVector, u: f64) -> (Matrix6<f64>, StateVector) {
    let h = 1e-6;
    let mut a = Matrix6::zeros();
    for j in 0..6 {
        let mut e = StateVector::zeros();
        e[j] = h;
        let col = (model.derivative(&(s + e), u) - model.derivative(&(s - e), u)) / (2.0 * h);
        a.set_column(j, &col);
    }
    let b = (model.derivative(s, u + h) - model.derivative(s, u - h)) / (2.0 * h);
    (a, b)
}

#[test]
fn linearisation_matches_finite_differences() {
    for params in [
        Params::TABLE_1,
        Params {
            m2: 0.2,
            l1: 0.1,
            m3: 0.0,
            ..Params::TABLE_1
        },
    ] {
        let model = Model::new(params);
        let (a, b) = model.upright_linearisation();
        let (a_fd, b_fd) = jacobian(&model, &StateVector::zeros(), 0.0);
        assert!(
            (a - a_fd).abs().max() < 1e-6,
            "A\n{a}\nfinite differences\n{a_fd}"
        );
        assert!((b - b_fd).abs().max() < 1e-6, "B {b} vs {b_fd}");
    }
}

#[test]
fn upright_poles_and_hanging_frequencies_match_table_1() {
    let model = Model::default();
    let (h, _) = model.upright_h_g();
    let mut poles: Vec<f64> = h.eigenvalues().unwrap().iter().map(|l| l.sqrt()).collect();
    poles.sort_by(f64::total_cmp);
    assert!(
        (poles[0] - 4.997).abs() < 1e-3 && (poles[1] - 10.265).abs() < 1e-3,
        "{poles:?}"
    );

    // Hanging: the finite-difference Jacobian of the nonlinear model has eigenvalues +-i w.
    let hanging = StateVector::new(0.0, 0.0, PI, 0.0, PI, 0.0);
    let (a, _) = jacobian(&model, &hanging, 0.0);
    let stiffness = nalgebra::Matrix2::new(a[(3, 2)], a[(3, 4)], a[(5, 2)], a[(5, 4)]);
    let mut w: Vec<f64> = stiffness
        .eigenvalues()
        .unwrap()
        .iter()
        .map(|l| (-l).sqrt())
        .collect();
    w.sort_by(f64::total_cmp);
    assert!(
        (w[0] - 4.997).abs() < 1e-3 && (w[1] - 10.265).abs() < 1e-3,
        "{w:?}"
    );
}

#[test]
fn small_hanging_oscillation_has_the_slow_period() {
    // Excite the slow mode shape of the hanging linearisation and time zero crossings.
    let model = Model::default();
    let (h, _) = model.upright_h_g();
    let m = h.eigenvalues().unwrap();
    let slow = if m[0] < m[1] { m[0] } else { m[1] };
    let v = (h - nalgebra::Matrix2::identity() * slow).transpose();
    // Null vector of (H - lambda I): orthogonal to its first row.
    let mode = nalgebra::Vector2::new(-v[(1, 0)], v[(0, 0)]).normalize() * 1e-3;
    let mut s = StateVector::new(0.0, 0.0, PI + mode[0], 0.0, PI + mode[1], 0.0);
    let dt = 1e-4;
    let mut crossings = Vec::new();
    let mut prev = s[2] - PI;
    for k in 1..=40_000 {
        s = integrate(&model, &s, 0.0, dt, 1);
        let now = s[2] - PI;
        if prev.signum() != now.signum() {
            crossings.push(k as f64 * dt - dt * now / (now - prev));
        }
        prev = now;
    }
    let half_periods: Vec<f64> = crossings.windows(2).map(|w| w[1] - w[0]).collect();
    let mean = half_periods.iter().sum::<f64>() / half_periods.len() as f64;
    let omega = PI / mean;
    assert!((omega - 4.997).abs() < 2e-3, "slow mode {omega} rad/s");
}

#[test]
fn mirrored_start_gives_mirrored_trajectory() {
    let model = Model::default();
    let s0 = StateVector::new(0.05, 0.2, 2.5, -1.0, -0.7, 3.0);
    let mut a = s0;
    let mut b = -s0;
    for k in 0..5_000 {
        let u = 5.0 * (k as f64 * 0.003).sin();
        a = integrate(&model, &a, u, DEFAULT_DT, DEFAULT_SUBSTEPS);
        b = integrate(&model, &b, -u, DEFAULT_DT, DEFAULT_SUBSTEPS);
        assert!(
            (a + b).abs().max() < 1e-9,
            "asymmetry at step {k}: {a} vs {b}"
        );
    }
}

#[test]
fn rk4_converges_with_fourth_order() {
    let model = Model::default();
    let s0 = large_angle_starts()[1];
    let reference = run(&model, s0, 2.0, 1.0, 1e-3, 64);
    let err = |substeps| {
        (run(&model, s0, 2.0, 1.0, 1e-3 * 4.0, substeps) - reference)
            .abs()
            .max()
    };
    let (e1, e2, e3) = (err(1), err(2), err(4));
    let (order_1, order_2) = ((e1 / e2).log2(), (e2 / e3).log2());
    assert!(
        (3.7..4.3).contains(&order_1) && (3.7..4.3).contains(&order_2),
        "observed orders {order_1}, {order_2} ({e1:e}, {e2:e}, {e3:e})"
    );
}

#[test]
fn default_step_agrees_with_exact_integration_over_five_seconds() {
    // "Exact": the same RK4 with 64x finer steps, whose own error is 64^4 times smaller.
    let model = Model::default();
    for s0 in large_angle_starts() {
        let coarse = run(&model, s0, 0.0, 5.0, DEFAULT_DT, DEFAULT_SUBSTEPS);
        let exact = run(&model, s0, 0.0, 5.0, DEFAULT_DT, DEFAULT_SUBSTEPS * 64);
        let angle_error = (coarse[2] - exact[2])
            .abs()
            .max((coarse[4] - exact[4]).abs());
        assert!(
            angle_error < 1e-6,
            "angle error {angle_error:e} rad from {s0:?}"
        );
    }
}

#[test]
fn end_stop_stops_the_cart_inside_the_rail_and_is_reported() {
    let limits = Limits::default();
    let s0 = StateVector::new(0.4, 1.0, PI, 0.0, PI, 0.0);
    let mut sim = Simulator::new(Model::default(), limits, DEFAULT_SUBSTEPS, s0);
    let mut hit = false;
    for _ in 0..500 {
        hit |= sim.step(10.0, DEFAULT_DT).hit_end_stop;
        assert!(sim.state()[0].abs() <= limits.rail_half_length);
    }
    assert!(hit && sim.end_stop_hits() == 1);
    assert_eq!(sim.state()[0], limits.rail_half_length);
    assert_eq!(sim.state()[1], 0.0);
    // The stop's impulse set the rods swinging.
    assert!(sim.state()[3].abs() + sim.state()[5].abs() > 0.1);
    // Pulling back leaves the stop.
    for _ in 0..100 {
        sim.step(-5.0, DEFAULT_DT);
    }
    assert!(sim.state()[0] < limits.rail_half_length);
}

#[test]
fn actuator_limit_clamps_and_reports() {
    let mut sim = Simulator::new(Model::default(), Limits::default(), 1, StateVector::zeros());
    assert!(sim.step(40.0, 0.001).saturated);
    assert!((sim.state()[1] - 0.015).abs() < 1e-12);
    assert!(!sim.step(f64::NAN, 0.001).saturated || sim.state()[1] == 0.015);
}

#[test]
fn parameter_file_errors_name_the_problem() {
    let err = |text: &str| {
        Params::from_toml_str(text, "p.toml")
            .unwrap_err()
            .to_string()
    };
    assert!(
        err("m2 = 0.1\nmass = 3\n").contains("unknown field `mass`"),
        "{}",
        err("mass = 3")
    );
    assert!(err("m2 = -0.1").contains("m2 = -0.1 is not physical"));
    assert!(err("l1 = 0").contains("l1"));
    assert!(err("g = nan").contains("g"));
    assert!(err("m3 = -1").contains("m3"));
    assert!(err("m2 = \"heavy\"").contains("p.toml"));
    assert!(err("m2 = = 1").contains("line 1"));
    let missing = Params::from_file(std::path::Path::new("/nonexistent/p.toml")).unwrap_err();
    assert!(missing.to_string().contains("/nonexistent/p.toml"));
    assert_eq!(Params::from_toml_str("", "empty").unwrap(), Params::TABLE_1);
}
