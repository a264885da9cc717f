//! The bridge's loop: local samples out to the link, samples off the link onto the local bus
//! (after the delay line, when `--delay-ms` asks for one), until SIGINT/SIGTERM.

use std::collections::VecDeque;
use std::time::Duration;

use anyhow::bail;
use iceoryx2::prelude::ZeroCopySend;
use plant::runtime::bus::{Endpoint, WaitMode, shutdown};
use plant::runtime::timing::monotonic_ns;
use zenoh::Wait;

use super::link::Mailbox;
use super::summary::BridgeCounters;
use super::wire::{self, Pod};

/// Samples the delay line holds at most: a 2 ms delay at 1 kHz needs 3; a full line drops its
/// oldest, so a stalled local bus never builds a queue.
const DELAY_LINE_CAP: usize = 64;

/// The longest the loop sleeps between looks at the stop flag and the delay line, ns.
const IDLE_WAIT_NS: u64 = 50_000_000;

/// What the bridge carries: a bus payload it may also send as bytes.
pub trait Sample: Pod + ZeroCopySend + std::fmt::Debug {}
impl<T: Pod + ZeroCopySend + std::fmt::Debug> Sample for T {}

/// Everything the loop moves samples between.
pub struct Forwarder<'a, In: Sample, Out: Sample> {
    /// The local bus: publishes `In` (off the link), reads `Out` (to the link).
    pub bus: &'a Endpoint<In, Out>,
    pub wait: WaitMode,
    pub publisher: &'a zenoh::pubsub::Publisher<'static>,
    pub mailbox: &'a Mailbox<In>,
    pub delay_ns: u64,
    pub counters: &'a mut BridgeCounters,
}

impl<In: Sample, Out: Sample> Forwarder<'_, In, Out> {
    /// Forwards both ways until a signal; a bus error ends the run with it.
    pub fn run(&mut self) -> anyhow::Result<()> {
        let mut line: VecDeque<(In, u64)> = VecDeque::with_capacity(DELAY_LINE_CAP);
        while !shutdown::requested() {
            let mut busy = self.forward_out()?;
            if let Some((value, arrived_ns)) = self.mailbox.take() {
                busy = true;
                if self.delay_ns == 0 {
                    self.publish_in(value)?;
                } else {
                    if line.len() == DELAY_LINE_CAP {
                        line.pop_front();
                        self.counters.in_delay_overflow += 1;
                    }
                    line.push_back((value, arrived_ns + self.delay_ns));
                }
            }
            let now = monotonic_ns();
            while let Some(&(value, due)) = line.front()
                && due <= now
            {
                line.pop_front();
                self.publish_in(value)?;
                busy = true;
            }
            if !busy {
                let until_due = line.front().map(|&(_, due)| due.saturating_sub(now));
                self.idle(until_due.unwrap_or(IDLE_WAIT_NS).min(IDLE_WAIT_NS))?;
            }
        }
        self.sync_mailbox_counters();
        Ok(())
    }

    /// The newest local sample, if one came, put on the link.
    fn forward_out(&mut self) -> anyhow::Result<bool> {
        let Some(value) = self.bus.try_receive()? else {
            return Ok(false);
        };
        let seq = value.seq();
        if let Some(last) = self.counters.last_out_seq
            && seq > last + 1
        {
            self.counters.out_seq_gaps += 1;
        }
        self.counters.last_out_seq = Some(seq);
        if self.publisher.put(wire::encode(&value)).wait().is_err() {
            self.counters.out_put_errors += 1;
        } else {
            self.counters.out_forwarded += 1;
        }
        Ok(true)
    }

    fn publish_in(&mut self, value: In) -> anyhow::Result<()> {
        self.bus.send(value)?;
        self.counters.in_forwarded += 1;
        self.counters.last_in_seq = Some(value.seq());
        Ok(())
    }

    /// Copies the subscriber callback's counts into the summary's.
    pub fn sync_mailbox_counters(&mut self) {
        use std::sync::atomic::Ordering::Relaxed;
        self.counters.in_received = self.mailbox.received.load(Relaxed);
        self.counters.in_superseded = self.mailbox.superseded.load(Relaxed);
        self.counters.in_malformed = self.mailbox.malformed.load(Relaxed);
    }

    /// Nothing to do: spin once (`--wait spin`), or sleep until the local peer notifies, a
    /// sample comes off the link, a signal, or `timeout_ns`.
    fn idle(&self, timeout_ns: u64) -> anyhow::Result<()> {
        let (WaitMode::Event, Some(listener)) = (self.wait, self.bus.listener_fd()) else {
            std::hint::spin_loop();
            return Ok(());
        };
        let mut fds = [
            libc::pollfd {
                fd: listener,
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: self.mailbox.wake.fd(),
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        let timeout = libc::timespec {
            tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: two valid pollfds and a valid timespec, all on the stack for the call.
        let ready = unsafe { libc::ppoll(fds.as_mut_ptr(), 2, &timeout, std::ptr::null()) };
        if ready < 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EINTR) {
                return Ok(());
            }
            bail!("cannot wait for the bus or the link: {err}");
        }
        // Drain before the next look at the samples: a sample that comes after the drain
        // wakes the following wait instead of being missed.
        if fds[1].revents != 0 {
            self.mailbox.wake.drain();
        }
        if fds[0].revents != 0 {
            self.bus.wait_notification(Duration::ZERO)?;
        }
        Ok(())
    }
}
