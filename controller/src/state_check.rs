//! Which states the controller acts on: the intake check every bus sample passes before the law
//! sees it. A refused state is answered with HOLD (the plant keeps its last command, and its
//! watchdog brakes if refusals last), never with a command computed from a bad sample.
//!
//! Pure: the process loop hands in the sample and the time it was received.

use bus_types::{CONTRACT_VERSION, State, StateFlags};
use serde::{Deserialize, Serialize};

/// Bounds of a believable state (the `[state_check]` section of a preset). Well beyond anything
/// the cart and rods do, so they catch a broken sensor or driver, not hard motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StateCheckConfig {
    /// Largest believable |x|, m (the rail is +-0.5 m).
    pub max_abs_x: f64,
    /// Largest believable |x_dot|, m/s.
    pub max_abs_x_dot: f64,
    /// Largest believable |theta1|, |theta2|, rad (angles are not wrapped on the bus, so a few
    /// turns are normal; beyond this the sample has lost its precision or its mind).
    pub max_abs_angle: f64,
    /// Largest believable |theta1_dot|, |theta2_dot|, rad/s.
    pub max_abs_rate: f64,
    /// Real time only: a state older than this when received is stale, s (timestamps share
    /// `CLOCK_MONOTONIC`; lockstep states carry no meaningful age).
    pub max_age_s: f64,
}

impl Default for StateCheckConfig {
    fn default() -> Self {
        Self {
            max_abs_x: 1.0,
            max_abs_x_dot: 10.0,
            max_abs_angle: 1000.0,
            max_abs_rate: 100.0,
            max_age_s: 0.01,
        }
    }
}

/// Why a state was refused (each has its own counter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Another contract version.
    BadVersion,
    /// A NaN or infinity in a value the law needs.
    NonFinite,
    /// A finite value beyond its bound.
    OutOfRange,
    /// Sampled longer ago than `max_age_s` (real time).
    Stale,
}

impl Refusal {
    /// The reason the HOLD answering a refused state carries on the bus.
    pub const fn hold_reason(self) -> bus_types::HoldReason {
        match self {
            Self::BadVersion => bus_types::HoldReason::ContractVersion,
            Self::NonFinite => bus_types::HoldReason::NonFinite,
            Self::OutOfRange => bus_types::HoldReason::OutOfRange,
            Self::Stale => bus_types::HoldReason::Stale,
        }
    }
}

impl StateCheckConfig {
    /// Checks `state`, received at `received_ns` (`CLOCK_MONOTONIC`). Velocities are only
    /// checked when the plant says they are valid.
    pub fn check(&self, state: &State, received_ns: u64) -> Result<(), Refusal> {
        if state.contract_version != CONTRACT_VERSION {
            return Err(Refusal::BadVersion);
        }
        let velocities = state.flags & StateFlags::VELOCITIES_VALID != 0;
        let used = |i: usize| velocities || i.is_multiple_of(2);
        let finite =
            state.plant_time_s.is_finite() && (0..6).all(|i| !used(i) || state.x[i].is_finite());
        if !finite {
            return Err(Refusal::NonFinite);
        }
        let bound = [
            self.max_abs_x,
            self.max_abs_x_dot,
            self.max_abs_angle,
            self.max_abs_rate,
            self.max_abs_angle,
            self.max_abs_rate,
        ];
        let in_range =
            state.plant_time_s >= 0.0 && (0..6).all(|i| !used(i) || state.x[i].abs() <= bound[i]);
        if !in_range {
            return Err(Refusal::OutOfRange);
        }
        let lockstep = state.flags & StateFlags::LOCKSTEP != 0;
        let age_ns = received_ns.saturating_sub(state.t_sampled_ns);
        if !lockstep && age_ns as f64 * 1e-9 > self.max_age_s {
            return Err(Refusal::Stale);
        }
        Ok(())
    }

    /// The bounds as `(name, value)`, for the preset's validation.
    pub fn named(&self) -> [(&'static str, f64); 5] {
        [
            ("state_check.max_abs_x", self.max_abs_x),
            ("state_check.max_abs_x_dot", self.max_abs_x_dot),
            ("state_check.max_abs_angle", self.max_abs_angle),
            ("state_check.max_abs_rate", self.max_abs_rate),
            ("state_check.max_age_s", self.max_age_s),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> State {
        let mut s = State::zeroed();
        s.contract_version = CONTRACT_VERSION;
        s.flags = StateFlags::VELOCITIES_VALID;
        s.x = [0.1, 0.5, 3.0, -2.0, 3.1, 4.0];
        s.plant_time_s = 1.0;
        s.t_sampled_ns = 1_000_000;
        s
    }

    const NOW: u64 = 1_200_000;

    #[test]
    fn a_good_state_passes() {
        assert_eq!(StateCheckConfig::default().check(&state(), NOW), Ok(()));
    }

    #[test]
    fn each_cause_is_named() {
        let c = StateCheckConfig::default();
        let mut s = state();
        s.contract_version = CONTRACT_VERSION + 1;
        assert_eq!(c.check(&s, NOW), Err(Refusal::BadVersion));
        for i in 0..6 {
            let mut s = state();
            s.x[i] = f64::NAN;
            assert_eq!(c.check(&s, NOW), Err(Refusal::NonFinite), "x[{i}]");
            s.x[i] = 1e6;
            assert_eq!(c.check(&s, NOW), Err(Refusal::OutOfRange), "x[{i}]");
            s.x[i] = -1e6;
            assert_eq!(c.check(&s, NOW), Err(Refusal::OutOfRange), "x[{i}]");
        }
        let mut s = state();
        s.plant_time_s = -1.0;
        assert_eq!(c.check(&s, NOW), Err(Refusal::OutOfRange));
        s.plant_time_s = f64::INFINITY;
        assert_eq!(c.check(&s, NOW), Err(Refusal::NonFinite));
    }

    #[test]
    fn velocities_are_ignored_unless_valid() {
        let c = StateCheckConfig::default();
        let mut s = state();
        s.flags = 0;
        s.x[1] = f64::NAN;
        s.x[3] = 1e9;
        assert_eq!(c.check(&s, NOW), Ok(()));
        s.x[2] = 2000.0;
        assert_eq!(c.check(&s, NOW), Err(Refusal::OutOfRange));
    }

    #[test]
    fn age_counts_in_real_time_only() {
        let c = StateCheckConfig::default();
        let mut s = state();
        let late = s.t_sampled_ns + 20_000_000;
        assert_eq!(c.check(&s, late), Err(Refusal::Stale));
        s.flags |= StateFlags::LOCKSTEP;
        assert_eq!(c.check(&s, late), Ok(()));
        // A sample stamped after its reception (another core's clock read) is not stale.
        let mut s = state();
        s.t_sampled_ns = NOW + 1000;
        assert_eq!(c.check(&s, NOW), Ok(()));
    }
}
