//! A calibration run's law on the bus: the excitation ([`Excite`]) for a set duration, with its
//! safety stop, as a pure function of the measurement ([`ExciteRun::process`]); the process
//! loop (`runner`) does the I/O, as for the swing-up.
//!
//! The run starts at the first state it answers (its plant time is the excitation's zero). It
//! ends in one of two ways, after which every answer is `u = 0` with `SHUTDOWN`, so the plant
//! ends the run (the shipped plant publishes one more state, with `END_OF_RUN`; a driver brings
//! the rig to rest):
//! * done: the duration has passed;
//! * stopped: the cart left `|x| < CART_LIMIT_M`, or a rod came above the horizontal
//!   (`cos theta > 0`, angles from upright). The stop is final: a plant that starts over does
//!   not restart the excitation, and the process exits 1 naming what tripped.

use bus_types::{Stage, State};

use crate::answer::{self, Decision};
use crate::bus_law::BusLaw;
use crate::excite::Excite;
use crate::state_check::StateCheckConfig;
use crate::{ControlOutput, Measurement};

/// The cart stays strictly inside this, m, or the run stops.
pub const CART_LIMIT_M: f64 = 0.3;
/// The period the excitation was designed at, s (its tones and centring work at any period).
pub const PERIOD_S: f64 = 0.001;

/// What stopped a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trip {
    /// The cart reached `x`, m, at `t`, s from the start.
    Cart { t: f64, x: f64 },
    /// Rod `rod` (1 or 2) came above the horizontal at `angle`, rad from upright.
    Rod { t: f64, rod: u8, angle: f64 },
}

impl std::fmt::Display for Trip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Trip::Cart { t, x } => write!(
                f,
                "the excitation stopped at t = {t:.3} s: the cart reached x = {x:+.4} m (limit |x| < {CART_LIMIT_M} m); the run was ended so the plant brakes to rest"
            ),
            Trip::Rod { t, rod, angle } => write!(
                f,
                "the excitation stopped at t = {t:.3} s: rod {rod} came above the horizontal (theta{rod} = {angle:.3} rad from upright); the run was ended so the plant brakes to rest"
            ),
        }
    }
}

/// Where a run is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Status {
    Running,
    /// The duration passed.
    Done,
    Stopped(Trip),
}

/// The excitation over a run of `duration_s`, with its safety stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExciteRun {
    law: Excite,
    duration_s: f64,
    u_max: f64,
    /// Plant time of the first state answered, s.
    start_t: Option<f64>,
    status: Status,
}

impl ExciteRun {
    /// A run of `duration_s` whose commands stay within `u_max`, m/s^2.
    pub fn new(duration_s: f64, u_max: f64) -> Self {
        Self {
            law: Excite::default(),
            duration_s,
            u_max,
            start_t: None,
            status: Status::Running,
        }
    }

    /// Where the run is.
    pub fn status(&self) -> Status {
        self.status
    }

    /// The command for one measurement: the excitation while running, 0 once done or stopped.
    /// Only positions are read. Allocation-free.
    pub fn process(&mut self, m: &Measurement) -> ControlOutput {
        let t = m.t - *self.start_t.get_or_insert(m.t);
        if self.status == Status::Running {
            if let Some(trip) = trip(t, &m.x) {
                self.status = Status::Stopped(trip);
            } else if t >= self.duration_s {
                self.status = Status::Done;
            }
        }
        let u = match self.status {
            Status::Running => self
                .law
                .command(t, m.x[0], m.x[2], m.x[4])
                .clamp(-self.u_max, self.u_max),
            Status::Done | Status::Stopped(_) => 0.0,
        };
        ControlOutput {
            u,
            stage: Stage::Idle,
            velocities_estimated: false,
        }
    }
}

/// What trips the safety stop at `t` in state `x`, if anything.
fn trip(t: f64, x: &[f64; 6]) -> Option<Trip> {
    if x[0].abs() >= CART_LIMIT_M {
        return Some(Trip::Cart { t, x: x[0] });
    }
    for (rod, angle) in [(1, x[2]), (2, x[4])] {
        if angle.cos() > 0.0 {
            return Some(Trip::Rod { t, rod, angle });
        }
    }
    None
}

impl BusLaw for ExciteRun {
    fn state_check(&self) -> StateCheckConfig {
        StateCheckConfig::default()
    }

    fn period_s(&self) -> f64 {
        PERIOD_S
    }

    fn decide(
        &mut self,
        check: &StateCheckConfig,
        _estimate_velocities: bool,
        state: &State,
        received_ns: u64,
    ) -> Decision {
        match check.check(state, received_ns) {
            Err(refusal) => answer::refused(refusal),
            // Positions only: the rates are never read.
            Ok(()) => answer::guard(&self.process(&answer::measurement(state, true)), self.u_max),
        }
    }

    fn ends_run(&self) -> bool {
        self.status != Status::Running
    }

    fn reset(&mut self) {
        // A plant that starts over starts the excitation over, unless the run was stopped.
        if !matches!(self.status, Status::Stopped(_)) {
            *self = Self::new(self.duration_s, self.u_max);
        }
    }

    fn verdict(&self) -> Result<(), String> {
        match self.status {
            Status::Stopped(trip) => Err(trip.to_string()),
            Status::Running | Status::Done => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t: f64, x: [f64; 6]) -> Measurement {
        Measurement {
            t,
            x,
            velocities_valid: false,
        }
    }

    const HANG: [f64; 6] = plant::model::HANGING;

    #[test]
    fn it_excites_from_the_first_state_until_the_duration_then_asks_to_end() {
        let mut run = ExciteRun::new(1.0, 15.0);
        let mut law = Excite::default();
        // Plant time starts at 5 s: the excitation's clock starts at the first state.
        for k in 0..1000 {
            let t = k as f64 * 1e-3;
            let out = run.process(&at(5.0 + t, HANG));
            // The same law up to the rounding of 5 + t - 5.
            assert!(
                (out.u - law.command(t, 0.0, HANG[2], HANG[4])).abs() < 1e-9,
                "k {k}"
            );
            assert!(!run.ends_run());
        }
        assert_eq!(run.process(&at(6.0, HANG)).u, 0.0);
        assert_eq!(run.status(), Status::Done);
        assert!(run.ends_run() && run.verdict().is_ok());
    }

    #[test]
    fn the_cart_at_the_limit_or_a_rod_above_horizontal_stops_the_run_for_good() {
        let mut cart = HANG;
        cart[0] = -0.3;
        let mut rod2 = HANG;
        rod2[4] = 1.5; // just above the horizontal
        let mut rod1 = HANG;
        rod1[2] = -1.5 + std::f64::consts::TAU; // unwrapped: a turn further, still above
        for (x, what) in [(cart, "cart"), (rod2, "rod 2"), (rod1, "rod 1")] {
            let mut run = ExciteRun::new(20.0, 15.0);
            run.process(&at(0.0, HANG));
            assert_eq!(run.process(&at(0.001, x)).u, 0.0);
            assert!(matches!(run.status(), Status::Stopped(_)), "{what}");
            assert!(run.ends_run());
            let why = run.verdict().unwrap_err();
            assert!(why.contains(what) && why.contains("t = 0.001 s"), "{why}");
            // Back at rest, and the plant starting over: still stopped.
            run.reset();
            assert_eq!(run.process(&at(0.0, HANG)).u, 0.0);
            assert!(run.verdict().is_err());
        }
        // Just inside both limits: running.
        let mut near = HANG;
        near[0] = 0.299;
        near[2] = std::f64::consts::FRAC_PI_2 + 0.01;
        let mut run = ExciteRun::new(20.0, 15.0);
        run.process(&at(0.0, near));
        assert_eq!(run.status(), Status::Running);
    }

    #[test]
    fn a_refused_state_is_a_hold_and_a_good_one_a_command_within_the_limit() {
        let mut run = ExciteRun::new(20.0, 0.5);
        let mut s = State::zeroed();
        s.x = HANG;
        s.plant_time_s = 0.25;
        let check = run.state_check();
        // The excitation's first command is tiny; later ones are clamped to 0.5.
        let d = run.decide(&check, false, &s, 0);
        assert!(matches!(d, Decision::Command { .. }), "{d:?}");
        let mut later = s;
        later.plant_time_s = 1.0;
        later.x[0] = -0.2;
        let Decision::Command { u, .. } = run.decide(&check, false, &later, 0) else {
            panic!("answered");
        };
        assert_eq!(u, 0.5);
        let mut nan = s;
        nan.x[0] = f64::NAN;
        assert!(matches!(
            run.decide(&check, false, &nan, 0),
            Decision::Hold { .. }
        ));
    }
}
