//! The plant: the cart with a double inverted pendulum of Bu & Wang (2023).
//!
//! Where it sits: `bus-types` <- `plant` <- `controller` <- `bench` (`tests` use all). The
//! controller takes the model and the [`runtime`] from here (`default-features = false,
//! features = ["runtime"]`), so building it builds neither rapier nor the plant's command line.
//!
//! Always built, pure (no bus, no threads):
//! * [`model`]: parameters, equations of motion, energies, linearisation.
//! * [`integrator`]: fixed-step RK4 with sub-steps.
//! * [`simulator`]: the model with the rig's actuator limit and rail end stops.
//! * [`backend`]: the driver seam between the runner and a plant (the simulator is one).
//! * [`faults`]: the fault specification and its injector on the sensor and actuator paths.
//! * [`input_file`]: reading the files a user names, regular files within a size limit only.
//!
//! Feature `runtime`, shared by both processes: [`runtime`] (bus endpoints, process set-up,
//! flags, the run record: summaries, counters, histograms, streamed outputs) and
//! [`recording`] (recordings of every bus sample: the plant writes them, `plant replay` and
//! `controller identify` read them).
//!
//! Feature `mcap` (with `runtime`): [`mcap_record`], a loop's samples as an MCAP file with
//! Foxglove's schemas (`plant recording --mcap`, and the bench's observer).
//!
//! Feature `rapier`: [`rapier_plant`], the second plant, an independent rapier multibody.
//!
//! Feature `process` (with `runtime`, `rapier` and `mcap`), the `plant` binary:
//! * [`runner`]: the `plant run` process loop: clock, bus I/O, and the shell around
//!   [`watchdog`] (safe state), [`misses`] (why a tick missed) and [`command_intake`] (how a
//!   command is sorted), which are pure: time is passed in, so they are unit-tested alone.
//! * [`fault_cli`]: the fault flags of `plant run`.
//! * [`offline`]: `plant simulate`, an open-loop input integrated offline.
//! * [`replay`]: the replay driver and the `plant replay` / `plant recording` commands.
//!
//! `default` is `rapier` and `process`: everything.

pub mod backend;
pub mod faults;
pub mod input_file;
pub mod integrator;
pub mod model;
pub mod simulator;

#[cfg(feature = "runtime")]
pub mod recording;
#[cfg(feature = "runtime")]
pub mod runtime;

#[cfg(feature = "mcap")]
pub mod mcap_record;
#[cfg(feature = "rapier")]
pub mod rapier_plant;

#[cfg(feature = "process")]
pub mod fault_cli;
#[cfg(feature = "process")]
pub mod offline;
#[cfg(feature = "process")]
pub mod replay;
#[cfg(feature = "process")]
pub mod runner;

#[cfg(feature = "process")]
pub mod command_intake;
#[cfg(feature = "process")]
pub mod misses;
#[cfg(feature = "process")]
pub mod watchdog;

pub use model::{Model, Params, ParamsError, StateVector};
pub use simulator::{Limits, Simulator};
