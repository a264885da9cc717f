//! The driver seam: what the plant runner needs from a plant, simulated or real.
//!
//! In the spirit of ros2_control's hardware interface: the runner owns the clock, the bus, the
//! watchdog, the safe state and the timing records; a [`Backend`] only reads the state, takes
//! the command, and reports its health. The simulator is one backend; a hardware driver, a
//! second physics engine or a replay of a recording are others.
//!
//! Per tick the runner calls `write(u)` then `advance(dt)` then `read()`. A simulated backend
//! integrates in `advance`; a hardware backend sends `u` in `write` and lets time pass by itself
//! (`advance` does nothing), which is why only simulated backends support lockstep.
//! Every method is called in the steady-state loop and must not allocate or block.

use bus_types::StateFlags;

use crate::model::StateVector;
use crate::simulator::{Limits, Simulator};

/// The plants this crate can run (`--backend` of `plant run` and `plant simulate`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "runtime", derive(clap::ValueEnum))]
pub enum BackendKind {
    /// Our equations of motion, integrated by RK4.
    Sim,
    /// The cart and rods as a rapier multibody: an independent engine.
    Rapier,
}

/// Static facts about a backend.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackendInfo {
    /// Short name for summaries (`simulator`, ...).
    pub name: &'static str,
    /// Time is simulated: [`Backend::advance`] integrates, so lockstep is possible.
    pub simulated: bool,
    /// The backend measures velocities (else the controller estimates them).
    pub velocities_measured: bool,
    /// Rail and actuator limits.
    pub limits: Limits,
}

impl BackendInfo {
    /// A simulated plant that measures its velocities.
    pub const fn simulated(name: &'static str, limits: Limits) -> Self {
        Self {
            name,
            simulated: true,
            velocities_measured: true,
            limits,
        }
    }
}

/// One reading of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reading {
    /// `[x, x_dot, th1, th1_dot, th2, th2_dot]`; velocities meaningless unless measured.
    pub x: [f64; 6],
    /// [`StateFlags`] bits the backend owns (RAIL_END_STOP, ACTUATOR_SATURATED, ...).
    pub flags: u32,
}

impl Reading {
    /// A simulated plant's reading: measured velocities, and the end-stop and saturation
    /// flags from its own record.
    pub fn simulated(x: [f64; 6], end_stop_hits: u64, saturated: bool) -> Self {
        let mut flags = StateFlags::VELOCITIES_VALID | StateFlags::SIMULATED;
        if end_stop_hits > 0 {
            flags |= StateFlags::RAIL_END_STOP;
        }
        if saturated {
            flags |= StateFlags::ACTUATOR_SATURATED;
        }
        Self { x, flags }
    }
}

/// Health of the plant behind the backend.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Health {
    /// The backend can keep running.
    pub ok: bool,
    /// End-stop hits so far.
    pub end_stop_hits: u64,
    /// Why it is not ok, if it is not.
    pub fault: Option<&'static str>,
}

/// A plant behind the runner.
pub trait Backend {
    /// Static facts.
    fn info(&self) -> BackendInfo;
    /// The current state.
    fn read(&mut self) -> Reading;
    /// Takes the cart acceleration to hold until the next `write`, m/s^2 (already checked to be
    /// finite by the runner; clamping to the actuator limit is the backend's job).
    fn write(&mut self, u: f64);
    /// Lets `dt` seconds of plant time pass (simulated backends integrate; hardware does nothing).
    fn advance(&mut self, dt: f64);
    /// Health.
    fn health(&self) -> Health;

    /// Adds `rate` rad/s to rod 1's or rod 2's angular rate (fault injection: a kick). Returns
    /// false when the backend cannot do that (hardware).
    fn inject_impulse(&mut self, rod: usize, rate: f64) -> bool {
        let _ = (rod, rate);
        false
    }

    /// The command of the safe state: brake the cart to rest inside the rail. Dead-beat on the
    /// cart velocity (the input is the cart acceleration), limited to the actuator limit, so the
    /// cart stops in `|v| / u_max` s and then stays put. A hardware driver with its own brake
    /// overrides this.
    fn safe_state_command(&self, reading: &Reading, dt: f64) -> f64 {
        let u_max = self.info().limits.u_max;
        (-reading.x[1] / dt).clamp(-u_max, u_max)
    }
}

/// The simulator as a backend.
#[derive(Debug, Clone)]
pub struct SimBackend {
    sim: Simulator,
    u: f64,
    saturated: bool,
}

impl SimBackend {
    /// Wraps `sim`.
    pub fn new(sim: Simulator) -> Self {
        Self {
            sim,
            u: 0.0,
            saturated: false,
        }
    }

    /// The simulator.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// The simulator, for fault injection (kicks).
    pub fn simulator_mut(&mut self) -> &mut Simulator {
        &mut self.sim
    }
}

fn to_array(s: &StateVector) -> [f64; 6] {
    [s[0], s[1], s[2], s[3], s[4], s[5]]
}

impl Backend for SimBackend {
    fn info(&self) -> BackendInfo {
        BackendInfo::simulated("simulator", *self.sim.limits())
    }

    fn read(&mut self) -> Reading {
        Reading::simulated(
            to_array(self.sim.state()),
            self.sim.end_stop_hits(),
            self.saturated,
        )
    }

    fn write(&mut self, u: f64) {
        self.u = u;
    }

    fn advance(&mut self, dt: f64) {
        self.saturated = self.sim.step(self.u, dt).saturated;
    }

    fn inject_impulse(&mut self, rod: usize, rate: f64) -> bool {
        self.sim.kick(rod, rate);
        true
    }

    /// Dead-beat on an ideal actuator; behind a lag `tau` a proportional brake with time
    /// constant `2.5 tau` instead (damping ratio 0.79 with the lag; dead-beat through a lag rings).
    fn safe_state_command(&self, reading: &Reading, dt: f64) -> f64 {
        let u_max = self.sim.limits().u_max;
        let horizon = dt.max(2.5 * self.sim.model().params().actuator_tau);
        (-reading.x[1] / horizon).clamp(-u_max, u_max)
    }

    fn health(&self) -> Health {
        let state_finite = self.sim.state().iter().all(|v| v.is_finite());
        Health {
            ok: state_finite,
            end_stop_hits: self.sim.end_stop_hits(),
            fault: (!state_finite).then_some("simulated state is not finite"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Model, Params};

    fn backend(initial: [f64; 6]) -> SimBackend {
        SimBackend::new(Simulator::new(
            Model::new(Params::default()),
            Limits::default(),
            4,
            StateVector::from_row_slice(&initial),
        ))
    }

    #[test]
    fn safe_state_brakes_the_cart_to_rest() {
        let dt = 0.001;
        let mut b = backend([0.0, 1.2, 0.1, 0.0, 0.1, 0.0]);
        for _ in 0..200 {
            let r = b.read();
            let u = b.safe_state_command(&r, dt);
            b.write(u);
            b.advance(dt);
        }
        let r = b.read();
        assert!(r.x[1].abs() < 1e-9, "cart still moving: {}", r.x[1]);
        assert!(r.x[0].abs() < Limits::default().rail_half_length);
    }

    #[test]
    fn safe_state_brakes_a_cart_behind_a_lagging_actuator_without_ringing() {
        let dt = 0.001;
        let params = Params {
            actuator_tau: 0.02,
            actuator_gain: 0.8,
            ..Params::default()
        };
        let mut b = SimBackend::new(Simulator::new(
            Model::new(params),
            Limits::default(),
            4,
            StateVector::from_row_slice(&[0.0, 1.2, 0.1, 0.0, 0.1, 0.0]),
        ));
        let mut sign_changes = 0;
        let mut last = 0.0f64;
        for _ in 0..1000 {
            let r = b.read();
            let u = b.safe_state_command(&r, dt);
            if u.abs() > 0.01 {
                if u * last < 0.0 {
                    sign_changes += 1;
                }
                last = u;
            }
            b.write(u);
            b.advance(dt);
        }
        let r = b.read();
        assert!(r.x[1].abs() < 1e-6, "cart still moving: {}", r.x[1]);
        assert!(
            sign_changes <= 2,
            "the brake rang: {sign_changes} sign changes"
        );
    }

    #[test]
    fn saturation_is_reported_in_the_flags() {
        let mut b = backend(crate::model::HANGING);
        b.write(100.0);
        b.advance(0.001);
        assert_ne!(b.read().flags & StateFlags::ACTUATOR_SATURATED, 0);
        assert_ne!(b.read().flags & StateFlags::VELOCITIES_VALID, 0);
    }
}
