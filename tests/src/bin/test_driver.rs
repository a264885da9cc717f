//! A small real-time plant driver written from the driver contract, for testing the
//! conformance suite: correct by default, or broken in one rule with `--defect NAME`, so the
//! suite's own tests prove it catches each broken rule and accepts each legal variant.
//!
//! `test_driver --loop NAME --iox-prefix P --iox-root DIR [--defect NAME] [--lockstep]`

use std::f64::consts::PI;
use std::time::{Duration, Instant};

use bus_types::{CONTRACT_VERSION, Command, CommandFlags, LoopName, State, StateFlags};
use plant::model::Model;
use plant::runtime::bus::{BusArgs, PlantEndpoint, WaitMode, shutdown};
use plant::runtime::timing::monotonic_ns;
use plant::simulator::{Limits, Simulator};

/// One broken rule (or a legal variant) of the contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Defect {
    /// Keeps the contract.
    None,
    /// Legal: stamps `plant_time_s` from its own clock, `SIMULATED` clear.
    HardwareClock,
    /// Legal: positions only (`VELOCITIES_VALID` clear, zero rates), braking by its own
    /// knowledge of the cart's speed.
    PositionsOnly,
    /// Flags the safe state but keeps driving with the last command.
    DrivesInSafeState,
    /// Leaves the safe state on the first fresh command.
    LeavesSafeStateAtOnce,
    /// Flags every tick as missed.
    FlagsEveryTickMissed,
    /// Its watchdog fires four periods after the limit.
    LateWatchdog,
    /// Positions only; in the safe state it coasts instead of braking.
    CoastsPositionsOnly,
    /// Applies a HOLD command's `u`.
    AppliesHold,
    /// Applies a command of another contract version.
    AppliesOtherVersion,
    /// Clamps a command beyond its actuator without flagging it.
    HidesSaturation,
    /// Runs every fiftieth tick without publishing its state (four times the overruns the
    /// contract allows).
    SkipsSeq,
    /// Drives the cart the wrong way (reports the command as applied).
    SignFlip,
    /// Takes `u` as cm/s^2 (reports the command as applied).
    WrongUnits,
    /// Its watchdog never fires.
    NoSafeState,
    /// Every hundredth state carries the seq of the one before.
    RepeatsSeq,
    /// From state 300 on, rod 2's rate reads NaN.
    NanState,
    /// Stamps its states with contract version 1.
    WrongVersion,
    /// Never flags COMMAND_MISSED.
    NoCommandMissed,
    /// Exits 1 after SIGTERM.
    BadExitCode,
    /// Exits on SIGTERM without publishing a last state with END_OF_RUN.
    NoEndOfRun,
    /// Never notifies `state-ready`.
    NoStateReady,
    /// Rod 2's encoder counts backwards: reads `2 pi - theta2` (and the rate negated).
    ReversedRod2,
}

#[derive(Debug, clap::Parser)]
struct Args {
    #[arg(long = "loop")]
    loop_name: String,
    #[command(flatten)]
    bus: BusArgs,
    #[arg(long, value_enum, default_value_t = Defect::None)]
    defect: Defect,
    /// Steps only once the answer to the state before is in (`SIMULATED | LOCKSTEP`).
    #[arg(long)]
    lockstep: bool,
}

const PERIOD_S: f64 = 1e-3;
const WATCHDOG_PERIODS: u64 = 20;

/// The watchdog of the contract: misses in a row, and answers since entering the safe state.
#[derive(Debug, Default)]
struct Watchdog {
    misses: u64,
    answers_in_safe: u64,
    safe: bool,
}

impl Watchdog {
    fn tick(&mut self, fresh: bool, defect: Defect) {
        let limit = WATCHDOG_PERIODS + if defect == Defect::LateWatchdog { 4 } else { 0 };
        let leave_after = if defect == Defect::LeavesSafeStateAtOnce {
            1
        } else {
            limit
        };
        if fresh {
            self.misses = 0;
            if self.safe {
                self.answers_in_safe += 1;
                self.safe = self.answers_in_safe < leave_after;
            }
        } else {
            self.misses += 1;
            if self.misses >= limit && defect != Defect::NoSafeState {
                self.safe = true;
                self.answers_in_safe = 0;
            }
        }
    }
}

/// Whether `c` answers state `seq` and may be applied (as `defect` sees it).
fn usable(c: &Command, seq: u64, defect: Defect) -> bool {
    let version = c.contract_version == CONTRACT_VERSION || defect == Defect::AppliesOtherVersion;
    let hold = c.flags & CommandFlags::HOLD != 0 && defect != Defect::AppliesHold;
    c.seq == seq && version && !hold && c.u.is_finite()
}

/// What one tick did, for the state that reports it.
struct Tick {
    seq: u64,
    u: f64,
    fresh: bool,
    saturated: bool,
    end_stop: bool,
    last: bool,
}

/// The driver's state `tick.seq`, as `defect` reports it.
fn report(
    sim: &Simulator,
    tick: &Tick,
    dog: &Watchdog,
    held: Option<(Command, u64)>,
    started: Instant,
    defect: Defect,
    lockstep: bool,
) -> State {
    let positions_only = matches!(defect, Defect::CoastsPositionsOnly | Defect::PositionsOnly);
    let seq = tick.seq;
    let mut s = State::zeroed();
    if defect == Defect::WrongVersion {
        s.contract_version = 1;
    }
    s.seq = if defect == Defect::RepeatsSeq && seq % 100 == 51 {
        seq - 1
    } else {
        seq
    };
    s.t_sampled_ns = monotonic_ns();
    s.plant_time_s = if defect == Defect::HardwareClock {
        started.elapsed().as_secs_f64()
    } else {
        seq as f64 * PERIOD_S
    };
    s.x.copy_from_slice(sim.state().as_slice());
    if positions_only {
        (s.x[1], s.x[3], s.x[5]) = (0.0, 0.0, 0.0);
    }
    if defect == Defect::ReversedRod2 {
        (s.x[4], s.x[5]) = (2.0 * PI - s.x[4], -s.x[5]);
    }
    if defect == Defect::NanState && seq >= 300 {
        s.x[5] = f64::NAN;
    }
    s.u_applied = if seq > 0 { tick.u } else { 0.0 };
    if let Some((c, received_ns)) = held.filter(|_| !dog.safe) {
        s.command_seq_applied = c.seq;
        s.t_command_received_ns = received_ns;
    }
    let missed = seq > 0
        && defect != Defect::NoCommandMissed
        && (!tick.fresh || defect == Defect::FlagsEveryTickMissed);
    s.flags = [
        (!positions_only, StateFlags::VELOCITIES_VALID),
        (defect != Defect::HardwareClock, StateFlags::SIMULATED),
        (lockstep, StateFlags::LOCKSTEP),
        (dog.safe, StateFlags::SAFE_STATE),
        (missed, StateFlags::COMMAND_MISSED),
        (tick.end_stop, StateFlags::RAIL_END_STOP),
        (
            tick.saturated && defect != Defect::HidesSaturation,
            StateFlags::ACTUATOR_SATURATED,
        ),
        (tick.last, StateFlags::END_OF_RUN),
    ]
    .iter()
    .filter(|(on, _)| *on)
    .fold(0, |flags, (_, bit)| flags | bit);
    s
}

/// Reads commands until one answers state `seq` (or a signal asks to stop); returns the newest.
fn wait_for_answer(
    bus: &PlantEndpoint,
    seq: u64,
    mut newest: Option<(Command, u64)>,
) -> anyhow::Result<Option<(Command, u64)>> {
    while !shutdown::requested() {
        while let Some(c) = bus.try_receive()? {
            newest = Some((c, monotonic_ns()));
        }
        // Any answer, usable or refused, lets the plant step.
        if newest.is_some_and(|(c, _)| c.seq >= seq) {
            break;
        }
        bus.wait_event(Duration::from_millis(1))?;
    }
    Ok(newest)
}

fn main() -> anyhow::Result<()> {
    let args: Args = plant::runtime::flags::parse("test_driver");
    let defect = args.defect;
    let loop_name = LoopName::new(&args.loop_name).map_err(|e| anyhow::anyhow!("{e}"))?;
    shutdown::install();
    // In lockstep the driver sleeps on `command-ready` while it waits for each answer.
    let wait = if args.lockstep {
        WaitMode::Event
    } else {
        WaitMode::Spin
    };
    let bus = PlantEndpoint::plant(&loop_name, &args.bus, wait)?;
    bus.wait_for_peer(Duration::from_secs(60), shutdown::flag())?;
    let limits = Limits::default();
    let hanging = plant::StateVector::from_row_slice(&plant::model::HANGING);
    let mut sim = Simulator::new(Model::default(), limits, 4, hanging);
    let (mut dog, mut held, mut end_stop) = (Watchdog::default(), None::<(Command, u64)>, false);
    let mut newest = None::<(Command, u64)>;
    let started = Instant::now();
    for seq in 0u64.. {
        // A signal ends the run with one last state, flagged END_OF_RUN.
        let last = shutdown::requested();
        if last && defect == Defect::NoEndOfRun {
            return Ok(());
        }
        while let Some(c) = bus.try_receive()? {
            newest = Some((c, monotonic_ns()));
        }
        let fresh = seq > 0 && newest.is_some_and(|(c, _)| usable(&c, seq - 1, defect));
        if fresh {
            held = newest;
        }
        dog.tick(fresh, defect);
        let commanded = held.map_or(0.0, |(c, _)| c.u);
        // The brake knows the cart's speed (a real driver's drive does).
        let brake = (-sim.state()[1] / (5.0 * PERIOD_S)).clamp(-limits.u_max, limits.u_max);
        let saturated = !dog.safe && commanded.abs() > limits.u_max;
        let u = match (dog.safe, defect) {
            (true, Defect::DrivesInSafeState) => commanded,
            (true, Defect::CoastsPositionsOnly) => 0.0,
            (true, _) => brake,
            (false, _) => commanded.clamp(-limits.u_max, limits.u_max),
        };
        let driven = match defect {
            Defect::SignFlip => -u,
            Defect::WrongUnits => u * 0.01,
            _ => u,
        };
        if seq > 0 {
            end_stop |= sim.step(driven, PERIOD_S).hit_end_stop;
        }
        let tick = Tick {
            seq,
            u,
            fresh,
            saturated,
            end_stop,
            last,
        };
        let mut s = report(&sim, &tick, &dog, held, started, defect, args.lockstep);
        s.t_published_ns = monotonic_ns();
        let published = defect != Defect::SkipsSeq || seq % 50 != 25;
        if defect == Defect::NoStateReady {
            bus.publish_unnotified(s)?;
        } else if published {
            bus.send(s)?;
        }
        if last {
            // The answer to the last state, if it comes, changes nothing: a period to read it.
            std::thread::sleep(Duration::from_secs_f64(PERIOD_S));
            drop(bus);
            if defect == Defect::BadExitCode {
                std::process::exit(1);
            }
            return Ok(());
        }
        if args.lockstep {
            // No schedule: the next tick waits for the answer to this state (one not
            // published has none to wait for).
            if published {
                newest = wait_for_answer(&bus, seq, newest)?;
            }
            continue;
        }
        let deadline = started + Duration::from_secs_f64((seq + 1) as f64 * PERIOD_S);
        std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
    }
    Ok(())
}
