//! Streaming the plant's records to disk while the loop runs.
//!
//! The loop's thread must not allocate, lock or do I/O, so it hands every finished
//! [`TickRecord`] over a pre-allocated lock-free single-producer single-consumer ring (`rtrb`)
//! to a writer thread. The writer formats the rows, appends them in blocks of whole lines to
//! `plant-trajectory.csv` and `plant-ticks.csv` ([`crate::runtime::output::StreamFile`]), and
//! replaces `plant-summary.json` (whole, by rename) with each progress note the loop sends about
//! once a second ([`PROGRESS_INTERVAL_NS`]): counters so far, `"outcome": "running"`, no metrics
//! (the whole-run histograms stay in the loop until the end). It also appends the histogram
//! intervals the loop hands over to `plant-histograms.hlog` ([`crate::runtime::intervals`]). Before
//! a summary is written, every row and interval the loop handed over before its note is on disk,
//! so a summary with `last_seq = S` promises rows `0..S` (row `S` is complete only once its
//! answer is applied, with the next tick).
//!
//! A full ring never stalls a real-time loop: the row is counted in `records_lost` instead.
//! The writer may allocate; it runs on its own thread.
//!
//! The periodic summary's pieces are generic, for a process that streams only its summary and
//! histogram log (the controller): [`NoteTx`] paces the loop's snapshots, [`PeriodicSummary`]
//! replaces the file, and [`start_summary_writer`] runs a writer thread around both and the log.

use std::io::Write as _;
use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::Duration;

use bus_types::Stage;
use rtrb::{Consumer, Producer, RingBuffer};
use serde::Serialize;

use crate::runtime::intervals::{self, IntervalLog, IntervalTx};
use crate::runtime::output::{OutputError, OutputFile, StreamFile};
use crate::runtime::timing::{self, Outcome, PlantCounters, PlantEvent, PlantSummary, Role};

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

/// Snapshots in flight to a summary-only writer: it keeps only the newest anyway.
const SUMMARY_SLOTS: usize = 4;

/// How long a summary-only writer sleeps when its ring is empty: a snapshot comes once a
/// second, so waking often would only take CPU from the loop.
const SUMMARY_IDLE: Duration = Duration::from_millis(20);

/// What the plant records per published state (streamed to the CSV files by
/// this module's writer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    pub x: [f64; 6],
    /// The command applied over `[k dt, (k+1) dt]` (for the last state: its answer, not applied;
    /// NaN when it never came).
    pub u: f64,
    pub stage: u32,
    pub flags: u32,
    pub deadline_ns: u64,
    pub wake_ns: u64,
    pub published_ns: u64,
    pub command_received_ns: u64,
    /// The controller's own stamps on that command: when it took this state off the bus, and
    /// when it handed the command to the bus (0 when no command answered).
    pub state_received_ns: u64,
    pub command_published_ns: u64,
    /// Seq of the command answering this state, if it came in time.
    pub command_seq: Option<u64>,
    /// The in-loop floor's round trip in this period (`--probe-floor`), ns; 0 when none was
    /// measured.
    pub probe_round_trip_ns: u64,
    /// The same ping's legs (0 when no echo came): when the plant sent it, and the
    /// controller's stamps on its echo (when it took the ping, when it sent the echo).
    pub probe_published_ns: u64,
    pub probe_received_ns: u64,
    pub probe_echoed_ns: u64,
}

impl Default for TickRecord {
    fn default() -> Self {
        Self {
            x: [0.0; 6],
            u: f64::NAN,
            stage: Stage::Idle as u32,
            flags: 0,
            deadline_ns: 0,
            wake_ns: 0,
            published_ns: 0,
            command_received_ns: 0,
            state_received_ns: 0,
            command_published_ns: 0,
            command_seq: None,
            probe_round_trip_ns: 0,
            probe_published_ns: 0,
            probe_received_ns: 0,
            probe_echoed_ns: 0,
        }
    }
}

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

/// The loop's end of a ring of notes for a periodic summary, and when the next snapshot is
/// due. Every method is wait-free and allocation-free.
pub struct NoteTx<N> {
    notes: Producer<N>,
    next_due_ns: u64,
}

impl<N> std::fmt::Debug for NoteTx<N> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NoteTx")
            .field("next_due_ns", &self.next_due_ns)
            .finish_non_exhaustive()
    }
}

impl<N> NoteTx<N> {
    fn new(notes: Producer<N>) -> Self {
        // Due at once: the first snapshot goes out with the loop's first lap.
        Self {
            notes,
            next_due_ns: 0,
        }
    }

    /// A snapshot is due at `now_ns`.
    #[inline]
    pub fn due(&self, now_ns: u64) -> bool {
        now_ns >= self.next_due_ns
    }

    /// Sends the snapshot taken at `now_ns`; the next is due [`PROGRESS_INTERVAL_NS`] later.
    /// Dropped when the ring is full: the next one supersedes it.
    #[inline]
    pub fn push_due(&mut self, now_ns: u64, note: N) {
        self.next_due_ns = now_ns + PROGRESS_INTERVAL_NS;
        let _ = self.notes.push(note);
    }

    /// Sends a note outside the schedule (dropped when the ring is full).
    #[inline]
    pub fn push(&mut self, note: N) {
        let _ = self.notes.push(note);
    }
}

/// The loop's end of the rings. Every method is wait-free and allocation-free.
pub struct StreamTx {
    rows: Producer<Row>,
    notes: NoteTx<Note>,
    /// The loop's end of `plant-histograms.hlog`, until the loop's recorder takes it.
    intervals: Option<IntervalTx>,
}

impl std::fmt::Debug for StreamTx {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamTx")
            .field("free_slots", &self.rows.slots())
            .finish_non_exhaustive()
    }
}

impl StreamTx {
    /// The loop's end of the histogram interval log (for [`timing::Recorder::attach_intervals`]);
    /// `None` once taken.
    pub fn take_intervals(&mut self) -> Option<IntervalTx> {
        self.intervals.take()
    }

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
        self.notes.due(now_ns)
    }

    /// Sends a progress note (dropped when the notes are full: the next one supersedes it).
    pub fn push_progress(&mut self, progress: Progress) {
        self.notes
            .push_due(progress.now_ns, Note::Progress(progress));
    }

    /// Sends an event for the periodic summary (the final summary has them all regardless).
    pub fn push_event(&mut self, event: PlantEvent) {
        self.notes.push(Note::Event(event));
    }
}

/// A summary replaced whole (by rename) each time the writer has news; the final summary,
/// written at the end by the process itself, replaces it last.
#[derive(Debug)]
pub struct PeriodicSummary<S> {
    path: PathBuf,
    /// The summary as it will be written next.
    pub summary: S,
    /// Names the process in the one message a failure prints.
    who: &'static str,
    failed: bool,
}

impl<S: Serialize> PeriodicSummary<S> {
    pub fn new(path: PathBuf, summary: S, who: &'static str) -> Self {
        Self {
            path,
            summary,
            who,
            failed: false,
        }
    }

    /// Replaces the file with [`PeriodicSummary::summary`]. A failure is printed once and
    /// otherwise ignored: the final summary reports its own; this one only informs.
    pub fn write(&mut self) {
        // Tagged: the final summary's temporary file may be open beside this one.
        let written = OutputFile::create_tagged(&self.path, ".running")
            .and_then(|f| f.write(|w| timing::write_json_to(w, &self.summary)));
        if let Err(e) = written
            && !std::mem::replace(&mut self.failed, true)
        {
            eprintln!("{}: periodic summary: {e}", self.who);
        }
    }
}

/// Starts a writer thread that keeps the summary at `path` current and, with `log`, appends
/// the loop's histogram intervals to that log: each snapshot `P` the loop sends through the returned
/// [`NoteTx`] is folded into `template` by `update`, and the result replaces the file. Dropping
/// the [`NoteTx`] (and finishing the log's [`IntervalTx`]) ends the thread, after what was
/// already sent; `who` names its thread and messages.
pub fn start_summary_writer<S, P>(
    who: &'static str,
    path: PathBuf,
    template: S,
    mut log: Option<IntervalLog>,
    mut update: impl FnMut(&mut S, &P) + Send + 'static,
) -> std::io::Result<(NoteTx<P>, Writer)>
where
    S: Serialize + Send + 'static,
    P: Send + 'static,
{
    let (tx, mut rx) = RingBuffer::<P>::new(SUMMARY_SLOTS);
    let mut out = PeriodicSummary::new(path, template, who);
    let thread = std::thread::Builder::new()
        .name(format!("{who}-writer"))
        .spawn(move || {
            crate::runtime::rt::demote_current_thread();
            loop {
                // Checked before draining: whatever was pushed before the drop is drained below.
                let done = rx.is_abandoned() && log.as_ref().is_none_or(IntervalLog::closed);
                let mut newest = None;
                while let Ok(p) = rx.pop() {
                    newest = Some(p);
                }
                // The intervals sent before the snapshot go to disk before its summary.
                if let Some(log) = &mut log {
                    log.drain();
                }
                if let Some(p) = newest {
                    update(&mut out.summary, &p);
                    out.write();
                }
                if done {
                    return log.and_then(IntervalLog::finish).into_iter().collect();
                }
                std::thread::sleep(SUMMARY_IDLE);
            }
        })?;
    Ok((NoteTx::new(tx), Writer { thread }))
}

/// Where the writer puts what it is handed.
#[derive(Debug)]
pub struct StreamFiles {
    pub trajectory: StreamFile,
    pub ticks: StreamFile,
    /// `plant-histograms.hlog`, one interval per metric appended about once a second.
    pub histograms: StreamFile,
    /// `plant-summary.json`, replaced by each periodic summary.
    pub summary: PathBuf,
}

/// The writer thread; [`Writer::finish`] waits for it once the loop's end ([`StreamTx`], or
/// the [`NoteTx`] of [`start_summary_writer`]) is dropped.
#[derive(Debug)]
pub struct Writer {
    thread: JoinHandle<Vec<OutputError>>,
}

impl Writer {
    /// Waits until the writer has drained the rings (the loop's end must be gone) and synced
    /// the files; returns the failures of the streamed files (CSV rows, the histogram log).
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
    let (intervals_tx, log) = intervals::channel(files.histograms, Role::Plant);
    let csv = CsvFiles {
        trajectory: files.trajectory,
        ticks: files.ticks,
        summary: files.summary,
    };
    let thread = std::thread::Builder::new()
        .name("plant-writer".to_owned())
        .spawn(move || {
            crate::runtime::rt::demote_current_thread();
            write_all(rows_rx, notes_rx, log, csv, template, dt)
        })?;
    let tx = StreamTx {
        rows: rows_tx,
        notes: NoteTx::new(notes_tx),
        intervals: Some(intervals_tx),
    };
    Ok((tx, Writer { thread }))
}

/// What the writer thread of [`start`] writes besides the interval log.
struct CsvFiles {
    trajectory: StreamFile,
    ticks: StreamFile,
    summary: PathBuf,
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
/// every ring is gone.
fn write_all(
    mut rows: Consumer<Row>,
    mut notes: Consumer<Note>,
    mut log: IntervalLog,
    files: CsvFiles,
    mut template: PlantSummary,
    dt: f64,
) -> Vec<OutputError> {
    let mut traj = Sink::new(files.trajectory, timing::TRAJECTORY_HEADER);
    let mut ticks = Sink::new(files.ticks, timing::TICKS_HEADER);
    // The headers at once: the files are readable CSV from the first moment.
    traj.flush();
    ticks.flush();
    template.metrics.clear();
    let mut summary = PeriodicSummary::new(files.summary, template, "plant");
    loop {
        // Checked before draining: whatever was pushed before the drop is drained below.
        let done = rows.is_abandoned() && notes.is_abandoned() && log.closed();
        let mut busy = drain(&mut rows, &mut traj, &mut ticks, dt);
        busy |= log.drain();
        while let Ok(note) = notes.pop() {
            busy = true;
            match note {
                Note::Event(e) => summary.summary.events.push(e),
                Note::Progress(p) => {
                    // Every row and interval handed over before the note goes to disk before
                    // the summary.
                    drain(&mut rows, &mut traj, &mut ticks, dt);
                    traj.flush();
                    ticks.flush();
                    log.drain();
                    update(&mut summary.summary, &p, dt);
                    summary.write();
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
    [traj.finish(), ticks.finish(), log.finish()]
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
        "{seq},{},{},{},{},{cseq},{},{},{},{},{},{},{}",
        r.deadline_ns,
        r.wake_ns,
        r.published_ns,
        r.command_received_ns,
        r.flags,
        r.probe_round_trip_ns,
        r.state_received_ns,
        r.command_published_ns,
        r.probe_published_ns,
        r.probe_received_ns,
        r.probe_echoed_ns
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
    fn a_summary_writer_writes_the_newest_snapshot_and_ends_when_the_loop_lets_go() {
        let dir = std::env::temp_dir().join(format!("stream-summary-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("s.json");
        let (mut tx, writer) = start_summary_writer(
            "test",
            path.clone(),
            vec![0u64],
            None,
            |s: &mut Vec<u64>, p| s.push(*p),
        )
        .unwrap();
        assert!(tx.due(0));
        tx.push_due(5, 7u64);
        assert!(!tx.due(5) && tx.due(5 + PROGRESS_INTERVAL_NS));
        tx.push(8);
        drop(tx);
        assert!(writer.finish().is_empty());
        // Both snapshots were sent before the drop; only the newest need be folded in.
        let back: Vec<u64> = timing::read_json(&path).unwrap();
        assert_eq!(back.first(), Some(&0));
        assert_eq!(back.last(), Some(&8));
        std::fs::remove_dir_all(&dir).unwrap();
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
        assert_eq!(lines[1], "3,0,0,0,0,-1,0,0,0,0,0,0,0");
        assert_eq!(
            lines[1].split(',').count(),
            timing::TICKS_HEADER.split(',').count()
        );
        assert!(text.ends_with('\n'));
    }
}
