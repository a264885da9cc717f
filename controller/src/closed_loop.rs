//! The in-process closed loop: a plant backend (the simulator, or any [`Backend`]) and the
//! controller at a fixed control rate with zero-order hold, optional pure command delay, sensor
//! noise, plant-parameter mismatch, velocity estimation and an impulse kick.
//!
//! The loop is exactly: for k = 0, 1, ...: the kick, if due at k, into the backend, measurement
//! at `t = k as f64 * dt` from the backend's state through the sensor path, `u =
//! controller.step(..).u`, then `write(u)` and `advance(dt)` through the actuator path. The
//! sensor and actuator faults are a [`FaultSpec`] driven through the [`FaultInjector`] of the
//! bus runs, called where the plant runner calls it, and without faults nothing at all sits
//! between the controller and the backend, so a lockstep run over the bus reproduces it bit for
//! bit.
//!
//! The kick keeps its own rule: it lands on the first tick at or after its time, where the
//! injector's kick lands on the nearest tick. The two agree for a time on the tick grid (the
//! campaigns' kicks); off the grid (`--kick 12.0003,..` at 1 kHz) the injector's rule would
//! kick one tick earlier than this loop always has.

use std::collections::BTreeMap;

use bus_types::Stage;
use plant::backend::{Backend, SimBackend};
use plant::faults::{Encoders, FaultInjector, FaultSpec, Sensed};
use plant::simulator::DEFAULT_SUBSTEPS;
use plant::{Limits, Model, Params, Simulator, StateVector};
use serde::Serialize;

use crate::judge::{Judge, Verdict};
use crate::{Config, Controller, Measurement};

/// An impulse on a rod's rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Kick {
    /// When, s.
    pub t: f64,
    /// Rod 1 or 2.
    pub rod: usize,
    /// Added rate, rad/s.
    pub rate: f64,
}

/// One closed-loop run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The controller's preset (its own model inside).
    pub controller: Config,
    /// The plant's true parameters.
    pub plant: Params,
    pub limits: Limits,
    pub substeps: u32,
    pub duration_s: f64,
    /// Pure command delay, in control periods.
    pub delay_steps: usize,
    /// Standard deviation of the angle noise, rad.
    pub noise_rad: f64,
    /// Standard deviation of the cart position noise, m.
    pub noise_x_m: f64,
    /// Measure only positions; the controller estimates the velocities.
    pub estimate_velocities: bool,
    /// The rig's encoders (counts; positions only also makes the controller estimate).
    pub encoders: Encoders,
    pub kick: Option<Kick>,
    pub seed: u64,
    /// Initial plant state (default: hanging at rest).
    pub initial: [f64; 6],
    /// Keep the trajectory.
    pub record: bool,
}

impl RunConfig {
    /// A nominal run of `controller` from hanging at rest, 20 s.
    pub fn new(controller: Config) -> Self {
        Self {
            plant: Params::TABLE_1,
            limits: Limits::default(),
            substeps: DEFAULT_SUBSTEPS,
            duration_s: 20.0,
            delay_steps: 0,
            noise_rad: 0.0,
            noise_x_m: 0.0,
            estimate_velocities: false,
            encoders: Encoders::default(),
            kick: None,
            seed: 0,
            initial: plant::model::HANGING,
            record: false,
            controller,
        }
    }

    /// Sets the command delay in milliseconds (rounded to whole control periods).
    pub fn with_delay_ms(mut self, ms: f64) -> Self {
        self.delay_steps = (ms * 1e-3 / self.controller.period_s).round() as usize;
        self
    }

    /// The run's sensor and actuator faults as the bus runs take them (`plant run`'s flags):
    /// noise on both angles and on the cart, the command delay, the encoders, seeded by `seed`
    /// (the kick is the loop's own: see the module's doc).
    pub fn fault_spec(&self) -> FaultSpec {
        let mut spec = FaultSpec {
            seed: self.seed,
            command_delay_periods: u32::try_from(self.delay_steps).unwrap_or(u32::MAX),
            encoders: self.encoders,
            ..FaultSpec::default()
        };
        // A negative deviation has always meant none.
        spec.noise.theta1 = self.noise_rad.max(0.0);
        spec.noise.theta2 = self.noise_rad.max(0.0);
        spec.noise.x = self.noise_x_m.max(0.0);
        spec
    }

    /// The simulator of this run's plant (`plant`, `limits`, `substeps`, `initial`).
    pub fn simulator(&self) -> Simulator {
        Simulator::new(
            Model::new(self.plant),
            self.limits,
            self.substeps,
            StateVector::from_column_slice(&self.initial),
        )
    }
}

/// One row of the trajectory: the plant's true state at `t`, the command computed for it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Row {
    pub t: f64,
    pub x: [f64; 6],
    pub u: f64,
    pub stage: Stage,
}

/// Chattering measures of one stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Chatter {
    /// Sign changes of `u` per second spent in the stage.
    pub sign_changes_per_s: f64,
    /// Mean `|u_k - u_(k-1)|` per step in the stage, m/s^2.
    pub mean_abs_du: f64,
    /// Largest `|u_k - u_(k-1)|` in the stage, m/s^2.
    pub max_abs_du: f64,
}

/// A stage transition as reported.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransitionRecord {
    pub t: f64,
    pub from: &'static str,
    pub to: &'static str,
    pub why: &'static str,
}

/// What a run achieved.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Upright (`upright_time_s` is set), still upright for the last 2 s, rail never touched.
    pub success: bool,
    /// First time after which both wrapped angles stay within 0.05 rad for at least 5 s.
    pub upright_time_s: Option<f64>,
    /// The rods stayed within the band from `upright_time_s` to the end of the run.
    pub held_from_upright: bool,
    pub max_abs_x_m: f64,
    pub max_abs_u: f64,
    pub stage_times_s: BTreeMap<&'static str, f64>,
    pub rail_touched: bool,
    pub end_stop_hits: u64,
    pub held_at_end: bool,
    pub duration_s: f64,
    pub final_state: [f64; 6],
    pub chattering: BTreeMap<&'static str, Chatter>,
    pub transitions: Vec<TransitionRecord>,
    pub transitions_total: usize,
}

impl Summary {
    /// The judge's verdict this summary carries.
    pub fn verdict(&self) -> Verdict {
        Verdict {
            success: self.success,
            upright_time_s: self.upright_time_s,
            held_from_upright: self.held_from_upright,
            held_at_end: self.held_at_end,
            rail_touched: self.rail_touched,
            max_abs_x_m: self.max_abs_x_m,
        }
    }
}

/// A run's summary and (when recorded) its trajectory.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub summary: Summary,
    pub trajectory: Vec<Row>,
}

/// The name of a stage in summaries and CSV files.
pub const fn stage_name(stage: Stage) -> &'static str {
    stage.name()
}

const STAGES: [Stage; 5] = [
    Stage::Idle,
    Stage::SwingRod1,
    Stage::SwingRod2,
    Stage::Balance,
    Stage::RailGuard,
];

/// Runs the closed loop on the simulator of `cfg`.
pub fn run(cfg: &RunConfig) -> anyhow::Result<RunResult> {
    run_on(cfg, SimBackend::new(cfg.simulator()))
}

/// Per-stage counts of a run, on the true state (not on what the controller saw).
struct Tally {
    stage_steps: [usize; 5],
    sign_changes: [usize; 5],
    du_sum: [f64; 5],
    du_max: [f64; 5],
    max_u: f64,
    prev_u: f64,
}

impl Tally {
    fn new() -> Self {
        Self {
            stage_steps: [0; 5],
            sign_changes: [0; 5],
            du_sum: [0.0; 5],
            du_max: [0.0; 5],
            max_u: 0.0,
            prev_u: 0.0,
        }
    }

    /// Counts step `k`'s command `u` in `stage`.
    fn count(&mut self, k: usize, u: f64, stage: Stage) {
        let i = stage as usize;
        self.stage_steps[i] += 1;
        if k > 0 {
            if u * self.prev_u < 0.0 {
                self.sign_changes[i] += 1;
            }
            let du = (u - self.prev_u).abs();
            self.du_sum[i] += du;
            self.du_max[i] = self.du_max[i].max(du);
        }
        self.prev_u = u;
        self.max_u = self.max_u.max(u.abs());
    }

    /// Time in each stage visited and its chattering measures, by stage name.
    fn stages(&self, dt: f64) -> (BTreeMap<&'static str, f64>, BTreeMap<&'static str, Chatter>) {
        let mut stage_times_s = BTreeMap::new();
        let mut chattering = BTreeMap::new();
        for stage in STAGES {
            let i = stage as usize;
            let n = self.stage_steps[i];
            if n == 0 {
                continue;
            }
            let time = n as f64 * dt;
            stage_times_s.insert(stage_name(stage), time);
            chattering.insert(
                stage_name(stage),
                Chatter {
                    sign_changes_per_s: self.sign_changes[i] as f64 / time,
                    mean_abs_du: self.du_sum[i] / n as f64,
                    max_abs_du: self.du_max[i],
                },
            );
        }
        (stage_times_s, chattering)
    }
}

/// The sensor path of tick `k` for the true state `s`: the sample the controller sees and the
/// tick it was taken at, or `None` when the path withholds it.
fn sense(faults: Option<&mut FaultInjector>, k: u64, s: [f64; 6]) -> Option<(u64, [f64; 6])> {
    let Some(f) = faults else {
        return Some((k, s));
    };
    match f.sense(k, &StateVector::from_column_slice(&s)) {
        Sensed::Publish { tick, x: y } => Some((tick, [y[0], y[1], y[2], y[3], y[4], y[5]])),
        Sensed::Drop => None,
    }
}

/// Runs the closed loop on `plant`, any backend that simulates (its own parameters, limits
/// and initial state: `cfg`'s `plant`, `limits`, `substeps` and `initial` describe only the
/// simulator [`run`] builds). Kicks need a backend that can take them.
pub fn run_on<B: Backend>(cfg: &RunConfig, mut plant: B) -> anyhow::Result<RunResult> {
    let mut controller = Controller::new(cfg.controller.clone())?;
    let dt = cfg.controller.period_s;
    let spec = cfg.fault_spec();
    // As the plant runner: no injector at all for a run without faults.
    let mut faults = if spec.is_empty() {
        None
    } else {
        Some(FaultInjector::new(&spec, dt)?)
    };
    if cfg.kick.is_some() && !plant.info().simulated {
        anyhow::bail!(
            "a kick needs a backend that can inject impulses; {} cannot",
            plant.info().name
        );
    }
    let mut kick = cfg.kick;
    let steps = (cfg.duration_s / dt).round() as usize;
    let estimate = cfg.estimate_velocities || cfg.encoders.positions_only;
    let limits = plant.info().limits;

    let mut trajectory = Vec::with_capacity(if cfg.record { steps } else { 0 });
    let mut tally = Tally::new();
    let mut judge = Judge::new(limits.rail_half_length);
    // What the controller last answered, held over a sample the sensor path withheld; what
    // the actuator path last applied, held over a command it dropped.
    let (mut answer, mut applied) = ((0.0, Stage::Idle), 0.0);

    for k in 0..steps {
        let t = k as f64 * dt;
        if let Some(due) = kick.filter(|kick| t >= kick.t) {
            plant.inject_impulse(due.rod, due.rate);
            kick = None;
        }
        // The true state at t; the controller sees it through the sensor path.
        let s = plant.read().x;
        if let Some((tick, mut x)) = sense(faults.as_mut(), k as u64, s) {
            if estimate {
                (x[1], x[3], x[5]) = (0.0, 0.0, 0.0);
            }
            let out = controller.step(&Measurement {
                t: tick as f64 * dt,
                x,
                velocities_valid: !estimate,
            });
            // Between states, as the process loop does after its answer is out.
            controller.foresee();
            answer = (out.u, out.stage);
        }
        let (u, stage) = answer;
        applied = match faults.as_mut() {
            None => u,
            Some(f) => f.actuate(k as u64, u).unwrap_or(applied),
        };
        plant.write(applied);
        plant.advance(dt);

        tally.count(k, u, stage);
        judge.sample(t, &s);
        if cfg.record {
            trajectory.push(Row { t, x: s, u, stage });
        }
    }
    let end_t = steps as f64 * dt;
    let end_stop_hits = plant.health().end_stop_hits;
    let verdict = judge.verdict(end_t, end_stop_hits);
    let (stage_times_s, chattering) = tally.stages(dt);
    let log = controller.supervisor().log();
    let summary = Summary {
        success: verdict.success,
        upright_time_s: verdict.upright_time_s,
        held_from_upright: verdict.held_from_upright,
        max_abs_x_m: verdict.max_abs_x_m,
        max_abs_u: tally.max_u,
        stage_times_s,
        rail_touched: verdict.rail_touched,
        end_stop_hits,
        held_at_end: verdict.held_at_end,
        duration_s: end_t,
        final_state: plant.read().x,
        chattering,
        transitions: log
            .entries()
            .iter()
            .map(|tr| TransitionRecord {
                t: tr.t,
                from: stage_name(tr.from),
                to: stage_name(tr.to),
                why: tr.why.as_str(),
            })
            .collect(),
        transitions_total: log.total(),
    };
    Ok(RunResult {
        summary,
        trajectory,
    })
}
