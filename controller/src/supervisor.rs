//! The switching law (27) with what it needs to work: hysteresis (a rod is "up" within eps but
//! "lost" only beyond a wider threshold), a rate gate on each catch, fall-back to stage 2 (not
//! stage 1) when rod 2 is lost, and a rail guard that brakes the cart when it would otherwise
//! reach the rail end.
//!
//! Transitions are kept in a fixed-capacity log, so deciding never allocates.

use bus_types::Stage;
use nalgebra::{Matrix6, Vector6};
use plant::Model;

use crate::laws;
use crate::preset::SupervisorConfig;

/// Why the supervisor switched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Why {
    /// First measurement.
    Start,
    /// Rod 1 inside eps1 with its rate and the cart inside their gates.
    Rod1Up,
    /// Both rods inside eps1, eps2 with the rates inside their gates.
    Rod2Caught,
    /// Rod 2 beyond `lost2` while balancing.
    Rod2Lost,
    /// Rod 1 beyond `lost1`.
    Rod1Lost,
    /// The cart would stop beyond `guard_x`.
    RailGuard,
    /// The cart no longer moves outwards.
    RailClear,
    /// `reset()` was called.
    Reset,
}

impl Why {
    /// A short name for logs.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Start => "start",
            Self::Rod1Up => "rod 1 up",
            Self::Rod2Caught => "rod 2 caught",
            Self::Rod2Lost => "rod 2 lost",
            Self::Rod1Lost => "rod 1 lost",
            Self::RailGuard => "rail guard",
            Self::RailClear => "rail clear",
            Self::Reset => "reset",
        }
    }
}

/// One stage transition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Measurement time, s.
    pub t: f64,
    pub from: Stage,
    pub to: Stage,
    pub why: Why,
}

/// Capacity of the transition log.
pub const LOG_CAPACITY: usize = 64;

/// The first [`LOG_CAPACITY`] transitions, plus the total count.
#[derive(Debug, Clone)]
pub struct TransitionLog {
    entries: [Transition; LOG_CAPACITY],
    total: usize,
}

impl Default for TransitionLog {
    fn default() -> Self {
        Self {
            entries: [Transition {
                t: 0.0,
                from: Stage::Idle,
                to: Stage::Idle,
                why: Why::Start,
            }; LOG_CAPACITY],
            total: 0,
        }
    }
}

impl TransitionLog {
    fn push(&mut self, tr: Transition) {
        if self.total < LOG_CAPACITY {
            self.entries[self.total] = tr;
        }
        self.total += 1;
    }

    /// The recorded transitions (at most [`LOG_CAPACITY`]).
    pub fn entries(&self) -> &[Transition] {
        &self.entries[..self.total.min(LOG_CAPACITY)]
    }

    /// How many transitions happened (including those not recorded).
    pub fn total(&self) -> usize {
        self.total
    }

    /// The most recent recorded transition.
    pub fn last(&self) -> Option<&Transition> {
        self.entries().last()
    }

    fn clear(&mut self) {
        self.total = 0;
    }
}

/// The stage selector.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    stage: Stage,
    log: TransitionLog,
    /// The stage-3 Riccati solution normalised by its th2' diagonal (zero until set).
    basin: Matrix6<f64>,
    /// Rod 1's upright input gain `th1'' / u`, 1/m (zero until set).
    rod1_gain: f64,
    /// The controller's model, for rod 2's energy (none until set: potential energy only).
    model: Option<Model>,
    /// The foresight's verdict for the next state: a balance begun there holds
    /// (`catch2_foresight_s`; consumed by the next decision).
    catch2_clear: bool,
}

impl Supervisor {
    pub fn new(cfg: SupervisorConfig) -> Self {
        Self {
            cfg,
            stage: Stage::Idle,
            log: TransitionLog::default(),
            basin: Matrix6::zeros(),
            rod1_gain: 0.0,
            model: None,
            catch2_clear: false,
        }
    }

    /// Sets the stage-3 Riccati solution `P` that the basin gates (`catch2_basin`,
    /// `lost2_basin`) use; it is normalised by its th2' diagonal.
    pub fn set_basin(&mut self, p: &Matrix6<f64>) {
        let n = p[(5, 5)];
        self.basin = if n > 0.0 { p / n } else { Matrix6::zeros() };
    }

    /// The normalised LQR cost to go `s' P s / P[5, 5]` ((rad/s)^2 of a rod 2 at upright).
    #[inline]
    pub fn basin_level(&self, s: &Vector6<f64>) -> f64 {
        let mut v = 0.0;
        for i in 0..6 {
            for j in 0..6 {
                v += s[i] * self.basin[(i, j)] * s[j];
            }
        }
        v
    }

    /// The active stage.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// The transition log.
    pub fn log(&self) -> &TransitionLog {
        &self.log
    }

    /// Back to Idle with an empty log.
    pub fn reset(&mut self) {
        self.stage = Stage::Idle;
        self.catch2_clear = false;
        self.log.clear();
    }

    /// Where the cart would stop braking at the guard's deceleration from `(x, v)`.
    fn stop_point(&self, x: f64, v: f64) -> f64 {
        x + v * self.cfg.guard_lag + v * v.abs() / (2.0 * self.cfg.guard_decel)
    }

    /// Whether the rail guard must take over at cart state `(x, v)`.
    pub fn guard_needed(&self, x: f64, v: f64) -> bool {
        x * v > 0.0 && self.stop_point(x, v).abs() > self.cfg.guard_x
    }

    /// The command of the rail guard: brake while moving outwards, then bring the cart back
    /// inside `guard_release` gently (a PD towards it, so it does not fly to the other end).
    pub fn guard_command(&self, x: f64, v: f64) -> f64 {
        if x * v > 0.0 {
            let planned = self.cfg.guard_decel;
            // Fed back: the deceleration that still stops the cart at `guard_x` from here, so
            // a drive weaker or slower than believed is made up for on the next periods.
            let decel = if self.cfg.guard_feedback {
                let room = (self.cfg.guard_x - x.abs() - v.abs() * self.cfg.guard_lag).max(1e-3);
                planned.max(v * v / (2.0 * room))
            } else {
                planned
            };
            -decel * v.signum()
        } else {
            let target = (self.cfg.guard_release - 0.05).max(0.0).copysign(x);
            (-20.0 * (x - target) - 8.0 * v).clamp(-self.cfg.guard_decel, self.cfg.guard_decel)
        }
    }

    /// Sets the controller's model: rod 1's upright input gain `th1'' / u` (its linearisation),
    /// which the catch of rod 1 uses to predict the cart's velocity once rod 1 is stopped, and
    /// rod 2's energy, which that catch waits on.
    pub fn set_model(&mut self, model: &Model) {
        self.rod1_gain = model.upright_h_g().1[0];
        self.model = Some(*model);
    }

    /// Rod 2's energy at `s`, normalised by `p2 g` (0 upright at rest, -2 hanging at rest).
    fn rod2_energy(&self, s: &Vector6<f64>) -> f64 {
        match &self.model {
            Some(model) => laws::rod2_energy(model, s),
            None => s[4].cos() - 1.0,
        }
    }

    /// Where the cart would stop if rod 1 were caught now: stopping its rate `th1'` takes a
    /// cart velocity change of `-th1' / (th1''/u)`, and stage 2 can then brake the cart only
    /// through rod 1's tilt, at about `catch1_decel`.
    fn stop_after_catch1(&self, s: &Vector6<f64>) -> f64 {
        let v = if self.rod1_gain > 0.0 {
            s[1] - s[3] / self.rod1_gain
        } else {
            s[1]
        };
        s[0] + v * v.abs() / (2.0 * self.cfg.catch1_decel)
    }

    fn rod1_up(&self, s: &Vector6<f64>) -> bool {
        let eps = if self.cfg.catch1_eps > 0.0 {
            self.cfg.catch1_eps
        } else {
            self.cfg.eps1
        };
        s[2].abs() <= eps
            && s[3].abs() <= self.cfg.catch1_rate
            && s[0].abs() <= self.cfg.catch1_x
            && self.rod2_energy(s) <= self.cfg.catch1_energy2
            && (self.cfg.catch1_stop <= 0.0
                || self.stop_after_catch1(s).abs() <= self.cfg.catch1_stop)
    }

    /// Sets the foresight's verdict for the next decision: a balance begun at the next state
    /// holds (`catch2_foresight_s`).
    pub fn set_catch2_clear(&mut self, clear: bool) {
        self.catch2_clear = clear;
    }

    /// Why a balance at `s` would end there (rod 1 or rod 2 lost, or the rail guard), if it
    /// would.
    pub fn balance_ends(&self, s: &Vector6<f64>) -> Option<(Stage, Why)> {
        if self.guard_needed(s[0], s[1]) {
            Some((Stage::RailGuard, Why::RailGuard))
        } else {
            self.rod_lost(s)
        }
    }

    /// Which rod a balance at `s` has lost, if one (rod 1 first).
    fn rod_lost(&self, s: &Vector6<f64>) -> Option<(Stage, Why)> {
        let c = &self.cfg;
        if s[2].abs() > c.lost1 {
            Some((Stage::SwingRod1, Why::Rod1Lost))
        } else if (s[4] + c.catch2_horizon * s[5]).abs() > c.lost2
            || (c.lost2_basin > 0.0 && self.basin_level(s) > c.lost2_basin)
        {
            // On the predicted angle: a rod 2 leaving fast is lost before the cart has run to
            // the rail trying to save it (the LQR's basin in th2' is narrow).
            Some((Stage::SwingRod2, Why::Rod2Lost))
        } else {
            None
        }
    }

    /// Both rods caught at `s`: inside eps1, eps2, and the foresight's verdict clear when it is
    /// on and `foresee` (no verdict is made before the first state), else the rate gates.
    fn both_up(&self, s: &Vector6<f64>, foresee: bool) -> bool {
        let c = &self.cfg;
        let inside = s[2].abs() <= c.eps1 && s[4].abs() <= c.eps2;
        if foresee && c.catch2_foresight_s > 0.0 {
            return inside && self.catch2_clear;
        }
        let rate_gates = s[5].abs() <= c.catch2_rate
            && s[3].abs() <= c.catch2_rate1
            && (s[4] + c.catch2_horizon * s[5]).abs() <= c.catch2_predicted;
        if c.catch2_basin > 0.0 {
            inside && (c.catch2_basin_only || rate_gates) && self.basin_level(s) <= c.catch2_basin
        } else {
            inside && rate_gates
        }
    }

    /// The stage to enter from scratch (start, after the guard).
    fn entry(&self, s: &Vector6<f64>) -> (Stage, Why) {
        if self.both_up(s, self.stage != Stage::Idle) {
            (Stage::Balance, Why::Rod2Caught)
        } else if self.rod1_up(s) {
            (Stage::SwingRod2, Why::Rod1Up)
        } else {
            (Stage::SwingRod1, Why::Start)
        }
    }

    /// Picks the stage for state `s` (angles wrapped to (-pi, pi]) at time `t`; returns the stage
    /// and whether it changed.
    pub fn decide(&mut self, t: f64, s: &Vector6<f64>) -> (Stage, bool) {
        let c = &self.cfg;
        let (x, v) = (s[0], s[1]);
        let next = match self.stage {
            Stage::Idle => {
                let (to, why) = self.entry(s);
                Some((to, if why == Why::Start { Why::Start } else { why }))
            }
            Stage::RailGuard => {
                if x * v <= 0.0 && x.abs() <= c.guard_release {
                    let (to, _) = self.entry(s);
                    Some((to, Why::RailClear))
                } else {
                    None
                }
            }
            _ if self.guard_needed(x, v) => Some((Stage::RailGuard, Why::RailGuard)),
            Stage::SwingRod1 => self.rod1_up(s).then_some((Stage::SwingRod2, Why::Rod1Up)),
            Stage::SwingRod2 => {
                if s[2].abs() > c.lost1 {
                    Some((Stage::SwingRod1, Why::Rod1Lost))
                } else if self.both_up(s, true) {
                    Some((Stage::Balance, Why::Rod2Caught))
                } else {
                    None
                }
            }
            // The rail guard was checked above for every stage.
            Stage::Balance => self.rod_lost(s),
        };
        self.catch2_clear = false;
        match next {
            Some((to, why)) if to != self.stage => {
                self.log.push(Transition {
                    t,
                    from: self.stage,
                    to,
                    why,
                });
                self.stage = to;
                (to, true)
            }
            _ => (self.stage, false),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sup() -> Supervisor {
        Supervisor::new(SupervisorConfig {
            // The gates on the state (the foresight's verdict has its own test).
            catch2_foresight_s: 0.0,
            lost2: 0.6,
            catch2_horizon: 0.1,
            catch2_predicted: 0.12,
            catch1_rate: 8.0,
            ..SupervisorConfig::default()
        })
    }

    #[test]
    fn rod_1_is_not_caught_while_the_catch_would_throw_the_cart_into_the_rail() {
        let mut s = Supervisor::new(SupervisorConfig {
            catch1_stop: 0.4,
            catch1_decel: 1.5,
            ..SupervisorConfig::default()
        });
        s.set_model(&Model::default());
        let hanging = Vector6::new(0.0, 0.0, std::f64::consts::PI, 0.0, 3.1, 0.0);
        assert_eq!(s.decide(0.0, &hanging).0, Stage::SwingRod1);
        // Rod 1 up, falling back at -4 rad/s: stopping it adds 4 / 6.62 m/s outwards to a cart
        // already at 0.2 m and 0.6 m/s, which stage 2 cannot stop before 0.4 m.
        let racing = Vector6::new(0.2, 0.6, 0.1, -4.0, 2.0, 0.0);
        assert_eq!(s.decide(1.0, &racing).0, Stage::SwingRod1);
        // The same rod with the cart at rest is caught.
        let still = Vector6::new(0.2, 0.0, 0.1, -1.0, 2.0, 0.0);
        assert_eq!(s.decide(2.0, &still), (Stage::SwingRod2, true));
    }

    #[test]
    fn the_rail_guard_brakes_harder_when_the_planned_deceleration_no_longer_stops_the_cart() {
        let cfg = SupervisorConfig {
            guard_feedback: true,
            ..SupervisorConfig::default()
        };
        let s = Supervisor::new(cfg);
        // Plenty of room: the planned deceleration.
        assert_eq!(s.guard_command(0.1, 1.0), -cfg.guard_decel);
        // 2 m/s at 0.4 m: the room to guard_x less what the drive's dead time runs on.
        let u = s.guard_command(0.4, 2.0);
        let room = cfg.guard_x - 0.4 - 2.0 * cfg.guard_lag;
        assert!((u + 4.0 / (2.0 * room)).abs() < 1e-12, "{u}");
        let fixed = Supervisor::new(SupervisorConfig {
            guard_feedback: false,
            ..cfg
        });
        assert_eq!(fixed.guard_command(0.4, 2.0), -cfg.guard_decel);
    }

    #[test]
    fn the_guard_plans_its_stop_from_where_the_drive_dead_time_leaves_the_cart() {
        let no_lag = Supervisor::new(SupervisorConfig {
            guard_lag: 0.0,
            ..SupervisorConfig::default()
        });
        let lagged = Supervisor::new(SupervisorConfig {
            guard_lag: 0.03,
            ..SupervisorConfig::default()
        });
        // 0.3 m out at 1.9 m/s: stops at 0.450 m braking at once, at 0.507 m after 30 ms.
        assert!(!no_lag.guard_needed(0.3, 1.9));
        assert!(lagged.guard_needed(0.3, 1.9));
        assert!(!lagged.guard_needed(0.3, -1.9));
    }

    #[test]
    fn rod_1_is_caught_in_its_own_window_and_not_beside_a_spinning_rod_2() {
        let model = Model::default();
        let cfg = SupervisorConfig {
            eps1: 0.25,
            catch1_eps: 0.5,
            catch1_energy2: 1.0,
            ..SupervisorConfig::default()
        };
        let start = |cfg: SupervisorConfig| {
            let mut s = Supervisor::new(cfg);
            s.set_model(&model);
            let hanging = Vector6::new(0.0, 0.0, std::f64::consts::PI, 0.0, 3.1, 0.0);
            s.decide(0.0, &hanging);
            s
        };
        // Outside eps1, inside its own window, rod 2 hanging still: caught.
        let rising = Vector6::new(0.0, 0.0, 0.4, -3.0, 3.0, 0.0);
        assert_eq!(start(cfg).decide(1.0, &rising), (Stage::SwingRod2, true));
        // The same with the window at eps1: not yet.
        let at_eps1 = SupervisorConfig {
            catch1_eps: 0.0,
            ..cfg
        };
        assert_eq!(start(at_eps1).decide(1.0, &rising).0, Stage::SwingRod1);
        // Rod 2 spinning over the top beside it: its energy is above the gate, not caught.
        let spinning = Vector6::new(0.0, 0.0, 0.4, -3.0, 0.5, 12.0);
        assert_eq!(start(cfg).decide(1.0, &spinning).0, Stage::SwingRod1);
        // Through the bottom at a rate that does not bring it near the top: caught.
        let swinging = Vector6::new(0.0, 0.0, 0.4, -3.0, 3.0, 6.0);
        assert_eq!(start(cfg).decide(1.0, &swinging), (Stage::SwingRod2, true));
    }

    #[test]
    fn follows_the_switching_law_with_hysteresis_and_rate_gates() {
        let mut s = sup();
        let hanging = Vector6::new(0.0, 0.0, std::f64::consts::PI, 0.0, 3.1, 0.0);
        assert_eq!(s.decide(0.0, &hanging), (Stage::SwingRod1, true));
        // Rod 1 inside eps1 but too fast: stay.
        let fast = Vector6::new(0.0, 0.0, 0.1, 9.0, 2.0, 0.0);
        assert_eq!(s.decide(1.0, &fast).0, Stage::SwingRod1);
        let rod1 = Vector6::new(0.0, 0.0, 0.1, 1.0, 2.0, 0.0);
        assert_eq!(s.decide(2.0, &rod1), (Stage::SwingRod2, true));
        // Rod 2 passing upright too fast is not caught.
        let pass = Vector6::new(0.0, 0.0, 0.05, 0.0, 0.05, 4.0);
        assert_eq!(s.decide(3.0, &pass).0, Stage::SwingRod2);
        // Moving away from upright: the predicted angle is outside the LQR's basin.
        let leaving = Vector6::new(0.0, 0.0, 0.05, 0.0, 0.05, 1.0);
        assert_eq!(s.decide(3.5, &leaving).0, Stage::SwingRod2);
        let caught = Vector6::new(0.0, 0.0, 0.05, 0.0, 0.05, -0.5);
        assert_eq!(s.decide(4.0, &caught), (Stage::Balance, true));
        // Between eps2 and lost2: still balancing (hysteresis).
        let wobble = Vector6::new(0.0, 0.0, 0.1, 0.0, 0.3, 0.0);
        assert_eq!(s.decide(5.0, &wobble).0, Stage::Balance);
        let lost2 = Vector6::new(0.0, 0.0, 0.1, 0.0, 0.9, 0.0);
        assert_eq!(s.decide(6.0, &lost2), (Stage::SwingRod2, true));
        let lost1 = Vector6::new(0.0, 0.0, 0.9, 0.0, 0.9, 0.0);
        assert_eq!(s.decide(7.0, &lost1), (Stage::SwingRod1, true));
        let whys: Vec<_> = s.log().entries().iter().map(|t| t.why).collect();
        assert_eq!(
            whys,
            [
                Why::Start,
                Why::Rod1Up,
                Why::Rod2Caught,
                Why::Rod2Lost,
                Why::Rod1Lost
            ]
        );
        assert_eq!(s.log().entries()[2].t, 4.0);
    }

    #[test]
    fn rail_guard_takes_over_and_hands_back() {
        let mut s = sup();
        let rest = Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(s.decide(0.0, &rest).0, Stage::Balance);
        // At 0.4 m moving out at 1.5 m/s the cart stops beyond guard_x at 12 m/s^2.
        let out = Vector6::new(0.4, 1.5, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(s.decide(1.0, &out), (Stage::RailGuard, true));
        assert!(s.guard_command(0.4, 1.5) < 0.0);
        // Stopped near the end: still guarded, pulled back inwards.
        let stopped = Vector6::new(0.47, -0.01, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(s.decide(1.1, &stopped).0, Stage::RailGuard);
        assert!(s.guard_command(0.47, 0.0) < 0.0);
        let inward = Vector6::new(0.37, -0.2, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(s.decide(1.2, &inward), (Stage::Balance, true));
        // Moving inward fast is no reason to brake.
        assert!(!s.guard_needed(0.45, -3.0));
    }

    #[test]
    fn with_foresight_rod_2_is_caught_inside_eps_only_on_a_clear_verdict_used_once() {
        let mut s = Supervisor::new(SupervisorConfig {
            catch2_foresight_s: 0.5,
            eps2: 0.35,
            ..SupervisorConfig::default()
        });
        let rod1 = Vector6::new(0.0, 0.0, 0.1, 1.0, 2.0, 0.0);
        assert_eq!(s.decide(0.0, &rod1), (Stage::SwingRod2, true));
        // Inside eps1 and eps2 at 3 rad/s: beyond the rate gates, yet caught when clear.
        let passing = Vector6::new(0.0, 0.0, 0.05, 0.0, 0.3, -3.0);
        assert_eq!(s.decide(0.1, &passing).0, Stage::SwingRod2);
        s.set_catch2_clear(true);
        assert_eq!(s.decide(0.2, &passing), (Stage::Balance, true));
        // A verdict serves one decision only.
        let mut t = Supervisor::new(SupervisorConfig {
            catch2_foresight_s: 0.5,
            ..SupervisorConfig::default()
        });
        assert_eq!(t.decide(0.0, &rod1).0, Stage::SwingRod2);
        t.set_catch2_clear(true);
        let outside = Vector6::new(0.0, 0.0, 0.05, 0.0, 1.0, 0.0);
        assert_eq!(t.decide(0.1, &outside).0, Stage::SwingRod2);
        let inside = Vector6::new(0.0, 0.0, 0.05, 0.0, 0.1, 0.0);
        assert_eq!(t.decide(0.2, &inside).0, Stage::SwingRod2);
    }

    #[test]
    fn log_has_fixed_capacity() {
        let mut s = sup();
        let a = Vector6::new(0.0, 0.0, 0.1, 0.0, 2.0, 0.0);
        let b = Vector6::new(0.0, 0.0, 1.0, 0.0, 2.0, 0.0);
        for i in 0..200 {
            s.decide(i as f64, if i % 2 == 0 { &a } else { &b });
        }
        assert_eq!(s.log().entries().len(), LOG_CAPACITY);
        assert_eq!(s.log().total(), 200);
    }
}
