//! The control laws of the three stages, each a small pure function of (state, parameters).
//!
//! State `s = [x, x', th1, th1', th2, th2']` with angles already wrapped to (-pi, pi]; all laws
//! use the controller's own [`Model`], never the plant's.

use nalgebra::{DMatrix, Matrix6, SMatrix, SVector, Vector6};
use plant::Model;

use crate::preset::{Stage1Config, Stage2Config, Stage2Hold, Stage3Config, Stage3Mode};

/// `sign` with a boundary layer of half-width `band` (a pure relay when `band == 0`).
/// `sign(0) = +1` so that a relay started at an exact rest still moves.
#[inline]
pub fn soft_sign(value: f64, band: f64) -> f64 {
    if band > 0.0 {
        (value / band).clamp(-1.0, 1.0)
    } else if value >= 0.0 {
        1.0
    } else {
        -1.0
    }
}

/// Rod 1's energy (rod 2 lumped at the joint), normalised by `p1 g`: 0 upright at rest,
/// -2 hanging at rest. `dE/dt = u th1' cos th1` (per `p1 g / g`), so the pump is in phase with
/// `th1' cos th1` (the sign the paper's prose describes; eq 14 as printed drains energy).
#[inline]
pub fn rod1_energy(model: &Model, s: &Vector6<f64>) -> f64 {
    let c = model.coefficients();
    0.5 * c.a * s[3] * s[3] / (c.p1 * c.g) + s[2].cos() - 1.0
}

/// Rod 2's energy about the joint normalised by `p2 g` (0 upright at rest, -2 hanging).
#[inline]
pub fn rod2_energy(model: &Model, s: &Vector6<f64>) -> f64 {
    let c = model.coefficients();
    0.5 * c.d * s[5] * s[5] / (c.p2 * c.g) + s[4].cos() - 1.0
}

/// Energy of both rods normalised by `(p1 + p2) g`: 0 both upright at rest, -2 both hanging.
#[inline]
pub fn total_energy(model: &Model, s: &Vector6<f64>) -> f64 {
    let c = model.coefficients();
    model.energy(s) / ((c.p1 + c.p2) * c.g) - 1.0
}

/// Boundary layer of the drain's sign, rad/s (a relay with no layer would chatter where the
/// rods' power changes sign).
const SETTLE_RATE_BAND: f64 = 0.5;

/// Memory of stage 1: the relay's last sign (for its hysteresis), and where it centres the
/// cart (0 unless the planner moves it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stage1State {
    pub relay_sign: f64,
    /// The cart position the centring pulls towards, m.
    pub centre: f64,
}

impl Default for Stage1State {
    fn default() -> Self {
        // sign(0) := +1 so that a start at the exact hanging rest moves.
        Self {
            relay_sign: 1.0,
            centre: 0.0,
        }
    }
}

/// Stage 1: `u = lambda1 sat((E* - E1)/band) sign(th1' cos th1) - kx (x - c) - kv x'` with `c`
/// the centre (`st.centre`), the sign with hysteresis (or a boundary layer when
/// `rate_band > 0`), the `sat` kept from draining where `cos th1 < drain_min_cos`.
#[inline]
pub fn stage1(model: &Model, cfg: &Stage1Config, st: &mut Stage1State, s: &Vector6<f64>) -> f64 {
    let e = rod1_energy(model, s);
    let phase = s[3] * s[2].cos();
    let sign = if cfg.rate_band > 0.0 {
        soft_sign(phase, cfg.rate_band)
    } else {
        if phase > cfg.rate_hysteresis {
            st.relay_sign = 1.0;
        } else if phase < -cfg.rate_hysteresis {
            st.relay_sign = -1.0;
        }
        st.relay_sign
    };
    let settle = (cfg.settle_energy > 0.0 && total_energy(model, s) > cfg.settle_energy)
        || rod2_energy(model, s) > cfg.settle_energy2;
    let pump = if settle {
        // dE/dt = u (p1 th1' cos th1 + p2 th2' cos th2): push against it.
        let c = model.coefficients();
        let power = (c.p1 * s[3] * s[2].cos() + c.p2 * s[5] * s[4].cos()) / (c.p1 + c.p2);
        -cfg.settle_gain * soft_sign(power, SETTLE_RATE_BAND)
    } else {
        let amplitude = soft_sign(cfg.energy_target - e, cfg.energy_band);
        let amplitude = if s[2].cos() < cfg.drain_min_cos {
            amplitude.max(0.0)
        } else {
            amplitude
        };
        cfg.lambda * amplitude * sign
    };
    // Rail-aware: fade an outward pump when the cart would stop near the rail end.
    let stop = s[0] + s[1] * s[1].abs() / (2.0 * cfg.stop_decel);
    let fade = if pump * stop > 0.0 {
        ((cfg.fade_end - stop.abs()) / (cfg.fade_end - cfg.fade_start)).clamp(0.0, 1.0)
    } else {
        1.0
    };
    fade * pump - cfg.kx * (s[0] - st.centre) - cfg.kv * s[1]
}

/// The cart acceleration that gives rod 1 the angular acceleration `v` (exact partial feedback
/// linearisation of the controller's model); `None` where rod 1 is near horizontal.
#[inline]
pub fn pfl_input(model: &Model, s: &Vector6<f64>, v: f64) -> Option<f64> {
    let c = model.coefficients();
    let (th1, w1, th2, w2) = (s[2], s[3], s[4], s[5]);
    let (s12, c12) = (th1 - th2).sin_cos();
    let (s1, c1) = th1.sin_cos();
    let (s2, c2) = th2.sin_cos();
    let coef = c.p1 * c1 - c.b * c12 * c.p2 * c2 / c.d;
    if coef.abs() < 1e-3 * c.p1 {
        return None;
    }
    let mut rhs = (c.a - c.b * c.b * c12 * c12 / c.d) * v
        + c.b * c12 * (c.p2 * c.g * s2 + c.b * w1 * w1 * s12) / c.d
        - c.p1 * c.g * s1
        + c.b * w2 * w2 * s12;
    if model.params().has_friction() {
        // The joints' torques enter both rows; rod 2's row is eliminated as above.
        let (t1, t2) = model.friction_torques(w1, w2);
        rhs += t1 - t2 - c.b * c12 * t2 / c.d;
    }
    Some(rhs / coef)
}

/// The quasi-car coordinate `xi = x - (a/p1) th1 - (b/p1) sin th2` and its rate: with rod 1
/// held, `xi'' = -g tan th1`, so centring `xi` (not `x`) leaves rod 2's reaction alone.
#[inline]
pub fn quasi_car(model: &Model, s: &Vector6<f64>) -> (f64, f64) {
    let c = model.coefficients();
    let xi = s[0] - c.a / c.p1 * s[2] - c.b / c.p1 * s[4].sin();
    let xi_dot = s[1] - c.a / c.p1 * s[3] - c.b / c.p1 * s[4].cos() * s[5];
    (xi, xi_dot)
}

/// Memory of stage 2: rod 2's last apex energy and the filtered tilt reference.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stage2State {
    /// `cos th2 - 1` at the last turning point of rod 2 (model-independent energy).
    pub apex_energy: Option<f64>,
    /// Sign of th2' at the previous step, to detect turning points.
    pub last_rate_sign: f64,
    /// Low-passed tilt reference of rod 1, rad.
    pub tilt_ref: f64,
    /// Apexes left to aim at the calmer retry target (after a lost catch).
    pub calm_apexes: u32,
    /// Deadbeat apex pump: the reference energy of the current half swing (last apex, or the
    /// estimate on leaving the top), its signed amplitude, and whether the gain may be learnt
    /// from the next apex.
    pub ref_energy: Option<f64>,
    pub amplitude: f64,
    pub learn: bool,
    /// Learnt energy per half swing at full amplitude (0 = not yet, use the preset's).
    pub gain: f64,
    /// Whether the previous step was near the top.
    pub was_near_top: bool,
    /// The last turning point was inside the top region, short of the target.
    pub top_apex: bool,
    /// Time since the last turning point of rod 2, s (noise makes spurious ones).
    pub since_apex: f64,
    /// Learnt energy a half swing loses whatever the pump does, `(cos th2 - 1)` units.
    pub loss: f64,
    /// Where the quasi-car's centring pulls it, m (0 unless the planner moves it).
    pub centre: f64,
}

impl Stage2State {
    /// Restarts the memory with the filtered reference at `tilt` (bumpless entry).
    pub fn reset(&mut self, tilt: f64) {
        *self = Self {
            apex_energy: None,
            last_rate_sign: 0.0,
            tilt_ref: tilt,
            // The learnt pump gain and loss belong to the plant, not to this entry: keep them.
            gain: self.gain,
            loss: self.loss,
            ..Self::default()
        };
    }

    /// Follows rod 2's turning points and passes over the top at `s`: the apex energy, and
    /// with the deadbeat pump each half swing's amplitude and the learnt gain. Returns whether
    /// rod 2 is near the top.
    fn track_apexes(
        &mut self,
        model: &Model,
        cfg: &Stage2Config,
        s: &Vector6<f64>,
        dt: f64,
    ) -> bool {
        let (th2, w2) = (s[4], s[5]);
        // Rod 2's energy: at a turning point it is pure potential, independent of l2 and
        // inertia.
        let rate_sign = if w2 >= 0.0 { 1.0 } else { -1.0 };
        let near_top = th2.abs() < cfg.near_top;
        self.since_apex += dt;
        if self.last_rate_sign != 0.0 && rate_sign != self.last_rate_sign {
            let e = th2.cos() - 1.0;
            self.apex_energy = Some(e);
            let genuine = self.since_apex > 0.2;
            self.since_apex = 0.0;
            // A turning point inside the top region well short of the target is a rod that did
            // not make it over: its energy is as model-free as any apex, so it sets the next
            // half swing.
            let short_of_top = near_top
                && cfg.top_apex_margin > 0.0
                && e < cfg.energy_target - cfg.top_apex_margin;
            if (!near_top || short_of_top) && genuine {
                self.top_apex = short_of_top;
                self.calm_apexes = self.calm_apexes.saturating_sub(1);
                if cfg.apex_deadbeat {
                    let target = if self.calm_apexes > 0 {
                        cfg.retry_energy_target
                    } else {
                        cfg.energy_target
                    };
                    self.start_half_swing(cfg, e, target, true);
                }
            }
        }
        self.last_rate_sign = rate_sign;
        if !self.was_near_top && near_top {
            self.top_apex = false;
        }
        if cfg.apex_deadbeat && self.was_near_top && !near_top && self.top_apex {
            // Falling back from a turning point short of the top: its amplitude stands.
            self.top_apex = false;
        } else if cfg.apex_deadbeat && self.was_near_top && !near_top {
            // Leaving the top: the instantaneous estimate is still good here (little kinetic
            // energy); it sets this half swing's amplitude, but a partial swing teaches no gain.
            // A half swing that ended over the top still measures the gain (up to the exit).
            self.start_half_swing(cfg, rod2_energy(model, s), cfg.energy_target, false);
        }
        self.was_near_top = near_top;
        if near_top {
            // Passing the top: the rod may go over, so the old apex says nothing any more.
            self.apex_energy = None;
        }
        near_top
    }

    /// Starts a half swing from rod 2's energy `e` towards `target`: the gain learnt from the
    /// half swing that ends here (when it may teach), then this one's amplitude; `learn` says
    /// whether this one may teach the next.
    fn start_half_swing(&mut self, cfg: &Stage2Config, e: f64, target: f64, learn: bool) {
        if self.gain <= 0.0 {
            self.gain = cfg.apex_gain0;
        }
        let path = |from: f64, to: f64| {
            if cfg.apex_geometry {
                swing_path(from) + swing_path(to)
            } else {
                1.0
            }
        };
        if let Some(prev) = self.ref_energy
            && self.learn
        {
            // One half swing: `e - prev = G path amplitude - loss`. A strong pump measures G, a
            // weak one (the energy already close) the loss.
            let gained = e - prev;
            let work = path(prev, e) * self.amplitude;
            if self.amplitude.abs() > 0.25 {
                let measured = (gained + self.loss) / work;
                if measured > 0.0 {
                    let w = cfg.apex_gain_smoothing;
                    self.gain = (1.0 - w) * self.gain + w * measured.clamp(0.02, 2.0);
                }
            } else if cfg.apex_loss_smoothing > 0.0 {
                let measured = (self.gain * work - gained).clamp(0.0, 0.5 * self.gain);
                let w = cfg.apex_loss_smoothing;
                self.loss = (1.0 - w) * self.loss + w * measured;
            }
        }
        self.ref_energy = Some(e);
        self.learn = learn;
        self.amplitude =
            ((target - e + self.loss) / (self.gain * path(e, target))).clamp(-1.0, 1.0);
    }
}

/// `int |cos th2| dth2` from a turning point of rod 2 with energy `e` (`cos th2 - 1`) down to
/// the bottom: the share of a half swing over which a horizontal push on the joint does work.
/// An energy at or above the top counts from the top.
pub fn swing_path(e: f64) -> f64 {
    let from_top = (1.0 + e).clamp(-1.0, 1.0).acos();
    if from_top <= std::f64::consts::FRAC_PI_2 {
        2.0 - from_top.sin()
    } else {
        from_top.sin()
    }
}

/// What stage 2 computed (for logs and tests).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stage2Output {
    pub u: f64,
    /// Commanded quasi-car (joint) acceleration, m/s^2.
    pub joint_accel: f64,
    /// Rod 2 energy estimate used by the pump.
    pub energy: f64,
}

/// Stage 2: hold rod 1 at a tilt reference that makes the joint (the quasi-car) accelerate as
/// the rod-2 energy pump (24) asks, plus centring of the quasi-car; the pump fades when the
/// quasi-car would stop near the rail.
pub fn stage2(
    model: &Model,
    cfg: &Stage2Config,
    sigma: f64,
    st: &mut Stage2State,
    s: &Vector6<f64>,
    dt: f64,
) -> Stage2Output {
    let g = model.params().g;
    let (th2, w2) = (s[4], s[5]);
    let near_top = st.track_apexes(model, cfg, s, dt);
    let energy = match st.apex_energy {
        Some(e) if !near_top => e,
        _ => rod2_energy(model, s),
    };
    let phase = w2 * th2.cos();
    let pump = if cfg.paper_lower_law && th2.abs() > sigma {
        // Eq (23): kept as an option; it removes energy where cos th2 > 0.
        -cfg.beta2 * soft_sign(w2, cfg.rate_band)
    } else {
        let band = if near_top {
            cfg.rate_band_top
        } else {
            cfg.rate_band
        };
        let target = if st.calm_apexes > 0 {
            cfg.retry_energy_target
        } else {
            cfg.energy_target
        };
        let amplitude = if cfg.apex_deadbeat && !near_top && st.ref_energy.is_some() {
            st.amplitude
        } else {
            soft_sign(target - energy, cfg.energy_band)
        };
        cfg.beta2 * amplitude * soft_sign(phase, band)
    };
    let (xi, xi_dot) = quasi_car(model, s);
    let stop = xi + xi_dot * xi_dot.abs() / (2.0 * cfg.stop_decel);
    let fade = if pump * stop > 0.0 {
        ((cfg.fade_end - stop.abs()) / (cfg.fade_end - cfg.fade_start)).clamp(0.0, 1.0)
    } else {
        1.0
    };
    // The quasi-car brake: once `xi` would run beyond `brake_x` even if braked now as hard as
    // rod 1's brake tilt allows, brake that hard (the linear centring is too weak to stop a
    // quasi-car that a hand-over threw outwards, and the rail guard would drop both rods).
    let brake_decel = g * cfg.brake_tilt.tan();
    let braking = cfg.brake_x > 0.0
        && xi * xi_dot > 0.0
        && (xi + xi_dot * xi_dot.abs() / (2.0 * brake_decel)).abs() > cfg.brake_x;
    let (joint_accel, tilt_max) = if braking {
        (
            -brake_decel * xi_dot.signum(),
            cfg.brake_tilt.max(cfg.tilt_max),
        )
    } else {
        let centring = cfg.kxi * (xi - st.centre) + cfg.kxi_dot * xi_dot;
        (fade * pump - centring, cfg.tilt_max)
    };
    // Holding rod 1 at tilt th1r makes the joint accelerate by about -g tan th1r.
    let tilt = (-joint_accel / g).atan().clamp(-tilt_max, tilt_max);
    let alpha = if cfg.tilt_tau > 0.0 {
        (dt / cfg.tilt_tau).min(1.0)
    } else {
        1.0
    };
    st.tilt_ref += alpha * (tilt - st.tilt_ref);
    let u = match cfg.hold {
        Stage2Hold::Pfl => {
            let v = cfg.kp * (st.tilt_ref - s[2]) - cfg.kd * s[3];
            pfl_input(model, s, v).unwrap_or(0.0)
        }
        Stage2Hold::PaperRelay => {
            // u21 = beta1 sign(e1) with e1 the tilt error (sign so that it pushes under the rod)
            // and u22 = -a the pump directly on the cart, as eq (27) adds them.
            cfg.beta1 * soft_sign(s[2] - st.tilt_ref, 0.0) - joint_accel
        }
    };
    Stage2Output {
        u,
        joint_accel,
        energy,
    }
}

/// ZOH discretisation of `s' = A s + B u` over `dt` (via the augmented matrix exponential).
pub fn discretise(a: &Matrix6<f64>, b: &Vector6<f64>, dt: f64) -> (Matrix6<f64>, Vector6<f64>) {
    zoh(a, b, dt)
}

/// [`discretise`] for any state dimension (design time only: it allocates).
pub fn zoh<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SVector<f64, N>,
    dt: f64,
) -> (SMatrix<f64, N, N>, SVector<f64, N>) {
    let mut m = DMatrix::<f64>::zeros(N + 1, N + 1);
    m.view_mut((0, 0), (N, N)).copy_from(&(a * dt));
    m.view_mut((0, N), (N, 1)).copy_from(&(b * dt));
    let e = m.exp();
    (
        SMatrix::from_fn(|i, j| e[(i, j)]),
        SVector::from_fn(|i, _| e[(i, N)]),
    )
}

/// Why the Riccati solution failed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LqrError {
    #[error("the Riccati doubling iteration hit a singular matrix")]
    Singular,
    #[error("the Riccati doubling iteration did not converge")]
    NoConvergence,
    #[error(
        "the stage-3 gain solved from stage3.q and stage3.r does not stabilise the \
         controller's own model: the closed loop's spectral radius is {radius} (it must be \
         below {STABLE_RADIUS})"
    )]
    Unstable { radius: f64 },
}

/// The largest spectral radius of a stable closed loop: a mode within rounding of the unit
/// circle (a cart left unweighted) does not decay.
pub const STABLE_RADIUS: f64 = 1.0 - 1e-9;

/// The spectral radius of the discrete closed loop `a - b k` (infinite when it is not finite).
pub fn closed_loop_radius<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SVector<f64, N>,
    k: &[f64; N],
) -> f64 {
    let closed = a - b * SMatrix::<f64, 1, N>::from_row_slice(k);
    // The eigenvalue iteration has no bound on its steps: never give it a NaN.
    if !closed.iter().all(|v| v.is_finite()) {
        return f64::INFINITY;
    }
    let dynamic = DMatrix::from_column_slice(N, N, closed.as_slice());
    let norms = dynamic.complex_eigenvalues().map(|z| z.norm());
    if norms.iter().any(|r| r.is_nan()) {
        return f64::INFINITY;
    }
    norms.max()
}

/// Refuses a gain `k` under which `s' = a s + b u`, `u = -k s`, does not decay (radius at
/// least [`STABLE_RADIUS`]).
pub fn check_stabilises<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SVector<f64, N>,
    k: &[f64; N],
) -> Result<(), LqrError> {
    let radius = closed_loop_radius(a, b, k);
    if radius < STABLE_RADIUS {
        Ok(())
    } else {
        Err(LqrError::Unstable { radius })
    }
}

/// Solves the discrete algebraic Riccati equation
/// `P = A'PA - A'PB (R + B'PB)^-1 B'PA + Q` by the structure-preserving doubling algorithm
/// (quadratic convergence, so slow cart modes at 1 kHz cost no more than fast ones).
pub fn solve_dare<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SVector<f64, N>,
    q: &SMatrix<f64, N, N>,
    r: f64,
) -> Result<SMatrix<f64, N, N>, LqrError> {
    let mut ak = *a;
    let mut gk = b * b.transpose() / r;
    let mut hk = *q;
    let id = SMatrix::<f64, N, N>::identity();
    for _ in 0..100 {
        let w = (id + gk * hk).try_inverse().ok_or(LqrError::Singular)?;
        let a_next = ak * w * ak;
        let g_next = gk + ak * w * gk * ak.transpose();
        let h_next = hk + ak.transpose() * hk * w * ak;
        let change = (h_next - hk).abs().max();
        ak = a_next;
        gk = g_next;
        hk = h_next;
        if change <= 1e-12 * hk.abs().max().max(1.0) {
            return Ok(0.5 * (hk + hk.transpose()));
        }
    }
    Err(LqrError::NoConvergence)
}

/// Discrete-time LQR gain `K` (so `u = -K s`) for the upright linearisation of `model` sampled
/// at `dt` with state weight `diag(q)` and input weight `r`.
pub fn lqr_gain(model: &Model, dt: f64, q: &[f64; 6], r: f64) -> Result<[f64; 6], LqrError> {
    lqr_gain_and_cost(model, dt, q, r).map(|(k, _)| k)
}

/// [`lqr_gain`] and the Riccati solution `P` (the cost to go `s' P s`, whose level sets are the
/// basin the catch gates on). Refuses a gain that does not stabilise the sampled model (weights
/// that leave a mode unobserved, or a solution lost to rounding).
pub fn lqr_gain_and_cost(
    model: &Model,
    dt: f64,
    q: &[f64; 6],
    r: f64,
) -> Result<([f64; 6], Matrix6<f64>), LqrError> {
    let (a, b) = model.upright_linearisation();
    let (ad, bd) = discretise(&a, &b, dt);
    let qm = Matrix6::from_diagonal(&Vector6::from_column_slice(q));
    let p = solve_dare(&ad, &bd, &qm, r)?;
    let k = (bd.transpose() * p * ad) / (r + (bd.transpose() * p * bd)[0]);
    let k = [k[0], k[1], k[2], k[3], k[4], k[5]];
    check_stabilises(&ad, &bd, &k)?;
    Ok((k, p))
}

/// [`lqr_gain_and_cost`] on the upright linearisation with the drive's lag as a seventh state
/// (`u_d' = (k u - u_d) / tau`, the model's `actuator_tau`, `actuator_gain`), weighted by
/// `q_delivered`: the gain `K` (`u = -K [s, u_d]`) plans through the lag instead of assuming the
/// command is delivered at once. `P` is the cost to go's block of the six rod and cart states.
/// Refuses a gain that does not stabilise the lagged model.
pub fn lqr_gain_lagged(
    model: &Model,
    dt: f64,
    q: &[f64; 6],
    q_delivered: f64,
    r: f64,
) -> Result<([f64; 7], Matrix6<f64>), LqrError> {
    let params = model.params();
    let (a6, b6) = model.upright_linearisation();
    let mut a = SMatrix::<f64, 7, 7>::zeros();
    a.fixed_view_mut::<6, 6>(0, 0).copy_from(&a6);
    a.fixed_view_mut::<6, 1>(0, 6).copy_from(&b6);
    a[(6, 6)] = -1.0 / params.actuator_tau;
    let mut b = SVector::<f64, 7>::zeros();
    b[6] = params.actuator_gain / params.actuator_tau;
    let (ad, bd) = zoh(&a, &b, dt);
    let mut qd = [0.0; 7];
    qd[..6].copy_from_slice(q);
    qd[6] = q_delivered;
    let qm = SMatrix::<f64, 7, 7>::from_diagonal(&SVector::from_column_slice(&qd));
    let p = solve_dare(&ad, &bd, &qm, r)?;
    let k = (bd.transpose() * p * ad) / (r + (bd.transpose() * p * bd)[0]);
    let k = std::array::from_fn(|i| k[i]);
    check_stabilises(&ad, &bd, &k)?;
    Ok((k, p.fixed_view::<6, 6>(0, 0).into_owned()))
}

/// Stage 3: hold both rods upright. `k[6]` weighs the delivered acceleration `delivered` (0
/// unless the gain was designed through the drive's lag).
#[inline]
pub fn stage3(cfg: &Stage3Config, k: &[f64; 7], s: &Vector6<f64>, delivered: f64) -> f64 {
    let ks: f64 = (0..6).map(|i| k[i] * s[i]).sum::<f64>() + k[6] * delivered;
    match cfg.mode {
        Stage3Mode::Lqr => -ks,
        Stage3Mode::Sliding => -cfg.sliding_gain * soft_sign(ks, cfg.sliding_band),
        // Eq (26) with e3i = th_i; the push goes under the rods (positive u tilts them positive,
        // so a positive tilt is answered by a positive push).
        Stage3Mode::PaperRelay => {
            cfg.beta3[0] * soft_sign(s[2], 0.0) + cfg.beta3[1] * soft_sign(s[4], 0.0)
        }
    }
}

#[cfg(test)]
mod tests;
