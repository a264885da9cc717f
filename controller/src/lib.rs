//! The three-stage sign-switching swing-up controller of Bu & Wang (2023), made to work.
//!
//! Pure logic (laws, supervisor, estimator, judge, identification, the excitation and its run
//! on the bus (`excite_run`), and `answer`: the answer to a bus state) has no I/O; the process
//! loop in `runner` is a thin shell around a [`bus_law::BusLaw`]: [`Controller`] for
//! `controller run`, the excitation for `controller excite`.
//!
//! Where it sits: `bus-types` <- `plant` <- `controller` <- `bench` (`tests` use all). From the
//! plant it takes the model, integrator, simulator and fault types, and `plant::runtime`, the
//! code both processes share (bus endpoints, process set-up, flags, the run record); it takes
//! the plant without its default features, so it builds neither rapier nor the plant's runner
//! or command line (`.ci/run` checks that rapier stays out of its dependency tree).

use bus_types::Stage;

/// One measurement handed to the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Plant time, s: always `seq as f64 * period` so that bus and in-process runs agree bit for bit.
    pub t: f64,
    /// `[x, x_dot, th1, th1_dot, th2, th2_dot]` (velocities meaningless unless `velocities_valid`).
    pub x: [f64; 6],
    /// The plant measured the velocities.
    pub velocities_valid: bool,
}

/// What the controller commands for one measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Cart acceleration, m/s^2, finite and within the configured limit.
    pub u: f64,
    /// The stage that produced `u`.
    pub stage: Stage,
    /// `u` was computed from estimated velocities.
    pub velocities_estimated: bool,
}

/// The swing-up controller: supervisor, laws and (when the plant measures only positions)
/// the velocity observer, all on the controller's own model.
#[derive(Debug, Clone)]
pub struct Controller {
    config: Config,
    model: Model,
    lqr: [f64; 7],
    /// The holding gains (equal to `lqr` when `stage3.hold_r` is 0).
    lqr_hold: [f64; 7],
    /// When the current balance began, s.
    balance_since: f64,
    supervisor: Supervisor,
    stage1: Stage1State,
    stage2: Stage2State,
    estimator: Estimator,
    actuator: Actuator,
    last_u: f64,
    last_state: StateVector,
    /// The measurement of the last step (what a rehearsal runs on).
    last_measurement: Measurement,
    /// The catch of rod 2 simulated ahead (`supervisor.catch2_foresight_s`), and the drive's
    /// replayed delivered acceleration before the last command (where its simulation starts).
    foresight: Option<Foresight>,
    drive_before_send: f64,
    /// `foresee` ran since the last step (else the next step runs it first).
    foreseen: bool,
    /// The centring of stages 1 and 2 planned ahead (`planner.when`).
    planner: Option<Box<Planner>>,
}

/// How far outside eps1, eps2 the foresight already judges a catch: a rod moves less than this
/// in one period.
const FORESIGHT_MARGIN: f64 = 0.05;

impl Default for Controller {
    fn default() -> Self {
        Self::from_preset("default").expect("the embedded default preset is valid")
    }
}

impl Controller {
    /// A controller for `config` (the LQR gains are computed here, once).
    pub fn new(config: Config) -> Result<Self, LqrError> {
        let model = Model::new(config.model);
        let s3 = &config.stage3;
        let design = |r: f64| {
            if s3.lag_aware && config.model.actuator_tau > 0.0 {
                laws::lqr_gain_lagged(&model, config.period_s, &s3.q, s3.q_delivered, r)
            } else {
                let (k, p) = laws::lqr_gain_and_cost(&model, config.period_s, &s3.q, r)?;
                Ok(([k[0], k[1], k[2], k[3], k[4], k[5], 0.0], p))
            }
        };
        let (lqr, cost) = design(s3.r)?;
        let lqr_hold = if s3.hold_r > 0.0 {
            design(s3.hold_r)?.0
        } else {
            lqr
        };
        let horizon = config.supervisor.catch2_foresight_s;
        let foresight =
            (horizon > 0.0).then(|| Foresight::new(model, config.u_max, horizon, config.period_s));
        let mut supervisor = Supervisor::new(config.supervisor);
        supervisor.set_basin(&cost);
        supervisor.set_model(&model);
        let plans = match config.planner.when {
            PlanWhen::Never => false,
            PlanWhen::ModelGiven => config.model_given,
            PlanWhen::Always => true,
        };
        let planner = if plans {
            // The simulated controller is this one without a planner of its own.
            let mut scratch = config.clone();
            scratch.planner.when = PlanWhen::Never;
            let scratch = Self::new(scratch)?;
            Some(Box::new(Planner::new(&config.planner, scratch)))
        } else {
            None
        };
        Ok(Self {
            supervisor,
            estimator: Estimator::new(model, config.period_s, &config.estimator),
            actuator: Actuator::new(&config.model, config.period_s, config.actuator.lead_tau)
                .learning_gain(config.period_s, config.actuator.learn_gain_s)
                .learning_lag_above(config.actuator.learn_lag_above),
            stage1: Stage1State::default(),
            stage2: Stage2State::default(),
            model,
            lqr,
            lqr_hold,
            balance_since: 0.0,
            last_u: 0.0,
            last_state: StateVector::zeros(),
            last_measurement: Measurement {
                t: 0.0,
                x: plant::model::HANGING,
                velocities_valid: true,
            },
            foresight,
            drive_before_send: 0.0,
            foreseen: false,
            planner,
            config,
        })
    }

    /// A controller for a shipped preset (`default`, `paper`) or a preset file (`*.toml`).
    pub fn from_preset(name: &str) -> anyhow::Result<Self> {
        Ok(Self::new(Config::load(name)?)?)
    }

    /// Back to the state of a new controller (same configuration).
    pub fn reset(&mut self) {
        self.supervisor.reset();
        self.stage1 = Stage1State::default();
        self.stage2 = Stage2State::default();
        self.estimator.reset();
        self.actuator.reset();
        self.balance_since = 0.0;
        self.last_u = 0.0;
        self.last_state = StateVector::zeros();
        self.drive_before_send = 0.0;
        self.foreseen = false;
        if let Some(planner) = &mut self.planner {
            planner.reset();
        }
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The stage-3 LQR gain `K` (`u = -K [s, u_d]`, `u_d` the delivered acceleration; its
    /// gain is 0 unless stage 3 was designed through the drive's lag).
    pub fn lqr_gain(&self) -> &[f64; 7] {
        &self.lqr
    }

    /// The supervisor (active stage, transition log).
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// The state the last command was computed from (angles wrapped; velocities estimated or
    /// measured).
    pub fn last_state(&self) -> &StateVector {
        &self.last_state
    }

    /// Runs the step that would follow the last one, on the last measurement a period on, and
    /// then puts back everything it changed (`scratch` holds it meanwhile: a clone of this
    /// controller, made once). After an idle wait the law's code and data are cold: a step
    /// after a 1 ms wait costs several times one back to back (`examples/step_cost`), so a loop
    /// rehearses shortly before the next state is due. Allocation-free.
    pub fn rehearse(&mut self, scratch: &mut Controller) {
        scratch.copy_memory_from(self);
        let mut m = self.last_measurement;
        m.t += self.config.period_s;
        std::hint::black_box(self.step(&m));
        self.copy_memory_from(scratch);
    }

    /// Copies what [`Self::step`] changes (not the configuration, model and gains, which
    /// both sides share) without allocating.
    pub(crate) fn copy_memory_from(&mut self, other: &Controller) {
        self.balance_since = other.balance_since;
        self.supervisor.clone_from(&other.supervisor);
        self.stage1 = other.stage1;
        self.stage2 = other.stage2;
        self.estimator.clone_from(&other.estimator);
        self.actuator.clone_from(&other.actuator);
        self.last_u = other.last_u;
        self.drive_before_send = other.drive_before_send;
        self.foreseen = other.foreseen;
        self.last_state = other.last_state;
        self.last_measurement = other.last_measurement;
    }

    /// Computes the command for one measurement (first the foresight, when [`Self::foresee`] did
    /// not run since the last step). Allocation-free, lock-free, no I/O.
    pub fn step(&mut self, m: &Measurement) -> ControlOutput {
        if !self.foreseen {
            // Nobody ran the work between states: run it now, on the same inputs, so that a
            // caller of `step` alone gets the same commands (only later).
            self.foresee();
        }
        self.foreseen = false;
        self.last_measurement = *m;
        self.actuator.observe_cart(m.x[0]);
        let estimated = !m.velocities_valid;
        let mut s = if estimated {
            self.estimator
                .update([m.x[0], m.x[2], m.x[4]], self.actuator.last_mean())
        } else {
            StateVector::from_column_slice(&m.x)
        };
        s[2] = wrap_angle(s[2]);
        s[4] = wrap_angle(s[4]);
        if !s.iter().all(|v| v.is_finite()) {
            // A bad measurement: command nothing rather than something unsafe.
            self.last_u = 0.0;
            self.actuator.sent(0.0);
            return ControlOutput {
                u: 0.0,
                stage: Stage::Idle,
                velocities_estimated: estimated,
            };
        }
        let (stage, changed) = self.supervisor.decide(m.t, &s);
        if changed && stage == Stage::SwingRod2 {
            self.stage2.reset(s[2]);
            if self
                .supervisor
                .log()
                .last()
                .is_some_and(|t| t.why == Why::Rod2Lost)
            {
                self.stage2.calm_apexes = self.config.stage2.retry_swings;
            }
        }
        if changed && stage == Stage::Balance {
            self.balance_since = m.t;
        }
        let cfg = &self.config;
        let u = match stage {
            Stage::Idle => 0.0,
            Stage::SwingRod1 => laws::stage1(&self.model, &cfg.stage1, &mut self.stage1, &s),
            Stage::SwingRod2 => {
                laws::stage2(
                    &self.model,
                    &cfg.stage2,
                    cfg.supervisor.sigma,
                    &mut self.stage2,
                    &s,
                    cfg.period_s,
                )
                .u
            }
            Stage::Balance => {
                let k = self.balance_gain(m.t);
                laws::stage3(&cfg.stage3, &k, &s, self.actuator.delivered())
            }
            Stage::RailGuard => self.supervisor.guard_command(s[0], s[1]),
        };
        // A stage-3 gain designed through the drive's lag needs no lead on top.
        let lead = !(stage == Stage::Balance && self.lqr[6] != 0.0);
        self.finish(u, stage, s, estimated, lead)
    }

    /// Between states: the foresight's verdict on catching rod 2 at the next state, from the
    /// state just answered (no-op unless `supervisor.catch2_foresight_s`), and the planner's
    /// share of work. Allocation-free, but it simulates the model, so a loop runs it after the
    /// answer is sent; [`Self::step`] runs it first when nobody did.
    pub fn foresee(&mut self) {
        self.foreseen = true;
        if let Some(mut planner) = self.planner.take() {
            if let Some((stage, centre)) = planner.tick(self) {
                *planner::centre_mut(self, stage) = centre;
            }
            self.planner = Some(planner);
        }
        let Some(foresight) = &mut self.foresight else {
            return;
        };
        let c = &self.config.supervisor;
        let s = &self.last_state;
        let near =
            s[2].abs() <= c.eps1 + FORESIGHT_MARGIN && s[4].abs() <= c.eps2 + FORESIGHT_MARGIN;
        let waiting = matches!(self.supervisor.stage(), Stage::SwingRod2 | Stage::RailGuard);
        let clear = waiting && near && {
            let law = BalanceLaw {
                gains: &self.lqr,
                stage3: &self.config.stage3,
                lead: self.lqr[6] == 0.0,
                u_max: self.config.u_max,
            };
            foresight.balance_holds(
                s,
                self.last_u,
                self.drive_before_send,
                &self.actuator,
                &law,
                &self.supervisor,
            )
        };
        self.supervisor.set_catch2_clear(clear);
    }

    /// Model steps the foresight has simulated since this controller was made.
    pub fn simulated(&self) -> u64 {
        self.foresight.as_ref().map_or(0, Foresight::simulated)
    }

    /// The stage-3 gain at time `t`: the catching gains, then (`stage3.hold_r`) the holding
    /// ones, blended in over [`preset::HOLD_BLEND_S`] so that the command does not jump.
    #[inline]
    fn balance_gain(&self, t: f64) -> [f64; 7] {
        let s3 = &self.config.stage3;
        if s3.hold_r <= 0.0 {
            return self.lqr;
        }
        let w = ((t - self.balance_since - s3.hold_after_s) / preset::HOLD_BLEND_S).clamp(0.0, 1.0);
        std::array::from_fn(|i| self.lqr[i] + w * (self.lqr_hold[i] - self.lqr[i]))
    }

    /// Sends the laws' `u` through the drive's compensation (`lead`), clamps it and records it.
    #[inline]
    fn finish(
        &mut self,
        u: f64,
        stage: Stage,
        s: StateVector,
        estimated: bool,
        lead: bool,
    ) -> ControlOutput {
        let u = if lead {
            self.actuator.command_for(u)
        } else {
            u
        };
        let u = if u.is_finite() {
            u.clamp(-self.config.u_max, self.config.u_max)
        } else {
            0.0
        };
        self.drive_before_send = self.actuator.delivered();
        self.actuator.sent(u);
        self.last_u = u;
        self.last_state = s;
        ControlOutput {
            u,
            stage,
            velocities_estimated: estimated,
        }
    }
}

pub mod actuator;
pub mod answer;
pub mod bus_law;
pub mod campaign;
pub mod closed_loop;
pub mod estimator;
pub mod excite;
pub mod excite_run;
pub mod foresight;
pub mod identify;
pub mod judge;
pub mod laws;
pub mod levenberg;
pub mod output_error;
pub mod planner;
pub mod preset;
pub mod state_check;
pub mod supervisor;

pub use preset::Config;

use actuator::Actuator;
use estimator::Estimator;
use foresight::{BalanceLaw, Foresight};
use laws::{LqrError, Stage1State, Stage2State};
use planner::Planner;
use plant::model::wrap_angle;
use plant::{Model, StateVector};
use preset::PlanWhen;
use supervisor::{Supervisor, Why};

pub mod excite_cli;
pub mod identify_cli;
pub mod runner;
pub mod simulate_cli;
