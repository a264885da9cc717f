//! The operator pieces of section 4.2.1 (robust right coprime factorisation of rod 1).
//!
//! The plant of rod 1 alone (eq 10) is `P1: u -> th1` with the right factorisation
//! `P1 = N1 D1^-1`: `N1 = I` and `D1(th1) = c th1''/cos th1 - g tan th1` (eq 17 with the `th1''`
//! that eq 15 drops), `c = J1/q1`. The controllers of eq (20) are
//! `A1(th1) = alpha1 th1 - D1(th1)/beta1` and `B1(u) = u/beta1`, so the Bezout identity
//! `A1 N1 + B1 D1 = M1 = alpha1 I` holds for any trajectory. The operators act pointwise on a
//! sampled trajectory `(th1, th1'')` at one instant.

use plant::Params;

/// A sample of rod 1's trajectory: angle and angular acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rod1Sample {
    pub th1: f64,
    pub th1_ddot: f64,
}

/// The operators with their parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rod1Operators {
    /// `c = J1/q1`: rod 1's inertia about the pivot over its first moment (rod 1 and the joint
    /// mass m3, as eq 10 lumps them; 0.1505 m for Table 1, the paper's 0.15).
    pub c: f64,
    pub g: f64,
    /// `0 < alpha1 <= 1`.
    pub alpha1: f64,
    /// `beta1 > 0`.
    pub beta1: f64,
}

impl Rod1Operators {
    /// The operators for `params` (eq 10's single-rod model) with the design parameters.
    pub fn new(params: &Params, alpha1: f64, beta1: f64) -> Self {
        let Params { m1, l1, m3, g, .. } = *params;
        Self {
            c: (4.0 / 3.0 * m1 + 4.0 * m3) * l1 / (m1 + 2.0 * m3),
            g,
            alpha1,
            beta1,
        }
    }

    /// `N1 = I`.
    pub fn n1(&self, s: Rod1Sample) -> f64 {
        s.th1
    }

    /// `D1(th1) = c th1''/cos th1 - g tan th1`: the input that produces the trajectory.
    pub fn d1(&self, s: Rod1Sample) -> f64 {
        self.c * s.th1_ddot / s.th1.cos() - self.g * s.th1.tan()
    }

    /// `A1(th1) = alpha1 th1 - D1(th1)/beta1`.
    pub fn a1(&self, s: Rod1Sample) -> f64 {
        self.alpha1 * s.th1 - self.d1(s) / self.beta1
    }

    /// `B1(u) = u / beta1`.
    pub fn b1(&self, u: f64) -> f64 {
        u / self.beta1
    }

    /// `B1^-1(w) = beta1 w` (the gain of the relay `u21 = beta1 sign(e1)`, eq 22).
    pub fn b1_inv(&self, w: f64) -> f64 {
        self.beta1 * w
    }

    /// `M1 = alpha1 I`.
    pub fn m1(&self, s: Rod1Sample) -> f64 {
        self.alpha1 * s.th1
    }

    /// `A1 N1 + B1 D1` applied to the sample (equals [`Self::m1`] by the Bezout identity).
    pub fn bezout_lhs(&self, s: Rod1Sample) -> f64 {
        // A1 acts on N1's output; N1 = I, so A1(N1(th1)) = A1(th1).
        let y = self.n1(s);
        self.a1(Rod1Sample { th1: y, ..s }) + self.b1(self.d1(s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant::{Limits, Model, Simulator, StateVector};

    /// A trajectory of the plant under a varied input, sampled with its exact accelerations.
    fn trajectory(params: Params) -> Vec<(Rod1Sample, f64)> {
        let model = Model::new(params);
        let mut sim = Simulator::new(
            model,
            Limits {
                rail_half_length: 100.0,
                u_max: 100.0,
            },
            4,
            StateVector::new(0.0, 0.0, 0.4, -0.5, 0.2, 0.0),
        );
        let mut out = Vec::new();
        for k in 0..1500 {
            let t = k as f64 * 0.001;
            let u = 3.0 * (7.0 * t).sin() + 1.5 * (2.3 * t).cos();
            let s = *sim.state();
            if s[2].cos() > 0.2 {
                let (acc1, _) = model.angular_accelerations(&s, u);
                out.push((
                    Rod1Sample {
                        th1: s[2],
                        th1_ddot: acc1,
                    },
                    u,
                ));
            }
            sim.step(u, 0.001);
        }
        out
    }

    #[test]
    fn bezout_identity_holds_on_sampled_trajectories() {
        for (alpha1, beta1) in [(1.0 / 3.0, 1.0 / 6.0), (1.0, 2.0), (0.1, 0.5)] {
            let ops = Rod1Operators::new(&Params::TABLE_1, alpha1, beta1);
            let samples = trajectory(Params::TABLE_1);
            assert!(samples.len() > 500);
            for (s, _) in samples {
                let lhs = ops.bezout_lhs(s);
                let rhs = ops.m1(s);
                assert!(
                    (lhs - rhs).abs() <= 1e-9 * (1.0 + ops.d1(s).abs() / beta1),
                    "alpha1 {alpha1} beta1 {beta1}: {lhs} vs {rhs}"
                );
            }
        }
    }

    #[test]
    fn d1_inverts_the_single_rod_plant() {
        // With rod 2 (almost) massless the plant is eq (10), and D1 N1^-1 recovers the input.
        let params = Params {
            m2: 1e-9,
            ..Params::TABLE_1
        };
        let ops = Rod1Operators::new(&params, 1.0 / 3.0, 1.0 / 6.0);
        assert!((ops.c - 0.1505).abs() < 1e-3, "c = {}", ops.c);
        // (m2 = 1e-9 is not quite zero: agreement to 1e-4 m/s^2.)
        for (s, u) in trajectory(params) {
            assert!(
                (ops.d1(s) - u).abs() < 1e-4,
                "D1 = {} vs u = {u}",
                ops.d1(s)
            );
        }
    }
}
