//! The three-stage sign-switching swing-up controller of Bu & Wang (2023), made to work.
//!
//! Pure logic (laws, operator, supervisor, estimator) has no I/O; the process loop in
//! `runner` is a thin shell around [`Controller`].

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

/// The swing-up controller (placeholder until issue 3's laws land).
#[derive(Debug, Default)]
pub struct Controller;

impl Controller {
    /// Computes the command for one measurement. Allocation-free.
    pub fn step(&mut self, _m: &Measurement) -> ControlOutput {
        ControlOutput {
            u: 0.0,
            stage: Stage::Idle,
            velocities_estimated: false,
        }
    }
}

pub mod runner;
pub mod simulate_cli;
