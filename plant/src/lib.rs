//! The plant: the cart with a double inverted pendulum of Bu & Wang (2023).
//!
//! * [`model`]: parameters, equations of motion, energies, linearisation (pure).
//! * [`integrator`]: fixed-step RK4 with sub-steps (pure).
//! * [`simulator`]: the model with the rig's actuator limit and rail end stops (pure).
//! * [`backend`]: the driver seam between the runner and a plant (the simulator is one).
//! * [`bus`]: the iceoryx2 endpoints of a loop, shared with the controller process.
//! * [`runner`]: the `plant run` process loop: clock, bus I/O, and the shell around
//!   [`watchdog`] (safe state), [`misses`] (why a tick missed) and [`command_intake`] (how a
//!   command is sorted), which are pure: time is passed in, so they are unit-tested alone.
//! * [`output`]: output files opened before the run and written whole or not at all.
//! * [`timing`]: metric names, histograms and the file layout of a run (shared with the bench).
//! * [`intervals`]: the histogram interval logs, streamed about once a second.
//! * [`faults`]: the fault specification and its injector on the sensor and actuator paths.
//! * [`fault_cli`]: the fault flags of `plant run`.
//! * [`recording`]: recordings of every bus sample, for replay.
//! * [`replay`]: the replay driver and the `plant replay` / `plant recording` commands.
//! * [`rt`]: pinning, priority, memory locking and absolute-deadline sleeps.
//! * [`input_file`]: reading the files a user names, regular files within a size limit only.

pub mod fault_cli;
pub mod faults;
pub mod flags;
pub mod input_file;
pub mod integrator;
pub mod model;
pub mod rapier_plant;
pub mod recording;
pub mod replay;
pub mod simulator;

pub use model::{Model, Params, ParamsError, StateVector};
pub use simulator::{Limits, Simulator};
pub mod backend;
pub mod bus;
pub mod command_intake;
pub mod intervals;
pub mod misses;
pub mod offline;
pub mod output;
pub mod rt;
pub mod runner;
pub mod stream;
pub mod timing;
pub mod watchdog;
