//! System identification of a rig from a recording of positions and commands: the drive's lag
//! and gain from the cart, then the rods' lumped parameters and joint friction.
//!
//! What is identifiable with the cart's acceleration as the input: each row of the equations of
//! motion (see `plant::model`) can be divided by its own `p1` or `p2` without changing the
//! motion, so the rods give four ratios, `a/p1`, `b/p1`, `b/p2 = 2 l1` and `d/p2 = 4/3 l2`, and
//! each joint's friction over `p1` or `p2`. Those fix `l1`, `l2` and the ratios of the masses,
//! not their scale: the masses are returned scaled so that `m1 + m2 + m3` is Table 1's (any
//! scale moves the rods identically; the cart mass `m0` never enters).
//!
//! Method: the drive by output error (for each lag on a grid refined around the best, the
//! delivered acceleration is the exact response of the lag to the held commands, and the cart
//! position is linear in the initial position, velocity and the gain: a linear least squares;
//! the lag with the smallest residual wins). The rods by equation error first: the angles'
//! rates and accelerations from a Savitzky-Golay fit, the delivered acceleration from the
//! identified drive, and one linear least squares per row (nalgebra's SVD). That fixes the
//! ratios but not friction, about 1 % of each row beside terms from twice-differentiated
//! counts (on exact positions, the window's own smoothing leaves joint 1's friction 20-70 %
//! off). Then the ratios and friction together by output error from there
//! (`crate::output_error`): the rods simulated from the delivered acceleration to trace the
//! measured angles, where light damping adds up over the record.
//!
//! Pure: no I/O, no clock; it runs on slices.

use nalgebra::{DMatrix, DVector};
use plant::Params;
use plant::model::COULOMB_WIDTH;

/// A recording at a fixed period: positions as measured and the command held over each period.
#[derive(Debug, Clone, Copy)]
pub struct Recording<'a> {
    /// Sample period, s.
    pub dt: f64,
    /// Cart position, m, one per sample.
    pub x: &'a [f64],
    /// Rod angles from upright, rad (unwrapped: continuous across turns).
    pub th1: &'a [f64],
    pub th2: &'a [f64],
    /// The commanded cart acceleration held from sample k to k + 1, m/s^2.
    pub u: &'a [f64],
}

/// A value and its standard error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub value: f64,
    pub std_error: f64,
}

/// What identification found.
#[derive(Debug, Clone, PartialEq)]
pub struct Identified {
    /// The rig's parameters (masses at Table 1's total, see the module docs), with joint
    /// friction and the drive.
    pub params: Params,
    pub actuator_tau: Estimate,
    pub actuator_gain: Estimate,
    /// `a/p1`, `b/p1`, `b/p2`, `d/p2` (m).
    pub ratios: [Estimate; 4],
    /// Joint 1 viscous, joint 1 Coulomb, joint 2 viscous, joint 2 Coulomb, each over `p1`
    /// (joint 1) or `p2` (joint 2).
    pub friction_ratios: [Estimate; 4],
    /// RMS of the cart's position residual, m.
    pub cart_residual_m: f64,
    /// RMS of each row's equation residual, m/s^2.
    pub row_residuals: [f64; 2],
}

/// Why a recording cannot identify the rig.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    #[error("the recording's arrays differ in length (x {x}, th1 {th1}, th2 {th2}, u {u})")]
    Lengths {
        x: usize,
        th1: usize,
        th2: usize,
        u: usize,
    },
    #[error("the recording is {seconds:.2} s long; identification needs at least {needed} s")]
    TooShort { seconds: f64, needed: f64 },
    #[error("a sample is not finite (index {0})")]
    NonFinite(usize),
    #[error("{what} is not identifiable from this recording: {why}")]
    NotIdentifiable { what: &'static str, why: String },
}

/// The shortest recording accepted, s.
pub const MIN_SECONDS: f64 = 5.0;
/// Half-width of the Savitzky-Golay window, s: wide enough that 1 mrad of angle noise leaves
/// the accelerations usable, short beside the rods' periods (0.3-1.1 s near hanging). Chosen on
/// the calibration sweep's tuning seed 1: 25/40/50/60 ms gave 62/99/96/79 of 100 rigs with every
/// ratio, the lag and the gain within their targets.
const SG_HALF_WIDTH_S: f64 = 0.04;
/// The smallest mass the model is given, as a share of the others, where the ratios ask for
/// less.
const MIN_MASS_SHARE: f64 = 0.01;
/// The longest drive lag searched, s.
const MAX_TAU: f64 = 0.1;

/// Identifies the rig from `rec`.
pub fn identify(rec: &Recording) -> Result<Identified, IdentifyError> {
    check(rec)?;
    let (tau, gain, cart_residual_m) = fit_drive(rec)?;
    let delivered = delivered(rec.u, rec.dt, tau.value, gain.value);
    let h = ((SG_HALF_WIDTH_S / rec.dt).round() as usize).max(2);
    let (w1, a1) = savitzky_golay(rec.th1, h, rec.dt);
    let (w2, a2) = savitzky_golay(rec.th2, h, rec.dt);
    let range = h..rec.x.len() - h;
    let g = Params::TABLE_1.g;
    let n = range.len();
    let mut x1 = DMatrix::zeros(n, 6);
    let mut y1 = DVector::zeros(n);
    let mut x2 = DMatrix::zeros(n, 4);
    let mut y2 = DVector::zeros(n);
    for (row, k) in range.enumerate() {
        let (th1, th2) = (rec.th1[k], rec.th2[k]);
        let (s12, c12) = (th1 - th2).sin_cos();
        let rel = w2[k] - w1[k];
        let u = delivered[k];
        // Row 1 over p1: (a/p1) th1'' + (b/p1)(c12 th2'' + s12 th2'^2) + friction = u c1 + g s1.
        let r1 = [
            a1[k],
            c12 * a2[k] + s12 * w2[k] * w2[k],
            w1[k],
            (w1[k] / COULOMB_WIDTH).tanh(),
            -rel,
            -(rel / COULOMB_WIDTH).tanh(),
        ];
        for (j, v) in r1.into_iter().enumerate() {
            x1[(row, j)] = v;
        }
        y1[row] = u * th1.cos() + g * th1.sin();
        // Row 2 over p2: (b/p2)(c12 th1'' - s12 th1'^2) + (d/p2) th2'' + friction = u c2 + g s2.
        let r2 = [
            c12 * a1[k] - s12 * w1[k] * w1[k],
            a2[k],
            rel,
            (rel / COULOMB_WIDTH).tanh(),
        ];
        for (j, v) in r2.into_iter().enumerate() {
            x2[(row, j)] = v;
        }
        y2[row] = u * th2.cos() + g * th2.sin();
    }
    let (p1, res1) = least_squares(&x1, &y1, "rod 1's row")?;
    let (p2, res2) = least_squares(&x2, &y2, "rod 2's row")?;
    let ratios = [p1[0], p1[1], p2[0], p2[1]];
    let friction_ratios = [p1[2], p1[3], p2[2], p2[3]];
    let start = [w1[h], w2[h]];
    let (ratios, friction_ratios) = crate::output_error::refined(
        rec,
        h,
        start,
        (tau.value, gain.value),
        ratios,
        friction_ratios,
    );
    let params = params_from(ratios, friction_ratios, tau.value, gain.value)?;
    Ok(Identified {
        params,
        actuator_tau: tau,
        actuator_gain: gain,
        ratios,
        friction_ratios,
        cart_residual_m,
        row_residuals: [res1, res2],
    })
}

/// The standard error of each parameter, in the order of [`Params::KEYS`] (0 for `m0` and
/// `g`, which are not fitted): the fits' standard errors carried through the parameters'
/// formulas to first order (a central difference over one standard error of each fitted value,
/// taken as independent of the others). The masses' errors are at the scale of the module
/// docs; NaN where a value's own error is unknown.
pub fn std_errors(id: &Identified) -> [f64; 13] {
    let mut inputs = [Estimate {
        value: 0.0,
        std_error: 0.0,
    }; 10];
    inputs[..4].copy_from_slice(&id.ratios);
    inputs[4..8].copy_from_slice(&id.friction_ratios);
    inputs[8] = id.actuator_tau;
    inputs[9] = id.actuator_gain;
    let at = |i: usize, shift: f64| {
        let mut v = inputs;
        v[i].value += shift;
        let r = [v[0], v[1], v[2], v[3]];
        let f = [v[4], v[5], v[6], v[7]];
        params_from(r, f, v[8].value, v[9].value).map(|p| p.values())
    };
    let mut var = [0.0f64; 13];
    for (i, e) in inputs.iter().enumerate() {
        let half = 0.5 * e.std_error;
        match (at(i, half), at(i, -half)) {
            // Over a shift of one standard error, the change is the value's error.
            (Ok(hi), Ok(lo)) if half.is_finite() => {
                for j in 0..13 {
                    var[j] += (hi[j] - lo[j]).powi(2);
                }
            }
            _ => var = [f64::NAN; 13],
        }
    }
    var.map(f64::sqrt)
}

fn check(rec: &Recording) -> Result<(), IdentifyError> {
    let n = rec.x.len();
    if rec.th1.len() != n || rec.th2.len() != n || rec.u.len() != n {
        return Err(IdentifyError::Lengths {
            x: n,
            th1: rec.th1.len(),
            th2: rec.th2.len(),
            u: rec.u.len(),
        });
    }
    let seconds = n as f64 * rec.dt;
    if !rec.dt.is_finite() || rec.dt <= 0.0 || seconds < MIN_SECONDS {
        return Err(IdentifyError::TooShort {
            seconds,
            needed: MIN_SECONDS,
        });
    }
    for k in 0..n {
        if ![rec.x[k], rec.th1[k], rec.th2[k], rec.u[k]]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(IdentifyError::NonFinite(k));
        }
    }
    Ok(())
}

/// The delivered acceleration at each sample: the first-order lag `tau` with gain `gain`,
/// started at rest, driven by the held commands (exact over each period).
pub(crate) fn delivered(u: &[f64], dt: f64, tau: f64, gain: f64) -> Vec<f64> {
    let decay = if tau > 0.0 { (-dt / tau).exp() } else { 0.0 };
    let mut out = Vec::with_capacity(u.len());
    let mut d = 0.0;
    for &uk in u {
        out.push(d);
        d = gain * uk + (d - gain * uk) * decay;
    }
    out
}

/// The cart's position from rest at 0 under the unit-gain lag `tau` and the held commands.
fn unit_cart_response(u: &[f64], dt: f64, tau: f64) -> Vec<f64> {
    let decay = if tau > 0.0 { (-dt / tau).exp() } else { 0.0 };
    let (mut x, mut v, mut d) = (0.0, 0.0, 0.0);
    let mut out = Vec::with_capacity(u.len());
    for &uk in u {
        out.push(x);
        // d(t) = uk + (d0 - uk) e^(-t/tau): integrated once and twice over the period.
        let e = d - uk;
        let (i1, i2) = if tau > 0.0 {
            let one = tau * (1.0 - decay);
            (one, tau * (dt - one))
        } else {
            (0.0, 0.0)
        };
        x += v * dt + 0.5 * uk * dt * dt + e * i2;
        v += uk * dt + e * i1;
        d = uk + e * decay;
    }
    out
}

/// Cart position fit for one lag: `x = x0 + v0 t + k X(tau)`; the coefficients and the RMS
/// residual.
fn cart_fit(rec: &Recording, tau: f64) -> Option<(DVector<f64>, DMatrix<f64>, f64)> {
    let n = rec.x.len();
    let unit = unit_cart_response(rec.u, rec.dt, tau);
    let a = DMatrix::from_fn(n, 3, |k, j| match j {
        0 => 1.0,
        1 => k as f64 * rec.dt,
        _ => unit[k],
    });
    let y = DVector::from_column_slice(rec.x);
    let svd = a.clone().svd(true, true);
    let coef = svd.solve(&y, 1e-12).ok()?;
    let r = &y - &a * &coef;
    let rms = (r.norm_squared() / n as f64).sqrt();
    Some((coef, a, rms))
}

fn fit_drive(rec: &Recording) -> Result<(Estimate, Estimate, f64), IdentifyError> {
    let residual = |tau: f64| cart_fit(rec, tau).map_or(f64::INFINITY, |(_, _, r)| r);
    // A coarse grid (1 ms), then golden-section search around the best point.
    let grid: Vec<f64> = (0..=100).map(|i| i as f64 * MAX_TAU / 100.0).collect();
    let best = grid
        .iter()
        .copied()
        .min_by(|a, b| residual(*a).total_cmp(&residual(*b)))
        .unwrap_or(0.0);
    let step = MAX_TAU / 100.0;
    let (mut lo, mut hi) = ((best - step).max(0.0), (best + step).min(MAX_TAU));
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..40 {
        let m1 = hi - phi * (hi - lo);
        let m2 = lo + phi * (hi - lo);
        if residual(m1) <= residual(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    let tau = 0.5 * (lo + hi);
    let (coef, a, rms) = cart_fit(rec, tau).ok_or_else(|| IdentifyError::NotIdentifiable {
        what: "the drive",
        why: "the cart's fit has no solution".into(),
    })?;
    let gain = coef[2];
    if gain.is_nan() || gain <= 0.0 {
        return Err(IdentifyError::NotIdentifiable {
            what: "the drive's gain",
            why: format!("the fit gives {gain:.3}: is the cart moving with the command?"),
        });
    }
    // Standard errors: the gain's from the linear fit; the lag's from the residual's curvature.
    let n = rec.x.len() as f64;
    let sigma2 = rms * rms * n / (n - 4.0);
    let gain_se = (a.transpose() * &a)
        .try_inverse()
        .map_or(f64::NAN, |c| (sigma2 * c[(2, 2)]).sqrt());
    let h = 1e-4;
    let (rm, r0, rp) = (
        residual((tau - h).max(0.0)),
        residual(tau),
        residual(tau + h),
    );
    let curvature = n * (rp * rp - 2.0 * r0 * r0 + rm * rm) / (h * h);
    let tau_se = if curvature > 0.0 {
        (2.0 * sigma2 / curvature).sqrt()
    } else {
        f64::NAN
    };
    Ok((
        Estimate {
            value: tau,
            std_error: tau_se,
        },
        Estimate {
            value: gain,
            std_error: gain_se,
        },
        rms,
    ))
}

/// Rates and accelerations of `y` by a quadratic Savitzky-Golay fit over `2 h + 1` samples
/// (zero within `h` of either end).
fn savitzky_golay(y: &[f64], h: usize, dt: f64) -> (Vec<f64>, Vec<f64>) {
    let hi = h as f64;
    let sum_k2 = hi * (hi + 1.0) * (2.0 * hi + 1.0) / 3.0;
    let mean_k2 = hi * (hi + 1.0) / 3.0;
    let sum_q2: f64 = (-(h as i64)..=h as i64)
        .map(|k| {
            let q = (k * k) as f64 - mean_k2;
            q * q
        })
        .sum();
    let n = y.len();
    let (mut rate, mut accel) = (vec![0.0; n], vec![0.0; n]);
    for c in h..n.saturating_sub(h) {
        let (mut s1, mut s2) = (0.0, 0.0);
        for k in -(h as i64)..=h as i64 {
            let v = y[(c as i64 + k) as usize];
            s1 += k as f64 * v;
            s2 += ((k * k) as f64 - mean_k2) * v;
        }
        rate[c] = s1 / sum_k2 / dt;
        accel[c] = 2.0 * s2 / sum_q2 / (dt * dt);
    }
    (rate, accel)
}

/// Least squares with standard errors; refuses a regressor the recording does not excite.
fn least_squares(
    a: &DMatrix<f64>,
    y: &DVector<f64>,
    what: &'static str,
) -> Result<(Vec<Estimate>, f64), IdentifyError> {
    let (n, p) = a.shape();
    // Columns scaled to unit norm, so the condition number speaks of excitation, not units.
    let norms: Vec<f64> = (0..p).map(|j| a.column(j).norm()).collect();
    if let Some(j) = norms.iter().position(|&v| v.is_nan() || v <= 0.0) {
        return Err(IdentifyError::NotIdentifiable {
            what,
            why: format!("regressor {j} is never excited"),
        });
    }
    let scaled = DMatrix::from_fn(n, p, |i, j| a[(i, j)] / norms[j]);
    let svd = scaled.clone().svd(true, true);
    let sv = &svd.singular_values;
    let (max, min) = (sv.max(), sv.min());
    if min.is_nan() || min <= 1e-6 * max {
        return Err(IdentifyError::NotIdentifiable {
            what,
            why: format!(
                "its regressors are nearly dependent (condition {:.1e})",
                max / min
            ),
        });
    }
    let coef = svd
        .solve(y, 1e-12)
        .map_err(|e| IdentifyError::NotIdentifiable {
            what,
            why: e.to_string(),
        })?;
    let r = y - &scaled * &coef;
    let sigma2 = r.norm_squared() / (n - p).max(1) as f64;
    let cov = (scaled.transpose() * &scaled)
        .try_inverse()
        .unwrap_or_else(|| DMatrix::from_element(p, p, f64::NAN));
    let est = (0..p)
        .map(|j| Estimate {
            value: coef[j] / norms[j],
            std_error: (sigma2 * cov[(j, j)]).sqrt() / norms[j],
        })
        .collect();
    Ok((est, (r.norm_squared() / n as f64).sqrt()))
}

/// The parameters with these ratios, the masses scaled to Table 1's total (module docs).
fn params_from(
    ratios: [Estimate; 4],
    friction: [Estimate; 4],
    tau: f64,
    gain: f64,
) -> Result<Params, IdentifyError> {
    let [a_p1, b_p1, b_p2, d_p2] = ratios.map(|e| e.value);
    let l1 = b_p2 / 2.0;
    let l2 = 0.75 * d_p2;
    // a/p1 = (4/3 m1 + 4 S) l1 / (m1 + 2 S) with S = m2 + m3, and b/p1 = 2 m2 l2 / (m1 + 2 S).
    let q = a_p1 / l1;
    let m1_over_s = (2.0 * q - 4.0) / (4.0 / 3.0 - q);
    let bad = |why: String| IdentifyError::NotIdentifiable {
        what: "the rods' masses",
        why,
    };
    if !(l1 > 0.0 && l2 > 0.0) {
        return Err(bad(format!("the fit gives l1 {l1:.4} m, l2 {l2:.4} m")));
    }
    if !m1_over_s.is_finite() {
        return Err(bad(format!("a/p1 = {a_p1:.4} m with l1 = {l1:.4} m")));
    }
    // Rod 1 is light beside what it carries (Table 1: m1 / (m2 + m3) = 0.12), so `a/p1` sits
    // near its bound `2 l1` and a small error can cross it: the nearest rig the model can
    // describe then has a rod 1 of `MIN_MASS_SHARE` of the rest, and `a/p1` is matched as
    // closely as that allows.
    let m1_over_s = m1_over_s.max(MIN_MASS_SHARE);
    let t = Params::TABLE_1;
    let total = t.m1 + t.m2 + t.m3;
    // m1 + S = total.
    let s = total / (1.0 + m1_over_s);
    let m1 = total - s;
    let big_m = m1 + 2.0 * s;
    let m2 = (b_p1 * big_m / (2.0 * l2)).min(s * (1.0 - MIN_MASS_SHARE));
    let m3 = s - m2;
    if m2.is_nan() || m2 <= 0.0 {
        return Err(bad(format!("b/p1 = {b_p1:.4} m gives m2 {m2:.4} kg")));
    }
    let p1 = big_m * l1;
    let p2 = m2 * l2;
    Ok(Params {
        m1,
        l1,
        m2,
        l2,
        m3,
        joint1_viscous: friction[0].value * p1,
        joint1_coulomb: friction[1].value * p1,
        joint2_viscous: friction[2].value * p2,
        joint2_coulomb: friction[3].value * p2,
        actuator_tau: tau,
        actuator_gain: gain,
        ..t
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant::faults::quantize;
    use plant::{Limits, Model, Simulator, StateVector};

    /// A rig off Table 1 in every identifiable value, with friction and a drive.
    fn rig() -> Params {
        Params {
            m1: 0.046,
            l1: 0.07,
            m2: 0.12,
            l2: 0.28,
            m3: 0.23,
            joint1_viscous: 8e-4,
            joint1_coulomb: 1e-3,
            joint2_viscous: 6e-4,
            joint2_coulomb: 5e-4,
            actuator_tau: 0.012,
            actuator_gain: 0.9,
            ..Params::TABLE_1
        }
    }

    /// Twenty seconds of the excitation law from hanging at rest, the positions measured with
    /// `angle_step` and `cart_step` (0 = exact).
    fn excite(params: Params, angle_step: f64, cart_step: f64) -> [Vec<f64>; 4] {
        let dt = 0.001;
        let mut sim = Simulator::new(
            Model::new(params),
            Limits::default(),
            4,
            StateVector::from(plant::model::HANGING),
        );
        let mut law = crate::excite::Excite::default();
        let [mut x, mut th1, mut th2, mut u] = [vec![], vec![], vec![], vec![]];
        for k in 0..20_000 {
            let t = k as f64 * dt;
            let s = *sim.state();
            let xm = quantize(s[0], cart_step);
            let (th1m, th2m) = (quantize(s[2], angle_step), quantize(s[4], angle_step));
            let uk = law.command(t, xm, th1m, th2m);
            x.push(xm);
            th1.push(th1m);
            th2.push(th2m);
            u.push(uk);
            sim.step(uk, dt);
        }
        [x, th1, th2, u]
    }

    fn identified(params: Params, angle_step: f64, cart_step: f64) -> Identified {
        let [x, th1, th2, u] = excite(params, angle_step, cart_step);
        identify(&Recording {
            dt: 0.001,
            x: &x,
            th1: &th1,
            th2: &th2,
            u: &u,
        })
        .unwrap()
    }

    /// Joint friction over p1 (joint 1) or p2 (joint 2), the scale the rods fix (module docs).
    fn friction(p: &Params) -> [f64; 4] {
        let c = p.coefficients();
        [
            p.joint1_viscous / c.p1,
            p.joint1_coulomb / c.p1,
            p.joint2_viscous / c.p2,
            p.joint2_coulomb / c.p2,
        ]
    }

    fn rel(found: f64, truth: f64) -> f64 {
        (found - truth).abs() / truth.abs()
    }

    /// The lengths within `tol[0]` (relative), the drive's lag within `tol[1]` s,
    /// the gain within `tol[2]` and each friction value within `tol[3]` (relative).
    fn assert_within(id: &Identified, truth: &Params, tol: [f64; 4]) {
        let p = id.params;
        assert!(
            rel(p.l1, truth.l1) < tol[0] && rel(p.l2, truth.l2) < tol[0],
            "{p:?}"
        );
        assert!(
            (p.actuator_tau - truth.actuator_tau).abs() < tol[1],
            "{id:?}"
        );
        assert!(rel(p.actuator_gain, truth.actuator_gain) < tol[2], "{id:?}");
        let (found, want) = (friction(&p), friction(truth));
        for (f, w) in found.iter().zip(want) {
            assert!(rel(*f, w) < tol[3], "friction {found:?} want {want:?}");
        }
    }

    #[test]
    fn exact_positions_give_the_rig_back() {
        let truth = rig();
        let id = identified(truth, 0.0, 0.0);
        let c = truth.coefficients();
        let found = [id.ratios[0], id.ratios[1], id.ratios[2], id.ratios[3]].map(|e| e.value);
        let want = [c.a / c.p1, c.b / c.p1, c.b / c.p2, c.d / c.p2];
        // Within 2 % (the output error leaves far less).
        for (f, w) in found.iter().zip(want) {
            assert!(rel(*f, w) < 0.02, "ratios {found:?} want {want:?}");
        }
        assert_within(&id, &truth, [0.01, 5e-4, 0.01, 0.05]);
    }

    #[test]
    fn the_identified_model_moves_like_the_rig() {
        // Whatever scale the masses take, the accelerations the model predicts are the rig's.
        let truth = rig();
        let id = identified(truth, 2.0 * std::f64::consts::PI / 4096.0, 1e-4);
        let (a, b) = (Model::new(truth), Model::new(id.params));
        for s in [
            StateVector::new(0.0, 0.0, 3.0, 1.0, 2.5, -2.0),
            StateVector::new(0.0, 0.0, 0.1, -0.5, -0.2, 0.3),
        ] {
            let (t1, t2) = a.angular_accelerations(&s, 2.0);
            let (f1, f2) = b.angular_accelerations(&s, 2.0);
            assert!(
                rel(f1, t1) < 0.03 && rel(f2, t2) < 0.03,
                "{f1} {t1} {f2} {t2}"
            );
        }
    }

    #[test]
    fn rig_encoders_identify_within_the_targets() {
        let truth = rig();
        let id = identified(truth, 2.0 * std::f64::consts::PI / 4096.0, 1e-4);
        assert_within(&id, &truth, [0.03, 2e-3, 0.03, 0.2]);
    }

    #[test]
    fn recordings_that_cannot_identify_are_refused_with_a_reason() {
        let short = vec![0.0; 100];
        let r = Recording {
            dt: 0.001,
            x: &short,
            th1: &short,
            th2: &short,
            u: &short,
        };
        assert!(matches!(identify(&r), Err(IdentifyError::TooShort { .. })));
        let long = vec![0.0; 10_000];
        let still = vec![std::f64::consts::PI; 10_000];
        let r = Recording {
            dt: 0.001,
            x: &long,
            th1: &still,
            th2: &still,
            u: &long,
        };
        let e = identify(&r).unwrap_err();
        assert!(matches!(e, IdentifyError::NotIdentifiable { .. }), "{e}");
        let r = Recording {
            dt: 0.001,
            x: &long,
            th1: &still,
            th2: &short,
            u: &long,
        };
        assert!(matches!(identify(&r), Err(IdentifyError::Lengths { .. })));
    }
}
