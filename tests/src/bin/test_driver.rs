//! A small real-time plant driver written from the driver contract, for testing the
//! conformance suite: correct by default, or broken in one rule with `--defect NAME`, so the
//! suite's own tests prove it catches each broken rule and accepts each legal variant.
//!
//! `test_driver --loop NAME --iox-prefix P --iox-root DIR [--defect NAME]`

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
}

#[derive(Debug, clap::Parser)]
struct Args {
    #[arg(long = "loop")]
    loop_name: String,
    #[command(flatten)]
    bus: BusArgs,
    #[arg(long, value_enum, default_value_t = Defect::None)]
    defect: Defect,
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
            if self.misses >= limit {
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

fn main() -> anyhow::Result<()> {
    let args: Args = plant::runtime::flags::parse("test_driver");
    let loop_name = LoopName::new(&args.loop_name).map_err(|e| anyhow::anyhow!("{e}"))?;
    shutdown::install();
    let bus = PlantEndpoint::plant(&loop_name, &args.bus, WaitMode::Spin)?;
    bus.wait_for_peer(Duration::from_secs(60), shutdown::flag())?;
    let limits = Limits::default();
    let hanging = plant::StateVector::from_row_slice(&plant::model::HANGING);
    let mut sim = Simulator::new(Model::default(), limits, 4, hanging);
    let positions_only = args.defect == Defect::CoastsPositionsOnly;
    let (mut dog, mut held, mut end_stop) = (Watchdog::default(), None::<Command>, false);
    let (mut newest, mut received_ns) = (None::<Command>, 0);
    let started = Instant::now();
    for seq in 0u64.. {
        if shutdown::requested() {
            return Ok(());
        }
        while let Some(c) = bus.try_receive()? {
            newest = Some(c);
            received_ns = monotonic_ns();
        }
        let fresh = seq > 0 && newest.is_some_and(|c| usable(&c, seq - 1, args.defect));
        if fresh {
            held = newest;
        }
        dog.tick(fresh, args.defect);
        let commanded = held.map_or(0.0, |c| c.u);
        let brake = (-sim.state()[1] / (5.0 * PERIOD_S)).clamp(-limits.u_max, limits.u_max);
        let saturated = !dog.safe && commanded.abs() > limits.u_max;
        let u = match (dog.safe, args.defect) {
            (true, Defect::DrivesInSafeState) => commanded,
            (true, Defect::CoastsPositionsOnly) => 0.0,
            (true, _) => brake,
            (false, _) => commanded.clamp(-limits.u_max, limits.u_max),
        };
        if seq > 0 {
            end_stop |= sim.step(u, PERIOD_S).hit_end_stop;
        }
        let mut s = State::zeroed();
        s.seq = seq;
        s.t_sampled_ns = monotonic_ns();
        s.plant_time_s = if args.defect == Defect::HardwareClock {
            started.elapsed().as_secs_f64()
        } else {
            seq as f64 * PERIOD_S
        };
        s.x.copy_from_slice(sim.state().as_slice());
        if positions_only {
            (s.x[1], s.x[3], s.x[5]) = (0.0, 0.0, 0.0);
        }
        s.u_applied = if seq > 0 { u } else { 0.0 };
        if let Some(c) = held.filter(|_| !dog.safe) {
            s.command_seq_applied = c.seq;
            s.t_command_received_ns = received_ns;
        }
        let missed = seq > 0 && (!fresh || args.defect == Defect::FlagsEveryTickMissed);
        s.flags = [
            (!positions_only, StateFlags::VELOCITIES_VALID),
            (args.defect != Defect::HardwareClock, StateFlags::SIMULATED),
            (dog.safe, StateFlags::SAFE_STATE),
            (missed, StateFlags::COMMAND_MISSED),
            (end_stop, StateFlags::RAIL_END_STOP),
            (
                saturated && args.defect != Defect::HidesSaturation,
                StateFlags::ACTUATOR_SATURATED,
            ),
        ]
        .iter()
        .filter(|(on, _)| *on)
        .fold(0, |flags, (_, bit)| flags | bit);
        s.t_published_ns = monotonic_ns();
        if args.defect != Defect::SkipsSeq || seq % 50 != 25 {
            bus.send(s)?;
        }
        let deadline = started + Duration::from_secs_f64((seq + 1) as f64 * PERIOD_S);
        std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
    }
    Ok(())
}
