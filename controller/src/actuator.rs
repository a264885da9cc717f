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
//! With `tau = 0` and `k = 1` both are the identity, bit for bit.

use plant::Params;

/// The believed drive and its replayed state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    /// `exp(-dt / tau)` (0 without a lag).
    decay: f64,
    /// Mean of the lag's response over a period, relative to its start: `tau / dt (1 - decay)`.
    mean_weight: f64,
    /// Believed gain `k`.
    gain: f64,
    /// `tau / tau_lead` (1 = no compensation).
    boost: f64,
    /// Replayed delivered acceleration, m/s^2.
    delivered: f64,
    /// Mean delivered acceleration over the last period, m/s^2.
    last_mean: f64,
}

impl Actuator {
    /// The drive of `model` at period `dt`, compensated down to a lag of `lead_tau` s (no
    /// compensation when the believed lag is already that short).
    pub fn new(model: &Params, dt: f64, lead_tau: f64) -> Self {
        let tau = model.actuator_tau;
        let (decay, mean_weight) = if tau > 0.0 {
            let decay = (-dt / tau).exp();
            (decay, tau / dt * (1.0 - decay))
        } else {
            (0.0, 0.0)
        };
        Self {
            decay,
            mean_weight,
            gain: model.actuator_gain,
            boost: if tau > lead_tau && lead_tau > 0.0 {
                tau / lead_tau
            } else {
                1.0
            },
            delivered: 0.0,
            last_mean: 0.0,
        }
    }

    /// Forgets the replayed state (the drive at rest).
    pub fn reset(&mut self) {
        self.delivered = 0.0;
        self.last_mean = 0.0;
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
}
