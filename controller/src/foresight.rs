//! Foresight for the catch of rod 2: before the balance takes over, the controller simulates
//! its own model from its own estimate, under the balance law it would run, and catches only
//! if that balance holds for the horizon (no rod lost, no rail guard).
//!
//! Gates on the state (rate, predicted angle, the LQR's cost to go, its linear admissible set)
//! judge a catch by the linearisation; on a rig rod 2 arrives tilted up to 0.2-0.5 rad with the
//! cart moving, where what decides is the saturated, lagged, nonlinear closed loop and the
//! rail. Simulating that closed loop decides it directly, and lets the catch window widen.
//!
//! The prediction runs between states (after the answer is sent, off the deadline's path):
//! from the state just answered and the command sent for it, one period on, then the balance.

use nalgebra::Vector6;
use plant::model::wrap_angle;
use plant::{Limits, Model, Simulator, StateVector};

use crate::actuator::Actuator;
use crate::laws;
use crate::preset::Stage3Config;
use crate::supervisor::Supervisor;

/// The closed loop of the balance on the controller's own model.
#[derive(Debug, Clone)]
pub struct Foresight {
    sim: Simulator,
    /// Periods simulated under the balance law.
    steps: usize,
    dt: f64,
    /// Model steps simulated so far (what the work between states cost).
    simulated: u64,
}

/// The balance law as the controller runs it: gains, its stage-3 settings, whether the
/// command goes through the drive's lead, and the command limit.
#[derive(Debug, Clone, Copy)]
pub struct BalanceLaw<'a> {
    pub gains: &'a [f64; 7],
    pub stage3: &'a Stage3Config,
    pub lead: bool,
    pub u_max: f64,
}

impl Foresight {
    /// A foresight of `horizon_s` on `model` at period `dt` with the command limit `u_max`
    /// (one RK4 step per period: the balance's modes are slow beside 1 ms).
    pub fn new(model: Model, u_max: f64, horizon_s: f64, dt: f64) -> Self {
        let limits = Limits {
            u_max,
            ..Limits::default()
        };
        Self {
            sim: Simulator::new(model, limits, 1, StateVector::zeros()),
            steps: (horizon_s / dt).round() as usize,
            dt,
            simulated: 0,
        }
    }

    /// Whether a balance begun one period after state `s` (the command `u` held over that
    /// period, the drive's delivered acceleration `delivered` at its start, `drive` the
    /// controller's replay of the drive after it) holds for the horizon by `supervisor`'s
    /// rules. Allocation-free.
    pub fn balance_holds(
        &mut self,
        s: &Vector6<f64>,
        u: f64,
        delivered: f64,
        drive: &Actuator,
        law: &BalanceLaw,
        supervisor: &Supervisor,
    ) -> bool {
        self.sim.set_state(*s, delivered);
        self.sim.step(u, self.dt);
        self.simulated += 1;
        let mut drive = *drive;
        for _ in 0..self.steps {
            let mut x = *self.sim.state();
            x[2] = wrap_angle(x[2]);
            x[4] = wrap_angle(x[4]);
            if supervisor.balance_ends(&x).is_some() {
                return false;
            }
            let wanted = laws::stage3(law.stage3, law.gains, &x, drive.delivered());
            let u = if law.lead {
                drive.command_for(wanted)
            } else {
                wanted
            };
            let u = u.clamp(-law.u_max, law.u_max);
            drive.sent(u);
            self.sim.step(u, self.dt);
            self.simulated += 1;
        }
        true
    }

    /// Model steps simulated since this foresight was made.
    pub fn simulated(&self) -> u64 {
        self.simulated
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Controller;

    fn holds(s: [f64; 6]) -> bool {
        let c = Controller::default();
        let cfg = c.config();
        let mut f = Foresight::new(Model::new(cfg.model), cfg.u_max, 0.5, cfg.period_s);
        let drive = Actuator::new(&cfg.model, cfg.period_s, cfg.actuator.lead_tau);
        let law = BalanceLaw {
            gains: c.lqr_gain(),
            stage3: &cfg.stage3,
            lead: true,
            u_max: cfg.u_max,
        };
        let sup = Supervisor::new(cfg.supervisor);
        f.balance_holds(
            &Vector6::from_column_slice(&s),
            0.0,
            0.0,
            &drive,
            &law,
            &sup,
        )
    }

    #[test]
    fn a_rod_2_near_upright_holds_one_leaving_fast_does_not() {
        assert!(holds([0.0, 0.0, 0.02, 0.0, 0.05, 0.0]));
        assert!(holds([0.0, 0.0, 0.0, 0.0, 0.25, -1.5]));
        // Tilted and leaving at 4 rad/s: lost within the horizon.
        assert!(!holds([0.0, 0.0, 0.0, 0.0, 0.3, 4.0]));
        // Upright, but the cart racing at the rail: the guard would take over.
        assert!(!holds([0.35, 1.5, 0.0, 0.0, 0.0, 0.0]));
    }
}
