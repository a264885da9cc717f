//! The excitation law of a calibration run: small, safe cart motions around hanging that make
//! every identifiable value observable, from measured positions only.
//!
//! `u = sum_i a_i sin(2 pi f_i t + phi_i) - kx x - kv v`, the velocity `v` estimated from the
//! cart encoder (a difference low-passed over `VELOCITY_TAU`). The tones sit around and between
//! the hanging rods' two modes (about 0.9 and 2-4 Hz on Table 1's rig and the rigs around it), so
//! both rods swing through a few tenths of a radian and friction, inertia and the drive's lag
//! all shape the record; the centring keeps the cart within about 0.1 m. Pure: time and the
//! measurement come in, the command goes out.

/// Tones of the multisine: frequency (Hz), amplitude (m/s^2), phase (rad).
const TONES: [(f64, f64, f64); 4] = [
    (0.9, 1.2, 0.0),
    (1.7, 0.9, 1.0),
    (3.1, 0.6, 2.0),
    (5.3, 0.5, 0.5),
];
/// Centring of the cart, 1/s^2 and 1/s.
const KX: f64 = 4.0;
const KV: f64 = 3.0;
/// Time constant of the cart velocity estimate, s.
const VELOCITY_TAU: f64 = 0.01;
/// The tones fade in over this long, s (no step at the start).
const RAMP_S: f64 = 0.5;

/// The default length of a calibration run, s.
pub const DEFAULT_DURATION_S: f64 = 20.0;

/// The excitation law's memory (the cart velocity estimate).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Excite {
    last: Option<(f64, f64)>,
    velocity: f64,
}

impl Excite {
    /// The command at time `t` (s, from the start of the run) for the measured cart position
    /// `x` (m).
    pub fn command(&mut self, t: f64, x: f64) -> f64 {
        if let Some((t0, x0)) = self.last
            && t > t0
        {
            let dt = t - t0;
            let alpha = dt / (VELOCITY_TAU + dt);
            self.velocity += alpha * ((x - x0) / dt - self.velocity);
        }
        self.last = Some((t, x));
        let ramp = (t / RAMP_S).clamp(0.0, 1.0);
        let drive: f64 = TONES
            .iter()
            .map(|&(f, a, phi)| a * (std::f64::consts::TAU * f * t + phi).sin())
            .sum();
        ramp * drive - KX * x - KV * self.velocity
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant::{Limits, Model, Params, Simulator, StateVector};

    #[test]
    fn the_cart_stays_near_the_centre_and_the_rods_swing_but_stay_down() {
        let pi = std::f64::consts::PI;
        let mut sim = Simulator::new(
            Model::new(Params::TABLE_1),
            Limits::default(),
            4,
            StateVector::from(plant::model::HANGING),
        );
        let mut law = Excite::default();
        let (mut max_x, mut max_u) = (0.0f64, 0.0f64);
        let (mut swing1, mut swing2, mut min_down) = (0.0f64, 0.0f64, pi);
        for k in 0..20_000 {
            let t = k as f64 * 0.001;
            let s = *sim.state();
            let u = law.command(t, plant::faults::quantize(s[0], 1e-4));
            max_x = max_x.max(s[0].abs());
            max_u = max_u.max(u.abs());
            let (d1, d2) = (
                plant::model::wrap_angle(s[2] - pi).abs(),
                plant::model::wrap_angle(s[4] - pi).abs(),
            );
            swing1 = swing1.max(d1);
            swing2 = swing2.max(d2);
            min_down = min_down.min(pi - d1.max(d2));
            sim.step(u, 0.001);
        }
        assert!(max_x < 0.2, "max |x| {max_x}");
        assert!(max_u < 10.0, "max |u| {max_u}");
        assert!(swing1 > 0.1 && swing2 > 0.1, "swings {swing1} {swing2}");
        // Never near the top: both rods stay more than a quarter turn from upright.
        assert!(min_down > pi / 2.0, "closest to upright {min_down}");
    }
}
