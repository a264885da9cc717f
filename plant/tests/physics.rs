//! Tests that fail if the physics were wrong: conservation, equilibria, linearisation,
//! frequencies, symmetry, integrator order and accuracy, end stops, parameter files, and the
//! rig's non-idealities (friction's energy balance, the actuator's lag, encoder counts).

use std::f64::consts::PI;

use nalgebra::Matrix6;
use plant::faults::{Encoders, quantize};
use plant::integrator::integrate;
use plant::model::{Model, Params, StateVector};
use plant::simulator::{DEFAULT_DT, DEFAULT_SUBSTEPS, Limits, Simulator};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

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
    let hanging = StateVector::from(plant::model::HANGING);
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

/// A rig with friction in both joints: viscous and Coulomb, at twice the rig ranges the
/// controller's campaign draws from.
fn rig_with_friction() -> Params {
    Params {
        joint1_viscous: 2e-3,
        joint2_viscous: 2e-3,
        joint1_coulomb: 3e-3,
        joint2_coulomb: 3e-3,
        ..Params::TABLE_1
    }
}

/// Large swings with the cart at rest (u = 0 keeps it there).
fn swinging_starts() -> [StateVector; 3] {
    large_angle_starts().map(|mut s| {
        s[1] = 0.0;
        s
    })
}

/// RK4 on the state augmented with the work friction has done, `W' = friction_power`: the
/// energy balance `E(0) - E(t) = W(t)` then holds to the integrator's error, not to a
/// quadrature's. Returns the state and `W` after each step.
fn run_with_friction_work(
    model: &Model,
    s0: StateVector,
    seconds: f64,
    h: f64,
) -> Vec<(StateVector, f64)> {
    let f = |s: &StateVector| (model.derivative(s, 0.0), model.friction_power(s));
    let steps = (seconds / h).round() as usize;
    let mut out = Vec::with_capacity(steps);
    let (mut s, mut w) = (s0, 0.0);
    for _ in 0..steps {
        let (k1, p1) = f(&s);
        let (k2, p2) = f(&(s + k1 * (0.5 * h)));
        let (k3, p3) = f(&(s + k2 * (0.5 * h)));
        let (k4, p4) = f(&(s + k3 * h));
        s += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
        w += (p1 + 2.0 * (p2 + p3) + p4) * (h / 6.0);
        out.push((s, w));
    }
    out
}

#[test]
fn friction_takes_out_exactly_the_work_of_its_power() {
    let model = Model::new(rig_with_friction());
    let h = 1e-4;
    for s0 in swinging_starts() {
        let e0 = model.energy(&s0);
        let run = run_with_friction_work(&model, s0, 4.0, h);
        let (s_end, w_end) = run[run.len() - 1];
        let lost = e0 - model.energy(&s_end);
        let mut worst: f64 = 0.0;
        for (s, w) in &run {
            worst = worst.max((e0 - model.energy(s) - w).abs());
        }
        let relative = worst / w_end;
        println!("from {s0:?}: lost {lost:.6} J, worst balance error {worst:e} J ({relative:e})");
        // Measured: 2.6e-13 .. 4.6e-13 of the work at h = 1e-4 (rounding, over 40000 steps).
        assert!(relative < 2e-12, "balance off by {relative:e} of the work");
        // A real loss, a good part of the swing's energy.
        assert!(lost > 0.05, "only {lost} J lost");
    }
}

#[test]
fn friction_dissipates_all_the_time() {
    let model = Model::new(rig_with_friction());
    for s0 in swinging_starts() {
        let mut sim = Simulator::new(model, Limits::default(), DEFAULT_SUBSTEPS, s0);
        let mut energies = vec![model.energy(&s0)];
        let mut worst_rise: f64 = 0.0;
        for k in 1..=5_000 {
            let before = model.energy(sim.state());
            sim.step(0.0, DEFAULT_DT);
            let after = model.energy(sim.state());
            assert!(model.friction_power(sim.state()) >= 0.0);
            worst_rise = worst_rise.max(after - before);
            if k % 250 == 0 {
                energies.push(after);
            }
        }
        println!("from {s0:?}: largest rise in one step {worst_rise:e} J");
        // Each step loses energy (measured: not one rose), up to rounding; every quarter second
        // loses a visible amount.
        assert!(
            worst_rise < 1e-14,
            "energy rose by {worst_rise:e} J in a step"
        );
        for (i, pair) in energies.windows(2).enumerate() {
            assert!(
                pair[1] < pair[0] - 1e-6,
                "no loss over quarter second {i}: {} -> {} J",
                pair[0],
                pair[1]
            );
        }
        // The cart never moved: the loss is the joints'.
        assert_eq!(sim.state()[1], 0.0);
    }
}

#[test]
fn the_actuator_lag_has_the_first_order_step_response() {
    let (tau, u) = (0.02, 2.0);
    for gain in [0.8, 1.0, 1.2] {
        let params = Params {
            actuator_tau: tau,
            actuator_gain: gain,
            ..Params::TABLE_1
        };
        let hanging = StateVector::from(plant::model::HANGING);
        let mut sim = Simulator::new(
            Model::new(params),
            Limits::default(),
            DEFAULT_SUBSTEPS,
            hanging,
        );
        let (mut worst_u, mut worst_v): (f64, f64) = (0.0, 0.0);
        for n in 1..=200 {
            sim.step(u, DEFAULT_DT);
            let t = n as f64 * DEFAULT_DT;
            let delivered = gain * u * (1.0 - (-t / tau).exp());
            let velocity = gain * u * (t - tau * (1.0 - (-t / tau).exp()));
            worst_u = worst_u.max((sim.delivered() - delivered).abs());
            worst_v = worst_v.max((sim.state()[1] - velocity).abs());
        }
        println!("gain {gain}: delivered off by {worst_u:e}, cart velocity off by {worst_v:e}");
        // Measured: 2.4e-15 m/s^2 and 3.9e-16 m/s at most (the lag is solved exactly per
        // sub-step, and the sub-step is driven by its exact mean).
        assert!(worst_u < 1e-12, "delivered off by {worst_u:e}");
        assert!(worst_v < 1e-13, "cart velocity off by {worst_v:e}");
    }
}

#[test]
fn quantize_reads_the_nearest_whole_count() {
    let mut rng = StdRng::seed_from_u64(17);
    for _ in 0..100_000 {
        let value = rng.random_range(-20.0..20.0);
        let step = 10f64.powf(rng.random_range(-6.0..-0.5));
        let q = quantize(value, step);
        let counts = q / step;
        assert!(
            (counts - counts.round()).abs() <= 1e-9 * counts.abs().max(1.0),
            "{value} with step {step} read as {q}: {counts} counts"
        );
        // Reading a count again changes nothing.
        assert_eq!(quantize(q, step), q);
        assert!(
            (q - value).abs() <= 0.5 * step * (1.0 + 1e-9),
            "{value} with step {step} read as {q}"
        );
        assert_eq!(quantize(value, 0.0), value, "step 0 reads exactly");
    }
}

#[test]
fn encoders_quantize_the_positions_and_drop_the_rates_only_when_positions_only() {
    let truth = StateVector::new(0.123_456, -0.7, 3.0, 4.5, -1.234_5, -6.0);
    let counts = Encoders {
        angle_step_rad: std::f64::consts::TAU / 4096.0,
        cart_step_m: 1e-4,
        positions_only: false,
    };
    let mut read = truth;
    counts.read(&mut read);
    let expected_positions = [
        quantize(truth[0], 1e-4),
        quantize(truth[2], counts.angle_step_rad),
        quantize(truth[4], counts.angle_step_rad),
    ];
    assert_eq!([read[0], read[2], read[4]], expected_positions);
    assert_ne!(read[2], truth[2], "an angle off the count grid moved");
    assert_eq!([read[1], read[3], read[5]], [truth[1], truth[3], truth[5]]);

    let mut positions = truth;
    Encoders {
        positions_only: true,
        ..counts
    }
    .read(&mut positions);
    assert_eq!(
        [positions[0], positions[2], positions[4]],
        expected_positions
    );
    assert_eq!([positions[1], positions[3], positions[5]], [0.0; 3]);

    let mut exact = truth;
    Encoders::default().read(&mut exact);
    assert_eq!(exact, truth, "ideal encoders change nothing");
}

#[test]
fn every_rig_key_at_its_default_is_bit_for_bit_table_1() {
    let explicit = Params::from_toml_str(
        "joint1_viscous = 0.0\njoint2_viscous = 0.0\njoint1_coulomb = 0.0\njoint2_coulomb = 0.0\nactuator_tau = 0.0\nactuator_gain = 1.0\n",
        "defaults.toml",
    )
    .unwrap();
    assert!(!explicit.has_friction() && !explicit.has_actuator_dynamics());
    let s0 = StateVector::new(0.0, 0.0, 2.0, 1.0, -1.0, -3.0);
    let mut table = Simulator::new(
        Model::new(Params::TABLE_1),
        Limits::default(),
        DEFAULT_SUBSTEPS,
        s0,
    );
    let mut keys = Simulator::new(
        Model::new(explicit),
        Limits::default(),
        DEFAULT_SUBSTEPS,
        s0,
    );
    // And both are the plain RK4 step, with no actuator in between.
    let mut plain = s0;
    for k in 0..3_000 {
        let u = 2.0 * (4.0 * k as f64 * DEFAULT_DT).cos();
        table.step(u, DEFAULT_DT);
        keys.step(u, DEFAULT_DT);
        plain = integrate(
            &Model::new(Params::TABLE_1),
            &plain,
            u,
            DEFAULT_DT,
            DEFAULT_SUBSTEPS,
        );
        let bits = |s: &StateVector| s.map(f64::to_bits);
        assert_eq!(bits(table.state()), bits(keys.state()), "step {k}");
        assert_eq!(bits(table.state()), bits(&plain), "step {k}");
        assert_eq!(table.delivered().to_bits(), u.to_bits());
        assert_eq!(keys.delivered().to_bits(), u.to_bits());
    }
}

#[test]
fn rig_keys_parse_and_out_of_range_values_are_refused_naming_the_key() {
    let p = Params::from_toml_str(
        "joint1_viscous = 0.001\njoint2_viscous = 0.002\njoint1_coulomb = 0.0015\njoint2_coulomb = 0.0025\nactuator_tau = 0.02\nactuator_gain = 0.8\n",
        "rig.toml",
    )
    .unwrap();
    assert_eq!(
        [
            p.joint1_viscous,
            p.joint2_viscous,
            p.joint1_coulomb,
            p.joint2_coulomb,
            p.actuator_tau,
            p.actuator_gain
        ],
        [0.001, 0.002, 0.0015, 0.0025, 0.02, 0.8]
    );
    assert_eq!((p.m2, p.l1), (Params::TABLE_1.m2, Params::TABLE_1.l1));
    assert!(p.has_friction() && p.has_actuator_dynamics());
    assert_eq!(
        Params::KEYS[7..],
        [
            "joint1_viscous",
            "joint2_viscous",
            "joint1_coulomb",
            "joint2_coulomb",
            "actuator_tau",
            "actuator_gain"
        ]
    );
    let err = |text: &str| {
        Params::from_toml_str(text, "rig.toml")
            .unwrap_err()
            .to_string()
    };
    let mut refused = vec![
        ("actuator_tau = 1.5", "actuator_tau = 1.5 is not physical"),
        (
            "actuator_tau = -0.01",
            "actuator_tau = -0.01 is not physical",
        ),
        ("actuator_gain = 0", "actuator_gain = 0 is not physical"),
        ("actuator_gain = 50", "actuator_gain = 50 is not physical"),
    ];
    let friction_keys = [
        "joint1_viscous",
        "joint2_viscous",
        "joint1_coulomb",
        "joint2_coulomb",
    ];
    let negative: Vec<(String, String)> = friction_keys
        .iter()
        .map(|k| {
            (
                format!("{k} = -0.001"),
                format!("{k} = -0.001 is not physical"),
            )
        })
        .collect();
    let nan: Vec<(String, String)> = Params::KEYS[7..]
        .iter()
        .map(|k| (format!("{k} = nan"), format!("{k} = NaN is not physical")))
        .collect();
    refused.extend(
        negative
            .iter()
            .chain(&nan)
            .map(|(a, b)| (a.as_str(), b.as_str())),
    );
    for (text, needle) in refused {
        let e = err(text);
        assert!(e.contains(needle), "{text}: {e}");
        assert!(!e.contains('\n'), "{text}: {e}");
    }
}
