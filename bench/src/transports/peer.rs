//! The two thin peers of `bench transports` (the hidden `bench __transport-peer`), built from
//! the project's own loop code: the plant side steps the simulator backend the bus runs use
//! ([`plant::backend::SimBackend`], Table 1, hanging at rest) in lockstep, one frame out per
//! step, and applies each answer as `controller simulate` does; the controller side reads the
//! payload, then answers with [`controller::answer::decide`] on the default preset (the intake
//! check, the law, the guard: what `controller run` does per state). Only the transport
//! differs between runs, so every transport must produce the very same commands. With
//! `--rate-hz` the plant side is paced by the clock instead ([`super::paced`]); the
//! controller side is the same.
//!
//! Start-up with the harness: the controller binds its end and prints `ready [ADDR]` on
//! stderr; the plant (started after it, given ADDR) connects, prints `ready`, and waits for a
//! byte on stdin (the harness's go, so side-by-side loops start together). Each writes its
//! result as JSON to `--result` and exits 0.

use std::io::Read;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use bus_types::{Command, LoopName, State, StateFlags};
use plant::backend::{Backend, SimBackend};
use plant::runtime::bus::{BusArgs, WaitMode};
use plant::runtime::timing::monotonic_ns;
use serde::{Deserialize, Serialize};

use super::iox_link::{IoxController, IoxPlant};
use super::link::{
    ControllerLink, PlantLink, ReadMode, Transport, checksum, expected_checksum, fill_byte, region,
};
use super::shm_floor::{ShmController, ShmPlant};
use super::socket_link::{UdpBound, UdsListener, udp_plant, uds_plant};
use crate::stats::{self, Stats};

/// How long either side waits for the other (to connect, or for the next sample).
const PEER_TIMEOUT: Duration = Duration::from_secs(10);

/// Which side of the loop a peer is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    Plant,
    Controller,
}

/// Arguments of the hidden `bench __transport-peer` subcommand (given by the harness).
#[derive(Debug, clap::Args)]
pub struct PeerArgs {
    #[arg(long, value_enum)]
    pub role: Role,
    #[arg(long, value_enum)]
    pub transport: Transport,
    #[arg(long, value_enum)]
    pub wait: WaitMode,
    /// Extra payload bytes behind the State.
    #[arg(long)]
    pub payload: usize,
    #[arg(long, value_enum)]
    pub read: ReadMode,
    /// Lockstep steps (the plant's).
    #[arg(long, default_value_t = 0)]
    pub steps: u64,
    /// Steps at the start left out of the statistics (both sides', by the frame's seq).
    #[arg(long, default_value_t = 0)]
    pub warmup: u64,
    /// Real time at this rate (the plant's; absent: lockstep).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    #[arg(long)]
    pub cpu: Option<usize>,
    /// The loop's name (iceoryx2 services `dip-transports/NAME/...`).
    #[arg(long = "loop")]
    pub loop_name: String,
    #[command(flatten)]
    pub bus: BusArgs,
    /// The Unix socket's path, the controller's UDP address, or the floor's mapping.
    #[arg(long)]
    pub endpoint: Option<String>,
    /// Where the result goes (JSON).
    #[arg(long)]
    pub result: PathBuf,
}

/// What the plant side measured and computed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantResult {
    pub steps: u64,
    pub warmup_steps: u64,
    /// Wall time of all the lockstep steps (simulator, payload writes, transport, law), ns.
    pub elapsed_ns: u64,
    /// Frame published (payload written) to its answer taken, ns (after the warm-up).
    pub round_trip: Stats,
    /// The controller's own share of each round trip: frame taken to answer sent (payload
    /// read and law), from the answer's timestamps, ns.
    pub controller_time: Stats,
    /// The plant's state after the last step.
    pub final_state: [f64; 6],
    /// FNV-1a over every answer's `u` bits, stage and flags, in order.
    pub command_digest: u64,
    /// Answers with HOLD.
    pub holds: u64,
    /// Real time only: the schedule's figures (in lockstep `None`). In real time `steps` are
    /// the ticks, `round_trip` and `controller_time` cover the answers in time.
    #[serde(default)]
    pub realtime: Option<super::paced::RealtimeFigures>,
}

/// What the controller side saw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerResult {
    /// Frames answered.
    pub states: u64,
    /// Frames whose payload (the part read) was not the bytes the plant wrote for that step.
    pub payload_mismatches: u64,
    /// The law's own time per answer (`controller::answer::decide`: the intake check, the
    /// law, the guard; the payload read is before it), frames after the warm-up.
    pub law: Stats,
}

fn fnv(digest: u64, word: u64) -> u64 {
    word.to_le_bytes().iter().fold(digest, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The digest before the first answer.
pub const DIGEST_START: u64 = 0xcbf2_9ce4_8422_2325;

/// Adds one answer to a digest of answers.
pub fn digest_command(digest: u64, u: f64, stage: u32, flags: u32) -> u64 {
    fnv(
        fnv(digest, u.to_bits()),
        u64::from(stage) << 32 | u64::from(flags),
    )
}

fn endpoint(args: &PeerArgs) -> anyhow::Result<&str> {
    args.endpoint
        .as_deref()
        .with_context(|| format!("{} needs --endpoint", args.transport.as_str()))
}

fn write_result<T: Serialize>(path: &PathBuf, value: &T) -> anyhow::Result<()> {
    let text = serde_json::to_string(value)?;
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// Runs one peer.
pub fn peer_main(args: PeerArgs) -> anyhow::Result<()> {
    if let Some(cpu) = args.cpu {
        crate::rt::pin_to_cpu(cpu)?;
    }
    if args.wait == WaitMode::Event && !args.transport.can_block() {
        bail!("--transport {} only spins", args.transport.as_str());
    }
    match args.role {
        Role::Controller => controller_main(&args),
        Role::Plant => plant_main(&args),
    }
}

fn controller_main(args: &PeerArgs) -> anyhow::Result<()> {
    let loop_name = LoopName::new(&args.loop_name)?;
    let mut link: Box<dyn ControllerLink> = match args.transport {
        Transport::Iox => {
            let link = IoxController::open(&loop_name, &args.bus, args.wait)?;
            eprintln!("ready");
            Box::new(link)
        }
        Transport::Shm => {
            let link = ShmController::open(endpoint(args)?.as_ref(), args.payload)?;
            eprintln!("ready");
            Box::new(link)
        }
        Transport::Uds => {
            let listener = UdsListener::bind(endpoint(args)?.as_ref())?;
            eprintln!("ready");
            Box::new(listener.accept(args.wait, args.payload)?)
        }
        Transport::Udp => {
            let bound = UdpBound::bind(args.payload)?;
            eprintln!("ready {}", bound.addr()?);
            Box::new(bound.accept(args.wait, args.payload)?)
        }
    };
    let result = answer_frames(link.as_mut(), args.read, args.warmup)?;
    write_result(&args.result, &result)
}

/// Answers every frame until END_OF_RUN: reads the payload, checks it, runs the law.
fn answer_frames(
    link: &mut dyn ControllerLink,
    read: ReadMode,
    warmup: u64,
) -> anyhow::Result<ControllerResult> {
    let mut law = controller::Controller::from_preset("default")?;
    let check = law.config().state_check;
    let mut law_time = stats::histogram();
    let mut result = ControllerResult {
        states: 0,
        payload_mismatches: 0,
        law: Stats::default(),
    };
    let mut last = Instant::now();
    loop {
        let mut frame: Option<(State, u64)> = None;
        let got = link.try_recv_state(&mut |state, payload| {
            let received = monotonic_ns();
            let part = region(payload, read);
            if checksum(part) != expected_checksum(part.len(), fill_byte(state.seq)) {
                result.payload_mismatches += 1;
            }
            frame = Some((*state, received));
        })?;
        let Some((state, received)) = frame.filter(|_| got) else {
            if last.elapsed() > PEER_TIMEOUT {
                bail!("no frame from the plant for {PEER_TIMEOUT:?}");
            }
            link.wait(Duration::from_millis(100))?;
            continue;
        };
        last = Instant::now();
        if state.flags & StateFlags::END_OF_RUN != 0 {
            result.law = Stats::of(&law_time);
            return Ok(result);
        }
        let law_started = monotonic_ns();
        let decision = controller::answer::decide(&check, &mut law, false, &state, received);
        let computed = monotonic_ns();
        let mut command = decision.command(&state, received, computed);
        command.t_published_ns = monotonic_ns();
        link.send_command(&command)?;
        result.states += 1;
        if state.seq >= warmup {
            stats::record(&mut law_time, computed - law_started);
        }
    }
}

fn plant_main(args: &PeerArgs) -> anyhow::Result<()> {
    let loop_name = LoopName::new(&args.loop_name)?;
    let mut link: Box<dyn PlantLink> = match args.transport {
        Transport::Iox => {
            let link = IoxPlant::open(&loop_name, &args.bus, args.wait, args.payload)?;
            let started = Instant::now();
            while !link.peer_present() {
                if started.elapsed() > PEER_TIMEOUT {
                    bail!("no controller appeared within {PEER_TIMEOUT:?}");
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Box::new(link)
        }
        Transport::Shm => Box::new(ShmPlant::open(endpoint(args)?.as_ref(), args.payload)?),
        Transport::Uds => Box::new(uds_plant(
            endpoint(args)?.as_ref(),
            args.wait,
            args.payload,
        )?),
        Transport::Udp => {
            let addr = endpoint(args)?
                .parse()
                .context("--endpoint is not a UDP address")?;
            Box::new(udp_plant(addr, args.wait, args.payload)?)
        }
    };
    eprintln!("ready");
    let mut go = [0u8; 1];
    std::io::stdin()
        .read_exact(&mut go)
        .context("the harness never said go")?;
    let result = match args.rate_hz {
        None => run_lockstep(link.as_mut(), args.steps, args.warmup)?,
        Some(rate) => super::paced::run_realtime(
            link.as_mut(),
            &super::paced::Schedule {
                ticks: args.steps,
                warmup: args.warmup,
                rate_hz: rate,
                wait: args.wait,
            },
        )?,
    };
    write_result(&args.result, &result)
}

/// Waits for the answer to step `seq` (older answers are skipped).
fn answer_to(link: &mut dyn PlantLink, seq: u64) -> anyhow::Result<Command> {
    let deadline = monotonic_ns() + PEER_TIMEOUT.as_nanos() as u64;
    loop {
        if let Some(command) = link.try_recv_command()?
            && command.seq == seq
        {
            return Ok(command);
        }
        let now = monotonic_ns();
        if now >= deadline {
            bail!("no answer to step {seq} within {PEER_TIMEOUT:?}");
        }
        link.wait(Duration::from_nanos(deadline - now))?;
    }
}

/// The lockstep loop: state out, answer back, the answer applied for one period.
fn run_lockstep(link: &mut dyn PlantLink, steps: u64, warmup: u64) -> anyhow::Result<PlantResult> {
    let config = controller::Config::load("default")?;
    let dt = config.period_s;
    let mut plant = SimBackend::new(controller::closed_loop::RunConfig::new(config).simulator());
    let mut round_trip = stats::histogram();
    let mut controller_time = stats::histogram();
    let (mut digest, mut holds) = (DIGEST_START, 0u64);
    let started = monotonic_ns();
    for k in 0..steps {
        let mut state = State::zeroed();
        state.seq = k;
        state.plant_time_s = k as f64 * dt;
        state.x = plant.read().x;
        state.flags = StateFlags::SIMULATED | StateFlags::LOCKSTEP | StateFlags::VELOCITIES_VALID;
        state.t_sampled_ns = monotonic_ns();
        link.send_frame(&mut state, fill_byte(k))?;
        let command = answer_to(link, k)?;
        let back = monotonic_ns();
        if k >= warmup {
            stats::record(&mut round_trip, back - state.t_published_ns);
            stats::record(
                &mut controller_time,
                command
                    .t_published_ns
                    .saturating_sub(command.t_state_received_ns),
            );
        }
        digest = digest_command(digest, command.u, command.stage, command.flags);
        holds += u64::from(command.flags & bus_types::CommandFlags::HOLD != 0);
        plant.write(command.u);
        plant.advance(dt);
    }
    let elapsed_ns = monotonic_ns() - started;
    let mut end = State::zeroed();
    end.seq = steps;
    end.flags = StateFlags::END_OF_RUN;
    link.send_frame(&mut end, fill_byte(steps))?;
    Ok(PlantResult {
        steps,
        warmup_steps: warmup.min(steps),
        elapsed_ns,
        round_trip: Stats::of(&round_trip),
        controller_time: Stats::of(&controller_time),
        final_state: plant.read().x,
        command_digest: digest,
        holds,
        realtime: None,
    })
}
