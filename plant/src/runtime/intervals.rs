//! Streaming a process's histogram interval log (`<role>-histograms.hlog`) while it runs.
//!
//! The loop's thread must not allocate, lock or do I/O, so it records every value into the
//! current [`Interval`] (beside the whole-run histograms of [`crate::runtime::timing::Recorder`]),
//! and about once a second ([`INTERVAL_NS`]) hands the filled interval to the writer thread over a
//! pre-allocated `rtrb` ring and takes a reset one back over another. Two sets of histograms
//! exist, both allocated and touched before the loop; moving one moves a few pointers, and
//! recording into a histogram sized for [`crate::runtime::timing::HISTOGRAM_MAX_NS`] with
//! auto-resize off never allocates. When the writer has not handed a set back yet, the loop keeps
//! recording into the one it has: that interval is longer, nothing is lost.
//!
//! The writer appends each interval as one block of whole lines, one per [`Metric`], so the log
//! parses at every moment and a killed process keeps every interval up to about a second before.
//! The last interval goes out when the loop closes its end; the intervals of one tag then add up
//! to the whole run exactly (same bounds, so adding is exact).

use std::io;
use std::path::Path;

use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::serialization::interval_log::{
    IntervalLogWriterBuilder, IntervalLogWriterError, Tag,
};
use rtrb::{Consumer, Producer, RingBuffer};

use crate::runtime::output::{OutputError, StreamFile};
use crate::runtime::timing::{Metric, Role};

/// How long one interval of the log lasts, ns of CLOCK_MONOTONIC.
pub const INTERVAL_NS: u64 = 1_000_000_000;

/// Sets of histograms in circulation: one filling in the loop, one being written or waiting.
const SETS: usize = 2;

/// One interval of every metric (indexed as [`Metric::ALL`]).
#[derive(Debug)]
pub struct Interval {
    histograms: Vec<Histogram<u64>>,
    /// CLOCK_MONOTONIC ns: the loop's start (the log's time origin), this interval's start and end.
    origin_ns: u64,
    start_ns: u64,
    end_ns: u64,
}

impl Interval {
    fn new() -> Self {
        let histograms = crate::runtime::timing::metric_histograms();
        Self {
            histograms,
            origin_ns: 0,
            start_ns: 0,
            end_ns: 0,
        }
    }

    /// The histogram of `metric` in this interval.
    pub fn histogram(&self, metric: Metric) -> &Histogram<u64> {
        &self.histograms[metric as usize]
    }
}

/// The loop's end: the interval filling now and the rings. Every method is wait-free and
/// allocation-free.
pub struct IntervalTx {
    current: Interval,
    full: Producer<Interval>,
    fresh: Consumer<Interval>,
    next_due_ns: u64,
}

impl std::fmt::Debug for IntervalTx {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IntervalTx")
            .field("next_due_ns", &self.next_due_ns)
            .finish_non_exhaustive()
    }
}

impl IntervalTx {
    /// Records one value (already clamped by the caller) into the current interval.
    #[inline]
    pub fn record(&mut self, metric: Metric, value_ns: u64) {
        self.current.histograms[metric as usize].saturating_record(value_ns);
    }

    /// The loop starts at `origin_ns`: the log's timestamps count from it, and the first
    /// interval ends [`INTERVAL_NS`] later.
    pub fn begin(&mut self, origin_ns: u64) {
        self.current.origin_ns = origin_ns;
        self.current.start_ns = origin_ns;
        self.next_due_ns = origin_ns.saturating_add(INTERVAL_NS);
    }

    /// An interval is due at `now_ns` ([`IntervalTx::begin`] was called).
    #[inline]
    pub fn due(&self, now_ns: u64) -> bool {
        now_ns >= self.next_due_ns
    }

    /// The writer has handed a reset set back, so [`IntervalTx::rotate`] would succeed.
    pub fn ready(&self) -> bool {
        !self.fresh.is_empty()
    }

    /// Ends the current interval at `now_ns` and sends it, if a reset set is back; otherwise
    /// the current interval goes on (and is sent at the next try). True when it was sent.
    #[inline]
    pub fn rotate(&mut self, now_ns: u64) -> bool {
        let Ok(mut next) = self.fresh.pop() else {
            return false;
        };
        self.next_due_ns = now_ns.saturating_add(INTERVAL_NS);
        next.origin_ns = self.current.origin_ns;
        next.start_ns = now_ns;
        let mut done = std::mem::replace(&mut self.current, next);
        done.end_ns = now_ns;
        // Never full: the ring holds every set there is.
        let _ = self.full.push(done);
        true
    }

    /// Sends the last interval (ending at `now_ns`) and closes the ring: the writer appends
    /// what it was sent and ends. Off the loop's path (it drops the spare set).
    pub fn finish(mut self, now_ns: u64) {
        if self.next_due_ns == u64::MAX {
            // Never begun (the run failed first): the log counts from here.
            self.begin(now_ns);
        }
        let interval = Interval {
            histograms: std::mem::take(&mut self.current.histograms),
            origin_ns: self.current.origin_ns,
            start_ns: self.current.start_ns,
            end_ns: now_ns.max(self.current.start_ns),
        };
        let _ = self.full.push(interval);
    }
}

/// The writer's end: appends every interval sent to the log file and hands the set back reset.
pub struct IntervalLog {
    file: StreamFile,
    full: Consumer<Interval>,
    fresh: Producer<Interval>,
    serializer: V2DeflateSerializer,
    block: Vec<u8>,
    /// The first failure; after it the file is left alone (the run goes on).
    error: Option<OutputError>,
}

impl std::fmt::Debug for IntervalLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IntervalLog")
            .field("path", &self.file.path())
            .finish_non_exhaustive()
    }
}

/// Allocates both sets and the rings, and writes the log's header to `file` at once (so the
/// file is a valid, empty log from the first moment).
pub fn channel(file: StreamFile, role: Role) -> (IntervalTx, IntervalLog) {
    let (full_tx, full_rx) = RingBuffer::new(SETS);
    let (mut fresh_tx, fresh_rx) = RingBuffer::new(SETS);
    for _ in 1..SETS {
        let _ = fresh_tx.push(Interval::new());
    }
    let tx = IntervalTx {
        current: Interval::new(),
        full: full_tx,
        fresh: fresh_rx,
        next_due_ns: u64::MAX,
    };
    let mut log = IntervalLog {
        file,
        full: full_rx,
        fresh: fresh_tx,
        serializer: V2DeflateSerializer::new(),
        block: Vec::with_capacity(64 * 1024),
        error: None,
    };
    log.header(role);
    (tx, log)
}

impl IntervalLog {
    fn header(&mut self, role: Role) {
        let comment = format!(
            "{} timing histograms, values in ns (CLOCK_MONOTONIC); one interval per metric \
             about once a second, timestamps in s since the loop started",
            role.as_str()
        );
        let mut serializer = V2DeflateSerializer::new();
        let written = IntervalLogWriterBuilder::new()
            .add_comment(&comment)
            .with_base_time(std::time::UNIX_EPOCH)
            .with_max_value_divisor(1.0)
            .begin_log_with(&mut self.block, &mut serializer)
            .map(drop);
        debug_assert!(written.is_ok(), "writing to a Vec cannot fail");
        self.append();
    }

    /// Appends every interval waiting, one block per interval; true when there was one.
    pub fn drain(&mut self) -> bool {
        let mut any = false;
        while let Ok(mut interval) = self.full.pop() {
            any = true;
            if let Err(e) = self.format(&interval) {
                // Formatting into memory fails only on a serializer fault: say so once.
                self.block.clear();
                self.error.get_or_insert(OutputError {
                    action: "write",
                    path: self.file.path().to_owned(),
                    cause: e,
                });
            }
            self.append();
            for h in &mut interval.histograms {
                h.reset();
            }
            // Refused only once the loop's end is gone (then the set is simply dropped).
            let _ = self.fresh.push(interval);
        }
        any
    }

    /// The loop's end is gone: after one more [`IntervalLog::drain`], nothing will come.
    pub fn closed(&self) -> bool {
        self.full.is_abandoned()
    }

    /// Drains what is left and syncs the file; the first failure, if any.
    pub fn finish(mut self) -> Option<OutputError> {
        self.drain();
        if self.error.is_none() {
            self.error = self.file.finish().err();
        }
        self.error
    }

    fn format(&mut self, interval: &Interval) -> io::Result<()> {
        let start = ns(interval.start_ns.saturating_sub(interval.origin_ns));
        let length = ns(interval.end_ns.saturating_sub(interval.start_ns));
        // No header here: an empty builder writes nothing, so the block is entries only.
        let mut writer = IntervalLogWriterBuilder::new()
            .with_max_value_divisor(1.0)
            .begin_log_with(&mut self.block, &mut self.serializer)?;
        for metric in Metric::ALL {
            writer
                .write_histogram(
                    interval.histogram(metric),
                    start,
                    length,
                    Tag::new(metric.name()),
                )
                .map_err(|e| match e {
                    IntervalLogWriterError::IoError(e) => e,
                    IntervalLogWriterError::SerializeError(e) => io::Error::other(format!("{e:?}")),
                })?;
        }
        Ok(())
    }

    fn append(&mut self) {
        if !self.block.is_empty() && self.error.is_none() {
            self.error = self.file.append(&self.block).err();
        }
        self.block.clear();
    }
}

fn ns(n: u64) -> std::time::Duration {
    std::time::Duration::from_nanos(n)
}

/// Opens `path` as a streamed log and starts its channel (see [`channel`]).
pub fn open(path: &Path, role: Role) -> Result<(IntervalTx, IntervalLog), OutputError> {
    Ok(channel(StreamFile::create(path)?, role))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::timing::read_interval_log;

    #[test]
    fn intervals_add_up_to_what_was_recorded_and_the_log_parses_between_them() {
        let dir = std::env::temp_dir().join(format!("intervals-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("x.hlog");
        let (mut tx, mut log) = open(&path, Role::Plant).unwrap();
        assert!(read_interval_log(&path).unwrap().is_empty());
        tx.begin(1000);
        assert!(!tx.due(1000) && tx.due(1000 + INTERVAL_NS));
        let mut sent = 0;
        for i in 1..=5u64 {
            for v in 1..=100 {
                tx.record(Metric::TickLateness, v * i);
            }
            assert!(tx.rotate(1000 + i * INTERVAL_NS));
            // The second set is out: no rotation until the writer hands one back.
            assert!(!tx.ready() && !tx.rotate(1000 + i * INTERVAL_NS + 1));
            sent += 1;
            assert!(log.drain());
            let back = read_interval_log(&path).unwrap();
            assert_eq!(back["tick_lateness"].len(), 100 * i);
            assert!(back["control_law"].is_empty());
        }
        tx.record(Metric::ControlLaw, 7);
        tx.finish(1000 + 6 * INTERVAL_NS);
        assert!(log.closed());
        assert!(log.finish().is_none());
        let text = std::fs::read_to_string(&path).unwrap();
        let tagged = |tag: &str| {
            text.lines()
                .filter(|l| l.starts_with(&format!("Tag={tag},")))
                .count()
        };
        assert_eq!(tagged("tick_lateness"), sent + 1);
        assert_eq!(tagged("control_law"), sent + 1);
        let back = read_interval_log(&path).unwrap();
        assert_eq!(back["tick_lateness"].len(), 500);
        assert_eq!(back["control_law"].len(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
