//! The excitation run of the calibration examples, simulated on a rig and measured as a rig
//! would measure it.

use controller::campaign::RIG_ENCODERS;
use controller::excite::Excite;
use plant::faults::quantize;
use plant::{Limits, Model, Params, Simulator, StateVector};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// The excitation run on `rig` with `noise_sd` rad of angle noise (seeded by `seed`), read
/// through the rig's encoders when `encoders` (else exact): the measured record `[x, th1, th2,
/// u]`, and the largest `|x|` and rod swing from hanging (m, rad) on the way.
pub fn record(rig: Params, seed: u64, noise_sd: f64, encoders: bool) -> ([Vec<f64>; 4], [f64; 2]) {
    let dt = 0.001;
    let mut sim = Simulator::new(
        Model::new(rig),
        Limits::default(),
        4,
        StateVector::from(plant::model::HANGING),
    );
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_sd).expect("a valid deviation");
    let mut law = Excite::default();
    let [mut x, mut th1, mut th2, mut u] = [vec![], vec![], vec![], vec![]];
    let (angle_step, cart_step) = if encoders {
        (RIG_ENCODERS.angle_step_rad, RIG_ENCODERS.cart_step_m)
    } else {
        (0.0, 0.0)
    };
    let mut extremes = [0.0f64; 2];
    for k in 0..(controller::excite::DEFAULT_DURATION_S / dt) as usize {
        let s = *sim.state();
        let pi = std::f64::consts::PI;
        let swing = [s[2], s[4]].map(|th| plant::model::wrap_angle(th - pi).abs());
        extremes[0] = extremes[0].max(s[0].abs());
        extremes[1] = extremes[1].max(swing[0]).max(swing[1]);
        let xm = quantize(s[0], cart_step);
        let a1 = quantize(s[2] + noise.sample(&mut rng), angle_step);
        let a2 = quantize(s[4] + noise.sample(&mut rng), angle_step);
        let uk = law.command(k as f64 * dt, xm, a1, a2);
        x.push(xm);
        th1.push(a1);
        th2.push(a2);
        u.push(uk);
        sim.step(uk, dt);
    }
    ([x, th1, th2, u], extremes)
}
