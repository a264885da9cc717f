//! Levenberg-Marquardt for nonlinear least squares: minimises `|r(x)|^2` from a start.
//!
//! Each iteration takes the Jacobian `J` at `x`, scales its columns by `D` (each column's
//! largest norm so far, so the damping treats every value in its own unit) and solves the
//! damped linear least-squares problem `min |J d - r|^2 + lambda |D d|^2` through nalgebra's
//! SVD of `J D^-1`: the step is `D^-1 V diag(s / (s^2 + lambda)) U^T r`, so a direction the
//! residuals do not see (`s = 0`) takes no step instead of breaking the solve. A trial that
//! lowers the cost by at least a small share of what the linear model predicts is taken and
//! the damping relaxed by the agreement of the two (Nielsen's rule); otherwise the damping
//! grows by a factor that doubles with each refusal in a row.
//!
//! It stops, converged, when the actual and predicted relative reductions of the cost both fall
//! within `ftol`, the scaled step within `xtol` of the scaled values, or the cosine between the
//! residuals and every column of `J` within `gtol`; it fails when the residuals or the
//! Jacobian cannot be computed or after `max_evaluations` evaluations of the residuals.

use nalgebra::{DMatrix, DVector, SVD};

/// A nonlinear least-squares problem: residuals `r(x)` and their Jacobian `dr/dx`; `None`
/// where they cannot be computed.
pub trait LeastSquares {
    fn residuals(&self, x: &DVector<f64>) -> Option<DVector<f64>>;
    /// `m x n` for `m` residuals and `n` values.
    fn jacobian(&self, x: &DVector<f64>) -> Option<DMatrix<f64>>;
}

/// When to stop (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub ftol: f64,
    pub xtol: f64,
    pub gtol: f64,
    /// Evaluations of the residuals allowed (the Jacobian's are not counted).
    pub max_evaluations: usize,
}

impl Settings {
    /// Tolerances near machine precision, `100 (n + 1)` evaluations for `n` values.
    pub fn tight(n: usize) -> Self {
        let tol = 30.0 * f64::EPSILON;
        Self {
            ftol: tol,
            xtol: tol,
            gtol: tol,
            max_evaluations: 100 * (n + 1),
        }
    }
}

/// Which test stopped a converged run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Converged {
    /// The residuals are exactly zero.
    Zero,
    Ftol,
    Xtol,
    Gtol,
}

/// Why a run failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Failure {
    #[error("the residuals could not be computed")]
    Residuals,
    #[error("the Jacobian could not be computed or is not finite")]
    Jacobian,
    #[error("not converged within the evaluations allowed")]
    Patience,
}

/// A converged run's values and how it got there.
#[derive(Debug, Clone, PartialEq)]
pub struct Minimum {
    pub x: DVector<f64>,
    pub residuals: DVector<f64>,
    pub evaluations: usize,
    pub converged: Converged,
}

/// Minimises `|problem.residuals(x)|^2` from `x`.
pub fn minimize(
    problem: &impl LeastSquares,
    mut x: DVector<f64>,
    settings: &Settings,
) -> Result<Minimum, Failure> {
    let mut r = problem.residuals(&x).ok_or(Failure::Residuals)?;
    let mut evaluations = 1;
    let mut cost = r.norm_squared();
    let mut scale = DVector::<f64>::zeros(x.len());
    let (mut lambda, mut grow) = (f64::NAN, 2.0);
    let done = |x, r, evaluations, converged| {
        Ok(Minimum {
            x,
            residuals: r,
            evaluations,
            converged,
        })
    };
    loop {
        if cost == 0.0 {
            return done(x, r, evaluations, Converged::Zero);
        }
        let mut j = problem.jacobian(&x).ok_or(Failure::Jacobian)?;
        if j.shape() != (r.len(), x.len()) || j.iter().any(|v| !v.is_finite()) {
            return Err(Failure::Jacobian);
        }
        let norms = DVector::from_iterator(x.len(), j.column_iter().map(|c| c.norm()));
        let cosine = (j.tr_mul(&r).iter().zip(&norms))
            .filter(|&(_, &n)| n > 0.0)
            .map(|(g, n)| (g / (n * cost.sqrt())).abs())
            .fold(0.0, f64::max);
        if cosine <= settings.gtol {
            return done(x, r, evaluations, Converged::Gtol);
        }
        for (s, &n) in scale.iter_mut().zip(&norms) {
            *s = s.max(n);
            if *s == 0.0 {
                *s = 1.0;
            }
        }
        for (mut column, s) in j.column_iter_mut().zip(&scale) {
            column /= *s;
        }
        let svd = SVD::new(j, true, true);
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            return Err(Failure::Jacobian);
        };
        let sigma = svd.singular_values;
        let ur = u.tr_mul(&r);
        if lambda.is_nan() {
            // Marquardt's start: a thousandth of the largest curvature, near Gauss-Newton.
            lambda = 1e-3 * sigma.iter().fold(0.0, |m: f64, s| m.max(s * s));
        }
        let scaled_x = x.component_mul(&scale).norm();
        loop {
            // The step in the SVD's basis, then the cost the linear model predicts it takes off.
            let w = DVector::from_fn(sigma.len(), |i, _| {
                sigma[i] * ur[i] / (sigma[i] * sigma[i] + lambda)
            });
            let predicted: f64 = (0..w.len())
                .map(|i| sigma[i] * w[i] * (2.0 * ur[i] - sigma[i] * w[i]))
                .sum();
            let scaled_step = v_t.tr_mul(&w);
            if scaled_step.norm() <= settings.xtol * (scaled_x + settings.xtol) {
                return done(x, r, evaluations, Converged::Xtol);
            }
            if evaluations >= settings.max_evaluations {
                return Err(Failure::Patience);
            }
            let trial = &x - scaled_step.component_div(&scale);
            let trial_r = problem.residuals(&trial).ok_or(Failure::Residuals)?;
            evaluations += 1;
            let trial_cost = trial_r.norm_squared();
            let rho = if trial_cost.is_finite() {
                (cost - trial_cost) / predicted
            } else {
                f64::NEG_INFINITY
            };
            let ftol = predicted <= settings.ftol * cost
                && (cost - trial_cost).abs() <= settings.ftol * cost;
            if rho > 1e-4 {
                (x, r, cost) = (trial, trial_r, trial_cost);
                lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                grow = 2.0;
                if ftol {
                    return done(x, r, evaluations, Converged::Ftol);
                }
                break;
            }
            if ftol {
                return done(x, r, evaluations, Converged::Ftol);
            }
            lambda *= grow;
            grow *= 2.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Residuals and Jacobian from closures of `x`.
    struct Closures<R, J>(R, J);

    impl<R, J> LeastSquares for Closures<R, J>
    where
        R: Fn(&DVector<f64>) -> DVector<f64>,
        J: Fn(&DVector<f64>) -> DMatrix<f64>,
    {
        fn residuals(&self, x: &DVector<f64>) -> Option<DVector<f64>> {
            Some((self.0)(x))
        }
        fn jacobian(&self, x: &DVector<f64>) -> Option<DMatrix<f64>> {
            Some((self.1)(x))
        }
    }

    fn rosenbrock() -> impl LeastSquares {
        Closures(
            |x: &DVector<f64>| DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]),
            |x: &DVector<f64>| DMatrix::from_row_slice(2, 2, &[-20.0 * x[0], 10.0, -1.0, 0.0]),
        )
    }

    #[test]
    fn rosenbrock_converges_to_its_minimum_from_the_classic_start() {
        let m = minimize(
            &rosenbrock(),
            DVector::from_vec(vec![-1.2, 1.0]),
            &Settings::tight(2),
        )
        .unwrap();
        assert!(
            (m.x[0] - 1.0).abs() < 1e-10 && (m.x[1] - 1.0).abs() < 1e-10,
            "{m:?}"
        );
    }

    #[test]
    fn a_noisy_exponential_fit_recovers_its_parameters() {
        // y = 2.5 exp(-1.3 t) + 0.4 with a deterministic +-1e-3 ripple.
        let t: Vec<f64> = (0..60).map(|i| i as f64 * 0.05).collect();
        let y: Vec<f64> = (t.iter().enumerate())
            .map(|(i, t)| 2.5 * (-1.3 * t).exp() + 0.4 + 1e-3 * (i as f64 * 2.1).sin())
            .collect();
        let t2 = t.clone();
        let fit = Closures(
            move |x: &DVector<f64>| {
                DVector::from_fn(t.len(), |i, _| y[i] - x[0] * (-x[1] * t[i]).exp() - x[2])
            },
            move |x: &DVector<f64>| {
                DMatrix::from_fn(t2.len(), 3, |i, k| {
                    let e = (-x[1] * t2[i]).exp();
                    [-e, x[0] * t2[i] * e, -1.0][k]
                })
            },
        );
        let m = minimize(
            &fit,
            DVector::from_vec(vec![1.0, 0.1, 0.0]),
            &Settings::tight(3),
        )
        .unwrap();
        assert!((m.x[0] - 2.5).abs() < 0.01, "{m:?}");
        assert!((m.x[1] - 1.3).abs() < 0.01, "{m:?}");
        assert!((m.x[2] - 0.4).abs() < 0.01, "{m:?}");
        assert!(m.residuals.norm() < 1e-2, "{m:?}");
    }

    #[test]
    fn a_direction_the_residuals_do_not_see_takes_no_step() {
        // Only x0 + x1 and x2 are seen; x1 - x0 stays where it started.
        let fit = Closures(
            |x: &DVector<f64>| {
                let s = x[0] + x[1];
                DVector::from_vec(vec![s - 3.0, s * s - 9.0, x[2].exp() - 2.0])
            },
            |x: &DVector<f64>| {
                let s = x[0] + x[1];
                DMatrix::from_row_slice(
                    3,
                    3,
                    &[1.0, 1.0, 0.0, 2.0 * s, 2.0 * s, 0.0, 0.0, 0.0, x[2].exp()],
                )
            },
        );
        let m = minimize(
            &fit,
            DVector::from_vec(vec![0.5, 1.5, 0.0]),
            &Settings::tight(3),
        )
        .unwrap();
        assert!((m.x[0] + m.x[1] - 3.0).abs() < 1e-10, "{m:?}");
        assert!((m.x[1] - m.x[0] - 1.0).abs() < 1e-12, "{m:?}");
        assert!((m.x[2] - 2f64.ln()).abs() < 1e-10, "{m:?}");
    }

    #[test]
    fn a_start_at_the_minimum_stops_at_once() {
        let m = minimize(
            &rosenbrock(),
            DVector::from_vec(vec![1.0, 1.0]),
            &Settings::tight(2),
        )
        .unwrap();
        assert_eq!((m.converged, m.evaluations), (Converged::Zero, 1));
    }

    #[test]
    fn too_few_evaluations_fail_and_uncomputable_residuals_fail() {
        let few = Settings {
            max_evaluations: 3,
            ..Settings::tight(2)
        };
        let start = DVector::from_vec(vec![-1.2, 1.0]);
        assert_eq!(
            minimize(&rosenbrock(), start.clone(), &few),
            Err(Failure::Patience)
        );
        struct Never;
        impl LeastSquares for Never {
            fn residuals(&self, _: &DVector<f64>) -> Option<DVector<f64>> {
                None
            }
            fn jacobian(&self, _: &DVector<f64>) -> Option<DMatrix<f64>> {
                None
            }
        }
        let tight = Settings::tight(2);
        assert_eq!(minimize(&Never, start, &tight), Err(Failure::Residuals));
    }
}
