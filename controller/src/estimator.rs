//! Velocities from measured positions: a model-based observer.
//!
//! Prediction runs the controller's nonlinear model one period ahead with the command that was
//! sent (RK4); correction feeds back the position innovations `[x, th1, th2]` through the
//! steady-state Kalman gains of a double integrator per coordinate (process noise = the
//! unmodelled acceleration, measurement noise = the sensor). The model carries the coupling and
//! gravity, so the Kalman part only has to absorb model error; raw differences of noisy angles
//! would amplify 1 mrad of noise to about 1.4 rad/s at 1 kHz.

use plant::integrator::rk4_step;
use plant::model::wrap_angle;
use plant::{Model, StateVector};

use crate::preset::EstimatorConfig;

/// Steady-state Kalman gains `(position [1], velocity [1/s])` of a sampled double integrator with white
/// acceleration noise of standard deviation `q` held over each period and measurement noise `r`.
pub fn double_integrator_gain(dt: f64, q: f64, r: f64) -> (f64, f64) {
    // P is the a-priori covariance [[p11, p12], [p12, p22]]; iterate the Riccati recursion.
    let (q11, q12, q22) = (
        q * q * dt.powi(4) / 4.0,
        q * q * dt.powi(3) / 2.0,
        q * q * dt * dt,
    );
    let (mut p11, mut p12, mut p22) = (r * r, 0.0, q * q);
    let mut gain = (0.0, 0.0);
    for _ in 0..200_000 {
        let s = p11 + r * r;
        let (k1, k2) = (p11 / s, p12 / s);
        // Posterior.
        let (a11, a12, a22) = ((1.0 - k1) * p11, (1.0 - k1) * p12, p22 - k2 * p12);
        // Predict with F = [[1, dt], [0, 1]].
        let n11 = a11 + 2.0 * dt * a12 + dt * dt * a22 + q11;
        let n12 = a12 + dt * a22 + q12;
        let n22 = a22 + q22;
        let done = (k1 - gain.0).abs() < 1e-13 && (k2 - gain.1).abs() < 1e-10;
        gain = (k1, k2);
        (p11, p12, p22) = (n11, n12, n22);
        if done {
            break;
        }
    }
    gain
}

/// The observer.
#[derive(Debug, Clone)]
pub struct Estimator {
    model: Model,
    dt: f64,
    /// Gains `(position, velocity)` for x, th1, th2.
    gains: [(f64, f64); 3],
    state: Option<StateVector>,
}

impl Estimator {
    /// An observer on `model` at period `dt`.
    pub fn new(model: Model, dt: f64, cfg: &EstimatorConfig) -> Self {
        let gains =
            [0, 1, 2].map(|i| double_integrator_gain(dt, cfg.process_sd[i], cfg.measurement_sd[i]));
        Self {
            model,
            dt,
            gains,
            state: None,
        }
    }

    /// The gains (position, velocity) for x, th1, th2.
    pub fn gains(&self) -> [(f64, f64); 3] {
        self.gains
    }

    /// Forgets the estimate (the next measurement restarts it at rest).
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// Folds in the positions `[x, th1, th2]` measured now, given that `u_prev` was applied over
    /// the last period, and returns the estimated full state (angles as measured, not wrapped).
    pub fn update(&mut self, positions: [f64; 3], u_prev: f64) -> StateVector {
        let Some(prev) = self.state else {
            let s = StateVector::new(positions[0], 0.0, positions[1], 0.0, positions[2], 0.0);
            self.state = Some(s);
            return s;
        };
        let mut s = rk4_step(&self.model, &prev, u_prev, self.dt);
        for (i, (k_pos, k_vel)) in self.gains.iter().enumerate() {
            let innovation = if i == 0 {
                positions[0] - s[0]
            } else {
                wrap_angle(positions[i] - s[2 * i])
            };
            s[2 * i] += k_pos * innovation;
            s[2 * i + 1] += k_vel * innovation;
        }
        // Keep the estimate near the measurement's branch so angles stay comparable.
        for i in [2, 4] {
            let m = positions[i / 2];
            s[i] = m + wrap_angle(s[i] - m);
        }
        if !s.iter().all(|v| v.is_finite()) {
            s = StateVector::new(positions[0], 0.0, positions[1], 0.0, positions[2], 0.0);
        }
        self.state = Some(s);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant::Params;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn gains_are_those_of_a_stable_filter() {
        let dt = 0.001;
        let (k1, k2) = double_integrator_gain(dt, 30.0, 1e-3);
        // As an alpha-beta filter (alpha = k1, beta = k2 dt): 0 < alpha < 1, 0 < beta,
        // 2 alpha + beta < 4.
        assert!(k1 > 0.0 && k1 < 1.0 && k2 > 0.0, "{k1} {k2}");
        assert!(2.0 * k1 + k2 * dt < 4.0);
    }

    #[test]
    fn tracks_free_swinging_rates_from_noisy_angles() {
        // A mismatched plant (rod 2 20 % heavier) swinging freely, angles with 1 mrad noise.
        let true_model = Model::new(Params {
            m2: Params::TABLE_1.m2 * 1.2,
            ..Params::TABLE_1
        });
        let mut est = Estimator::new(Model::default(), 0.001, &EstimatorConfig::default());
        let mut s = StateVector::new(0.0, 0.0, 2.0, 0.0, -1.0, 0.0);
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let noise = Normal::new(0.0, 1e-3).unwrap();
        let mut worst: f64 = 0.0;
        let mut sum_sq = 0.0;
        let n = 3000;
        for k in 0..n {
            let u = 2.0 * (k as f64 * 0.003).sin();
            let m = [
                s[0],
                s[2] + noise.sample(&mut rng),
                s[4] + noise.sample(&mut rng),
            ];
            let e = est.update(
                m,
                if k == 0 {
                    0.0
                } else {
                    2.0 * ((k - 1) as f64 * 0.003).sin()
                },
            );
            if k > 500 {
                let err = (e[3] - s[3]).abs().max((e[5] - s[5]).abs());
                worst = worst.max(err);
                sum_sq += err * err;
            }
            s = plant::integrator::integrate(&true_model, &s, u, 0.001, 4);
        }
        let rms = (sum_sq / (n - 500) as f64).sqrt();
        // A raw difference would have about 1.4 rad/s rms noise here.
        assert!(rms < 0.15, "rms rate error {rms} rad/s (worst {worst})");
    }
}
