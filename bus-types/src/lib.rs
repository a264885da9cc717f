//! The wire contract between a plant (simulator or hardware driver) and the controller.
//!
//! Everything that crosses the bus is defined here and nowhere else: the sample types, the
//! contract version, the service names and the units and sign conventions. There is no logic
//! in this crate beyond deriving names; a driver author can implement the contract from this
//! file and `README.md` alone.
//!
//! Where it sits: `bus-types` <- `plant` <- `controller` <- `bench` (`tests` use all). This
//! crate depends on none of them; every other crate of the workspace depends on it.
//!
//! # Units and sign conventions (the single source of truth)
//!
//! * SI units throughout: metres, seconds, radians, m/s, rad/s, m/s^2. Timestamps are
//!   nanoseconds of `CLOCK_MONOTONIC` (one clock domain for both processes on one machine).
//! * The state vector is `[x, x_dot, theta1, theta1_dot, theta2, theta2_dot]`
//!   (see [`StateIndex`]).
//! * `x` is the cart position on the rail, positive to the right, 0 at the rail centre.
//! * `theta1`, `theta2` are the absolute angles of rod 1 (lower) and rod 2 (upper) measured
//!   from upright: 0 is upright, +-pi is hanging. They are not wrapped on the bus.
//! * Sign (the paper's convention, Bu & Wang 2023, Fig. 3): the centre of mass of rod 1 sits at
//!   `(x - l1 sin theta1, l1 cos theta1)`, so a positive cart acceleration tilts the rods towards
//!   positive angles.
//! * The command `u` is the cart acceleration `x_ddot` in m/s^2 (the paper's eq. 9), positive to
//!   the right.

#![forbid(unsafe_code)]

mod names;
mod samples;

pub use names::{LoopName, LoopNameError, ServiceNames};
pub use samples::{Command, CommandFlags, HoldReason, Stage, State, StateFlags, StateIndex};

/// Version of this contract. Both sides refuse samples carrying another version.
///
/// Bump it on any change to the layout or meaning of [`State`] or [`Command`]. Version 2: the
/// command's reserved word became [`Command::hold_reason`].
pub const CONTRACT_VERSION: u32 = 2;

/// Number of entries in the state vector.
pub const STATE_DIM: usize = 6;

/// Nanoseconds in one second, for the timestamp fields.
pub const NANOS_PER_SECOND: u64 = 1_000_000_000;
