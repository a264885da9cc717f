//! The cart drive as the controller believes it: a first-order lag `tau` and a gain `k` between
//! the commanded and the delivered cart acceleration (the `actuator_tau`, `actuator_gain` keys of
//! the controller's model).
//!
//! Two jobs, both pure:
//! * **Prediction**: the delivered acceleration `u_d` is replayed from the commands sent, so the
//!   observer predicts the rods with what the cart really did, not with what was asked.
//! * **Compensation**: the laws ask for a delivered acceleration `u*`; the command
//!   `u = (u_d + (tau / tau_lead) (u* - u_d)) / k` makes `u_d` follow `u*` with the shorter lag
//!   `tau_lead` (in the continuous limit `u_d' = (u* - u_d) / tau_lead`). Seen from `u*` it is the
//!   lead filter `(tau s + 1) / (tau_lead s + 1) / k`, so a drive faster than believed gets a
//!   little phase lead, not instability.
//!
//! * **Learning the gain** (`actuator.learn_gain_s`): the cart encoder measures what the drive
//!   did. From rest, the cart's travel is `k` times the travel a unit-gain drive with the believed
//!   lag gives under the same commands, plus a term in that drive's velocity for a lag that is
//!   not the believed one; the least squares of the measured travel on those two over the first
//!   seconds of the run sets `k`.
//! * **Learning a slow lag** (`actuator.learn_lag_above`): the velocity term `h` of the same fit
//!   is the first order of a lag that differs, `tau - h / k`; it replaces the believed lag only
//!   when it comes out above the threshold, beyond the lags the compensation was tuned over.
//!
//! With `tau = 0` and `k = 1` both are the identity, bit for bit.

use plant::Params;

/// The believed drive and its replayed state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    /// `exp(-dt / tau)` (0 without a lag).
    decay: f64,
    /// Mean of the lag's response over a period, relative to its start: `tau / dt (1 - decay)`.
    mean_weight: f64,
    /// Believed gain `k` (learnt, once the cart's travel decides it).
    gain: f64,
    /// The model's gain, which a reset goes back to.
    model_gain: f64,
    /// `tau / tau_lead` (1 = no compensation).
    boost: f64,
    /// Replayed delivered acceleration, m/s^2.
    delivered: f64,
    /// Mean delivered acceleration over the last period, m/s^2.
    last_mean: f64,
    /// Learns `gain` from the cart's travel (`None` = the believed gain stands).
    learner: Option<GainLearner>,
    /// The believed lag, the model's, and the lag the compensation leads down to, s.
    tau: f64,
    model_tau: f64,
    lead_tau: f64,
    /// A lag learnt from the same fit replaces the model's only above this, s (0 = never).
    learn_lag_above: f64,
}

/// Fewest samples before a learnt gain is used.
const LEARN_MIN_SAMPLES: u32 = 300;
/// Least sum of squared unit-gain travel before a learnt gain is used, m^2 (300 samples of
/// about 1.3 cm: the cart encoder's 0.1 mm is then under 1 % of the travel).
const LEARN_MIN_TRAVEL2: f64 = 0.05;
/// The learnt gain is kept inside these (twice the spread of real drives about 1).
const LEARN_GAIN_RANGE: (f64, f64) = (0.6, 1.4);
/// A learnt lag is kept inside these, s.
const LEARN_LAG_RANGE: (f64, f64) = (0.002, 0.05);

/// Decay and period mean weight of a first-order lag `tau` at period `dt` (zeros without one).
fn lag_weights(tau: f64, dt: f64) -> (f64, f64) {
    if tau > 0.0 {
        let decay = (-dt / tau).exp();
        (decay, tau / dt * (1.0 - decay))
    } else {
        (0.0, 0.0)
    }
}

/// The least squares of the cart's measured travel `dx` on the unit-gain drive's travel `p`
/// and velocity `v` (`dx = k p + h v`), from the first sample on.
#[derive(Debug, Clone, Copy, PartialEq)]
struct GainLearner {
    dt: f64,
    /// Samples to learn from after a start.
    window: u32,
    /// Samples still to learn from (`window - left` taken).
    left: u32,
    /// The unit-gain drive with the model's lag (`decay`, `mean_weight`): delivered
    /// acceleration, velocity and travel from the first sample.
    decay: f64,
    mean_weight: f64,
    delivered: f64,
    v: f64,
    p: f64,
    /// The cart's position at the first sample (`NaN` before it).
    x0: f64,
    /// The normal equations' sums.
    spp: f64,
    spv: f64,
    svv: f64,
    sxp: f64,
    sxv: f64,
}

impl GainLearner {
    fn new(dt: f64, seconds: f64, tau: f64) -> Self {
        Self::with_window(dt, (seconds / dt).round() as u32, tau)
    }

    fn with_window(dt: f64, window: u32, tau: f64) -> Self {
        let (decay, mean_weight) = lag_weights(tau, dt);
        Self {
            dt,
            window,
            left: window,
            decay,
            mean_weight,
            delivered: 0.0,
            v: 0.0,
            p: 0.0,
            x0: f64::NAN,
            spp: 0.0,
            spv: 0.0,
            svv: 0.0,
            sxp: 0.0,
            sxv: 0.0,
        }
    }

    /// One sample of the cart's position; the gain `k` and the velocity term `h` once the
    /// travel decides them.
    fn observe(&mut self, x: f64) -> Option<(f64, f64)> {
        if self.left == 0 || !x.is_finite() {
            return None;
        }
        self.left -= 1;
        if self.x0.is_nan() {
            self.x0 = x;
        }
        let dx = x - self.x0;
        self.spp += self.p * self.p;
        self.spv += self.p * self.v;
        self.svv += self.v * self.v;
        self.sxp += dx * self.p;
        self.sxv += dx * self.v;
        let det = self.spp * self.svv - self.spv * self.spv;
        let decided = self.window - self.left >= LEARN_MIN_SAMPLES
            && self.spp >= LEARN_MIN_TRAVEL2
            && det > 1e-6 * self.spp * self.svv;
        let k = (self.sxp * self.svv - self.sxv * self.spv) / det;
        let h = (self.sxv * self.spp - self.sxp * self.spv) / det;
        (decided && k.is_finite() && h.is_finite())
            .then(|| (k.clamp(LEARN_GAIN_RANGE.0, LEARN_GAIN_RANGE.1), h))
    }

    /// One period of the unit-gain drive under the command `u`.
    fn sent(&mut self, u: f64) {
        if self.left == 0 {
            return;
        }
        let (decay, mean_weight) = (self.decay, self.mean_weight);
        let (mean, next) = if decay > 0.0 {
            (
                u + (self.delivered - u) * mean_weight,
                u + (self.delivered - u) * decay,
            )
        } else {
            (u, u)
        };
        self.delivered = next;
        self.p += self.v * self.dt + 0.5 * mean * self.dt * self.dt;
        self.v += mean * self.dt;
    }
}

impl Actuator {
    /// The drive of `model` at period `dt`, compensated down to a lag of `lead_tau` s (no
    /// compensation when the believed lag is already that short).
    pub fn new(model: &Params, dt: f64, lead_tau: f64) -> Self {
        let tau = model.actuator_tau;
        let mut drive = Self {
            decay: 0.0,
            mean_weight: 0.0,
            gain: model.actuator_gain,
            model_gain: model.actuator_gain,
            boost: 1.0,
            delivered: 0.0,
            last_mean: 0.0,
            learner: None,
            // No lag believed yet: the `set_lag` below always computes the weights.
            tau: f64::NAN,
            model_tau: tau,
            lead_tau,
            learn_lag_above: 0.0,
        };
        drive.set_lag(tau, dt);
        drive
    }

    /// Believes the lag `tau` from now on (the replayed state carries over); the weights are
    /// recomputed only when it changes.
    fn set_lag(&mut self, tau: f64, dt: f64) {
        if tau == self.tau {
            return;
        }
        self.tau = tau;
        (self.decay, self.mean_weight) = lag_weights(tau, dt);
        self.boost = if tau > self.lead_tau && self.lead_tau > 0.0 {
            tau / self.lead_tau
        } else {
            1.0
        };
    }

    /// The same drive, its gain learnt from the cart's travel over the first `seconds` of
    /// samples ([`Self::observe_cart`]); 0 = the believed gain stands.
    pub fn learning_gain(mut self, dt: f64, seconds: f64) -> Self {
        self.learner = (seconds > 0.0).then(|| GainLearner::new(dt, seconds, self.model_tau));
        self
    }

    /// The same drive, its lag learnt too, from the same fit (`tau - h / k`), but believed only
    /// when it comes out above `above` s: the compensation of the model's lag survives the
    /// lags it was tuned over, and a lag learnt that far beyond them is no noise of the fit.
    /// 0 = the model's lag stands.
    pub fn learning_lag_above(mut self, above: f64) -> Self {
        self.learn_lag_above = above;
        self
    }

    /// The believed lag now, s.
    pub fn lag(&self) -> f64 {
        self.tau
    }

    /// The believed gain now (learnt, once the cart's travel decides it).
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// The cart encoder's reading at the sample the next command answers.
    #[inline]
    pub fn observe_cart(&mut self, x: f64) {
        let Some(l) = self.learner.as_mut() else {
            return;
        };
        let dt = l.dt;
        if let Some((k, h)) = l.observe(x) {
            self.gain = k;
            if self.learn_lag_above > 0.0 {
                let tau = (self.model_tau - h / k).clamp(LEARN_LAG_RANGE.0, LEARN_LAG_RANGE.1);
                let believed = if tau > self.learn_lag_above {
                    tau
                } else {
                    self.model_tau
                };
                self.set_lag(believed, dt);
            }
        }
    }

    /// Forgets the replayed state (the drive at rest) and what was learnt: a fresh start may be
    /// another rig, so the gain is learnt again from the model's.
    pub fn reset(&mut self) {
        self.delivered = 0.0;
        self.last_mean = 0.0;
        self.gain = self.model_gain;
        if let Some(l) = &mut self.learner {
            let dt = l.dt;
            *l = GainLearner::with_window(dt, l.window, self.model_tau);
            self.set_lag(self.model_tau, dt);
        }
    }

    /// The replayed delivered acceleration now, m/s^2.
    pub fn delivered(&self) -> f64 {
        self.delivered
    }

    /// The mean delivered acceleration over the last period (what the observer integrates).
    pub fn last_mean(&self) -> f64 {
        self.last_mean
    }

    /// The command that makes the delivered acceleration follow `wanted`.
    #[inline]
    pub fn command_for(&self, wanted: f64) -> f64 {
        let raw = if self.decay > 0.0 {
            self.delivered + self.boost * (wanted - self.delivered)
        } else {
            wanted
        };
        if self.gain == 1.0 {
            raw
        } else {
            raw / self.gain
        }
    }

    /// Replays one period of the drive under the command `u` actually sent.
    #[inline]
    pub fn sent(&mut self, u: f64) {
        if let Some(l) = &mut self.learner {
            l.sent(u);
        }
        let target = if self.gain == 1.0 { u } else { self.gain * u };
        if self.decay > 0.0 {
            self.last_mean = target + (self.delivered - target) * self.mean_weight;
            self.delivered = target + (self.delivered - target) * self.decay;
        } else {
            self.last_mean = target;
            self.delivered = target;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_ideal_drive_is_the_identity() {
        let mut a = Actuator::new(&Params::TABLE_1, 0.001, 0.003);
        for u in [0.0, 3.5, -15.0, 1e-300] {
            assert_eq!(a.command_for(u).to_bits(), u.to_bits());
            a.sent(u);
            assert_eq!(a.last_mean().to_bits(), u.to_bits());
        }
    }

    #[test]
    fn compensation_shortens_the_lag_to_the_lead_time_constant() {
        let (dt, tau, lead) = (0.001, 0.02, 0.004);
        let params = Params {
            actuator_tau: tau,
            actuator_gain: 0.8,
            ..Params::TABLE_1
        };
        let mut a = Actuator::new(&params, dt, lead);
        // A step of the wanted acceleration: the delivered one reaches 63 % after about `lead`.
        let mut t63 = None;
        for k in 1..200 {
            let u = a.command_for(1.0);
            a.sent(u);
            if t63.is_none() && a.delivered() >= 1.0 - (-1.0f64).exp() {
                t63 = Some(k as f64 * dt);
            }
        }
        let t63 = t63.expect("never reached 63 %");
        assert!((t63 - lead).abs() <= 1.5 * dt, "63 % after {t63} s");
        assert!((a.delivered() - 1.0).abs() < 1e-9);
    }

    /// Drives a cart through `truth` with `believed` learning: the believed drive's commands
    /// (a two-tone excitation), the cart integrated from the true drive's mean acceleration.
    fn learn_on(believed: &mut Actuator, truth: &Params, seconds: f64) {
        let dt = 0.001;
        let mut drive = Actuator::new(truth, dt, 0.0);
        let (mut x, mut v) = (0.12, 0.0);
        for k in 0..(seconds / dt) as usize {
            believed.observe_cart(x);
            let t = k as f64 * dt;
            let wanted = 5.0 * (2.0 * std::f64::consts::PI * 1.3 * t).sin()
                + 3.0 * (2.0 * std::f64::consts::PI * 3.1 * t).sin();
            let u = believed.command_for(wanted);
            believed.sent(u);
            drive.sent(u);
            x += v * dt + 0.5 * drive.last_mean() * dt * dt;
            v += drive.last_mean() * dt;
        }
    }

    #[test]
    fn the_gain_is_learnt_from_the_carts_travel_and_then_kept() {
        let believed = Params {
            actuator_tau: 0.017,
            ..Params::TABLE_1
        };
        for (gain, tau) in [(0.85, 0.010), (1.15, 0.020), (0.8, 0.0)] {
            let truth = Params {
                actuator_tau: tau,
                actuator_gain: gain,
                ..Params::TABLE_1
            };
            let mut a = Actuator::new(&believed, 0.001, 0.004).learning_gain(0.001, 3.0);
            learn_on(&mut a, &truth, 3.0);
            assert!(
                (a.gain() - gain).abs() < 0.02,
                "{gain}, {tau}: {}",
                a.gain()
            );
            // Past its window it learns nothing more, whatever the cart does.
            let learnt = a.gain();
            let stuck = Params {
                actuator_gain: 0.3,
                ..truth
            };
            learn_on(&mut a, &stuck, 1.0);
            assert_eq!(a.gain().to_bits(), learnt.to_bits());
        }
        // A reset goes back to the model's gain and learns again, from the cart where it is.
        let mut a = Actuator::new(&believed, 0.001, 0.004).learning_gain(0.001, 3.0);
        let first = Params {
            actuator_gain: 0.8,
            ..Params::TABLE_1
        };
        learn_on(&mut a, &first, 3.0);
        a.reset();
        assert_eq!(a.gain(), 1.0);
        let second = Params {
            actuator_gain: 1.2,
            ..Params::TABLE_1
        };
        learn_on(&mut a, &second, 3.0);
        assert!((a.gain() - 1.2).abs() < 0.02, "{}", a.gain());
        // Off, the believed gain stands.
        let mut off = Actuator::new(&believed, 0.001, 0.004).learning_gain(0.001, 0.0);
        learn_on(&mut off, &Params::TABLE_1, 3.0);
        assert_eq!(off.gain(), 1.0);
    }

    #[test]
    fn a_lag_learnt_beyond_the_threshold_replaces_the_believed_one_and_a_reset_restores_it() {
        let dt = 0.001;
        let believed = Params {
            actuator_tau: 0.017,
            ..Params::TABLE_1
        };
        let learning = || {
            Actuator::new(&believed, dt, 0.004)
                .learning_gain(dt, 3.0)
                .learning_lag_above(0.025)
        };
        let drive = |gain: f64, tau: f64| Params {
            actuator_tau: tau,
            actuator_gain: gain,
            ..Params::TABLE_1
        };
        // A drive slower than any the lead was tuned over: its lag is learnt to within 10 % (the
        // fit's velocity term is the first order of a lag that differs), with the gain.
        for (gain, tau) in [(1.0, 0.040), (0.85, 0.035), (1.2, 0.045)] {
            let mut a = learning();
            learn_on(&mut a, &drive(gain, tau), 3.0);
            assert!(
                (a.lag() - tau).abs() < 0.1 * tau,
                "{gain}, {tau}: {}",
                a.lag()
            );
            assert!(
                (a.gain() - gain).abs() < 0.03,
                "{gain}, {tau}: {}",
                a.gain()
            );
        }
        // Inside the range the believed lag stands, exactly.
        for tau in [0.0, 0.010, 0.020] {
            let mut a = learning();
            learn_on(&mut a, &drive(1.0, tau), 3.0);
            assert_eq!(a.lag(), 0.017, "{tau}");
        }
        // A reset believes the model's lag again; off, a slow drive changes nothing.
        let mut a = learning();
        learn_on(&mut a, &drive(1.0, 0.040), 3.0);
        a.reset();
        assert_eq!(a.lag(), 0.017);
        let mut off = Actuator::new(&believed, dt, 0.004).learning_gain(dt, 3.0);
        learn_on(&mut off, &drive(1.0, 0.040), 3.0);
        assert_eq!(off.lag(), 0.017);
    }
}
