//! The runtime both processes share (feature `runtime`): the plant process and the controller
//! process import it from here, and the bench and the tests read the run record through it.
//!
//! * [`bus`]: the iceoryx2 endpoints of a loop and their QoS, the wait modes, the bus's files,
//!   the shutdown flag.
//! * [`observer`]: extra subscribers of a loop's samples (watches, recorders) that never
//!   publish.
//! * [`clock`]: how plant time advances (`--clock`).
//! * [`rt`]: process set-up (pinning, priority, memory locking) and absolute-deadline sleeps.
//! * [`flags`]: the command-line parsers and ranges both processes' flags use.
//! * [`timing`]: the run record: metric names, histograms, percentiles and the file layout of
//!   a run; [`summary`]: the summaries (outcome, counters, events) and their JSON.
//! * [`intervals`]: the histogram interval logs, streamed about once a second.
//! * [`stream`]: the writer threads that stream records and summaries while the loop runs.
//! * [`output`]: output files opened before the run and written whole or not at all.
//!
//! Files a user names (parameters, presets, fault specifications) are read through
//! [`crate::input_file`], which the model needs too and so lives outside this module.

pub mod bus;
pub mod clock;
pub mod flags;
pub mod intervals;
pub mod observer;
pub mod output;
pub mod rt;
pub mod stream;
pub mod summary;
pub mod timing;
