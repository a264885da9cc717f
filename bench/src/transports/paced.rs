//! The plant side of `bench transports` in real time: the same loop as lockstep, but paced by
//! the clock. Tick `k` wakes at its absolute deadline `t0 + k * period` (spin: polling the
//! clock; event: the plant's own `clock_nanosleep(TIMER_ABSTIME)`, as `plant run` sleeps),
//! sends its frame and waits for the answer to that frame until the next deadline. An answer
//! taken before then is applied for the tick; a later one (or none) is a miss, and the command
//! in force is held, as a rig's drive holds its last command.
//!
//! The simulator advances the law's period per tick whatever the wall rate, so a run without
//! a miss computes the in-process run's commands bit for bit at any rate.

use crate::rt::wait_for_deadline;
use anyhow::bail;
use bus_types::{CommandFlags, State, StateFlags};
use plant::backend::{Backend, SimBackend};
use plant::runtime::bus::WaitMode;
use plant::runtime::timing::monotonic_ns;
use serde::{Deserialize, Serialize};
use std::time::Duration;

use super::link::{PlantLink, fill_byte};
use super::peer::{DIGEST_START, PlantResult, digest_command};
use crate::stats::{self, Stats};

/// How long the plant waits at the end for the floor's last frame to be answered.
const END_TIMEOUT_NS: u64 = 1_000_000_000;

/// The schedule of a real-time run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Ticks in all, the first `warmup` of them left out of the figures.
    pub ticks: u64,
    pub warmup: u64,
    pub rate_hz: f64,
    pub wait: WaitMode,
}

/// What the schedule saw, over the ticks after the warm-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RealtimeFigures {
    pub rate_hz: f64,
    pub period_ns: u64,
    /// Ticks after the warm-up: every count below is over these.
    pub ticks: u64,
    /// Ticks whose own answer was taken before the next tick's deadline.
    pub answered: u64,
    /// Ticks without: `ticks - answered` (a late answer, none, or a withheld frame).
    pub misses: u64,
    /// Misses whose frame the floor withheld: the last frame was still unanswered, so writing
    /// the shared frame would have written under the reader (only `shm`; 0 elsewhere).
    pub withheld: u64,
    /// Misses whose tick woke at or after its answer's due time (the plant's own schedule was
    /// a period or more behind, its core taken; the frame went out, no answer was awaited).
    /// Not counted again in `withheld`: the two are apart.
    pub overruns: u64,
    /// Misses during the warm-up (not in the counts above).
    pub warmup_misses: u64,
    /// The plant's wake after the tick's deadline, every tick.
    pub wake_lateness: Stats,
    /// The answer taken after the tick's deadline (the wake's lateness, the frame, the round
    /// trip), answered ticks; a miss is one of `period_ns` or more.
    pub answer_lateness: Stats,
}

/// The answer to frame `seq` and when it was taken, if it came before `due_ns` (older
/// answers are skipped).
fn answer_by(
    link: &mut dyn PlantLink,
    seq: u64,
    due_ns: u64,
) -> anyhow::Result<Option<(bus_types::Command, u64)>> {
    loop {
        let command = link.try_recv_command()?;
        let now = monotonic_ns();
        if now >= due_ns {
            return Ok(None);
        }
        if let Some(c) = command
            && c.seq == seq
        {
            return Ok(Some((c, now)));
        }
        link.wait(Duration::from_nanos(due_ns - now))?;
    }
}

/// The histograms and counts of a run.
struct Tally {
    round_trip: hdrhistogram::Histogram<u64>,
    controller_time: hdrhistogram::Histogram<u64>,
    wake_lateness: hdrhistogram::Histogram<u64>,
    answer_lateness: hdrhistogram::Histogram<u64>,
    answered: u64,
    withheld: u64,
    overruns: u64,
    warmup_misses: u64,
    digest: u64,
    holds: u64,
}

/// The real-time loop; its result in the lockstep loop's shape, with the schedule's figures.
pub fn run_realtime(link: &mut dyn PlantLink, s: &Schedule) -> anyhow::Result<PlantResult> {
    if !(s.rate_hz.is_finite() && s.rate_hz > 0.0) {
        bail!("--rate-hz {}: not a rate", s.rate_hz);
    }
    let config = controller::Config::load("default")?;
    let dt = config.period_s;
    let mut plant = SimBackend::new(controller::closed_loop::RunConfig::new(config).simulator());
    let period_ns = ((1e9 / s.rate_hz).round() as u64).max(1);
    let mut t = Tally {
        round_trip: stats::histogram(),
        controller_time: stats::histogram(),
        wake_lateness: stats::histogram(),
        answer_lateness: stats::histogram(),
        answered: 0,
        withheld: 0,
        overruns: 0,
        warmup_misses: 0,
        digest: DIGEST_START,
        holds: 0,
    };
    let mut u = 0.0;
    let t0 = monotonic_ns() + period_ns;
    for k in 0..s.ticks {
        let deadline = t0 + k * period_ns;
        wait_for_deadline(s.wait, deadline);
        let wake = monotonic_ns();
        let measured = k >= s.warmup;
        if measured {
            stats::record(&mut t.wake_lateness, wake.saturating_sub(deadline));
        }
        let answer = if link.ready_for_frame() {
            t.overruns += u64::from(measured && wake >= deadline + period_ns);
            let mut state = State::zeroed();
            state.seq = k;
            state.plant_time_s = k as f64 * dt;
            state.x = plant.read().x;
            state.flags = StateFlags::SIMULATED | StateFlags::VELOCITIES_VALID;
            state.t_sampled_ns = wake;
            link.send_frame(&mut state, fill_byte(k))?;
            answer_by(link, k, deadline + period_ns)?.map(|(c, back)| (c, state, back))
        } else {
            t.withheld += u64::from(measured);
            None
        };
        match answer {
            Some((command, state, back)) => {
                if measured {
                    t.answered += 1;
                    stats::record(&mut t.round_trip, back - state.t_published_ns);
                    stats::record(&mut t.answer_lateness, back - deadline);
                    stats::record(
                        &mut t.controller_time,
                        command
                            .t_published_ns
                            .saturating_sub(command.t_state_received_ns),
                    );
                }
                t.digest = digest_command(t.digest, command.u, command.stage, command.flags);
                t.holds += u64::from(command.flags & CommandFlags::HOLD != 0);
                u = command.u;
            }
            None if !measured => t.warmup_misses += 1,
            None => {}
        }
        plant.write(u);
        plant.advance(dt);
    }
    let elapsed_ns = monotonic_ns().saturating_sub(t0);
    end_run(link, s.ticks)?;
    let ticks = s.ticks - s.warmup.min(s.ticks);
    Ok(PlantResult {
        steps: s.ticks,
        warmup_steps: s.warmup.min(s.ticks),
        elapsed_ns,
        round_trip: Stats::of(&t.round_trip),
        controller_time: Stats::of(&t.controller_time),
        final_state: plant.read().x,
        command_digest: t.digest,
        holds: t.holds,
        realtime: Some(RealtimeFigures {
            rate_hz: s.rate_hz,
            period_ns,
            ticks,
            answered: t.answered,
            misses: ticks - t.answered,
            withheld: t.withheld,
            overruns: t.overruns,
            warmup_misses: t.warmup_misses,
            wake_lateness: Stats::of(&t.wake_lateness),
            answer_lateness: Stats::of(&t.answer_lateness),
        }),
    })
}

/// Sends END_OF_RUN once the transport can take a frame (the floor: once the last frame was
/// answered).
fn end_run(link: &mut dyn PlantLink, seq: u64) -> anyhow::Result<()> {
    let until = monotonic_ns() + END_TIMEOUT_NS;
    while !link.ready_for_frame() {
        // Answers that come now are only taken off the transport.
        link.try_recv_command()?;
        if monotonic_ns() >= until {
            bail!("the controller never answered the last frame");
        }
        link.wait(Duration::from_millis(1))?;
    }
    let mut end = State::zeroed();
    end.seq = seq;
    end.flags = StateFlags::END_OF_RUN;
    link.send_frame(&mut end, fill_byte(seq))
}
