//! The in-process closed loop: the plant simulator and the controller at a fixed control rate
//! with zero-order hold, optional pure command delay, sensor noise, plant-parameter mismatch,
//! velocity estimation and an impulse kick.
//!
//! The loop is exactly: for k = 0, 1, ...: measurement at `t = k as f64 * dt` from the simulator
//! state (plus noise), `u = controller.step(..).u`, then `sim.step(u, dt)` (through the delay
//! line when one is configured). Nothing else sits between the controller and the simulator, so
//! a lockstep run over the bus can reproduce it bit for bit.

use std::collections::{BTreeMap, VecDeque};

use bus_types::Stage;
use plant::faults::Encoders;
use plant::simulator::DEFAULT_SUBSTEPS;
use plant::{Limits, Model, Params, Simulator, StateVector};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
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
    match stage {
        Stage::Idle => "idle",
        Stage::SwingRod1 => "swing_rod1",
        Stage::SwingRod2 => "swing_rod2",
        Stage::Balance => "balance",
        Stage::RailGuard => "rail_guard",
    }
}

const STAGES: [Stage; 5] = [
    Stage::Idle,
    Stage::SwingRod1,
    Stage::SwingRod2,
    Stage::Balance,
    Stage::RailGuard,
];

/// Runs the closed loop.
pub fn run(cfg: &RunConfig) -> anyhow::Result<RunResult> {
    let mut controller = Controller::new(cfg.controller.clone())?;
    let dt = cfg.controller.period_s;
    let mut sim = Simulator::new(
        Model::new(cfg.plant),
        cfg.limits,
        cfg.substeps,
        StateVector::from_column_slice(&cfg.initial),
    );
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
    let angle_noise = Normal::new(0.0, cfg.noise_rad.max(0.0))?;
    let x_noise = Normal::new(0.0, cfg.noise_x_m.max(0.0))?;
    let steps = (cfg.duration_s / dt).round() as usize;
    let mut delay_line: VecDeque<f64> = std::iter::repeat_n(0.0, cfg.delay_steps).collect();
    let mut kicked = false;
    let estimate = cfg.estimate_velocities || cfg.encoders.positions_only;

    let mut trajectory = Vec::with_capacity(if cfg.record { steps } else { 0 });
    let mut stage_steps = [0usize; 5];
    let mut sign_changes = [0usize; 5];
    let mut du_sum = [0.0f64; 5];
    let mut du_max = [0.0f64; 5];
    let mut max_u = 0.0f64;
    let mut judge = Judge::new(cfg.limits.rail_half_length);
    let mut prev_u = 0.0;

    for k in 0..steps {
        let t = k as f64 * dt;
        if let Some(kick) = cfg.kick
            && !kicked
            && t >= kick.t
        {
            sim.kick(kick.rod, kick.rate);
            kicked = true;
        }
        let s = *sim.state();
        let mut y = s;
        if cfg.noise_rad > 0.0 {
            y[2] += angle_noise.sample(&mut rng);
            y[4] += angle_noise.sample(&mut rng);
        }
        if cfg.noise_x_m > 0.0 {
            y[0] += x_noise.sample(&mut rng);
        }
        cfg.encoders.read(&mut y);
        if estimate {
            y[1] = 0.0;
            y[3] = 0.0;
            y[5] = 0.0;
        }
        let out = controller.step(&Measurement {
            t,
            x: [y[0], y[1], y[2], y[3], y[4], y[5]],
            velocities_valid: !estimate,
        });
        let u = out.u;
        let applied = if cfg.delay_steps > 0 {
            delay_line.push_back(u);
            delay_line.pop_front().unwrap_or(0.0)
        } else {
            u
        };
        sim.step(applied, dt);

        // Bookkeeping on the true state at t (not on what the controller saw).
        let i = out.stage as usize;
        stage_steps[i] += 1;
        if k > 0 {
            if u * prev_u < 0.0 {
                sign_changes[i] += 1;
            }
            let du = (u - prev_u).abs();
            du_sum[i] += du;
            du_max[i] = du_max[i].max(du);
        }
        prev_u = u;
        max_u = max_u.max(u.abs());
        judge.sample(t, &[s[0], s[1], s[2], s[3], s[4], s[5]]);
        if cfg.record {
            trajectory.push(Row {
                t,
                x: [s[0], s[1], s[2], s[3], s[4], s[5]],
                u,
                stage: out.stage,
            });
        }
    }
    let end_t = steps as f64 * dt;
    let verdict = judge.verdict(end_t, sim.end_stop_hits());
    let mut stage_times_s = BTreeMap::new();
    let mut chattering = BTreeMap::new();
    for stage in STAGES {
        let i = stage as usize;
        let n = stage_steps[i];
        if n == 0 {
            continue;
        }
        let time = n as f64 * dt;
        stage_times_s.insert(stage_name(stage), time);
        chattering.insert(
            stage_name(stage),
            Chatter {
                sign_changes_per_s: sign_changes[i] as f64 / time,
                mean_abs_du: du_sum[i] / n as f64,
                max_abs_du: du_max[i],
            },
        );
    }
    let log = controller.supervisor().log();
    let fs = sim.state();
    let summary = Summary {
        success: verdict.success,
        upright_time_s: verdict.upright_time_s,
        held_from_upright: verdict.held_from_upright,
        max_abs_x_m: verdict.max_abs_x_m,
        max_abs_u: max_u,
        stage_times_s,
        rail_touched: verdict.rail_touched,
        end_stop_hits: sim.end_stop_hits(),
        held_at_end: verdict.held_at_end,
        duration_s: end_t,
        final_state: [fs[0], fs[1], fs[2], fs[3], fs[4], fs[5]],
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
