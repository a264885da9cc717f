//! The excitation law of a calibration run: small, safe cart motions around hanging that make
//! every identifiable value observable, from measured positions only.
//!
//! `u = l sum_i a_i sin(2 pi f_i t + phi_i) - k P - kx x - kv v`: ten tones from 0.45 to 5.6 Hz
//! across the hanging rods' two modes (0.75-1.1 and 2-4 Hz over the rigs of Table 1's size),
//! so both rods swing through several tenths of a radian, reverse often and at many amplitudes,
//! and friction, inertia and the drive's lag all shape the record; the centring keeps the cart
//! within about 0.2 m. Rates are the encoders' differences low-passed over `VELOCITY_TAU`. A
//! rig whose mode sits on a tone gains energy from it faster than its joints lose it, so while
//! either rod's recent peak swing passes `SWING_SOFT` the tones' level `l` is turned down and
//! the rods are damped through the cart (`k P`, `P` the rods' momentum along the cart); both
//! come back slowly. The command stays known (it is recorded), only its size adapts. Measured
//! over 300 random rigs (`RigRanges::RIG`): the rods within 1.24 rad of hanging, the cart
//! within 0.21 m. Pure: time and the measured positions come in, the command goes out.

/// Tones of the multisine: frequency (Hz), amplitude (m/s^2), phase (rad). Many small tones
/// rather than a few large ones: a lightly damped mode that one of them hits swings up in
/// proportion to that tone alone. Schroeder's phases keep their sum's peaks low.
const TONES: [(f64, f64, f64); 10] = tones();

const fn tones() -> [(f64, f64, f64); 10] {
    const F: [f64; 10] = [0.45, 0.65, 0.85, 1.1, 1.45, 1.9, 2.5, 3.3, 4.3, 5.6];
    let mut out = [(0.0, 0.0, 0.0); 10];
    let mut i = 0;
    while i < 10 {
        let k = (i + 1) as f64;
        // Below 1 Hz in proportion to the frequency: the cart's excursion goes as a / f^2.
        let a = if F[i] < 1.0 { F[i] } else { 1.0 };
        out[i] = (
            F[i],
            a * TONE_AMPLITUDE,
            -std::f64::consts::PI * k * (k - 1.0) / 10.0,
        );
        i += 1;
    }
    out
}
/// Each tone's amplitude, m/s^2.
const TONE_AMPLITUDE: f64 = 0.45;
/// Centring of the cart, 1/s^2 and 1/s.
const KX: f64 = 4.0;
const KV: f64 = 3.0;
/// Time constant of the cart velocity estimate, s.
const VELOCITY_TAU: f64 = 0.01;
/// The tones fade in over this long, s (no step at the start).
const RAMP_S: f64 = 0.5;

/// A rod's swing from hanging above which the rods are damped and the tones turned down, rad
/// (the safety stop is at a quarter turn, 1.57 rad).
const SWING_SOFT: f64 = 0.6;
/// The swing above `SWING_SOFT` over which the damping comes in fully, rad.
const DAMP_SPAN: f64 = 0.2;
/// Gain of the damping, m/s^2 per kg m/s: `u = -KD P`, `P = sum p_i cos(th_i) th_i'` (Table 1's
/// `p1`, `p2`), takes energy out of the rods at the rate `KD P^2`.
const KD: f64 = 10.0;
/// The recent peak swing forgets over this long, s, and the tones come back up over this long.
const PEAK_TAU: f64 = 1.0;
const RECOVER_S: f64 = 2.0;

/// The default length of a calibration run, s.
pub const DEFAULT_DURATION_S: f64 = 20.0;

/// The excitation law's memory: rate estimates, the recent peak swing and the tones' level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Excite {
    /// Time and positions `x, th1, th2` of the last call.
    last: Option<(f64, [f64; 3])>,
    /// Rate estimates of `x, th1, th2`.
    rates: [f64; 3],
    /// The larger rod swing from hanging, held and forgotten over `PEAK_TAU`, rad.
    peak: f64,
    /// The share of the tones applied, in (0, 1].
    level: f64,
}

impl Default for Excite {
    fn default() -> Self {
        Self {
            last: None,
            rates: [0.0; 3],
            peak: 0.0,
            level: 1.0,
        }
    }
}

impl Excite {
    /// The command at time `t` (s, from the start of the run) for the measured cart position
    /// `x` (m) and rod angles `th1`, `th2` (rad from upright).
    pub fn command(&mut self, t: f64, x: f64, th1: f64, th2: f64) -> f64 {
        let pos = [x, th1, th2];
        let swing = [th1, th2]
            .map(|th| std::f64::consts::PI - plant::model::wrap_angle(th).abs())
            .into_iter()
            .fold(0.0, f64::max);
        if let Some((t0, p0)) = self.last
            && t > t0
        {
            let dt = t - t0;
            let alpha = dt / (VELOCITY_TAU + dt);
            for i in 0..3 {
                self.rates[i] += alpha * ((pos[i] - p0[i]) / dt - self.rates[i]);
            }
            self.peak *= (-dt / PEAK_TAU).exp();
            self.level = (self.level + dt / RECOVER_S).min(1.0);
        }
        self.last = Some((t, pos));
        self.peak = self.peak.max(swing);
        // A rod near resonance gains energy from a tone faster than its joints lose it, and
        // turning the tone down does not take that energy out: the damping does.
        self.level = self.level.min(SWING_SOFT / self.peak.max(SWING_SOFT));
        let damping = KD * ((self.peak - SWING_SOFT) / DAMP_SPAN).clamp(0.0, 1.0);
        let c = plant::Params::TABLE_1.coefficients();
        let momentum = c.p1 * th1.cos() * self.rates[1] + c.p2 * th2.cos() * self.rates[2];
        let ramp = (t / RAMP_S).clamp(0.0, 1.0);
        let drive: f64 = TONES
            .iter()
            .map(|&(f, a, phi)| a * (std::f64::consts::TAU * f * t + phi).sin())
            .sum();
        self.level * ramp * drive - damping * momentum - KX * x - KV * self.rates[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::{self, RIG_ENCODERS, RigRanges};
    use plant::faults::quantize;
    use plant::{Limits, Model, Params, Simulator, StateVector};

    /// Largest `|x|`, `|u|` and each rod's largest swing from hanging over a default run on
    /// `rig`, measured by the rig's encoders.
    fn extremes(rig: Params) -> (f64, f64, [f64; 2]) {
        let pi = std::f64::consts::PI;
        let mut sim = Simulator::new(
            Model::new(rig),
            Limits::default(),
            4,
            StateVector::from(plant::model::HANGING),
        );
        let e = RIG_ENCODERS;
        let mut law = Excite::default();
        let (mut max_x, mut max_u, mut swing) = (0.0f64, 0.0f64, [0.0f64; 2]);
        for k in 0..(DEFAULT_DURATION_S * 1000.0) as usize {
            let t = k as f64 * 0.001;
            let s = *sim.state();
            let u = law.command(
                t,
                quantize(s[0], e.cart_step_m),
                quantize(s[2], e.angle_step_rad),
                quantize(s[4], e.angle_step_rad),
            );
            max_x = max_x.max(s[0].abs());
            max_u = max_u.max(u.abs());
            for (w, th) in swing.iter_mut().zip([s[2], s[4]]) {
                *w = w.max(plant::model::wrap_angle(th - pi).abs());
            }
            sim.step(u, 0.001);
        }
        (max_x, max_u, swing)
    }

    #[test]
    fn the_cart_stays_near_the_centre_and_the_rods_swing_but_stay_down() {
        let cases = campaign::rig_random_cases(20, 7, &RigRanges::RIG, false);
        let rigs = std::iter::once(Params::TABLE_1).chain(cases.iter().map(|c| c.plant()));
        for (i, rig) in rigs.enumerate() {
            let (max_x, max_u, [swing1, swing2]) = extremes(rig);
            assert!(max_x < 0.25, "rig {i}: max |x| {max_x}");
            assert!(max_u < 10.0, "rig {i}: max |u| {max_u}");
            assert!(
                swing1 > 0.1 && swing2 > 0.1,
                "rig {i}: swings {swing1} {swing2}"
            );
            // Well below the safety stop at a quarter turn, on rigs whose modes sit on a tone
            // too (undamped, those swing up).
            assert!(
                swing1.max(swing2) < 1.4,
                "rig {i}: swings {swing1} {swing2}"
            );
        }
    }
}
