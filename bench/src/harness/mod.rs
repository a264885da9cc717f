//! The one harness of the bench commands and the process tests (`tests/` imports it):
//!
//! * [`binaries`]: the workspace's binaries in the running executable's profile directory,
//!   built first when stale;
//! * [`namespace`]: a private iceoryx2 namespace (prefix and owner-only root), removed on drop;
//! * [`reaper`]: spawned processes killed and reaped on drop (never a zombie), stderr kept;
//! * [`launcher`]: a loop's plant and controller started with typed options, waited for with
//!   a timeout;
//! * [`watch`]: the loop's states seen through the bus code's observer ([`plant::runtime::bus::Observer`]).

pub mod binaries;
pub mod launcher;
pub mod namespace;
pub mod reaper;
pub mod watch;

pub use binaries::{Binaries, Build};
pub use launcher::{ControllerOptions, Launcher, Loop, LoopFlags, Options, PlantOptions};
pub use namespace::Namespace;
pub use reaper::Reaped;
pub use watch::StateWatch;
