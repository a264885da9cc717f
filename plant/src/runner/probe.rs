//! The ping-pong floor inside the loop (`--probe-floor`): in the middle of every real-time
//! period the plant sends a bare ping (a state flagged `StateFlags::PROBE`) on the loop's own
//! services, and the controller echoes it with nothing in between (a command flagged
//! `CommandFlags::PROBE`). Its round trip goes in the tick's record beside the loop's own, so
//! the loop and its floor are compared tick by tick, in the same two processes on the same
//! cores, a few hundred microseconds apart: on a shared host whose cost of moving a cache line
//! between cores changes from one second to the next, a floor measured in another stretch of
//! the run cannot tell 1.1x from 1.0x. And over the same services, so through the same memory:
//! two services' round trips differ by up to a sixth in one run here, and by how much changes
//! from run to run with where their memory landed.
//!
//! Real time and spin only: both exchanges then follow half a period of the same busy-poll,
//! and neither delays the other (the loop's answer comes microseconds after its deadline).

use anyhow::bail;
use bus_types::{Command, CommandFlags, State, StateFlags};

use super::{ClockMode, PlantLoop};
use crate::backend::Backend;
use crate::runtime::bus::WaitMode;
use crate::runtime::timing::monotonic_ns;

/// The plant's end of the in-loop floor.
#[derive(Debug)]
pub(super) struct Probe {
    /// Seq of the next ping.
    seq: u64,
    /// When the next ping is due, ns (`u64::MAX`: not in this period).
    due_ns: u64,
}

/// The in-loop floor runs only in real time with a spinning wait.
pub(super) fn check_settings(clock: ClockMode, wait: WaitMode) -> anyhow::Result<()> {
    if clock != ClockMode::Realtime || wait != WaitMode::Spin {
        bail!(
            "--probe-floor needs --clock realtime and --wait spin (got {} and {})",
            clock.as_str(),
            wait.as_str()
        );
    }
    Ok(())
}

/// Command `c` is the echo of ping `seq` (anything else taken meanwhile goes to the loop's
/// intake, which drops the late echoes of earlier pings). Pure.
pub(super) fn is_echo_of(c: &Command, seq: u64) -> bool {
    c.flags & CommandFlags::PROBE != 0 && c.seq == seq
}

/// The ping number `seq`, stamped now.
fn ping(seq: u64) -> State {
    let mut ping = State::zeroed();
    ping.flags = StateFlags::PROBE;
    ping.seq = seq;
    ping.t_sampled_ns = monotonic_ns();
    ping.t_published_ns = monotonic_ns();
    ping
}

impl<B: Backend> PlantLoop<B> {
    /// Pings the controller in the middle of every period from now on (before
    /// [`PlantLoop::start`]); refused unless the loop runs in real time and spins.
    pub fn attach_probe(&mut self) -> anyhow::Result<()> {
        check_settings(self.cfg.clock, self.cfg.wait)?;
        self.probe = Some(Probe {
            seq: 0,
            due_ns: u64::MAX,
        });
        Ok(())
    }

    /// Schedules the ping of the period ending at `deadline_ns`: half a period before it.
    #[inline]
    pub(super) fn schedule_probe(&mut self, deadline_ns: u64) {
        if let Some(p) = &mut self.probe {
            p.due_ns = deadline_ns.saturating_sub(self.period_ns / 2);
        }
    }

    /// Pings once the ping is due at `now`, if the period's answer has come, and waits
    /// (busy-polling) for its echo, at most a quarter period and never past `deadline_ns`;
    /// records the round trip and the echo's stamps in the tick's record. A command of the
    /// loop's taken meanwhile goes to its intake. Allocation-free.
    #[inline]
    pub(super) fn probe_if_due(&mut self, now: u64, deadline_ns: u64) {
        let answered = self.cur.command_seq.is_some();
        let Some(p) = &mut self.probe else {
            return;
        };
        if now < p.due_ns {
            return;
        }
        p.due_ns = u64::MAX;
        if !answered {
            // Only once the loop's own answer is in: the ping then never takes the place of a
            // state the controller has not taken (latest value), nor its echo that of a
            // command the plant has not.
            return;
        }
        let ping = ping(p.seq);
        p.seq += 1;
        self.counters.probes_sent += 1;
        if let Err(e) = self.bus.send(ping) {
            self.fail(e.context("the in-loop floor (--probe-floor)"));
            return;
        }
        let until = deadline_ns.min(ping.t_published_ns + self.period_ns / 4);
        loop {
            let c = match self.bus.try_receive() {
                Ok(Some(c)) => c,
                Ok(None) if monotonic_ns() >= until => return,
                Ok(None) => {
                    core::hint::spin_loop();
                    continue;
                }
                Err(e) => return self.fail(e.context("the in-loop floor (--probe-floor)")),
            };
            let received = monotonic_ns();
            if !is_echo_of(&c, ping.seq) {
                self.receive_command(c, received);
                continue;
            }
            self.cur.probe_round_trip_ns = received - ping.t_published_ns;
            self.cur.probe_published_ns = ping.t_published_ns;
            self.cur.probe_received_ns = c.t_state_received_ns;
            self.cur.probe_echoed_ns = c.t_published_ns;
            self.counters.probes_answered += 1;
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_echo_is_told_from_a_late_echo_and_from_the_loops_command() {
        let mut c = Command::zeroed();
        c.seq = 7;
        assert!(!is_echo_of(&c, 7), "no flag: the loop's");
        c.flags = CommandFlags::PROBE;
        assert!(is_echo_of(&c, 7));
        assert!(!is_echo_of(&c, 8), "an earlier ping's");
    }

    #[test]
    fn a_ping_is_flagged_and_stamped() {
        let p = ping(3);
        assert_eq!((p.seq, p.flags), (3, StateFlags::PROBE));
        assert!(p.t_sampled_ns > 0 && p.t_published_ns >= p.t_sampled_ns);
        assert_eq!(p.contract_version, bus_types::CONTRACT_VERSION);
    }
}
