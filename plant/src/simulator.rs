//! The simulated plant: the model integrated with its actuator (limit, lag, gain) and rail end
//! stops.
//!
//! The actuator is a cart drive that tracks the commanded acceleration through its own loop:
//! the command is clamped to `u_max`, then the delivered acceleration `u_d` follows
//! `u_d' = (k u_cmd - u_d) / tau` (`k = actuator_gain`, `tau = actuator_tau`). `u_d` is part of
//! the plant's state ([`Simulator::delivered`]). Over each RK4 sub-step of length `h` the lag is
//! solved exactly: `u_d` moves to `target + (u_d - target) e^(-h/tau)`, and the sub-step is
//! integrated with `u_d`'s exact mean over it, so the cart's velocity gains exactly the integral
//! of the delivered acceleration. With `tau = 0` and `k = 1` the command is delivered as it is,
//! bit for bit the ideal actuator.

use serde::{Deserialize, Serialize};

use crate::integrator::rk4_step;
use crate::model::{Model, StateVector};

/// Physical limits of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Half-length of the rail: the cart lives in `|x| <= rail_half_length`, m.
    pub rail_half_length: f64,
    /// Actuator limit on the commanded cart acceleration, m/s^2.
    pub u_max: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            rail_half_length: 0.5,
            u_max: 15.0,
        }
    }
}

/// Default control period of the simulator, s.
pub const DEFAULT_DT: f64 = 0.001;

/// Default RK4 sub-steps per period: chosen by measurement (see the `accuracy` test and
/// README), the fewest that keep 5 s of energetic motion within 1e-6 rad of a reference.
pub const DEFAULT_SUBSTEPS: u32 = 4;

/// What happened during one [`Simulator::step`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepReport {
    /// The command was clamped to the actuator limit.
    pub saturated: bool,
    /// The cart hit an end stop during this step.
    pub hit_end_stop: bool,
}

impl StepReport {
    /// The command a step applies, `u` clamped to `[-u_max, u_max]` (0 when it is not
    /// finite), and the report of a step that has not hit an end stop yet.
    pub fn clamp(u: f64, u_max: f64) -> (f64, Self) {
        let clamped = if u.is_finite() {
            u.clamp(-u_max, u_max)
        } else {
            0.0
        };
        let report = Self {
            saturated: clamped != u,
            hit_end_stop: false,
        };
        (clamped, report)
    }
}

/// The cart and pendulum with the rig's limits.
///
/// At a rail end the cart meets an end stop: its velocity drops to zero in an instant (the rods
/// receive the matching impulse, [`Model::rate_jump`]) and it stays at the stop while the
/// command pushes outwards. The run is flagged ([`Simulator::end_stop_hits`]).
#[derive(Debug, Clone)]
pub struct Simulator {
    model: Model,
    limits: Limits,
    substeps: u32,
    state: StateVector,
    /// Delivered cart acceleration (the actuator's lag state), m/s^2.
    delivered: f64,
    time: f64,
    end_stop_hits: u64,
}

impl Simulator {
    /// A simulator starting at `initial`, time 0.
    pub fn new(model: Model, limits: Limits, substeps: u32, initial: StateVector) -> Self {
        Self {
            model,
            limits,
            substeps: substeps.max(1),
            state: initial,
            delivered: 0.0,
            time: 0.0,
            end_stop_hits: 0,
        }
    }

    /// The delivered cart acceleration: the actuator's lag state, m/s^2 (the clamped command
    /// times the gain for an actuator without lag, after the first step).
    pub fn delivered(&self) -> f64 {
        self.delivered
    }

    /// The current state.
    pub fn state(&self) -> &StateVector {
        &self.state
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// How many times the cart has hit an end stop.
    pub fn end_stop_hits(&self) -> u64 {
        self.end_stop_hits
    }

    /// Adds `delta` to the rod rates (an impulse, for fault injection).
    pub fn kick(&mut self, rod: usize, delta: f64) {
        let index = if rod == 1 { 3 } else { 5 };
        self.state[index] += delta;
    }

    /// Overwrites the state and the drive's delivered acceleration (a prediction from a known
    /// state of both), time and end-stop count kept.
    pub fn set_state(&mut self, state: StateVector, delivered: f64) {
        self.state = state;
        self.delivered = delivered;
    }

    /// Overwrites the state (restarting a run).
    pub fn reset(&mut self, state: StateVector) {
        self.state = state;
        self.delivered = 0.0;
        self.time = 0.0;
        self.end_stop_hits = 0;
    }

    /// Advances by `dt` with the command `u` held, clamped to the actuator limit.
    pub fn step(&mut self, u: f64, dt: f64) -> StepReport {
        let (clamped, mut report) = StepReport::clamp(u, self.limits.u_max);
        let rail = self.limits.rail_half_length;
        let h = dt / f64::from(self.substeps);
        let params = self.model.params();
        let (tau, gain) = (params.actuator_tau, params.actuator_gain);
        let target = if gain == 1.0 { clamped } else { gain * clamped };
        // Per sub-step: the lag's decay over h and the ratio of its mean over h to its start.
        let (decay, mean_weight) = if tau > 0.0 {
            let decay = (-h / tau).exp();
            (decay, tau / h * (1.0 - decay))
        } else {
            (0.0, 0.0)
        };
        for _ in 0..self.substeps {
            let at_stop = self.state[0].abs() >= rail;
            let drive = if tau > 0.0 {
                let mean = target + (self.delivered - target) * mean_weight;
                self.delivered = target + (self.delivered - target) * decay;
                mean
            } else {
                self.delivered = target;
                target
            };
            // At a stop the cart cannot be accelerated further outwards.
            let u_eff = if at_stop && drive * self.state[0] > 0.0 {
                0.0
            } else {
                drive
            };
            let mut next = rk4_step(&self.model, &self.state, u_eff, h);
            if next[0].abs() > rail {
                next[0] = rail.copysign(next[0]);
                let dv = -next[1];
                if dv != 0.0 {
                    let (dw1, dw2) = self.model.rate_jump(&next, dv);
                    next[1] = 0.0;
                    next[3] += dw1;
                    next[5] += dw2;
                    if !at_stop {
                        report.hit_end_stop = true;
                        self.end_stop_hits += 1;
                    }
                }
            }
            self.state = next;
        }
        self.time += dt;
        report
    }
}
