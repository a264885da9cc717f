//! Fixed-step fourth-order Runge-Kutta with sub-steps and a zero-order hold on the input.

use crate::model::{Model, StateVector};

/// One classic RK4 step of length `h` with the input `u` held constant.
#[inline]
pub fn rk4_step(model: &Model, s: &StateVector, u: f64, h: f64) -> StateVector {
    let k1 = model.derivative(s, u);
    let k2 = model.derivative(&(s + k1 * (0.5 * h)), u);
    let k3 = model.derivative(&(s + k2 * (0.5 * h)), u);
    let k4 = model.derivative(&(s + k3 * h), u);
    s + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
}

/// Integrates over `dt` in `substeps` equal RK4 steps, `u` held (zero-order hold).
#[inline]
pub fn integrate(model: &Model, s: &StateVector, u: f64, dt: f64, substeps: u32) -> StateVector {
    let h = dt / f64::from(substeps.max(1));
    let mut next = *s;
    for _ in 0..substeps.max(1) {
        next = rk4_step(model, &next, u, h);
    }
    next
}
