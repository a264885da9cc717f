//! Streaming the plant's records to disk while the loop runs.
//!
//! The loop's thread must not allocate, lock or do I/O, so it hands every finished
//! [`TickRecord`] over a pre-allocated lock-free single-producer single-consumer ring (`rtrb`)
//! to a writer thread. The writer formats the rows, appends them in blocks of whole lines to
//! `plant-trajectory.csv` and `plant-ticks.csv` ([`crate::output::StreamFile`]), and replaces
//! `plant-summary.json` (whole, by rename) with each progress note the loop sends about once a
//! second ([`PROGRESS_INTERVAL_NS`]): counters so far, `"outcome": "running"`, no metrics (the
//! histograms stay in the loop until the end). Before a summary is written, every row the loop
//! handed over before its note is on disk, so a summary with `last_seq = S` promises rows
//! `0..S` (row `S` is complete only once its answer is applied, with the next tick).
//!
//! A full ring never stalls a real-time loop: the row is counted in `records_lost` instead.
//! The writer may allocate; it runs on its own thread.

use std::io::Write as _;
use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::Duration;

use rtrb::{Consumer, Producer, RingBuffer};

use crate::output::{OutputError, OutputFile, StreamFile};
use crate::runner::TickRecord;
use crate::timing::{self, Outcome, PlantCounters, PlantEvent, PlantSummary};

/// Rows the ring holds: 16 s at 1 kHz (about 2 MB) of room for a writer held up by the disk.
pub const RING_SLOTS: usize = 1 << 14;

/// Progress notes and events in flight; the writer takes them every few milliseconds.
const NOTE_SLOTS: usize = 64;

/// How often the loop sends its counters for the periodic summary, ns of CLOCK_MONOTONIC.
pub const PROGRESS_INTERVAL_NS: u64 = 1_000_000_000;

/// Bytes of formatted rows gathered before one append.
const BLOCK_BYTES: usize = 64 * 1024;

/// How long the writer sleeps when the rings are empty.
const IDLE: Duration = Duration::from_millis(2);

/// One finished tick record and its seq.
#[derive(Debug, Clone, Copy, Default)]
pub struct Row {
    pub seq: u64,
    pub record: TickRecord,
}

/// The loop's counters at one moment, for the periodic summary.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    pub counters: PlantCounters,
    /// Seq of the newest published state.
    pub seq: u64,
    /// That state.
    pub x: [f64; 6],
    pub started_ns: u64,
    pub now_ns: u64,
}

// Not boxed: a box would allocate on the loop's thread; the ring holds only 64 of them.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
enum Note {
    Progress(Progress),
    Event(PlantEvent),
}

/// The loop's end of the rings. Every method is wait-free and allocation-free.
pub struct StreamTx {
    rows: Producer<Row>,
    notes: Producer<Note>,
    next_progress_ns: u64,
}

impl std::fmt::Debug for StreamTx {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamTx")
            .field("free_slots", &self.rows.slots())
            .finish_non_exhaustive()
    }
}

impl StreamTx {
    /// Hands a row over; false when the ring is full (the row is not taken).
    #[inline]
    pub fn push_row(&mut self, row: Row) -> bool {
        self.rows.push(row).is_ok()
    }

    /// The writer thread is gone (it panicked): nothing will drain the ring again.
    #[inline]
    pub fn writer_gone(&self) -> bool {
        self.rows.is_abandoned()
    }

    /// A progress note is due at `now_ns`.
    #[inline]
    pub fn progress_due(&self, now_ns: u64) -> bool {
        now_ns >= self.next_progress_ns
    }

    /// Sends a progress note (dropped when the notes are full: the next one supersedes it).
    pub fn push_progress(&mut self, progress: Progress) {
        self.next_progress_ns = progress.now_ns + PROGRESS_INTERVAL_NS;
        let _ = self.notes.push(Note::Progress(progress));
    }

    /// Sends an event for the periodic summary (the final summary has them all regardless).
    pub fn push_event(&mut self, event: PlantEvent) {
        let _ = self.notes.push(Note::Event(event));
    }
}

/// Where the writer puts what it is handed.
#[derive(Debug)]
pub struct StreamFiles {
    pub trajectory: StreamFile,
    pub ticks: StreamFile,
    /// `plant-summary.json`, replaced by each periodic summary.
    pub summary: PathBuf,
}

/// The writer thread; [`Writer::finish`] waits for it once the [`StreamTx`] is dropped.
#[derive(Debug)]
pub struct Writer {
    thread: JoinHandle<Vec<OutputError>>,
}

impl Writer {
    /// Waits until the writer has drained the rings (the [`StreamTx`] must be gone) and
    /// synced the files; returns the failures of the CSV files.
    pub fn finish(self) -> Vec<OutputError> {
        self.thread.join().unwrap_or_default()
    }
}

/// Starts the writer. `template` is the summary as it stands before the run (the fields that
/// do not change); `dt` the integration step. The rings are allocated and their pages touched
/// here, before the loop.
pub fn start(
    files: StreamFiles,
    template: PlantSummary,
    dt: f64,
) -> std::io::Result<(StreamTx, Writer)> {
    let (mut rows_tx, mut rows_rx) = RingBuffer::<Row>::new(RING_SLOTS);
    // Fill and empty the ring once: its memory is touched now, not by the loop's first laps.
    while rows_tx.push(Row::default()).is_ok() {}
    while rows_rx.pop().is_ok() {}
    let (notes_tx, notes_rx) = RingBuffer::<Note>::new(NOTE_SLOTS);
    let thread = std::thread::Builder::new()
        .name("plant-writer".to_owned())
        .spawn(move || write_all(rows_rx, notes_rx, files, template, dt))?;
    let tx = StreamTx {
        rows: rows_tx,
        notes: notes_tx,
        next_progress_ns: 0,
    };
    Ok((tx, Writer { thread }))
}

/// One CSV file and the block of rows not yet appended to it.
struct Sink {
    file: StreamFile,
    block: Vec<u8>,
    /// The first failure; after it the file is left alone (the run goes on).
    error: Option<OutputError>,
}

impl Sink {
    fn new(file: StreamFile, header: &str) -> Self {
        let mut block = Vec::with_capacity(2 * BLOCK_BYTES);
        let _ = writeln!(block, "{header}");
        Self {
            file,
            block,
            error: None,
        }
    }

    fn flush(&mut self) {
        if !self.block.is_empty() && self.error.is_none() {
            self.error = self.file.append(&self.block).err();
        }
        self.block.clear();
    }

    fn flush_if_full(&mut self) {
        if self.block.len() >= BLOCK_BYTES {
            self.flush();
        }
    }

    fn finish(mut self) -> Option<OutputError> {
        self.flush();
        if self.error.is_none() {
            self.error = self.file.finish().err();
        }
        self.error
    }
}

/// The writer thread's whole life: drain, format, append, summarise, until the loop's end of
/// both rings is gone.
fn write_all(
    mut rows: Consumer<Row>,
    mut notes: Consumer<Note>,
    files: StreamFiles,
    mut summary: PlantSummary,
    dt: f64,
) -> Vec<OutputError> {
    let mut traj = Sink::new(files.trajectory, timing::TRAJECTORY_HEADER);
    let mut ticks = Sink::new(files.ticks, timing::TICKS_HEADER);
    // The headers at once: the files are readable CSV from the first moment.
    traj.flush();
    ticks.flush();
    summary.metrics.clear();
    let mut summary_failed = false;
    loop {
        // Checked before draining: whatever was pushed before the drop is drained below.
        let done = rows.is_abandoned() && notes.is_abandoned();
        let mut busy = drain(&mut rows, &mut traj, &mut ticks, dt);
        while let Ok(note) = notes.pop() {
            busy = true;
            match note {
                Note::Event(e) => summary.events.push(e),
                Note::Progress(p) => {
                    // Every row handed over before the note goes to disk before the summary.
                    drain(&mut rows, &mut traj, &mut ticks, dt);
                    traj.flush();
                    ticks.flush();
                    update(&mut summary, &p, dt);
                    let written = OutputFile::create_tagged(&files.summary, ".running")
                        .and_then(|f| f.write(|w| timing::write_json_to(w, &summary)));
                    if let Err(e) = written
                        && !std::mem::replace(&mut summary_failed, true)
                    {
                        // The final summary reports its own failure; this one only informs.
                        eprintln!("plant: periodic summary: {e}");
                    }
                }
            }
        }
        if done {
            break;
        }
        if !busy {
            std::thread::sleep(IDLE);
        }
    }
    [traj.finish(), ticks.finish()]
        .into_iter()
        .flatten()
        .collect()
}

/// Formats every row waiting; true when there was one.
fn drain(rows: &mut Consumer<Row>, traj: &mut Sink, ticks: &mut Sink, dt: f64) -> bool {
    let mut any = false;
    while let Ok(row) = rows.pop() {
        any = true;
        trajectory_row(&mut traj.block, row.seq, dt, &row.record);
        ticks_row(&mut ticks.block, row.seq, &row.record);
        traj.flush_if_full();
        ticks.flush_if_full();
    }
    any
}

fn update(summary: &mut PlantSummary, p: &Progress, dt: f64) {
    summary.run.outcome = Outcome::Running;
    summary.run.started_ns = p.started_ns;
    summary.run.ended_ns = p.now_ns;
    summary.counters = p.counters;
    summary.last_seq = p.seq;
    summary.plant_time_s = p.seq as f64 * dt;
    summary.final_state = p.x;
    let elapsed_s = p.now_ns.saturating_sub(p.started_ns) as f64 / 1e9;
    summary.steps_per_s = if elapsed_s > 0.0 {
        p.counters.ticks as f64 / elapsed_s
    } else {
        0.0
    };
}

/// One row of the trajectory CSV ([`timing::TRAJECTORY_HEADER`]).
pub fn trajectory_row(out: &mut Vec<u8>, seq: u64, dt: f64, r: &TickRecord) {
    let t = seq as f64 * dt;
    let [x, xd, t1, t1d, t2, t2d] = r.x;
    // Debug formatting: shortest round-trip digits, with an exponent for tiny values.
    let _ = writeln!(
        out,
        "{t:?},{x:?},{xd:?},{t1:?},{t1d:?},{t2:?},{t2d:?},{:?},{}",
        r.u, r.stage
    );
}

/// One row of the per-tick timing CSV ([`timing::TICKS_HEADER`]).
pub fn ticks_row(out: &mut Vec<u8>, seq: u64, r: &TickRecord) {
    let cseq = r.command_seq.map_or(-1, |s| s as i64);
    let _ = writeln!(
        out,
        "{seq},{},{},{},{},{cseq},{}",
        r.deadline_ns, r.wake_ns, r.published_ns, r.command_received_ns, r.flags
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn complete_lines_leave_out_a_cut_last_line() {
        let text = "h\n1,2\n3,";
        assert_eq!(
            timing::complete_lines(text).collect::<Vec<_>>(),
            ["h", "1,2"]
        );
        assert_eq!(timing::complete_lines("h\n").count(), 1);
        assert_eq!(timing::complete_lines("h").count(), 0);
    }

    #[test]
    fn rows_are_whole_lines() {
        let mut out = Vec::new();
        let r = TickRecord::default();
        trajectory_row(&mut out, 3, 0.001, &r);
        ticks_row(&mut out, 3, &r);
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0].split(',').count(), 9);
        assert_eq!(lines[1], "3,0,0,0,0,-1,0");
        assert!(text.ends_with('\n'));
    }
}
