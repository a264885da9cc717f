//! The rapier plant against the RK4 model: open-loop agreement, hanging frequencies, the sign of
//! the input, energy, geometry and end stops. Tolerances are the figures measured by
//! `cargo run --release -p plant --example rapier_agreement` with a margin (stated per test).

use std::f64::consts::PI;

use plant::model::{Model, Params, StateVector, wrap_angle};
use plant::rapier_plant::{DEFAULT_ENGINE_SUBSTEPS, RapierPlant};
use plant::simulator::{DEFAULT_DT, DEFAULT_SUBSTEPS, Limits, Simulator};

/// Runs both plants open loop and returns the worst |difference| per state component.
fn worst_difference(start: StateVector, seconds: f64, u: impl Fn(f64) -> f64) -> [f64; 6] {
    let params = Params::default();
    let mut sim = Simulator::new(
        Model::new(params),
        Limits::default(),
        DEFAULT_SUBSTEPS,
        start,
    );
    let mut rp = RapierPlant::new(params, Limits::default(), start);
    let mut worst = [0.0f64; 6];
    for k in 0..(seconds / DEFAULT_DT).round() as usize {
        let uk = u(k as f64 * DEFAULT_DT);
        sim.step(uk, DEFAULT_DT);
        rp.step(uk, DEFAULT_DT);
        for (w, d) in worst.iter_mut().zip((sim.state() - rp.state()).iter()) {
            *w = w.max(d.abs());
        }
    }
    worst
}

fn assert_within(name: &str, worst: [f64; 6], position: f64, angle: f64, rate: f64) {
    let ok = worst[0] <= position
        && worst[1] <= rate
        && worst[2] <= angle
        && worst[3] <= rate
        && worst[4] <= angle
        && worst[5] <= rate;
    assert!(
        ok,
        "{name}: worst |rapier - RK4| = {:?} (x, x', th1, th1', th2, th2'); \
         tolerances: x {position:e} m, angles {angle:e} rad, rates {rate:e} /s",
        worst.map(|v| format!("{v:.2e}"))
    );
}

#[test]
fn default_substeps_are_the_documented_ones() {
    let rp = RapierPlant::new(Params::default(), Limits::default(), StateVector::zeros());
    assert_eq!(rp.substeps(), DEFAULT_ENGINE_SUBSTEPS);
}

#[test]
fn small_oscillations_from_hanging_agree_over_ten_seconds() {
    let start = StateVector::new(0.0, 0.0, PI + 0.05, 0.0, PI - 0.03, 0.0);
    let worst = worst_difference(start, 10.0, |_| 0.0);
    // Measured (8 engine sub-steps): angles 3.2e-5 rad, rates 3.4e-5 rad/s, the cart still.
    assert_within("small oscillations, 10 s", worst, 1e-12, 1e-4, 1e-4);
}

#[test]
fn sinusoidal_inputs_from_hanging_agree_over_ten_seconds() {
    // The cart swings between -0.2 and 0.21 m, clear of the stops.
    let start = StateVector::new(-0.2, 0.0, PI, 0.0, PI, 0.0);
    let worst = worst_difference(start, 10.0, |t| 2.0 * (PI * t).cos());
    // Measured (8 engine sub-steps): x 4.0e-5 m (the cart leads by h/2 (v - v0)), angles
    // 2.7e-4 rad, rates 4.8e-4 rad/s.
    assert_within("u = 2 cos(pi t), 10 s", worst, 1.5e-4, 1e-3, 2e-3);
    // Faster than both modes.
    let start = StateVector::from(plant::model::HANGING);
    let worst = worst_difference(start, 10.0, |t| 8.0 * (5.0 * PI * t).cos());
    // Measured (8 engine sub-steps): x 3.2e-5 m, angles 1.1e-3 rad, rates 8.9e-3 rad/s.
    assert_within("u = 8 cos(5 pi t), 10 s", worst, 1e-4, 4e-3, 3e-2);
}

#[test]
fn energetic_large_angle_start_agrees_over_two_seconds() {
    let start = StateVector::new(0.0, 0.0, 2.0, 0.0, -1.0, 0.0);
    let worst = worst_difference(start, 2.0, |_| 0.0);
    // Measured (8 engine sub-steps): angles 2.6e-2 rad, rates 0.19 rad/s. The motion is chaotic,
    // so the first-order phase error grows fast: 0.46 rad by 5 s (it halves with each doubling
    // of the sub-steps, see the example).
    assert_within("large angles, 2 s", worst, 1e-12, 0.07, 0.5);
}

#[test]
fn push_near_upright_agrees_over_half_a_second() {
    let start = StateVector::new(0.0, 0.0, 0.1, 0.0, 0.05, 0.0);
    let worst = worst_difference(start, 0.5, |t| if t < 0.2 { 3.0 } else { 0.0 });
    // Measured (8 engine sub-steps): x 3.8e-5 m, angles 3.1e-3 rad, rates 2.9e-2 rad/s.
    assert_within("u = 3 for 0.2 s near upright", worst, 1.2e-4, 1e-2, 0.1);
}

/// Frequency (rad/s) of the largest Hann-windowed DFT magnitude of `signal` (sampled at `dt`)
/// in `[lo, hi]`, by a coarse scan refined around the peak.
fn peak_frequency(signal: &[f64], dt: f64, lo: f64, hi: f64) -> f64 {
    let n = signal.len() as f64;
    let mean = signal.iter().sum::<f64>() / n;
    let windowed: Vec<f64> = signal
        .iter()
        .enumerate()
        .map(|(k, v)| (v - mean) * (0.5 - 0.5 * (2.0 * PI * k as f64 / n).cos()))
        .collect();
    let magnitude = |w: f64| {
        let (mut re, mut im) = (0.0, 0.0);
        for (k, v) in windowed.iter().enumerate() {
            let (s, c) = (w * k as f64 * dt).sin_cos();
            re += v * c;
            im += v * s;
        }
        re * re + im * im
    };
    let scan = |lo: f64, hi: f64, step: f64| {
        let mut best = (lo, 0.0);
        let mut w = lo;
        while w <= hi {
            let m = magnitude(w);
            if m > best.1 {
                best = (w, m);
            }
            w += step;
        }
        best.0
    };
    let coarse = scan(lo, hi, 0.02);
    scan(coarse - 0.03, coarse + 0.03, 1e-4)
}

#[test]
fn hanging_small_oscillation_shows_both_mode_frequencies() {
    // A start that excites both modes; 20 s of rod 1's angle.
    let start = StateVector::new(0.0, 0.0, PI + 0.01, 0.0, PI - 0.01, 0.0);
    let mut rp = RapierPlant::new(Params::default(), Limits::default(), start);
    let dt = DEFAULT_DT;
    let signal: Vec<f64> = (0..20_000)
        .map(|_| {
            rp.step(0.0, dt);
            rp.state()[2]
        })
        .collect();
    let slow = peak_frequency(&signal, dt, 3.0, 7.5);
    let fast = peak_frequency(&signal, dt, 7.5, 13.0);
    // The model's values are 4.997 and 10.265 rad/s; measured here 4.9968 and 10.2643.
    println!("hanging modes in rapier: {slow:.4} and {fast:.4} rad/s");
    assert!(
        (slow - 4.997).abs() < 5e-3 && (fast - 10.265).abs() < 5e-3,
        "hanging modes at {slow:.4} and {fast:.4} rad/s"
    );
}

#[test]
fn positive_input_from_hanging_tilts_rod_1_the_way_the_model_says() {
    let start = StateVector::from(plant::model::HANGING);
    let params = Params::default();
    let mut sim = Simulator::new(
        Model::new(params),
        Limits::default(),
        DEFAULT_SUBSTEPS,
        start,
    );
    let mut rp = RapierPlant::new(params, Limits::default(), start);
    for _ in 0..20 {
        sim.step(2.0, DEFAULT_DT);
        rp.step(2.0, DEFAULT_DT);
    }
    let (model_d, rapier_d) = (sim.state()[2] - PI, rp.state()[2] - PI);
    // Hanging, cos th1 = -1: a positive cart acceleration drives th1 below pi.
    assert!(model_d < 0.0, "model: th1 - pi = {model_d}");
    assert!(
        rapier_d < 0.0 && (rapier_d - model_d).abs() < 0.05 * model_d.abs(),
        "rapier th1 - pi = {rapier_d}, model {model_d}"
    );
    // And physically, in rapier's own frame: the cart moved to +x, rod 1 trails behind it.
    let poses = rp.body_poses();
    assert!(poses[0].com[0] > 0.0 && poses[1].com[0] < poses[0].com[0]);
}

#[test]
fn body_poses_follow_our_geometry() {
    let p = Params::default();
    let s0 = StateVector::new(0.1, 0.2, 2.5, -1.0, -0.7, 3.0);
    let mut rp = RapierPlant::new(p, Limits::default(), s0);
    for _ in 0..300 {
        rp.step(1.0, DEFAULT_DT);
    }
    let s = *rp.state();
    let [cart, rod1, joint, rod2] = rp.body_poses();
    let (s1, c1, s2, c2) = (s[2].sin(), s[2].cos(), s[4].sin(), s[4].cos());
    let expect = [
        (cart.com, [s[0], 0.0]),
        (rod1.com, [s[0] - p.l1 * s1, p.l1 * c1]),
        (joint.com, [s[0] - 2.0 * p.l1 * s1, 2.0 * p.l1 * c1]),
        (
            rod2.com,
            [
                s[0] - 2.0 * p.l1 * s1 - p.l2 * s2,
                2.0 * p.l1 * c1 + p.l2 * c2,
            ],
        ),
    ];
    for (i, (got, want)) in expect.iter().enumerate() {
        assert!(
            (got[0] - want[0]).abs() < 1e-12 && (got[1] - want[1]).abs() < 1e-12,
            "body {i}: rapier {got:?}, from the state {want:?}"
        );
    }
    // rapier's rotation angles are our absolute rod angles (counter-clockwise from upright).
    assert!(wrap_angle(rod1.angle - s[2]).abs() < 1e-12);
    assert!(wrap_angle(rod2.angle - s[4]).abs() < 1e-12);
    assert!(wrap_angle(joint.angle - s[2]).abs() < 1e-12);
    assert!(cart.angle.abs() < 1e-12);
}

#[test]
fn energy_is_roughly_conserved_with_zero_input() {
    let p = Params::default();
    let model = Model::new(p);
    let start = StateVector::new(0.0, 0.0, 2.0, 0.0, -1.0, 0.0);
    let mut rp = RapierPlant::new(p, Limits::default(), start);
    let e0 = rp.body_energy();
    assert!(
        (e0 - model.energy(&start)).abs() < 1e-12,
        "energies differ at the start"
    );
    // Scale: the energy it takes to lift both rods from hanging to upright.
    let c = model.coefficients();
    let scale = 2.0 * c.g * (c.p1 + c.p2);
    let mut worst: f64 = 0.0;
    for _ in 0..5_000 {
        rp.step(0.0, DEFAULT_DT);
        worst = worst.max((rp.body_energy() - e0).abs());
        assert!(rp.state()[1].abs() < 1e-15, "the cart must stay still");
    }
    // Measured (8 engine sub-steps): 1.65e-3 J over 5 s, 9.5e-4 of the swing-up energy; the
    // drift halves with each doubling of the sub-steps (semi-implicit Euler).
    assert!(
        worst < 5e-3,
        "energy drift {worst:e} J over 5 s ({:e} of the swing-up energy)",
        worst / scale
    );
}

#[test]
fn cart_velocity_follows_the_integrated_command() {
    let start = StateVector::new(0.0, 0.0, PI - 0.5, 2.0, PI + 0.3, -1.0);
    let mut rp = RapierPlant::new(Params::default(), Limits::default(), start);
    let mut v = 0.0;
    for k in 0..1000 {
        let u = 3.0 * (k as f64 * 0.01).sin();
        rp.step(u, DEFAULT_DT);
        v += u * DEFAULT_DT;
        assert!(
            (rp.state()[1] - v).abs() < 1e-9,
            "x' = {}, integral of u = {v}",
            rp.state()[1]
        );
    }
}

#[test]
fn end_stop_stops_the_cart_on_the_rail_and_is_reported() {
    let limits = Limits::default();
    let s0 = StateVector::new(0.4, 1.0, PI, 0.0, PI, 0.0);
    let params = Params::default();
    let mut rp = RapierPlant::new(params, limits, s0);
    let mut sim = Simulator::new(Model::new(params), limits, DEFAULT_SUBSTEPS, s0);
    let mut hit = false;
    for _ in 0..500 {
        hit |= rp.step(10.0, DEFAULT_DT).hit_end_stop;
        sim.step(10.0, DEFAULT_DT);
        assert!(rp.state()[0].abs() <= limits.rail_half_length);
    }
    assert!(hit && rp.end_stop_hits() == 1);
    assert_eq!(rp.state()[0], limits.rail_half_length);
    assert_eq!(rp.state()[1], 0.0);
    // The stop's impulse set the rods swinging, as in the simulator.
    let d = sim.state() - rp.state();
    assert!(rp.state()[3].abs() + rp.state()[5].abs() > 0.1);
    // Measured (8 engine sub-steps): 7.4e-3 rad on either rod.
    assert!(
        d[2].abs() < 0.03 && d[4].abs() < 0.05,
        "after the stop, rapier - RK4 = {d:?}"
    );
    // Pulling back leaves the stop.
    for _ in 0..100 {
        rp.step(-5.0, DEFAULT_DT);
    }
    assert!(rp.state()[0] < limits.rail_half_length);
}

#[test]
fn actuator_limit_clamps_and_reports() {
    let mut rp = RapierPlant::new(Params::default(), Limits::default(), StateVector::zeros());
    assert!(rp.step(40.0, 0.001).saturated);
    assert!((rp.state()[1] - 0.015).abs() < 1e-12);
    assert!(rp.step(f64::NAN, 0.001).saturated);
    assert!((rp.state()[1] - 0.015).abs() < 1e-12);
}

#[test]
fn backend_reports_flags_and_brakes_in_the_safe_state() {
    use bus_types::StateFlags;
    use plant::backend::Backend;
    use plant::rapier_plant::RapierBackend;

    let start = StateVector::new(0.0, 1.2, PI - 0.1, 0.0, PI, 0.0);
    let mut b = RapierBackend::new(RapierPlant::new(
        Params::default(),
        Limits::default(),
        start,
    ));
    assert_eq!(b.info().name, "rapier");
    assert!(b.info().simulated && b.info().velocities_measured);
    b.write(100.0);
    b.advance(DEFAULT_DT);
    let r = b.read();
    assert_ne!(r.flags & StateFlags::ACTUATOR_SATURATED, 0);
    assert_ne!(r.flags & StateFlags::VELOCITIES_VALID, 0);
    assert!((r.x[1] - (1.2 + 15.0 * DEFAULT_DT)).abs() < 1e-12);
    for _ in 0..300 {
        let r = b.read();
        let u = b.safe_state_command(&r, DEFAULT_DT);
        b.write(u);
        b.advance(DEFAULT_DT);
    }
    let r = b.read();
    assert!(r.x[1].abs() < 1e-9, "cart still moving: {}", r.x[1]);
    assert!(r.x[0].abs() < Limits::default().rail_half_length);
    assert_eq!(r.flags & StateFlags::RAIL_END_STOP, 0);
    assert!(b.health().ok && b.health().end_stop_hits == 0);
    assert!(b.inject_impulse(2, 0.25));
    assert_eq!(b.read().x[5], 0.25 + r.x[5]);
}

#[test]
fn kicks_change_one_rod_rate_and_then_follow_the_model() {
    let start = StateVector::from(plant::model::HANGING);
    let params = Params::default();
    let mut rp = RapierPlant::new(params, Limits::default(), start);
    let mut sim = Simulator::new(
        Model::new(params),
        Limits::default(),
        DEFAULT_SUBSTEPS,
        start,
    );
    rp.kick(1, 0.5);
    sim.kick(1, 0.5);
    assert_eq!(rp.state()[3], 0.5);
    assert!(rp.state()[5].abs() < 1e-15);
    rp.kick(2, -0.3);
    sim.kick(2, -0.3);
    assert!((rp.state()[5] + 0.3).abs() < 1e-15 && (rp.state()[3] - 0.5).abs() < 1e-15);
    for _ in 0..1000 {
        rp.step(0.0, DEFAULT_DT);
        sim.step(0.0, DEFAULT_DT);
    }
    let d = sim.state() - rp.state();
    assert!(
        d[2].abs() < 1e-4 && d[4].abs() < 1e-4,
        "1 s after the kicks: {d:?}"
    );
}

#[test]
fn plant_simulate_agrees_with_its_rapier_backend() {
    use plant::offline::{InputSample, simulate, simulate_rapier};
    // A push-and-return input on an irregular time grid, from hanging.
    let input: Vec<InputSample> = [(0.0, 2.0), (0.3, -2.0), (0.9, 2.0), (1.25, 0.0), (3.0, 0.0)]
        .into_iter()
        .map(|(t, u)| InputSample { t, u })
        .collect();
    let start = StateVector::from(plant::model::HANGING);
    let params = Params::default();
    let rk4 = simulate(
        &Model::new(params),
        start,
        &input,
        DEFAULT_DT,
        DEFAULT_SUBSTEPS,
    )
    .unwrap();
    let rapier =
        simulate_rapier(params, start, &input, DEFAULT_DT, DEFAULT_ENGINE_SUBSTEPS).unwrap();
    assert_eq!(rk4.len(), rapier.len());
    let mut worst = [0.0f64; 6];
    for (a, b) in rk4.iter().zip(&rapier) {
        assert_eq!(a.t, b.t);
        // Neither actuator lags: both deliver the input held up to the row.
        assert_eq!(a.u_delivered, b.u_delivered);
        for (w, d) in worst.iter_mut().zip((a.x - b.x).iter()) {
            *w = w.max(d.abs());
        }
    }
    println!("plant simulate vs --backend rapier, worst: {worst:?}");
    // Measured (at the input times): x 3.8e-5 m, angles 5.4e-4 rad, rates 1.3e-3 rad/s.
    assert_within("plant simulate, 3 s", worst, 1e-4, 2e-3, 5e-3);
}

#[test]
fn parameters_rapier_does_not_model_are_refused_in_one_line_naming_the_key() {
    use plant::rapier_plant::check_params;
    assert_eq!(check_params(&Params::TABLE_1), Ok(()));
    // The masses and lengths are the engine's own: any of them is fine.
    assert_eq!(
        check_params(&Params {
            m2: 0.2,
            l1: 0.1,
            ..Params::TABLE_1
        }),
        Ok(())
    );
    let refused = |p: Params| check_params(&p).unwrap_err();
    let t = Params::TABLE_1;
    let cases = [
        (
            Params {
                joint1_viscous: 0.001,
                ..t
            },
            "joint1_viscous (= 0.001)",
        ),
        (
            Params {
                joint2_viscous: 0.002,
                ..t
            },
            "joint2_viscous (= 0.002)",
        ),
        (
            Params {
                joint1_coulomb: 0.0015,
                ..t
            },
            "joint1_coulomb (= 0.0015)",
        ),
        (
            Params {
                joint2_coulomb: 0.003,
                ..t
            },
            "joint2_coulomb (= 0.003)",
        ),
        (
            Params {
                actuator_tau: 0.02,
                ..t
            },
            "actuator_tau (= 0.02)",
        ),
        (
            Params {
                actuator_gain: 0.8,
                ..t
            },
            "actuator_gain (= 0.8)",
        ),
    ];
    for (params, named) in cases {
        let e = refused(params);
        assert_eq!(
            e,
            format!("the rapier backend does not model {named}; use --backend sim")
        );
    }
}
