//! The ping-pong floor inside the loop (`--probe-floor`): in the middle of every real-time
//! period the plant sends a bare ping over an endpoint of the loop's own types (State out,
//! Command back, the same QoS and wake-up) on a loop of its own (`<loop>-probe`), and the
//! controller echoes it with nothing in between. Its round trip goes in the tick's record
//! beside the loop's own, so the loop and its floor are compared tick by tick, in the same
//! two processes on the same cores, a few hundred microseconds apart: on a shared host whose
//! cost of moving a cache line between cores changes from one second to the next, a floor
//! measured in another stretch of the run cannot tell 1.1x from 1.0x.
//!
//! Real time and spin only: both exchanges then follow half a period of the same busy-poll,
//! and neither delays the other (the loop's answer comes microseconds after its deadline).

use anyhow::bail;
use bus_types::State;

use super::{ClockMode, PlantLoop};
use crate::backend::Backend;
use crate::runtime::bus::{PlantEndpoint, WaitMode};
use crate::runtime::timing::monotonic_ns;

/// The plant's end of the in-loop floor.
#[derive(Debug)]
pub(super) struct Probe {
    bus: PlantEndpoint,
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

impl<B: Backend> PlantLoop<B> {
    /// Pings the controller on `bus` in the middle of every period from now on (before
    /// [`PlantLoop::start`]); refused unless the loop runs in real time and spins.
    pub fn attach_probe(&mut self, bus: PlantEndpoint) -> anyhow::Result<()> {
        check_settings(self.cfg.clock, self.cfg.wait)?;
        self.probe = Some(Probe {
            bus,
            seq: 0,
            due_ns: u64::MAX,
        });
        Ok(())
    }

    /// Waits (`--peer-timeout`) for the probe's echo side; at once without a probe. A
    /// controller opens it before the loop's own endpoint, so it is there by now unless the
    /// controller runs without `--probe-floor`.
    pub fn wait_for_probe_peer(&self) -> anyhow::Result<()> {
        match &self.probe {
            Some(p) => p
                .bus
                .wait_for_peer(self.cfg.peer_timeout, crate::runtime::bus::shutdown::flag())
                .map_err(|e| e.context("--probe-floor: is the controller run with it too?")),
            None => Ok(()),
        }
    }

    /// Schedules the ping of the period ending at `deadline_ns`: half a period before it.
    #[inline]
    pub(super) fn schedule_probe(&mut self, deadline_ns: u64) {
        if let Some(p) = &mut self.probe {
            p.due_ns = deadline_ns.saturating_sub(self.period_ns / 2);
        }
    }

    /// Pings once the ping is due at `now` and waits (busy-polling) for its echo, at most a
    /// quarter period and never past `deadline_ns`; records the round trip in the tick's
    /// record. Allocation-free.
    #[inline]
    pub(super) fn probe_if_due(&mut self, now: u64, deadline_ns: u64) {
        let Some(p) = &mut self.probe else {
            return;
        };
        if now < p.due_ns {
            return;
        }
        p.due_ns = u64::MAX;
        let mut ping = State::zeroed();
        ping.seq = p.seq;
        p.seq += 1;
        ping.t_sampled_ns = monotonic_ns();
        ping.t_published_ns = monotonic_ns();
        let until = deadline_ns.min(ping.t_published_ns + self.period_ns / 4);
        let outcome = p.bus.send(ping).and_then(|()| {
            loop {
                if let Some(echo) = p.bus.try_receive()?
                    && echo.seq == ping.seq
                {
                    break Ok(Some((monotonic_ns(), echo)));
                }
                if monotonic_ns() >= until {
                    break Ok(None);
                }
                core::hint::spin_loop();
            }
        });
        self.counters.probes_sent += 1;
        match outcome {
            Ok(Some((received, echo))) => {
                self.cur.probe_round_trip_ns = received - ping.t_published_ns;
                self.cur.probe_published_ns = ping.t_published_ns;
                self.cur.probe_received_ns = echo.t_state_received_ns;
                self.cur.probe_echoed_ns = echo.t_published_ns;
                self.counters.probes_answered += 1;
            }
            Ok(None) => {}
            Err(e) => self.fail(e.context("the in-loop floor (--probe-floor)")),
        }
    }
}
