//! The range of every numeric key of each preset section (see [`Config::ranges`]).

use super::{
    EstimatorConfig, KeyRange, Stage1Config, Stage2Config, Stage3Config, SupervisorConfig,
};

/// The upper end of a gate or threshold's range: this large, it never acts ("off", as the
/// paper preset's gates).
pub(super) const OFF: f64 = 1e9;

/// Accelerations a law may ask for, m/s^2 (about 100 g: far beyond any drive).
pub(super) const ACCEL: f64 = 1e3;

impl Stage1Config {
    pub(super) fn ranges(&self) -> [KeyRange; 14] {
        [
            ("stage1.lambda", self.lambda, 0.0, ACCEL),
            ("stage1.energy_target", self.energy_target, -1.0, 10.0),
            ("stage1.energy_band", self.energy_band, 0.0, 10.0),
            ("stage1.rate_band", self.rate_band, 0.0, 100.0),
            ("stage1.rate_hysteresis", self.rate_hysteresis, 0.0, 100.0),
            ("stage1.kx", self.kx, 0.0, 1e4),
            ("stage1.kv", self.kv, 0.0, 1e4),
            ("stage1.stop_decel", self.stop_decel, 1e-3, ACCEL),
            ("stage1.fade_start", self.fade_start, 0.0, OFF),
            ("stage1.fade_end", self.fade_end, 0.0, 2.0 * OFF),
            ("stage1.settle_energy", self.settle_energy, 0.0, 100.0),
            ("stage1.settle_gain", self.settle_gain, 0.0, ACCEL),
            ("stage1.settle_energy2", self.settle_energy2, -2.0, 1e9),
            ("stage1.drain_min_cos", self.drain_min_cos, -1.0, 1.0),
        ]
    }
}

impl Stage2Config {
    pub(super) fn ranges(&self) -> [KeyRange; 24] {
        [
            ("stage2.kp", self.kp, 0.0, 1e6),
            ("stage2.kd", self.kd, 0.0, 1e4),
            ("stage2.beta1", self.beta1, 0.0, ACCEL),
            ("stage2.beta2", self.beta2, 0.0, ACCEL),
            ("stage2.energy_target", self.energy_target, -2.0, 10.0),
            ("stage2.energy_band", self.energy_band, 0.0, 10.0),
            ("stage2.rate_band", self.rate_band, 0.0, 100.0),
            ("stage2.rate_band_top", self.rate_band_top, 0.0, 100.0),
            ("stage2.near_top", self.near_top, 0.0, std::f64::consts::PI),
            ("stage2.kxi", self.kxi, 0.0, 1e4),
            ("stage2.kxi_dot", self.kxi_dot, 0.0, 1e4),
            // Below a right angle: the tilt is reached through tan.
            ("stage2.tilt_max", self.tilt_max, 1e-3, 1.5),
            ("stage2.tilt_tau", self.tilt_tau, 0.0, 10.0),
            ("stage2.brake_x", self.brake_x, 0.0, OFF),
            ("stage2.brake_tilt", self.brake_tilt, 1e-3, 1.5),
            ("stage2.stop_decel", self.stop_decel, 1e-3, ACCEL),
            ("stage2.fade_start", self.fade_start, 0.0, OFF),
            ("stage2.fade_end", self.fade_end, 0.0, 2.0 * OFF),
            (
                "stage2.retry_swings",
                f64::from(self.retry_swings),
                0.0,
                1e3,
            ),
            (
                "stage2.retry_energy_target",
                self.retry_energy_target,
                -2.0,
                10.0,
            ),
            // The bounds the online estimate of the same gain is held to.
            ("stage2.apex_gain0", self.apex_gain0, 0.02, 2.0),
            (
                "stage2.apex_gain_smoothing",
                self.apex_gain_smoothing,
                0.0,
                1.0,
            ),
            ("stage2.top_apex_margin", self.top_apex_margin, 0.0, 10.0),
            (
                "stage2.apex_loss_smoothing",
                self.apex_loss_smoothing,
                0.0,
                1.0,
            ),
        ]
    }
}

impl Stage3Config {
    pub(super) fn ranges(&self) -> [KeyRange; 14] {
        let q = |i: usize| (Q_NAMES[i], self.q[i], 0.0, 1e9);
        [
            q(0),
            q(1),
            q(2),
            q(3),
            q(4),
            q(5),
            ("stage3.r", self.r, 1e-9, 1e9),
            ("stage3.sliding_gain", self.sliding_gain, 0.0, ACCEL),
            ("stage3.sliding_band", self.sliding_band, 1e-6, ACCEL),
            ("stage3.beta3[0]", self.beta3[0], 0.0, ACCEL),
            ("stage3.beta3[1]", self.beta3[1], 0.0, ACCEL),
            ("stage3.q_delivered", self.q_delivered, 0.0, 1e9),
            ("stage3.hold_r", self.hold_r, 0.0, 1e9),
            ("stage3.hold_after_s", self.hold_after_s, 0.0, 3600.0),
        ]
    }
}

const Q_NAMES: [&str; 6] = [
    "stage3.q[0]",
    "stage3.q[1]",
    "stage3.q[2]",
    "stage3.q[3]",
    "stage3.q[4]",
    "stage3.q[5]",
];

impl SupervisorConfig {
    pub(super) fn ranges(&self) -> [KeyRange; 22] {
        // A gate of 1e-6 still lets something through; 0 would let nothing.
        let gate = |name, value| (name, value, 1e-6, OFF);
        [
            ("supervisor.eps1", self.eps1, 1e-6, std::f64::consts::PI),
            (
                "supervisor.catch1_eps",
                self.catch1_eps,
                0.0,
                std::f64::consts::PI,
            ),
            ("supervisor.eps2", self.eps2, 1e-6, std::f64::consts::PI),
            ("supervisor.sigma", self.sigma, 1e-6, std::f64::consts::PI),
            gate("supervisor.catch1_rate", self.catch1_rate),
            gate("supervisor.catch1_x", self.catch1_x),
            ("supervisor.catch1_stop", self.catch1_stop, 0.0, OFF),
            ("supervisor.catch1_decel", self.catch1_decel, 1e-3, ACCEL),
            ("supervisor.catch1_energy2", self.catch1_energy2, -2.0, 1e9),
            gate("supervisor.catch2_rate", self.catch2_rate),
            gate("supervisor.catch2_rate1", self.catch2_rate1),
            ("supervisor.catch2_horizon", self.catch2_horizon, 0.0, 10.0),
            gate("supervisor.catch2_predicted", self.catch2_predicted),
            gate("supervisor.lost1", self.lost1),
            gate("supervisor.lost2", self.lost2),
            gate("supervisor.guard_x", self.guard_x),
            ("supervisor.guard_decel", self.guard_decel, 1e-3, ACCEL),
            ("supervisor.guard_lag", self.guard_lag, 0.0, 1.0),
            gate("supervisor.guard_release", self.guard_release),
            ("supervisor.catch2_basin", self.catch2_basin, 0.0, OFF),
            ("supervisor.lost2_basin", self.lost2_basin, 0.0, OFF),
            (
                "supervisor.catch2_foresight_s",
                self.catch2_foresight_s,
                0.0,
                10.0,
            ),
        ]
    }
}

impl EstimatorConfig {
    pub(super) fn ranges(&self) -> [KeyRange; 6] {
        let (m, p) = (&self.measurement_sd, &self.process_sd);
        [
            ("estimator.measurement_sd[0]", m[0], 1e-12, 1e3),
            ("estimator.measurement_sd[1]", m[1], 1e-12, 1e3),
            ("estimator.measurement_sd[2]", m[2], 1e-12, 1e3),
            ("estimator.process_sd[0]", p[0], 1e-12, 1e6),
            ("estimator.process_sd[1]", p[1], 1e-12, 1e6),
            ("estimator.process_sd[2]", p[2], 1e-12, 1e6),
        ]
    }
}
