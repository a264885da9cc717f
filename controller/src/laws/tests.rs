//! Tests of the stage laws, the energies and the LQR design on the model.

use super::*;
use plant::Params;

#[test]
fn pfl_gives_the_requested_rod1_acceleration() {
    let model = Model::default();
    for (i, v) in [-50.0, 0.0, 3.0, 120.0].into_iter().enumerate() {
        let s = Vector6::new(0.1, -0.3, 0.1 * i as f64 - 0.15, 1.2, 2.0 - i as f64, -3.0);
        let u = pfl_input(&model, &s, v).unwrap();
        let (acc1, _) = model.angular_accelerations(&s, u);
        assert!((acc1 - v).abs() < 1e-9, "v {v}: got {acc1}");
    }
}

#[test]
fn pfl_gives_the_requested_rod1_acceleration_with_joint_friction() {
    let model = Model::new(Params {
        joint1_viscous: 1e-3,
        joint2_viscous: 8e-4,
        joint1_coulomb: 1.5e-3,
        joint2_coulomb: 1e-3,
        ..Params::TABLE_1
    });
    for v in [-40.0, 0.0, 25.0] {
        let s = Vector6::new(0.0, 0.3, 0.12, -2.0, 1.1, 4.0);
        let u = pfl_input(&model, &s, v).unwrap();
        let (acc1, _) = model.angular_accelerations(&s, u);
        assert!((acc1 - v).abs() < 1e-9, "v {v}: got {acc1}");
    }
}

#[test]
fn quasi_car_obeys_its_reduced_dynamics_at_small_tilt() {
    // xi'' = -g tan th1 exactly when th1 = 0 and th1'' = 0 (the PFL holding rod 1).
    let model = Model::default();
    let s = Vector6::new(0.0, 0.2, 0.0, 0.0, 1.0, 2.5);
    let u = pfl_input(&model, &s, 0.0).unwrap();
    let dt = 1e-6;
    let next = plant::integrator::rk4_step(&model, &s, u, dt);
    let prev = plant::integrator::rk4_step(&model, &s, u, -dt);
    let xi_dd = (quasi_car(&model, &next).0 - 2.0 * quasi_car(&model, &s).0
        + quasi_car(&model, &prev).0)
        / (dt * dt);
    assert!(xi_dd.abs() < 1e-3, "xi'' = {xi_dd}");
}

#[test]
fn dare_solution_satisfies_the_riccati_equation() {
    let model = Model::new(Params::TABLE_1);
    let (a, b) = model.upright_linearisation();
    let (ad, bd) = discretise(&a, &b, 0.001);
    let q = Matrix6::from_diagonal(&Vector6::new(20.0, 5.0, 100.0, 1.0, 200.0, 1.0));
    let r = 0.1;
    let p = solve_dare(&ad, &bd, &q, r).unwrap();
    let pb = p * bd;
    let rhs = ad.transpose() * p * ad
        - ad.transpose() * pb * pb.transpose() * ad / (r + (bd.transpose() * pb)[0])
        + q;
    let rel = (rhs - p).abs().max() / p.abs().max();
    assert!(rel < 1e-9, "residual {rel}");
}

#[test]
fn a_gain_that_does_not_stabilise_is_refused() {
    let model = Model::default();
    let k = lqr_gain(&model, 0.001, &[20.0, 5.0, 100.0, 1.0, 200.0, 1.0], 0.1).unwrap();
    let (a, b) = model.upright_linearisation();
    let (ad, bd) = discretise(&a, &b, 0.001);
    assert_eq!(check_stabilises(&ad, &bd, &k), Ok(()));
    // Upright without feedback falls; the gain with its sign turned pushes the rods over.
    for bad in [[0.0; 6], k.map(|g| -g)] {
        let err = check_stabilises(&ad, &bd, &bad).unwrap_err();
        let LqrError::Unstable { radius } = err else {
            panic!("{err}")
        };
        assert!(radius > 1.0, "{radius}");
    }
    let nan = [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(closed_loop_radius(&ad, &bd, &nan), f64::INFINITY);
}

#[test]
fn weights_that_leave_the_cart_unobserved_give_no_gain() {
    // Without a weight on x and x', the cart's double integrator is left where it is.
    let q = [0.0, 0.0, 100.0, 1.0, 200.0, 1.0];
    let err = lqr_gain(&Model::default(), 0.001, &q, 0.1).unwrap_err();
    assert!(matches!(err, LqrError::Unstable { .. }), "{err}");
}

#[test]
fn lqr_closed_loop_is_stable_and_continuous_limit_is_consistent() {
    let model = Model::default();
    let k = lqr_gain(&model, 0.001, &[20.0, 5.0, 100.0, 1.0, 200.0, 1.0], 0.1).unwrap();
    let (a, b) = model.upright_linearisation();
    let (ad, bd) = discretise(&a, &b, 0.001);
    let kv = nalgebra::RowVector6::from_column_slice(&k);
    let cl = ad - bd * kv;
    let radius = cl
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    assert!(radius < 1.0, "spectral radius {radius}");
    // The rod gains have opposite signs with th2's larger: rod 2 is balanced by moving rod 1
    // under it, against rod 1's own correction.
    assert!(k[2] * k[4] < 0.0 && k[4].abs() > k[2].abs(), "K = {k:?}");
}

#[test]
fn lqr_through_the_drive_lag_stabilises_the_lagged_plant() {
    let model = Model::new(Params {
        actuator_tau: 0.02,
        actuator_gain: 0.9,
        ..Params::TABLE_1
    });
    let q = [20.0, 5.0, 100.0, 1.0, 200.0, 1.0];
    let (k, _) = lqr_gain_lagged(&model, 0.001, &q, 0.0, 0.1).unwrap();
    // The same augmented plant the gain was designed on, closed with u = -K [s, u_d].
    let (a6, b6) = model.upright_linearisation();
    let mut a = SMatrix::<f64, 7, 7>::zeros();
    a.fixed_view_mut::<6, 6>(0, 0).copy_from(&a6);
    a.fixed_view_mut::<6, 1>(0, 6).copy_from(&b6);
    a[(6, 6)] = -1.0 / 0.02;
    let mut b = SVector::<f64, 7>::zeros();
    b[6] = 0.9 / 0.02;
    let (ad, bd) = zoh(&a, &b, 0.001);
    let kv = nalgebra::RowSVector::<f64, 7>::from_row_slice(&k);
    let radius = (ad - bd * kv)
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    assert!(radius < 1.0, "spectral radius {radius}");
    // zoh agrees with the six-state discretisation where they overlap.
    let (d6, _) = discretise(&a6, &b6, 0.001);
    assert!((ad.fixed_view::<6, 6>(0, 0) - d6).abs().max() < 1e-12);
}

#[test]
fn stage1_drains_rods_that_have_far_too_much_energy() {
    let model = Model::default();
    let cfg = Stage1Config {
        kx: 0.0,
        kv: 0.0,
        ..Stage1Config::default()
    };
    let c = *model.coefficients();
    for s in [
        Vector6::new(0.0, 0.0, 0.3, 15.0, -2.0, -20.0),
        Vector6::new(0.0, 0.0, -2.9, -12.0, 1.0, 18.0),
        Vector6::new(0.0, 0.0, 1.2, 9.0, 0.2, 14.0),
    ] {
        assert!(total_energy(&model, &s) > cfg.settle_energy, "{s:?}");
        let u = stage1(&model, &cfg, &mut Stage1State::default(), &s);
        let de = energy_rate_from_u(&model, &s, u);
        assert!(u != 0.0 && de < 0.0, "{s:?}: u {u}, dE/dt from u {de}");
        let power = c.p1 * s[3] * s[2].cos() + c.p2 * s[5] * s[4].cos();
        assert!(
            (de - u * power).abs() < 1e-3 * (u * power).abs().max(1.0),
            "{de} vs {}",
            u * power
        );
    }
}

/// The rate of the rods' energy that `u` adds at `s`, by finite difference of the model's own
/// dynamics.
fn energy_rate_from_u(model: &Model, s: &Vector6<f64>, u: f64) -> f64 {
    let h = 1e-6;
    let rate = |u: f64| {
        let next = s + model.derivative(s, u) * h;
        (model.energy(&next) - model.energy(s)) / h
    };
    rate(u) - rate(0.0)
}

#[test]
fn stage1_drains_a_spinning_rod_2_over_a_hanging_rod_1() {
    let model = Model::default();
    let cfg = Stage1Config {
        kx: 0.0,
        kv: 0.0,
        ..Stage1Config::default()
    };
    // Rod 1 low, rod 2 spinning: little of both rods' energy, much of rod 2's.
    let states = [
        Vector6::new(0.0, 0.0, 2.8, 1.0, 0.5, 15.0),
        Vector6::new(0.0, 0.0, -2.6, -2.0, -0.5, -15.0),
    ];
    for s in states {
        assert!(total_energy(&model, &s) < cfg.settle_energy, "{s:?}");
        assert!(rod2_energy(&model, &s) > cfg.settle_energy2, "{s:?}");
        let u = stage1(&model, &cfg, &mut Stage1State::default(), &s);
        let de = energy_rate_from_u(&model, &s, u);
        assert!(u != 0.0 && de < 0.0, "{s:?}: u {u}, dE/dt from u {de}");
    }
    // Without the rule the same states pump rod 1.
    let off = Stage1Config {
        settle_energy2: 1e9,
        ..cfg
    };
    for s in states {
        let u = stage1(&model, &off, &mut Stage1State::default(), &s);
        assert!(u * s[3] * s[2].cos() > 0.0, "{s:?}: u {u}");
    }
}

#[test]
fn stage1_pumps_energy_in() {
    let model = Model::default();
    let cfg = Stage1Config {
        kx: 0.0,
        kv: 0.0,
        ..Stage1Config::default()
    };
    // dE1/dt has the sign of u th1' cos th1: pumping means u th1' cos th1 > 0.
    for s in [
        Vector6::new(0.0, 0.0, 2.5, 1.0, 2.5, 0.0),
        Vector6::new(0.0, 0.0, -2.5, 1.0, 2.5, 0.0),
        Vector6::new(0.0, 0.0, 0.5, -2.0, 0.0, 0.0),
    ] {
        let u = stage1(&model, &cfg, &mut Stage1State::default(), &s);
        assert!(u * s[3] * s[2].cos() > 0.0, "{s:?}");
    }
}

#[test]
fn swing_path_is_the_integral_of_abs_cos_down_to_the_bottom() {
    // From the bottom nothing, from the horizontal 1, from the top (or over it) 2.
    assert!(swing_path(-2.0).abs() < 1e-6);
    assert!((swing_path(-1.0) - 1.0).abs() < 1e-12);
    assert!((swing_path(0.0) - 2.0).abs() < 1e-12);
    assert!((swing_path(0.5) - 2.0).abs() < 1e-12);
    // Against a midpoint sum of |cos th| from an apex 0.4 rad off the top to the bottom.
    let (from, n) = (0.4_f64, 100_000);
    let h = (std::f64::consts::PI - from) / f64::from(n);
    let sum: f64 = (0..n)
        .map(|i| (from + (f64::from(i) + 0.5) * h).cos().abs() * h)
        .sum();
    assert!((swing_path(from.cos() - 1.0) - sum).abs() < 1e-6);
}

#[test]
fn the_apex_pump_learns_the_friction_loss_and_makes_it_up() {
    // A rod whose half swing gains `G P amplitude - L`: with the loss learnt the pump's
    // amplitude lands the next apex on the target; without it the apex stalls short.
    let cfg = Stage2Config {
        apex_geometry: true,
        apex_loss_smoothing: 0.5,
        ..Stage2Config::default()
    };
    let (g_true, loss_true) = (0.2, 0.03);
    let next = |e: f64, amp: f64, target: f64| {
        (e + g_true * (swing_path(e) + swing_path(target)) * amp - loss_true).min(0.1)
    };
    let run = |cfg: &Stage2Config| {
        let mut st = Stage2State::default();
        let mut e = -0.6;
        for _ in 0..12 {
            st.start_half_swing(cfg, e, cfg.energy_target, true);
            e = next(e, st.amplitude, cfg.energy_target);
        }
        (e, st)
    };
    let (e, st) = run(&cfg);
    assert!((e - cfg.energy_target).abs() < 0.005, "apex {e}");
    assert!((st.loss - loss_true).abs() < 0.005, "loss {}", st.loss);
    let (e_lossless, _) = run(&Stage2Config {
        apex_loss_smoothing: 0.0,
        ..cfg
    });
    assert!(e_lossless < cfg.energy_target - 0.02, "apex {e_lossless}");
}

#[test]
fn a_quasi_car_thrown_outwards_is_braked_through_rod_1s_tilt() {
    // Rod 1 held upright, rod 2 hanging at rest, the quasi-car at 0.25 m running out at
    // 1 m/s: braked now at g tan 0.45 it would still stop beyond 0.3 m.
    let model = Model::default();
    let s = Vector6::new(0.25, 1.0, 0.0, 0.0, std::f64::consts::PI, 0.0);
    let (xi, xi_dot) = quasi_car(&model, &s);
    let cfg = Stage2Config::default();
    let decel = model.params().g * cfg.brake_tilt.tan();
    assert!(xi + xi_dot * xi_dot / (2.0 * decel) > cfg.brake_x);
    let mut st = Stage2State::default();
    let out = stage2(&model, &cfg, 1.0, &mut st, &s, 1e-3);
    assert!(
        (out.joint_accel + decel).abs() < 1e-12,
        "{}",
        out.joint_accel
    );
    // The tilt reference heads for the brake tilt, beyond the pump's own limit.
    for _ in 0..200 {
        stage2(&model, &cfg, 1.0, &mut st, &s, 1e-3);
    }
    assert!(
        st.tilt_ref > cfg.tilt_max && st.tilt_ref <= cfg.brake_tilt,
        "{}",
        st.tilt_ref
    );
    // Without the brake only the linear centring acts, and the tilt stays within tilt_max.
    let off = Stage2Config {
        brake_x: 0.0,
        ..cfg
    };
    let mut st = Stage2State::default();
    let out = stage2(&model, &off, 1.0, &mut st, &s, 1e-3);
    assert!(out.joint_accel > -decel / 2.0, "{}", out.joint_accel);
    // Running inwards is never braked.
    let inwards = Vector6::new(0.25, -1.0, 0.0, 0.0, std::f64::consts::PI, 0.0);
    let mut st = Stage2State::default();
    let out = stage2(&model, &cfg, 1.0, &mut st, &inwards, 1e-3);
    assert!(out.joint_accel.abs() < decel / 2.0, "{}", out.joint_accel);
}
