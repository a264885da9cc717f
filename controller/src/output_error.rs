//! Output-error refinement of the rods: the four ratios and the joints' friction fitted so that
//! the rods, simulated from the delivered cart acceleration, trace the measured angles.
//!
//! The equation-error fit in `identify` sees friction as a term of about 1 % of each row
//! beside terms taken from twice-differentiated encoder counts, so small errors in those swamp
//! it. A rod's light damping instead adds up over the record: each swing loses a little energy
//! and the simulated angles drift from the measured ones unless the friction is right. The
//! residual is the angles themselves (quantisation and noise enter once, undifferentiated).
//!
//! Method: the equations of motion in their ratio form (`identify`'s module docs), integrated
//! by RK4 at the recording's period with the drive's mean over each period; the parameters are
//! the ratios, the friction ratios and the rods' state at the first sample. Levenberg-Marquardt
//! (`crate::levenberg`, on nalgebra's SVD least squares) on prefixes of the record of growing
//! length, each started from the last, so the lightly damped modes never drift by a cycle
//! before their frequencies are fitted. Pure: no I/O, no clock.

use nalgebra::{DMatrix, DVector};
use plant::Params;
use plant::model::COULOMB_WIDTH;

use crate::identify::{Estimate, Recording};
use crate::levenberg::{self, LeastSquares, Settings};

/// Number of fitted values: 4 ratios, 4 friction ratios, the initial `th1, th1', th2, th2'`.
const P: usize = 12;
/// What one unit of each fitted value is inside the solver (its finite-difference step is a
/// thousandth of that): ratios in m, friction in m/s (viscous, per rad/s) or m/s^2, angles in
/// rad, rates in rad/s.
const SCALES: [f64; P] = [
    1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-2, 1e-3, 1e-2,
];
/// Lengths of the fitted prefixes, s (the last is the whole record).
const STAGES_S: [f64; 3] = [4.0, 10.0, f64::INFINITY];
/// The residual of an angle where the simulation broke down (a nonphysical trial), rad.
const BROKEN: f64 = 10.0;

/// The fitted values with their standard errors, in the order of the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    pub values: [f64; P],
    pub std_errors: [f64; P],
    /// RMS of the angles' residual over the whole record, rad.
    pub residual_rad: f64,
}

/// The rods' record and the drive as identified: angles measured at each sample, the mean
/// delivered cart acceleration over each period.
#[derive(Debug, Clone, Copy)]
pub struct RodRecord<'a> {
    pub dt: f64,
    pub g: f64,
    pub th1: &'a [f64],
    pub th2: &'a [f64],
    pub drive: &'a [f64],
}

/// `identify`'s rods refined from sample `h` on, where the
/// rates `start` are known; the equation-error values where that fails.
pub(crate) fn refined(
    rec: &Recording,
    h: usize,
    start: [f64; 2],
    (tau, gain): (f64, f64),
    ratios: [Estimate; 4],
    friction: [Estimate; 4],
) -> ([Estimate; 4], [Estimate; 4]) {
    let decay = if tau > 0.0 {
        (-rec.dt / tau).exp()
    } else {
        0.0
    };
    let weight = if tau > 0.0 {
        tau / rec.dt * (1.0 - decay)
    } else {
        0.0
    };
    // The lag's mean over each period, which is what moves the rods over it.
    let drive: Vec<f64> = crate::identify::delivered(rec.u, rec.dt, tau, gain)
        .iter()
        .zip(rec.u)
        .skip(h)
        .map(|(&d, &u)| gain * u + (d - gain * u) * weight)
        .collect();
    let rods = RodRecord {
        dt: rec.dt,
        g: Params::TABLE_1.g,
        th1: &rec.th1[h..],
        th2: &rec.th2[h..],
        drive: &drive,
    };
    let mut x = [0.0; 12];
    for i in 0..4 {
        x[i] = ratios[i].value;
        x[4 + i] = friction[i].value;
    }
    x[8..].copy_from_slice(&[rec.th1[h], start[0], rec.th2[h], start[1]]);
    match refine(&rods, x) {
        Some(r) => {
            let e = |i: usize| Estimate {
                value: r.values[i],
                std_error: r.std_errors[i],
            };
            (std::array::from_fn(e), std::array::from_fn(|i| e(4 + i)))
        }
        None => (ratios, friction),
    }
}

/// Refines `start` (same order as [`Refined::values`]) on `rec`; `None` if the solver fails.
pub fn refine(rec: &RodRecord, start: [f64; P]) -> Option<Refined> {
    let mut x = start;
    for &stage in &STAGES_S {
        let n = ((stage / rec.dt) as usize).min(rec.th1.len());
        let problem = Problem {
            rec: *rec,
            n,
            origin: x,
        };
        let found = levenberg::minimize(&problem, DVector::zeros(P), &Settings::tight(P)).ok()?;
        x = at(&x, &found.x);
    }
    let problem = Problem {
        rec: *rec,
        n: rec.th1.len(),
        origin: x,
    };
    let z = DVector::zeros(P);
    let r = problem.residuals(&z)?;
    let j = problem.jacobian(&z)?;
    let m = r.len();
    let sigma2 = r.norm_squared() / (m - P).max(1) as f64;
    let cov = (j.transpose() * &j).try_inverse()?;
    let std_errors = std::array::from_fn(|i| (sigma2 * cov[(i, i)]).sqrt() * SCALES[i]);
    Some(Refined {
        values: x,
        std_errors,
        residual_rad: (r.norm_squared() / m as f64).sqrt(),
    })
}

/// The fit on the first `n` samples; the solver's values `z` are the departures from `origin`
/// in units of [`SCALES`].
struct Problem<'a> {
    rec: RodRecord<'a>,
    n: usize,
    origin: [f64; P],
}

impl Problem<'_> {
    /// The residuals at `p` into `r` (`2 n` long): measured minus simulated angles, th1 then
    /// th2 per sample.
    fn residuals_into(&self, p: &[f64; P], r: &mut [f64]) {
        let mut s = Some([p[8], p[9], p[10], p[11]]);
        for (k, pair) in r.chunks_exact_mut(2).enumerate() {
            let Some(now) = s.filter(|s| s.iter().all(|v| v.is_finite())) else {
                pair.fill(BROKEN);
                continue;
            };
            pair[0] = self.rec.th1[k] - now[0];
            pair[1] = self.rec.th2[k] - now[2];
            s = rk4(p, &now, self.rec.drive[k], self.rec.g, self.rec.dt);
        }
    }
}

fn at(origin: &[f64; P], z: &DVector<f64>) -> [f64; P] {
    std::array::from_fn(|i| origin[i] + z[i] * SCALES[i])
}

impl LeastSquares for Problem<'_> {
    fn residuals(&self, z: &DVector<f64>) -> Option<DVector<f64>> {
        let mut r = DVector::zeros(2 * self.n);
        self.residuals_into(&at(&self.origin, z), r.as_mut_slice());
        Some(r)
    }

    fn jacobian(&self, z: &DVector<f64>) -> Option<DMatrix<f64>> {
        // Forward differences over a thousandth of each value's unit, each column computed in
        // place (column-major storage) and the base residuals taken off it.
        const H: f64 = 1e-3;
        let p = at(&self.origin, z);
        let m = 2 * self.n;
        let mut base = vec![0.0; m];
        self.residuals_into(&p, &mut base);
        let mut j = DMatrix::zeros(m, P);
        for (i, column) in j.as_mut_slice().chunks_exact_mut(m).enumerate() {
            let mut q = p;
            q[i] += H * SCALES[i];
            self.residuals_into(&q, column);
            for (c, b) in column.iter_mut().zip(&base) {
                *c = (*c - b) / H;
            }
        }
        Some(j)
    }
}

/// One RK4 step of the rods' state `[th1, th1', th2, th2']` over `dt` with the cart
/// acceleration `u` held; `None` where the mass matrix is singular (a nonphysical trial).
fn rk4(p: &[f64; P], s: &[f64; 4], u: f64, g: f64, dt: f64) -> Option<[f64; 4]> {
    let f = |s: &[f64; 4]| -> Option<[f64; 4]> {
        let (a1, a2) = accelerations(p, s, u, g)?;
        Some([s[1], a1, s[3], a2])
    };
    let add = |s: &[f64; 4], k: &[f64; 4], h: f64| std::array::from_fn(|i| s[i] + h * k[i]);
    let k1 = f(s)?;
    let k2 = f(&add(s, &k1, 0.5 * dt))?;
    let k3 = f(&add(s, &k2, 0.5 * dt))?;
    let k4 = f(&add(s, &k3, dt))?;
    Some(std::array::from_fn(|i| {
        s[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    }))
}

/// The rods' angular accelerations in the ratio form of the equations of motion.
fn accelerations(p: &[f64; P], s: &[f64; 4], u: f64, g: f64) -> Option<(f64, f64)> {
    let [a, b, c, d, v1, c1, v2, c2] = [p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]];
    let [th1, w1, th2, w2] = *s;
    let (s1, co1) = th1.sin_cos();
    let (s2, co2) = th2.sin_cos();
    let (s12, c12) = (th1 - th2).sin_cos();
    let rel = w2 - w1;
    let t2 = v2 * rel + c2 * (rel / COULOMB_WIDTH).tanh();
    // Joint 2's torque over p1 is its ratio over p2 times p2/p1 = (b/p1)/(b/p2).
    let f1 = u * co1 + g * s1 - b * s12 * w2 * w2 - v1 * w1 - c1 * (w1 / COULOMB_WIDTH).tanh()
        + t2 * b / c;
    let f2 = u * co2 + g * s2 + c * s12 * w1 * w1 - t2;
    let (m12, m21) = (b * c12, c * c12);
    let det = a * d - m12 * m21;
    if !det.is_finite() || det.abs() <= 1e-12 || !c.is_finite() || c == 0.0 {
        return None;
    }
    Some(((d * f1 - m12 * f2) / det, (a * f2 - m21 * f1) / det))
}
