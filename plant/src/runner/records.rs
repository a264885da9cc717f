//! What the plant loop keeps of its run: events, the recording of every bus sample, the
//! per-tick records handed to the writer thread, and the progress notes.

use std::time::Duration;

use super::{ClockMode, PlantLoop, TickRecord};
use crate::backend::Backend;
use crate::recording::{Entry, Recording, RecordingHeader};
use crate::runtime::stream::{Progress, Row, StreamTx};
use crate::runtime::timing::{PlantEvent, PlantEventKind, monotonic_ns};

impl<B: Backend> PlantLoop<B> {
    /// Logs `kind` at the current tick (into room reserved up front: no allocation).
    pub(super) fn event(&mut self, kind: PlantEventKind) {
        if self.events.len() < self.events.capacity() {
            let event = PlantEvent {
                seq: self.k,
                t_s: self.k as f64 * self.dt,
                kind,
            };
            self.events.push(event);
            if let Some(s) = &mut self.stream {
                s.push_event(event);
            }
        } else {
            self.counters.events_lost += 1;
        }
    }

    /// Records every published state and received command from now on. Room for two commands
    /// per tick is reserved here, so recording never allocates in the loop; beyond that,
    /// entries are counted as lost rather than stored.
    pub fn enable_recording(&mut self, source: &str) {
        let header = RecordingHeader::new(self.cfg.loop_name.as_str(), self.dt, source);
        let capacity = 3 * (self.cfg.ticks as usize + 1);
        self.recording = Some(Recording::with_capacity(header, capacity));
    }

    /// The recording, if enabled.
    pub fn recording(&self) -> Option<&Recording> {
        self.recording.as_ref()
    }

    pub(super) fn record(&mut self, entry: Entry) {
        if let Some(rec) = &mut self.recording {
            if rec.entries.len() < rec.entries.capacity() {
                rec.entries.push(entry);
            } else {
                self.counters.recording_lost += 1;
            }
        }
    }

    /// Keeps every per-tick record in memory for [`PlantLoop::records`] (room for the whole
    /// run is allocated and touched here). Only for callers that compare the records after the
    /// run; the files get them streamed either way.
    pub fn keep_records(&mut self) {
        let mut kept = vec![TickRecord::default(); self.cfg.ticks as usize + 1];
        kept.clear();
        self.kept = Some(kept);
    }

    /// Streams every finished record from now on to the writer behind `tx`.
    pub fn attach_stream(&mut self, mut tx: StreamTx) {
        if let Some(intervals) = tx.take_intervals() {
            self.rec.attach_intervals(intervals);
        }
        self.stream = Some(tx);
    }

    /// The per-tick records finished so far (all of them once the run is over), when
    /// [`PlantLoop::keep_records`] was asked for; empty otherwise.
    pub fn records(&self) -> &[TickRecord] {
        self.kept.as_deref().unwrap_or(&[])
    }

    /// The record of state `seq` is final: hands it to the writer and the kept records, and
    /// starts the next one. A full ring loses the row in real time (the loop never waits for
    /// the disk); lockstep has no deadline and waits for room, so its files are complete.
    pub(super) fn finish_record(&mut self, seq: u64) {
        let record = self.cur;
        if let Some(kept) = &mut self.kept
            && kept.len() < kept.capacity()
        {
            kept.push(record);
        }
        if let Some(s) = &mut self.stream {
            let row = Row { seq, record };
            while !s.push_row(row) {
                if self.cfg.clock == ClockMode::Realtime || s.writer_gone() {
                    self.counters.records_lost += 1;
                    break;
                }
                std::thread::yield_now();
            }
        }
        self.prev_u = record.u;
        self.cur = TickRecord::default();
    }

    /// After the loop: hands over the newest record (waiting a little for room, the loop is
    /// over) and the last histogram interval, and closes the rings, so the writer drains them
    /// and ends.
    pub(super) fn close_records(&mut self) {
        if std::mem::replace(&mut self.records_closed, true) {
            return;
        }
        let end_ns = if self.ended_ns > 0 {
            self.ended_ns
        } else {
            monotonic_ns()
        };
        self.rec.finish_intervals(end_ns);
        let record = self.cur;
        if let Some(kept) = &mut self.kept
            && kept.len() < kept.capacity()
        {
            kept.push(record);
        }
        if let Some(mut s) = self.stream.take() {
            let row = Row {
                seq: self.k,
                record,
            };
            let until = monotonic_ns() + 1_000_000_000;
            while !s.push_row(row) {
                if s.writer_gone() || monotonic_ns() >= until {
                    self.counters.records_lost += 1;
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }

    /// Sends the counters so far to the writer's periodic summary, once per interval.
    pub(super) fn send_progress(&mut self, now_ns: u64) {
        if !self.stream.as_ref().is_some_and(|s| s.progress_due(now_ns)) {
            return;
        }
        let mut counters = self.counters;
        counters.end_stop_hits = self.backend.health().end_stop_hits;
        let progress = Progress {
            counters,
            seq: self.k,
            x: self.cur.x,
            started_ns: self.t0_ns,
            now_ns,
        };
        if let Some(s) = &mut self.stream {
            s.push_progress(progress);
        }
    }
}
