//! Commands off the bus: taken, sorted by the pure [`command_intake::sort`], counted, timed.

use bus_types::{Command, CommandFlags};

use super::{Held, PlantLoop};
use crate::backend::Backend;
use crate::command_intake::{self, Sorted};
use crate::recording::Entry;
use crate::runtime::timing::{Metric, monotonic_ns};

impl<B: Backend> PlantLoop<B> {
    /// Takes every command off the bus (latest value: at most one is waiting) and sorts it:
    /// the answer to state k, a late one, or one that is refused.
    #[inline]
    pub(super) fn collect(&mut self) {
        loop {
            let command = match self.bus.try_receive() {
                Ok(Some(c)) => c,
                Ok(None) => return,
                Err(e) => {
                    self.fail(e);
                    return;
                }
            };
            self.receive_command(command, monotonic_ns());
        }
    }

    /// Counts and takes command `c`, taken off the bus at `received_ns`; the echo of an
    /// in-loop floor's ping that came after its wait is not a command, and is dropped.
    #[inline]
    pub(super) fn receive_command(&mut self, c: Command, received_ns: u64) {
        if c.flags & CommandFlags::PROBE != 0 {
            return;
        }
        self.counters.commands_received += 1;
        self.take_command(c, received_ns);
    }

    /// Sorts command `c`, received at `received_ns` ([`command_intake::sort`]), counts it and
    /// records its timing; the answer to state k is held and applied, a newer late one held.
    pub(super) fn take_command(&mut self, c: Command, received_ns: u64) {
        self.record(Entry::Command(c));
        let sorted = command_intake::sort(&c, self.k, self.held.seq, self.cfg.command_max_age);
        match sorted {
            Sorted::BadVersion => self.counters.bad_version_commands += 1,
            Sorted::Unexpected => self.counters.unexpected_commands += 1,
            _ => {}
        }
        if !sorted.is_read() {
            return;
        }
        self.counters.command_seq_gaps += command_intake::seq_gap(self.last_command_seq, c.seq);
        self.last_command_seq = Some(self.last_command_seq.map_or(c.seq, |l| l.max(c.seq)));
        self.record_command_timing(&c, received_ns);
        let held = Held {
            u: c.u,
            stage: c.stage,
            seq: Some(c.seq),
            received_ns,
        };
        if let Sorted::Late { replaces_held } = sorted {
            self.counters.late_commands += 1;
            self.stale_seen = true;
            if replaces_held {
                self.held = held;
            }
            return;
        }
        // The answer to state k.
        self.cur.command_received_ns = received_ns;
        self.cur.state_received_ns = c.t_state_received_ns;
        self.cur.command_published_ns = c.t_published_ns;
        self.cur.command_seq = Some(c.seq);
        match sorted {
            Sorted::Hold => {
                self.counters.hold_commands += 1;
                self.rejected = true;
            }
            Sorted::NonFinite => {
                self.counters.non_finite_commands += 1;
                self.rejected = true;
            }
            Sorted::Answer { shutdown, .. } => {
                self.shutdown_asked |= shutdown;
                self.held = held;
                self.answer = Some(c);
            }
            Sorted::BadVersion | Sorted::Unexpected | Sorted::Late { .. } => {}
        }
    }

    /// Timing of every command answering a state we published, late ones included, so the
    /// late tail is in the histograms (no coordinated omission).
    fn record_command_timing(&mut self, c: &Command, received_ns: u64) {
        self.rec
            .record_span(Metric::CommandToPlant, c.t_published_ns, received_ns);
        if self.k - c.seq < self.published.len() as u64 {
            let mask = self.published.len() - 1;
            let state_published = self.published[c.seq as usize & mask];
            self.rec
                .record_span(Metric::RoundTrip, state_published, received_ns);
        } else {
            self.counters.round_trips_unmeasured += 1;
        }
        self.rec.record_span(
            Metric::StateToController,
            c.t_state_published_ns,
            c.t_state_received_ns,
        );
        self.rec
            .record_span(Metric::ControlLaw, c.t_state_received_ns, c.t_computed_ns);
    }
}
