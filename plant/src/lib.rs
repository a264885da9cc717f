//! The plant: the cart with a double inverted pendulum of Bu & Wang (2023).
//!
//! * [`model`]: parameters, equations of motion, energies, linearisation (pure).
//! * [`integrator`]: fixed-step RK4 with sub-steps (pure).
//! * [`simulator`]: the model with the rig's actuator limit and rail end stops (pure).

pub mod integrator;
pub mod model;
pub mod simulator;

pub use model::{Model, Params, ParamsError, StateVector};
pub use simulator::{Limits, Simulator};
pub mod offline;
pub mod runner;
pub mod timing;
