//! `plant replay` and `plant recording`: feed a recorded run's states to a controller and
//! compare its commands with the recorded ones, bit for bit; print or convert recordings.
//!
//! The replay is a [`Backend`] like any plant: the runner publishes recorded state k as
//! state k (lockstep), so a deterministic controller must answer exactly as it did when the
//! run was recorded. A difference is a regression in the controller (or a non-deterministic
//! one), and the command says at which seq it first appeared.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use bus_types::StateFlags;

use crate::backend::{Backend, BackendInfo, BackendKind, Health, Reading};
use crate::recording::Recording;
use crate::runner::{ClockMode, PlantConfig, RunArgs, execute};
use crate::runtime::bus::{BusArgs, WaitMode};
use crate::runtime::flags::RtArgs;
use crate::runtime::output::OutputFile;
use crate::simulator::Limits;

/// Recorded states played back in order; commands are taken and ignored.
#[derive(Debug, Clone)]
pub struct ReplayBackend {
    states: Vec<([f64; 6], u32)>,
    k: usize,
}

impl ReplayBackend {
    /// Plays the states of `recording` (at least one).
    pub fn new(recording: &Recording) -> anyhow::Result<Self> {
        let states: Vec<([f64; 6], u32)> = recording.states().map(|s| (s.x, s.flags)).collect();
        if states.is_empty() {
            bail!("the recording holds no states");
        }
        Ok(Self { states, k: 0 })
    }

    /// Number of recorded states.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// True when there is nothing to replay (never, by construction).
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

impl Backend for ReplayBackend {
    fn info(&self) -> BackendInfo {
        BackendInfo {
            name: "replay",
            // Time advances only when the runner steps: lockstep is possible.
            simulated: true,
            velocities_measured: self.states[0].1 & StateFlags::VELOCITIES_VALID != 0,
            limits: Limits::default(),
        }
    }

    fn read(&mut self) -> Reading {
        let (x, flags) = self.states[self.k];
        // The runner owns the loop flags (safe state, misses, lockstep, end of run); the
        // backend's own are replayed as recorded.
        let owned = StateFlags::VELOCITIES_VALID
            | StateFlags::SIMULATED
            | StateFlags::RAIL_END_STOP
            | StateFlags::ACTUATOR_SATURATED;
        Reading {
            x,
            flags: flags & owned,
        }
    }

    fn write(&mut self, _u: f64) {}

    fn advance(&mut self, _dt: f64) {
        self.k = (self.k + 1).min(self.states.len() - 1);
    }

    fn health(&self) -> Health {
        Health {
            ok: true,
            end_stop_hits: 0,
            fault: None,
        }
    }
}

/// Arguments of `plant replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The recording to play (`plant run --record FILE`).
    #[arg(long)]
    pub recording: PathBuf,
    /// Loop name the controller listens on.
    #[arg(long = "loop", default_value = "default")]
    pub loop_name: String,
    /// How to wait for commands.
    #[arg(long, value_enum, default_value_t = WaitMode::Spin)]
    pub wait: WaitMode,
    /// Seconds to wait for the controller, and for each command [0.001, 3600].
    #[arg(long, default_value_t = 5.0, value_parser = crate::runtime::flags::within(0.001, 3600.0))]
    pub peer_timeout: f64,
    /// Where to write the replay's own summary, histograms and trajectory.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Record the replay itself (a recording of a replay replays to the same commands).
    #[arg(long)]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub bus: BusArgs,
}

/// Result of comparing replayed commands with recorded ones.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Comparison {
    /// States that had a recorded answer.
    pub compared: usize,
    /// Those whose replayed answer differs in `u` (bits) or stage, or never came.
    pub differing: usize,
    /// The first differing seq.
    pub first_difference: Option<u64>,
}

/// Runs `plant replay`: exit 0 when every command matches, 1 when any differs.
pub fn run(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    let recording = Recording::read(&args.recording)?;
    let backend = ReplayBackend::new(&recording)?;
    let period = recording.header.period_s;
    if !(period.is_finite() && period > 0.0) {
        bail!(
            "{}: period_s {period} in the header is not a period",
            args.recording.display()
        );
    }
    let ticks = backend.len() - 1;
    if ticks == 0 {
        bail!(
            "{}: one state only; nothing to replay",
            args.recording.display()
        );
    }
    let run_args = RunArgs {
        loop_name: args.loop_name.clone(),
        clock: ClockMode::Lockstep,
        rate: 1.0 / period,
        duration: ticks as f64 * period,
        phase_us: None,
        init: "0,0,0,0,0,0".to_owned(),
        params: None,
        // The replay backend is neither engine; these only fill the flags.
        backend: BackendKind::Sim,
        substeps: 1,
        engine_substeps: 1,
        cpu: None,
        wait: args.wait,
        watchdog_periods: 1,
        command_max_age: 0,
        peer_timeout: args.peer_timeout,
        out_dir: args.out_dir.clone(),
        rt: RtArgs::default(),
        record: args.record.clone(),
        // A replay feeds back exactly what was recorded: no faults on top.
        faults: Default::default(),
        bus: args.bus.clone(),
        probe_floor: false,
    };
    let mut cfg = PlantConfig::from_args(&run_args)?;
    // The recorded run's length, exactly (the duration above may round).
    cfg.ticks = ticks as u64;
    // No safe state: the replay feeds back what was recorded, whatever the controller answers.
    cfg.watchdog_periods = u64::MAX / 2;
    let (plant, summary) = execute(&run_args, cfg, backend, true).context("replay")?;
    if let Some(error) = &summary.run.error {
        // A failed run or a lost output: the comparison would not be the whole story.
        eprintln!("plant replay: error: {error}");
        return Ok(ExitCode::from(1));
    }
    let cmp = compare(&recording, plant.records());
    match cmp.first_difference {
        None => {
            eprintln!(
                "plant replay: {} commands compared, all identical to {}",
                cmp.compared,
                args.recording.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Some(seq) => {
            eprintln!(
                "plant replay: {} of {} commands differ from {}; the first at seq {seq}",
                cmp.differing,
                cmp.compared,
                args.recording.display()
            );
            Ok(ExitCode::from(1))
        }
    }
}

/// Compares the recorded answer to each state with the replay's (the runner's per-tick log).
pub fn compare(
    recording: &Recording,
    replayed: &[crate::runtime::stream::TickRecord],
) -> Comparison {
    let mut cmp = Comparison {
        compared: 0,
        differing: 0,
        first_difference: None,
    };
    let mut seen = vec![false; replayed.len()];
    for c in recording.commands() {
        let k = c.seq as usize;
        if k >= replayed.len() || seen[k] {
            continue;
        }
        seen[k] = true;
        cmp.compared += 1;
        let r = &replayed[k];
        let same =
            r.command_seq == Some(c.seq) && r.u.to_bits() == c.u.to_bits() && r.stage == c.stage;
        if !same {
            cmp.differing += 1;
            cmp.first_difference.get_or_insert(c.seq);
        }
    }
    cmp
}

/// Arguments of `plant recording`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecordingArgs {
    /// The recording.
    pub file: PathBuf,
    /// Write `<prefix>-states.csv` and `<prefix>-commands.csv` instead of printing a summary.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write the recording as this MCAP file (the channels of `bench monitor`, for Foxglove)
    /// instead of printing a summary.
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
    /// The rig's parameter file, for the rods' lengths in the MCAP file's 3D view (default
    /// Table 1).
    #[arg(long, value_name = "FILE", requires = "mcap")]
    pub params: Option<PathBuf>,
}

/// Runs `plant recording`: a summary of a recording, or its CSV or MCAP conversion.
pub fn recording_command(args: RecordingArgs) -> anyhow::Result<ExitCode> {
    // Both outputs are opened before the recording is read, so a bad --csv is refused first.
    let outputs = match &args.csv {
        Some(prefix) => {
            let open = |what: &str| {
                let path = PathBuf::from(format!("{}-{what}.csv", prefix.display()));
                OutputFile::create(&path).with_context(|| format!("--csv {}", prefix.display()))
            };
            Some((open("states")?, open("commands")?))
        }
        None => None,
    };
    let geometry = match (&args.mcap, &args.params) {
        (Some(path), params) => {
            crate::runtime::output::probe_file(path)
                .with_context(|| format!("--mcap {}", path.display()))?;
            let p = match params {
                Some(file) => crate::Params::from_file(file).context("--params")?,
                None => crate::Params::TABLE_1,
            };
            Some(crate::mcap_record::Geometry::of(&p))
        }
        (None, _) => None,
    };
    let rec = Recording::read(&args.file)?;
    if let (Some(path), Some(geometry)) = (&args.mcap, geometry) {
        let counts = crate::mcap_record::write_recording(&rec, path, &geometry)?;
        println!(
            "wrote {}: {} states, {} commands, {} events",
            path.display(),
            counts.states,
            counts.commands,
            counts.events
        );
    }
    if let Some((states_file, commands_file)) = outputs {
        let (states, commands) = rec.to_csv();
        let paths = format!(
            "{} and {}",
            states_file.path().display(),
            commands_file.path().display()
        );
        let failures: Vec<_> = [(states_file, states), (commands_file, commands)]
            .into_iter()
            .filter_map(|(file, text)| file.write(|w| w.write_all(text.as_bytes())).err())
            .collect();
        for e in &failures {
            eprintln!("plant recording: error: {e}");
        }
        if !failures.is_empty() {
            return Ok(ExitCode::from(1));
        }
        println!("wrote {paths}");
        return Ok(ExitCode::SUCCESS);
    }
    if args.mcap.is_some() {
        return Ok(ExitCode::SUCCESS);
    }
    let h = &rec.header;
    let states = rec.states().count();
    let commands = rec.commands().count();
    println!(
        "{}: {} v{}, contract v{}, loop {:?}, period {} s, {}",
        args.file.display(),
        h.format,
        h.format_version,
        h.contract_version,
        h.loop_name,
        h.period_s,
        h.source
    );
    println!("{states} states, {commands} commands");
    if let (Some(first), Some(last)) = (rec.states().next(), rec.states().last()) {
        println!(
            "first state seq {} at {} s: x = {:?}",
            first.seq, first.plant_time_s, first.x
        );
        println!(
            "last state  seq {} at {} s: x = {:?}",
            last.seq, last.plant_time_s, last.x
        );
    }
    Ok(ExitCode::SUCCESS)
}
