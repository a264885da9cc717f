//! The centring of stages 1 and 2 planned ahead on the controller's own model.
//!
//! Through rod 1's catch the cart keeps the quasi-car's velocity `xi' = x' - (a/p1) th1'`, and
//! near the top the cart has no lever on it: where the cart runs after the catch, and whether
//! that meets the rail, is settled by how stage 1 arrived, swings earlier. Rod 2's catch is
//! settled the same way by stage 2's swings before it. Which arrival holds is chaotic in the
//! rig (a few centimetres of centring one way or the other turn a failure into a success), but
//! on a model the controller can trust it is predictable over a swing or two. So the planner
//! simulates the running stage on with each of a few centres (the cart's in stage 1, the
//! quasi-car's in stage 2) and keeps the first whose catch holds.
//!
//! The work is spread over the periods between states, at most a fixed number of model steps
//! per period, so a loop's deadline sees a bounded cost and the commands do not depend on
//! timing: a plan begun after the answer to state `k` starts from that state, simulates the
//! present centre over the lead (`L` periods, the states until `k + L`), branches there into
//! the centres, and its choice takes effect at state `k + L`, where the simulation put it.

use plant::{Limits, Simulator, StateVector};

use crate::Controller;
use crate::preset::PlannerConfig;
use bus_types::Stage;

/// How a simulated centre went, worst first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Verdict {
    /// The rail guard took over, a rod was lost, or the catch did not hold.
    Fails,
    /// The stage's rod not caught within the horizon.
    Open,
    /// Caught, and held `hold_s`.
    Holds,
    /// Stage 1's plan only: rod 2 caught too, within the hold.
    Balances,
}

#[derive(Debug, Clone, Copy)]
enum Phase {
    /// No plan running.
    Idle,
    /// The present centre simulated over the lead: `done` steps of `lead - 1`.
    Lead { done: usize },
    /// Centre number `index` simulated from the lead's end: `done` steps, the stage's rod
    /// caught at step `caught`.
    Trial {
        index: usize,
        done: usize,
        caught: Option<usize>,
    },
    /// Decided: the centre to hand over at the lead's end.
    Decided(f64),
}

/// The planner: two scratch controllers (the branch at the lead's end, and the one trying a
/// centre from there), each with its own simulator, made once.
#[derive(Debug, Clone)]
pub struct Planner {
    lead: usize,
    horizon: usize,
    hold: usize,
    /// Model steps simulated per period (the simulated controllers' own foresight included).
    budget: u64,
    /// Grid of centres `-n..=n` times `step`.
    n: i32,
    step: f64,
    branch: Box<Controller>,
    branch_sim: Simulator,
    trial: Box<Controller>,
    trial_sim: Simulator,
    /// Periods since this plan began, and the time of the state it began after.
    ticks: usize,
    t0: f64,
    /// Periods simulated, ever.
    steps: u64,
    /// The stage this plan is for, and its centre when the plan began.
    planned: Stage,
    present: f64,
    phase: Phase,
    best: (Verdict, f64),
}

impl Planner {
    /// A planner for `cfg` on `scratch`, a controller with the same configuration but no
    /// planner (the simulated controller).
    pub fn new(cfg: &PlannerConfig, scratch: Controller) -> Self {
        let dt = scratch.config.period_s;
        let periods = |s: f64| ((s / dt).round() as usize).max(1);
        let (lead, horizon) = (periods(cfg.lead_s), periods(cfg.horizon_s));
        let n = (cfg.limit_m / cfg.step_m + 1e-9).floor() as i32;
        let limits = Limits {
            u_max: scratch.config.u_max,
            ..Limits::default()
        };
        let sim = Simulator::new(scratch.model, limits, 1, StateVector::zeros());
        Self {
            lead,
            horizon,
            hold: (cfg.hold_s / dt).round() as usize,
            budget: cfg.budget,
            n,
            step: cfg.step_m,
            branch: Box::new(scratch.clone()),
            branch_sim: sim.clone(),
            trial: Box::new(scratch),
            trial_sim: sim,
            ticks: 0,
            t0: 0.0,
            steps: 0,
            planned: Stage::SwingRod1,
            present: 0.0,
            phase: Phase::Idle,
            best: (Verdict::Fails, 0.0),
        }
    }

    /// Drops any plan in progress.
    pub fn reset(&mut self) {
        self.phase = Phase::Idle;
    }

    /// One period's share of the work, after `c` answered a state: when a plan ends there, the
    /// stage it was for and the centre that stage must use from `c`'s next state on.
    /// Allocation-free.
    pub fn tick(&mut self, c: &Controller) -> Option<(Stage, f64)> {
        let stage = c.supervisor.stage();
        let plans = matches!(stage, Stage::SwingRod1 | Stage::SwingRod2);
        if !plans || (!matches!(self.phase, Phase::Idle) && stage != self.planned) {
            self.phase = Phase::Idle;
        }
        if !plans {
            return None;
        }
        if matches!(self.phase, Phase::Idle) {
            self.begin(c);
        }
        self.ticks += 1;
        let start = self.simulated();
        while self.simulated() - start < self.budget && !matches!(self.phase, Phase::Decided(_)) {
            self.advance();
        }
        if self.ticks < self.lead {
            return None;
        }
        let centre = match self.phase {
            Phase::Decided(centre) => centre,
            _ => self.best.1,
        };
        self.phase = Phase::Idle;
        Some((self.planned, centre))
    }

    /// Model steps the plan has simulated: one per simulated period, and the simulated
    /// controllers' foresight.
    fn simulated(&self) -> u64 {
        self.steps + self.branch.simulated() + self.trial.simulated()
    }

    fn begin(&mut self, c: &Controller) {
        self.branch.copy_memory_from(c);
        self.branch_sim.set_state(c.last_state, c.drive_before_send);
        self.branch_sim.step(c.last_u, c.config.period_s);
        self.ticks = 0;
        self.t0 = c.last_measurement.t;
        self.planned = c.supervisor.stage();
        self.present = centre(c, self.planned);
        self.best = (Verdict::Fails, self.present);
        self.phase = Phase::Lead { done: 0 };
    }

    /// Centre number `index`: the present one first, then the grid's points by their distance
    /// from it, the one nearer the rail's centre first on a tie; `None` past the last.
    fn centre(&self, index: usize) -> Option<f64> {
        if index == 0 {
            return Some(self.present);
        }
        let at = (self.present / self.step).round() as i32;
        // The side of `at` towards the rail's centre (the right when `at` is the centre).
        let inward = if at > 0 { -1 } else { 1 };
        (1..=2 * self.n)
            .flat_map(|d| [at + inward * d, at - inward * d])
            .filter(|i| i.abs() <= self.n)
            .nth(index - 1)
            .map(|i| f64::from(i) * self.step)
    }

    /// One simulated step of the plan.
    fn advance(&mut self) {
        self.steps += 1;
        let dt = self.branch.config.period_s;
        match self.phase {
            Phase::Idle | Phase::Decided(_) => {}
            Phase::Lead { done } if done + 1 >= self.lead => self.start_trial(0),
            Phase::Lead { done } => {
                let t = self.t0 + (done + 1) as f64 * dt;
                let stage = step(&mut self.branch, &mut self.branch_sim, t);
                // The stage over (or the guard) within the lead: this plan is moot.
                self.phase = if stage == self.planned {
                    Phase::Lead { done: done + 1 }
                } else {
                    Phase::Decided(self.present)
                };
            }
            Phase::Trial {
                index,
                done,
                caught,
            } => {
                let t = self.t0 + (self.lead + done) as f64 * dt;
                let stage = step(&mut self.trial, &mut self.trial_sim, t);
                let caught = caught.or((stage as u8 > self.planned as u8).then_some(done));
                let verdict = self.verdict(stage, done, caught);
                match verdict {
                    None => {
                        self.phase = Phase::Trial {
                            index,
                            done: done + 1,
                            caught,
                        }
                    }
                    Some(v) => self.judge(index, v),
                }
            }
        }
    }

    /// How the trial stands after its step `done` into `stage`, rod caught at step `caught`.
    fn verdict(&self, stage: Stage, done: usize, caught: Option<usize>) -> Option<Verdict> {
        let lower = (stage as u8) < self.planned as u8 || stage == Stage::Idle;
        match stage {
            Stage::RailGuard => Some(Verdict::Fails),
            // Rod 1 lost again after its catch, or the balance lost.
            _ if lower || (caught.is_some() && stage == self.planned) => Some(Verdict::Fails),
            Stage::Balance if self.planned == Stage::SwingRod1 => Some(Verdict::Balances),
            _ if caught.is_some_and(|c| done - c >= self.hold) => Some(Verdict::Holds),
            _ if done + 1 >= self.horizon => Some(Verdict::Open),
            _ => None,
        }
    }

    fn start_trial(&mut self, index: usize) {
        let Some(centre) = self.centre(index) else {
            self.phase = Phase::Decided(self.best.1);
            return;
        };
        self.trial.copy_memory_from(&self.branch);
        *centre_mut(&mut self.trial, self.planned) = centre;
        self.trial_sim.clone_from(&self.branch_sim);
        self.phase = Phase::Trial {
            index,
            done: 0,
            caught: None,
        };
    }

    fn judge(&mut self, index: usize, verdict: Verdict) {
        let centre = centre(&self.trial, self.planned);
        if index == 0 || verdict > self.best.0 {
            self.best = (verdict, centre);
        }
        if verdict >= Verdict::Holds {
            self.phase = Phase::Decided(centre);
        } else {
            self.start_trial(index + 1);
        }
    }
}

/// The centre the plan of `stage` moves: the cart's in stage 1, the quasi-car's in stage 2.
fn centre(c: &Controller, stage: Stage) -> f64 {
    match stage {
        Stage::SwingRod2 => c.stage2.centre,
        _ => c.stage1.centre,
    }
}

/// The centre of [`centre`], to set.
pub(crate) fn centre_mut(c: &mut Controller, stage: Stage) -> &mut f64 {
    match stage {
        Stage::SwingRod2 => &mut c.stage2.centre,
        _ => &mut c.stage1.centre,
    }
}

/// One step of a simulated controller on its simulator at time `t`: the stage it chose.
fn step(c: &mut Controller, sim: &mut Simulator, t: f64) -> Stage {
    let s = *sim.state();
    let out = c.step(&crate::Measurement {
        t,
        x: [s[0], s[1], s[2], s[3], s[4], s[5]],
        velocities_valid: true,
    });
    sim.step(out.u, c.config.period_s);
    out.stage
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Config;

    fn planner(present: f64) -> Planner {
        let mut config = Config::default();
        config.planner.when = crate::preset::PlanWhen::Never;
        let cfg = PlannerConfig {
            step_m: 0.05,
            limit_m: 0.15,
            ..PlannerConfig::default()
        };
        let mut p = Planner::new(&cfg, Controller::new(config).unwrap());
        p.present = present;
        p
    }

    fn centres(p: &Planner) -> Vec<f64> {
        (0..)
            .map_while(|i| p.centre(i))
            .map(|c| (c * 100.0).round() / 100.0)
            .collect()
    }

    #[test]
    fn centres_are_tried_from_the_present_one_outwards_each_once() {
        let all = [0.0, 0.05, -0.05, 0.1, -0.1, 0.15, -0.15];
        assert_eq!(centres(&planner(0.0)), all);
        // Right of the middle: the tie goes to the side towards the middle.
        assert_eq!(
            centres(&planner(0.1)),
            [0.1, 0.05, 0.15, 0.0, -0.05, -0.1, -0.15]
        );
        assert_eq!(
            centres(&planner(-0.15)),
            [-0.15, -0.1, -0.05, 0.0, 0.05, 0.1, 0.15]
        );
    }

    #[test]
    fn the_budget_finishes_every_centre_within_the_lead() {
        let p = planner(0.0);
        assert_eq!((p.lead, p.horizon), (200, 2500));
        // Stage 1's trials simulate no foresight of their own until rod 1 is caught.
        let (lead, horizon) = (p.lead as u64, p.horizon as u64);
        assert!(p.budget * lead >= lead - 1 + 7 * horizon);
    }
}
