//! The benchmark harness and the one-command demo.
//!
//! Where it sits: `bus-types` <- `plant` <- `controller` <- `bench` (`tests` use all). It spawns
//! the `plant` and `controller` binaries and reads their run record through `plant::runtime`.
//!
//! * [`floor_periodic`], [`floor_pingpong`]: the floors every figure is reported against.
//! * [`environment`]: what the figures were measured on.
//! * [`histogram_logs`]: both processes' histogram logs of a run, read back.
//! * [`stats`]: percentile summaries; [`report`]: the JSON report and the terminal table;
//!   [`plot`]: PNG plots.
//! * [`harness`]: the binaries, private iceoryx2 namespaces, reaped processes, the launcher
//!   of a loop's two processes and the watch on its states; the process tests use it too.
//! * [`calibrate`]: `bench calibrate`, excitation, identification and swing-up in one go.
//! * [`monitor`]: `bench monitor`, an observer that records a running loop to MCAP
//!   ([`mcap_record`]: the file, its channels and schemas for Foxglove).
//! * `bridge` (feature `bridge`): `bench bridge`, one loop across two hosts over Zenoh.
//! * [`soak`]: the long real-time run: memory over time, every count, the accounting invariants.
//!
//! Each command with processes ([`swingup`], [`loop_cmd`], [`soak`], [`faults_cmd`]) is a
//! directory of the same parts: `orchestrate` starts and waits for the processes, `collect`
//! reads what they wrote, the analysis (`analyse`, or what the figures are of: `trajectory`,
//! `memory`) makes the figures from that data alone, so it has unit tests, and `render`
//! writes the tables, plots and JSON.

#[cfg(feature = "bridge")]
pub mod bridge;
pub mod calibrate;
pub mod environment;
pub mod faults_cmd;
pub mod floor_periodic;
pub mod floor_pingpong;
pub mod floors_cmd;
pub mod harness;
pub mod histogram_logs;
pub mod loop_cmd;
pub mod mcap_record;
pub mod monitor;
pub mod plot;
pub mod report;
pub mod rt;
pub mod soak;
pub mod stats;
pub mod sweep;
pub mod swingup;

/// How a process waits for its peer's samples: the loop's own (`--wait` of both processes).
pub use plant::runtime::bus::WaitMode;
