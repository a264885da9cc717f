//! Controller presets: the controller's own model parameters and every gain, loaded from TOML.
//!
//! The controller's model is separate from the plant's true parameters: a mismatch between the
//! two is a fault case. Unknown keys are refused; missing keys keep the `default` preset's value.
//! The shipped presets are embedded with `include_str!` so the binary works from any directory.

use std::path::Path;

use plant::Params;
use serde::{Deserialize, Serialize};

use crate::state_check::StateCheckConfig;

/// The shipped presets, by name.
pub const PRESETS: [(&str, &str); 2] = [
    ("default", include_str!("../presets/default.toml")),
    ("paper", include_str!("../presets/paper.toml")),
];

/// Why a preset was refused.
#[derive(Debug, thiserror::Error)]
pub enum PresetError {
    #[error("unknown preset {0:?} (known: default, paper)")]
    Unknown(String),
    // The reason is in the message, not a `source`: a chain printer would say it twice.
    #[error("cannot read preset file {path}: {error}")]
    Io {
        path: String,
        error: plant::input_file::InputFileError,
    },
    #[error("preset {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error(
        "preset {origin}: {name} = {} is out of range: it must be a finite number in \
         [{lower}, {upper}]",
        plant::model::readable(*.value)
    )]
    OutOfRange {
        origin: String,
        name: &'static str,
        value: f64,
        lower: f64,
        upper: f64,
    },
    #[error("preset {origin}: {name} = {value} is invalid: {why}")]
    Invalid {
        origin: String,
        name: &'static str,
        value: f64,
        why: &'static str,
    },
}

/// Everything the controller needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// A short description of the preset.
    pub description: String,
    /// Control period, s (the plant is stepped with zero-order hold at this period).
    pub period_s: f64,
    /// Actuator limit the controller respects, m/s^2.
    pub u_max: f64,
    /// The controller's model of the plant (keys of the plant parameter file). A preset file's
    /// `[model]` names only what differs: the keys it leaves out keep the default preset's
    /// beliefs (its drive lag included), not the plant's Table 1 defaults.
    #[serde(deserialize_with = "model_over_the_default")]
    pub model: Params,
    pub stage1: Stage1Config,
    pub stage2: Stage2Config,
    pub stage3: Stage3Config,
    pub supervisor: SupervisorConfig,
    pub estimator: EstimatorConfig,
    /// How the laws' commands go through the drive the model describes.
    pub actuator: ActuatorConfig,
    /// Which bus states the process loop acts on.
    pub state_check: StateCheckConfig,
    /// The centring of stages 1 and 2 planned ahead on the controller's own model.
    pub planner: PlannerConfig,
    /// The model is a rig's own parameter file (`--model`, or a campaign telling the rig's
    /// values), not the preset's belief. Set by whoever loads the model, never by a preset.
    #[serde(skip)]
    pub model_given: bool,
}

/// Reads a `[model]` table over the default preset's model (unknown keys still refused).
fn model_over_the_default<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Params, D::Error> {
    use serde::de::Error;
    let given = toml::Table::deserialize(d)?;
    let mut model = toml::Table::try_from(Config::default().model).map_err(D::Error::custom)?;
    model.extend(given);
    model.try_into().map_err(D::Error::custom)
}

/// Stage 1: energy relay on rod 1 (eq 14 with the pumping sign) and weak cart centring.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stage1Config {
    /// Relay amplitude lambda1, m/s^2.
    pub lambda: f64,
    /// Target energy of rod 1 as a fraction of its hanging depth `2 p1 g` (0 = just reaches the top).
    pub energy_target: f64,
    /// Width of the boundary layer on the energy error, same units as `energy_target`.
    pub energy_band: f64,
    /// Boundary layer on `th1' cos th1`, rad/s (0 = pure relay).
    pub rate_band: f64,
    /// Hysteresis of the relay on `th1' cos th1`, rad/s: keeps estimated-rate noise from
    /// chattering the relay at the hanging rest (0 = none).
    pub rate_hysteresis: f64,
    /// Cart centring stiffness, 1/s^2.
    pub kx: f64,
    /// Cart centring damping, 1/s.
    pub kv: f64,
    /// Deceleration assumed when predicting where the cart stops, m/s^2.
    pub stop_decel: f64,
    /// Predicted stop beyond which the outward pump starts to fade, m.
    pub fade_start: f64,
    /// Predicted stop at which the outward pump is off, m.
    pub fade_end: f64,
    /// Drain first: above this energy of both rods together (normalised by `(p1 + p2) g`: 0
    /// both upright at rest, -2 both hanging at rest) stage 1 takes energy out of the rods
    /// instead of pumping rod 1 (0 = off). A controller that restarts on falling, spinning rods
    /// meets such states; pumping rod 1 then only feeds the chaos.
    pub settle_energy: f64,
    /// Drain too while rod 2's own energy (normalised by `p2 g`) is above this: a rod 2
    /// spinning over a rod 1 that hangs low is little of both rods' energy, and the catch of
    /// rod 1 waits for rod 2 to calm (`supervisor.catch1_energy2`) (1e9 = off).
    pub settle_energy2: f64,
    /// Amplitude of the drain, m/s^2.
    pub settle_gain: f64,
    /// The relay drains rod 1 (energy above target) only where `cos th1` is at least this;
    /// lower it only pumps (-1 = drains anywhere). Through the bottom rod 1 is fastest, and
    /// there the energy leans most on the kinetic term, `a/p1` of the model: a rig whose rod 1
    /// is shorter than believed reads above target there and was drained where a push does
    /// the most.
    pub drain_min_cos: f64,
}

/// How stage 2 holds rod 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage2Hold {
    /// Partial feedback linearisation `th1'' = v` with a PD on the tilt reference.
    Pfl,
    /// The paper's relay `u21 = beta1 sign(e1)` (too weak to hold rod 1: kept to show it).
    PaperRelay,
}

/// Stage 2: hold rod 1, pump rod 2 through the quasi-car (rod 1's tilt reference).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stage2Config {
    pub hold: Stage2Hold,
    /// PD stiffness on rod 1's tilt error, 1/s^2.
    pub kp: f64,
    /// PD damping on rod 1's rate, 1/s.
    pub kd: f64,
    /// The paper's beta1 (relay amplitude of `u21` in `paper_relay` hold), m/s^2.
    pub beta1: f64,
    /// Pump amplitude beta2 of the quasi-car acceleration, m/s^2 (the paper's beta21 = beta22).
    pub beta2: f64,
    /// Use the paper's lower-region law (23) `-beta21 sign(th2')` when `|th2| > sigma`.
    pub paper_lower_law: bool,
    /// Target energy of rod 2 as `(cos th2 - 1)` units (a little above 0 to creep over the top).
    pub energy_target: f64,
    /// Boundary layer on rod 2's energy error, same units.
    pub energy_band: f64,
    /// Boundary layer on `th2' cos th2` far from the top, rad/s.
    pub rate_band: f64,
    /// Boundary layer on `th2' cos th2` near the top (`|th2| < near_top`), rad/s.
    pub rate_band_top: f64,
    /// Below this |th2| the energy is estimated instantaneously; above, from the last apex, rad.
    pub near_top: f64,
    /// Quasi-car centring stiffness, 1/s^2.
    pub kxi: f64,
    /// Quasi-car centring damping, 1/s.
    pub kxi_dot: f64,
    /// Largest tilt reference of rod 1, rad.
    pub tilt_max: f64,
    /// Time constant of the low-pass on the tilt reference, s.
    pub tilt_tau: f64,
    /// Deceleration assumed when predicting where the quasi-car stops, m/s^2.
    pub stop_decel: f64,
    /// Predicted stop beyond which the outward pump starts to fade, m.
    pub fade_start: f64,
    /// Predicted stop at which the outward pump is off, m.
    pub fade_end: f64,
    /// After a lost catch, aim rod 2's energy at `retry_energy_target` for this many apexes
    /// (a calmer swing before the next try; 0 = off).
    pub retry_swings: u32,
    /// Energy target of the calming swings after a lost catch, `(cos th2 - 1)` units.
    pub retry_energy_target: f64,
    /// Away from the top, regulate rod 2's apex energy per half swing (deadbeat): the pump
    /// amplitude is `(target - apex) / G` (saturated at beta2), with `G` the energy a full
    /// half swing of pumping adds, learnt online from successive apexes (model-free).
    pub apex_deadbeat: bool,
    /// Initial `G`, `(cos th2 - 1)` units per half swing at full amplitude.
    pub apex_gain0: f64,
    /// Weight of a new measurement of `G` in its running estimate (0..1).
    pub apex_gain_smoothing: f64,
    /// A turning point of rod 2 inside the top region more than this below `energy_target`
    /// (a rod that fell back short of the top) sets the next half swing's amplitude like an
    /// apex outside it, `(cos th2 - 1)` units (0 = off: inside the region only the relay acts).
    pub top_apex_margin: f64,
    /// Weight of a new measurement of the energy a half swing loses to friction whatever the
    /// pump does, learnt from half swings pumped too weakly to teach `G` (0 = off: the pump
    /// believes a lossless rod, and a small deficit against friction is never made up).
    pub apex_loss_smoothing: f64,
    /// Scale `G` with the half swing's path: the pump's work is `A int |cos th2| dth2` over
    /// the swing, so a half swing from a low apex adds far less than one from near the top
    /// (false: `G` is one number for every swing).
    pub apex_geometry: bool,
    /// The quasi-car brake: when `xi` would run beyond this even braked at once through a
    /// tilt of `brake_tilt`, stage 2 brakes at that tilt with the pump off, m (0 = off).
    pub brake_x: f64,
    /// Rod 1's tilt while braking the quasi-car, rad (at most `lost1`'s worth, or rod 1 is
    /// given up).
    pub brake_tilt: f64,
}

/// How stage 3 balances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage3Mode {
    /// Discrete-time LQR on the upright linearisation.
    Lqr,
    /// Sign switching on the LQR sliding variable `s = K x` with a boundary layer.
    Sliding,
    /// The paper's eq (26): `beta31 sign(th1) + beta32 sign(th2)` (cannot stabilise: kept to show it).
    PaperRelay,
}

/// Stage 3: hold both rods upright.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stage3Config {
    pub mode: Stage3Mode,
    /// Diagonal of the LQR state weight over `[x, x', th1, th1', th2, th2']`.
    pub q: [f64; 6],
    /// LQR input weight.
    pub r: f64,
    /// Relay amplitude of the sliding mode, m/s^2.
    pub sliding_gain: f64,
    /// Boundary layer of the sliding mode on `K x`, m/s^2.
    pub sliding_band: f64,
    /// The paper's beta31, beta32, m/s^2.
    pub beta3: [f64; 2],
    /// When the model has a drive lag, design the LQR through it (the delivered acceleration as
    /// a seventh state) instead of leading the command.
    pub lag_aware: bool,
    /// LQR weight of the delivered acceleration when `lag_aware`.
    pub q_delivered: f64,
    /// Input weight of the holding LQR that takes over from the catching one `hold_after_s`
    /// into a balance (0 = the catching gains throughout): a stiffer hold keeps joint friction
    /// from setting up a limit cycle, a softer catch keeps the cart off the rail.
    pub hold_r: f64,
    /// Time in balance after which the holding gains take over (blended over
    /// [`HOLD_BLEND_S`]), s.
    pub hold_after_s: f64,
}

/// How long the catching gains take to hand over to the holding ones, s.
pub const HOLD_BLEND_S: f64 = 0.25;

/// The switching law (27) and what it needs to work.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Rod 1 "up" threshold eps1, rad.
    pub eps1: f64,
    /// Rod 1's own catch (stage 1 to 2) inside this, rad (0 = eps1, which then only bounds
    /// rod 1 in rod 2's catch).
    pub catch1_eps: f64,
    /// Rod 2 "up" threshold eps2, rad.
    pub eps2: f64,
    /// Boundary between the lower and upper pump regions sigma, rad.
    pub sigma: f64,
    /// Stage 1 -> 2 only with |th1'| below this, rad/s.
    pub catch1_rate: f64,
    /// Stage 1 -> 2 only with |x| below this, m.
    pub catch1_x: f64,
    /// Stage 1 -> 2 only when the cart, given the velocity that stopping rod 1 will add, would
    /// stop (at `catch1_decel`) within this |x|, m (0 = off): a catch that throws the cart into
    /// the rail guard costs the whole swing.
    pub catch1_stop: f64,
    /// How hard stage 2 can brake the cart (through rod 1's tilt: about `g tan tilt_max`), m/s^2.
    pub catch1_decel: f64,
    /// Stage 1 -> 2 only with rod 2's energy (normalised by `p2 g`: 0 upright at rest, -2
    /// hanging at rest) at most this: holding rod 1 against a rod 2 that spins takes more than
    /// the drive has, and stage 2's pump cannot drain it.
    pub catch1_energy2: f64,
    /// Stage 2 -> 3 only with |th2'| below this (the rate gate), rad/s.
    pub catch2_rate: f64,
    /// Stage 2 -> 3 only with |th1'| below this, rad/s.
    pub catch2_rate1: f64,
    /// Horizon of the predicted rod-2 angle `th2 + horizon th2'` used by the catch, s.
    pub catch2_horizon: f64,
    /// Stage 2 -> 3 only with the predicted |th2| below this, rad (the LQR's basin is narrow).
    pub catch2_predicted: f64,
    /// Rod 1 is lost (stage 2 or 3 -> stage 1) beyond this |th1|, rad.
    pub lost1: f64,
    /// Rod 2 is lost (stage 3 -> stage 2) beyond this predicted |th2 + catch2_horizon th2'|, rad.
    pub lost2: f64,
    /// The rail guard takes over when the cart would stop beyond this |x|, m.
    pub guard_x: f64,
    /// Braking deceleration of the rail guard, m/s^2.
    pub guard_decel: f64,
    /// Brake with the deceleration that still stops the cart at `guard_x` when that is more
    /// than `guard_decel` (a drive weaker or slower than believed), instead of `guard_decel`.
    pub guard_feedback: bool,
    /// The drive's dead time as the guard sees it, s: the cart runs on at its speed this long
    /// before the braking bites, so the guard plans its stop from that far on.
    pub guard_lag: f64,
    /// The rail guard hands back only once the cart is inside this |x|, m.
    pub guard_release: f64,
    /// Catch inside the LQR's own basin: stage 2 -> 3 also needs `s' P s / P[th2', th2'] <=
    /// catch2_basin` with `P` the Riccati solution of stage 3 (cart terms included), i.e. a cost
    /// to go no larger than that of a rod 2 at upright with `sqrt(catch2_basin)` rad/s. 0 = off.
    pub catch2_basin: f64,
    /// With the basin gate on, drop the separate rate and predicted-angle gates of rod 2.
    pub catch2_basin_only: bool,
    /// Rod 2 is also lost (stage 3 -> 2) when the normalised cost to go exceeds this. 0 = off.
    pub lost2_basin: f64,
    /// Catch rod 2 (both rods inside eps1, eps2) only when the controller's own model,
    /// simulated this long from its own estimate under the balance law, stays balanced (no
    /// rod lost, no rail guard); this replaces the rate and predicted-angle gates. s, 0 = off.
    pub catch2_foresight_s: f64,
}

/// Compensation of the drive's lag (the model's `actuator_tau`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorConfig {
    /// The lag the compensated drive is made to have, s: the command leads the believed lag
    /// down to this one (0 = no compensation).
    pub lead_tau: f64,
    /// Learn the drive's gain from the cart encoder over this much of the run's start, s (0 =
    /// the model's `actuator_gain` stands).
    pub learn_gain_s: f64,
    /// From the same fit, believe a learnt lag instead of the model's when it comes out above
    /// this, s (0 = the model's `actuator_tau` stands).
    pub learn_lag_above: f64,
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        Self {
            lead_tau: 0.004,
            learn_gain_s: 3.0,
            learn_lag_above: 0.025,
        }
    }
}

/// When the planner runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanWhen {
    Never,
    /// Only on a model given as the rig's own (`Config::model_given`): on a belief the
    /// simulation ahead is wrong, and choosing by it costs as many rigs as it saves.
    ModelGiven,
    Always,
}

/// The centring of stages 1 and 2 planned ahead: every `lead_s` the controller simulates its
/// own model a `lead_s` on under the running stage, and from there each centre of a grid
/// (`step_m` apart, within `limit_m`, nearest the present centre first) through the stage's
/// catch (rod 1's in stage 1, rod 2's in stage 2); from the end of the lead the first centre
/// whose catch holds `hold_s` (else the best) is the one the stage pulls the cart (stage 1) or
/// the quasi-car (stage 2) to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    pub when: PlanWhen,
    /// How far ahead a plan begins, and how often one is made, s.
    pub lead_s: f64,
    /// How long each centre is simulated from the end of the lead at most, s.
    pub horizon_s: f64,
    /// How long rod 1 must stay caught in the simulation, s.
    pub hold_s: f64,
    /// The grid of centres: its spacing and its largest |x|, m.
    pub step_m: f64,
    pub limit_m: f64,
    /// Model steps simulated per period at most (the work between two states); a plan not
    /// finished at the lead's end keeps the best centre it found.
    pub budget: u64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            when: PlanWhen::ModelGiven,
            lead_s: 0.2,
            horizon_s: 2.5,
            hold_s: 1.0,
            step_m: 0.05,
            limit_m: 0.15,
            budget: 400,
        }
    }
}

/// The velocity observer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Standard deviation of the position measurement noise `[x, th1, th2]`, m or rad.
    pub measurement_sd: [f64; 3],
    /// Standard deviation of the unmodelled acceleration `[x, th1, th2]`, m/s^2 or rad/s^2.
    pub process_sd: [f64; 3],
}

impl Default for Config {
    fn default() -> Self {
        Self {
            description: "built-in defaults".into(),
            period_s: 0.001,
            u_max: 15.0,
            model: Params {
                joint1_viscous: 5e-4,
                joint2_viscous: 5e-4,
                joint1_coulomb: 7.5e-4,
                joint2_coulomb: 7.5e-4,
                actuator_tau: 0.017,
                ..Params::TABLE_1
            },
            stage1: Stage1Config::default(),
            stage2: Stage2Config::default(),
            stage3: Stage3Config::default(),
            supervisor: SupervisorConfig::default(),
            estimator: EstimatorConfig::default(),
            actuator: ActuatorConfig::default(),
            state_check: StateCheckConfig::default(),
            planner: PlannerConfig::default(),
            model_given: false,
        }
    }
}

impl Default for Stage1Config {
    fn default() -> Self {
        Self {
            lambda: 5.378813718891666,
            energy_target: 0.05,
            energy_band: 0.05,
            rate_band: 0.0,
            rate_hysteresis: 0.2,
            kx: 1.0,
            kv: 0.7250031188517256,
            stop_decel: 3.0,
            fade_start: 0.25,
            fade_end: 0.4,
            settle_energy: 0.5,
            settle_gain: 6.0,
            settle_energy2: 3.0,
            drain_min_cos: -0.5,
        }
    }
}

impl Default for Stage2Config {
    fn default() -> Self {
        Self {
            hold: Stage2Hold::Pfl,
            kp: 700.0,
            kd: 50.0,
            beta1: 1.0 / 6.0,
            beta2: 1.5145119543016499,
            paper_lower_law: false,
            energy_target: 0.03,
            energy_band: 0.039208998572776904,
            rate_band: 0.6658461346291873,
            rate_band_top: 1.1831567479605896,
            near_top: 0.65,
            kxi: 0.6016224404179976,
            kxi_dot: 1.5,
            tilt_max: 0.32,
            tilt_tau: 0.02,
            stop_decel: 1.0,
            fade_start: 0.1,
            fade_end: 0.15,
            retry_swings: 0,
            retry_energy_target: -0.05,
            apex_deadbeat: true,
            apex_gain0: 0.15,
            apex_gain_smoothing: 0.8,
            top_apex_margin: 0.05,
            apex_loss_smoothing: 0.5,
            apex_geometry: true,
            brake_x: 0.3,
            brake_tilt: 0.35,
        }
    }
}

impl Default for Stage3Config {
    fn default() -> Self {
        Self {
            mode: Stage3Mode::Lqr,
            q: [20.0, 5.0, 100.0, 1.0, 200.0, 1.0],
            r: 0.1,
            sliding_gain: 15.0,
            sliding_band: 15.0,
            beta3: [1.0 / 6.0, 1.0 / 6.0],
            lag_aware: false,
            q_delivered: 0.0,
            hold_r: 0.003,
            hold_after_s: 0.5,
        }
    }
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            eps1: 0.25,
            catch1_eps: 0.5,
            eps2: 0.35,
            sigma: 1.049,
            catch1_rate: 7.963124571563697,
            catch1_x: 0.35,
            catch1_stop: 0.0,
            catch1_decel: 1.5,
            catch1_energy2: 1.0,
            catch2_rate: 2.0,
            catch2_rate1: 3.0,
            catch2_horizon: 0.2,
            catch2_predicted: 0.25,
            lost1: 0.6,
            lost2: 0.4,
            guard_x: 0.49,
            guard_decel: 12.0,
            guard_feedback: true,
            guard_lag: 0.03,
            guard_release: 0.38,
            catch2_basin: 0.0,
            catch2_basin_only: false,
            lost2_basin: 0.0,
            catch2_foresight_s: 0.5,
        }
    }
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            measurement_sd: [1e-4, 1e-3, 1e-3],
            process_sd: [1.0, 30.0, 30.0],
        }
    }
}

/// A numeric key of a preset: its name, its value and its range `[lower, upper]`.
pub type KeyRange = (&'static str, f64, f64, f64);

mod ranges;
use ranges::{ACCEL, OFF};

impl Config {
    /// Every numeric key with its range, the one place they are documented: a value outside
    /// its range (or not finite) is refused naming the key. The ranges are generous (a law's
    /// accelerations up to 1000 m/s^2, gains up to 1e4 or 1e6, LQR weights up to 1e9); a
    /// gate or threshold may be set to 1e9 to mean "off".
    pub fn ranges(&self) -> Vec<KeyRange> {
        let top = [
            ("period_s", self.period_s, 1e-5, 0.05),
            ("u_max", self.u_max, 1e-2, ACCEL),
            ("actuator.lead_tau", self.actuator.lead_tau, 0.0, 1.0),
            (
                "actuator.learn_gain_s",
                self.actuator.learn_gain_s,
                0.0,
                3600.0,
            ),
            (
                "actuator.learn_lag_above",
                self.actuator.learn_lag_above,
                0.0,
                1.0,
            ),
        ];
        let p = &self.planner;
        let planner = [
            ("planner.lead_s", p.lead_s, 1e-3, 10.0),
            ("planner.horizon_s", p.horizon_s, 1e-3, 10.0),
            ("planner.hold_s", p.hold_s, 0.0, 10.0),
            ("planner.step_m", p.step_m, 1e-3, 1.0),
            ("planner.limit_m", p.limit_m, 0.0, 1.0),
            ("planner.budget", p.budget as f64, 1.0, 1e6),
        ];
        let checks = self.state_check.named().map(|(n, v)| (n, v, 1e-9, OFF));
        top.into_iter()
            .chain(self.stage1.ranges())
            .chain(self.stage2.ranges())
            .chain(self.stage3.ranges())
            .chain(self.supervisor.ranges())
            .chain(self.estimator.ranges())
            .chain(planner)
            .chain(checks)
            .collect()
    }

    /// A shipped preset by name (`default` or `paper`).
    pub fn preset(name: &str) -> Result<Self, PresetError> {
        let text = PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| PresetError::Unknown(name.to_owned()))?;
        Self::from_toml_str(text, name)
    }

    /// A shipped preset by name, or a preset file when `name_or_path` ends in `.toml`.
    pub fn load(name_or_path: &str) -> Result<Self, PresetError> {
        if name_or_path.ends_with(".toml") {
            Self::from_file(Path::new(name_or_path))
        } else {
            Self::preset(name_or_path)
        }
    }

    /// Reads a preset file: a regular file of at most
    /// [`CONFIG_LIMIT`](plant::input_file::CONFIG_LIMIT) bytes (1 MiB).
    pub fn from_file(path: &Path) -> Result<Self, PresetError> {
        let limit = plant::input_file::CONFIG_LIMIT;
        let text =
            plant::input_file::read_to_string(path, limit).map_err(|error| PresetError::Io {
                path: path.display().to_string(),
                error,
            })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// A shipped preset or preset file (as [`Config::load`]) whose model is replaced by the
    /// parameter file `model` when one is given: the rig as the controller believes it (masses,
    /// lengths, joint friction, the drive's lag and gain; keys of the plant's parameter file).
    pub fn load_with_model(name_or_path: &str, model: Option<&Path>) -> anyhow::Result<Self> {
        let mut config = Self::load(name_or_path)?;
        if let Some(path) = model {
            config.model = Params::from_file(path)?;
            config.model_given = true;
        }
        Ok(config)
    }

    /// Parses and validates a preset; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, PresetError> {
        let config: Self = toml::from_str(text).map_err(|e| PresetError::Parse {
            origin: origin.to_owned(),
            message: one_line(e.message())
                + &e.span()
                    .map(|s| format!(" (at line {})", text[..s.start].matches('\n').count() + 1))
                    .unwrap_or_default(),
        })?;
        config.validate(origin)?;
        Ok(config)
    }

    /// Refuses values the laws cannot work with: the model's (see [`Params::validate`]), any
    /// key outside its [`Config::ranges`], and thresholds out of order.
    pub fn validate(&self, origin: &str) -> Result<(), PresetError> {
        self.model.validate().map_err(|e| PresetError::Parse {
            origin: origin.to_owned(),
            message: format!("[model]: {e}"),
        })?;
        for (name, value, lower, upper) in self.ranges() {
            if !(value.is_finite() && (lower..=upper).contains(&value)) {
                return Err(PresetError::OutOfRange {
                    origin: origin.to_owned(),
                    name,
                    value,
                    lower,
                    upper,
                });
            }
        }
        self.check_order(origin)
    }

    /// Refuses fades that end before they start and rods lost inside their catch threshold.
    fn check_order(&self, origin: &str) -> Result<(), PresetError> {
        let invalid = |name, value, why| PresetError::Invalid {
            origin: origin.to_owned(),
            name,
            value,
            why,
        };
        if self.stage1.fade_end <= self.stage1.fade_start {
            let why = "it must exceed stage1.fade_start";
            return Err(invalid("stage1.fade_end", self.stage1.fade_end, why));
        }
        if self.stage2.fade_end <= self.stage2.fade_start {
            let why = "it must exceed stage2.fade_start";
            return Err(invalid("stage2.fade_end", self.stage2.fade_end, why));
        }
        let s = &self.supervisor;
        if s.lost1 <= s.eps1 || s.lost2 <= s.eps2 {
            return Err(invalid(
                "supervisor.lost1/lost2",
                s.lost1.min(s.lost2),
                "a rod must be lost only beyond its catch threshold",
            ));
        }
        Ok(())
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests;
