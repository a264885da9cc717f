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
//! * [`campaign`]: `bench campaign`, the in-process Monte Carlo campaigns, sharded and merged.
//! * [`calibrate`]: `bench calibrate`, excitation, identification and swing-up in one go.
//! * [`monitor`]: `bench monitor`, an observer that records a running loop to MCAP
//!   ([`mcap_record`]: the file, its channels and schemas for Foxglove; the plant's, so
//!   `plant recording --mcap` writes the same) and serves it live over the Foxglove WebSocket
//!   protocol ([`monitor::live`], `--live`, port 8765); `bench swingup`, `bench soak` and each
//!   `bench faults` case record their loop the same way.
//! * [`outputs`]: the output flags the commands share (`--json`, `--out-dir`, `--no-plots`,
//!   `--no-mcap`).
//! * [`transports`]: `bench transports`, the same loop over iceoryx2, Unix sockets, UDP and a
//!   raw shared-memory floor, by payload size, and iceoryx2 loops side by side.
//! * `bridge` (feature `bridge`): `bench bridge`, one loop across two hosts over Zenoh;
//!   `bridge_bench`: `bench bridge-bench`, that loop across a veth pair between two network
//!   namespaces, by one-way delay, beside the local loop.
//! * [`soak`]: the long real-time run: memory over time, every count, the accounting invariants.
//!
//! Each command with processes ([`swingup`], [`loop_cmd`], [`soak`], [`faults_cmd`]) is a
//! directory of the same parts: `orchestrate` starts and waits for the processes, `collect`
//! reads what they wrote, the analysis (`analyse`, or what the figures are of: `trajectory`,
//! `memory`) makes the figures from that data alone, so it has unit tests, and `render`
//! writes the tables, plots and JSON.

#[cfg(feature = "bridge")]
pub mod bridge;
#[cfg(feature = "bridge")]
pub mod bridge_bench;
pub mod calibrate;
pub mod campaign;
pub mod environment;
pub mod faults_cmd;
pub mod floor_cache;
pub mod floor_law;
pub mod floor_periodic;
pub mod floor_pingpong;
pub mod floors_cmd;
pub mod harness;
pub mod histogram_logs;
pub mod loop_cmd;
pub mod monitor;
pub mod outputs;
pub mod plot;
pub mod report;
pub mod rt;
pub mod soak;
pub mod stats;
pub mod sweep;
pub mod swingup;
pub mod transports;

/// The MCAP file of a loop's samples, its channels and schemas for Foxglove (the plant's, so
/// `plant recording --mcap` writes the same file).
pub use plant::mcap_record;

/// How a process waits for its peer's samples: the loop's own (`--wait` of both processes).
pub use plant::runtime::bus::WaitMode;
