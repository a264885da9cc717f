//! `bench swingup`: the one-command demo. The swing-up from hanging with the plant and the
//! controller as two pinned processes over iceoryx2, real-time at 1 kHz (or lockstep, as fast
//! as the machine allows), live progress, a short report, the trajectory, histograms and plots.
//!
//! Live progress comes from an extra subscriber on the loop's state and command services,
//! polled 10 times a second from this (unpinned, mostly sleeping) process: the publishers
//! deliver one more copy per sample, nothing waits for it. `--quiet` leaves it out.
//!
//! The command in its parts: [`orchestrate`] runs the processes with the live view,
//! [`collect`] reads what they wrote, [`trajectory`] judges the plant's trajectory and makes
//! the summary (pure), [`render`] makes the plots and the report.

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use bus_types::LoopName;
use plant::runtime::flags::within;
use plant::runtime::timing::{self, Stats};
use serde::{Deserialize, Serialize};

use crate::WaitMode;
use crate::harness::{
    Binaries, Build, ControllerOptions, LoopFlags, Namespace, Options, PlantOptions,
};
use crate::monitor::Background;
use crate::outputs::{McapArgs, OutputArgs, PlotArgs};

pub mod collect;
pub mod orchestrate;
pub mod render;
pub mod trajectory;

/// The plant's clock (`--clock`): the plant's own clock mode.
pub use plant::runner::ClockMode as Clock;
pub use trajectory::{TrajRow, judge, read_trajectory};

/// Arguments of `bench swingup`.
#[derive(Debug, clap::Args)]
#[command(
    mut_arg("json", |a| a.help("Also write the JSON summary here")),
    mut_arg("out_dir", |a| a.help("Output directory (default `out/swingup-<UTC timestamp>`)"))
)]
pub struct SwingupArgs {
    #[arg(long, value_enum, default_value_t = Clock::Realtime)]
    pub clock: Clock,
    /// Control rate [1, 100000] Hz.
    #[arg(long, default_value_t = 1000.0, value_parser = within(1.0, 100_000.0))]
    pub rate: f64,
    /// Plant time [0.01, 3600] s.
    #[arg(long, default_value_t = 20.0, value_parser = within(0.01, 3600.0))]
    pub duration: f64,
    /// Wake-up mode of both processes (default: event in real time, so at most one core
    /// spins on a 2-core machine; spin in lockstep, for throughput).
    #[arg(long, value_enum)]
    pub wait: Option<WaitMode>,
    /// Initial state (`plant run --init`), default hanging at rest.
    #[arg(long, default_value = "0,0,pi,0,pi,0", allow_hyphen_values = true)]
    pub init: String,
    /// Controller preset.
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// The rig as the controller believes it (`controller run --model`): a parameter file.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// The plant behind the bus: our RK4 simulator, or the independent rapier multibody.
    #[arg(long, value_enum, default_value_t = plant::backend::BackendKind::Sim)]
    pub backend: plant::backend::BackendKind,
    /// The rig the plant simulates (`plant run --params`), when it is not Table 1.
    #[arg(long, value_name = "FILE")]
    pub plant_params: Option<PathBuf>,
    /// More `plant run` flags (`bench calibrate`'s encoders), after the others.
    #[arg(skip)]
    pub plant_args: Vec<String>,
    /// CPU of the plant [0, 1023].
    #[arg(long, default_value_t = 0, value_parser = within(0usize, 1023))]
    pub plant_cpu: usize,
    /// CPU of the controller [0, 1023].
    #[arg(long, default_value_t = 1, value_parser = within(0usize, 1023))]
    pub controller_cpu: usize,
    /// Ask for SCHED_FIFO at this priority (carries on when not granted) [1, 99].
    #[arg(long, value_parser = within(1, 99))]
    pub rt_priority: Option<i32>,
    /// Lock memory with mlockall (carries on when not granted).
    #[arg(long)]
    pub mlock: bool,
    #[command(flatten)]
    pub outputs: OutputArgs,
    /// No live progress (no extra subscriber on the bus).
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub plots: PlotArgs,
    #[command(flatten)]
    pub mcap: McapArgs,
    #[command(flatten)]
    pub live: crate::monitor::LiveArgs,
    /// Real time: seconds of each floor (bare periodic loop, raw iceoryx2 ping-pong) measured
    /// first with the same cores, rate, wake-up and priority, to read the loop's figures
    /// against (0 = none) [0, 600] s.
    #[arg(long, default_value_t = 5.0, value_parser = within(0.0, 600.0))]
    pub floor_s: f64,
}

/// The swing-up summary: the keys of `controller simulate`, plus the loop's own figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwingupSummary {
    pub success: bool,
    pub upright_time_s: Option<f64>,
    pub max_abs_x_m: f64,
    pub max_abs_u: f64,
    pub stage_times_s: BTreeMap<String, f64>,
    pub rail_touched: bool,
    pub end_stop_hits: u64,
    pub held_at_end: bool,
    pub duration_s: f64,
    pub final_state: [f64; 6],
    /// Plant steps per second of wall time (each a full round trip in lockstep).
    pub steps_per_s: f64,
    pub clock: Clock,
    pub wait: WaitMode,
    pub rate_hz: f64,
    /// Ticks without a fresh answer (the plant held the last command), and safe-state entries.
    pub missed: u64,
    pub safe_state_entries: u64,
    pub round_trip: Stats,
    pub control_law: Stats,
    pub tick_lateness: Stats,
    pub plant_cpu: usize,
    pub controller_cpu: usize,
    pub rt_priority_granted: bool,
    pub mlock_granted: bool,
    /// Real time: the floors measured before the swing-up (`--floor-s`).
    #[serde(default)]
    pub floors: Option<crate::report::Floors>,
    pub files: BTreeMap<String, String>,
}

/// Runs `bench swingup`.
pub fn run(args: SwingupArgs) -> anyhow::Result<ExitCode> {
    plant::runner::ticks_for("--duration", args.duration, args.rate)?;
    // The controller would refuse a bad model file too, but only after the floors ran.
    controller::Config::load_with_model(&args.preset, args.model.as_deref())
        .with_context(|| format!("--preset {:?}", args.preset))?;
    if let Some(p) = &args.plant_params {
        plant::Params::from_file(p).context("--plant-params")?;
    }
    let wait = args.wait.unwrap_or(match args.clock {
        Clock::Realtime => WaitMode::Event,
        Clock::Lockstep => WaitMode::Spin,
    });
    let out_dir = args.outputs.prepare("swingup")?;
    let binaries = Binaries::locate(Build::WhenStale)?;
    let ns = Namespace::new("su")?;
    let loop_name = LoopName::new(&format!("swingup-{}", std::process::id()))?;
    eprintln!(
        "bench swingup: {} at {:.0} Hz for {:.1} s of plant time, wait {}, plant on cpu {}, controller on cpu {}",
        args.clock.as_str(),
        args.rate,
        args.duration,
        wait.as_str(),
        args.plant_cpu,
        args.controller_cpu
    );
    let floors = floors(&args, wait)?;
    let mut controller_opts = ControllerOptions::new(&out_dir).preset(&args.preset);
    if let Some(model) = &args.model {
        controller_opts = controller_opts.args([OsStr::new("--model"), model.as_os_str()]);
    }
    let backend = match args.backend {
        plant::backend::BackendKind::Sim => "sim",
        plant::backend::BackendKind::Rapier => "rapier",
    };
    let flags = LoopFlags {
        wait,
        peer_timeout_s: 10.0,
        rt_priority: args.rt_priority,
        mlock: args.mlock,
    };
    let mut plant_opts = PlantOptions::new(&out_dir)
        .clock(args.clock)
        .rate(args.rate)
        .duration(args.duration)
        .args(["--init", args.init.as_str(), "--backend", backend]);
    if let Some(p) = &args.plant_params {
        plant_opts = plant_opts.args([OsStr::new("--params"), p.as_os_str()]);
    }
    plant_opts = plant_opts.args(&args.plant_args);
    let recording = Background::start_in(
        args.mcap.no_mcap,
        args.live.port(),
        &loop_name,
        &ns.bus_args(),
        &out_dir,
        args.plant_params.as_deref(),
    )?;
    orchestrate::run_loop(
        &binaries,
        ns,
        loop_name,
        &flags.apply(plant_opts, Some(args.plant_cpu)),
        &flags.apply(controller_opts, Some(args.controller_cpu)),
        &args,
    )?;

    let written = collect::read_outputs(&out_dir)?;
    let mut summary = trajectory::summarise(&args, wait, &written);
    summary.floors = floors;
    // Without the file there is nothing to count (the live view has gone with the run).
    if Background::finish_some(recording, "bench swingup", args.mcap.no_mcap)?.is_some()
        && !args.mcap.no_mcap
    {
        summary
            .files
            .insert("mcap".into(), crate::mcap_record::FILE_NAME.into());
    }

    // The files and the report.
    render::list_files(&mut summary.files);
    if !args.plots.no_plots {
        render::plots(&out_dir, &args, &mut summary, &written)?;
    }
    timing::write_json(&out_dir.join("swingup-summary.json"), &summary)?;
    if let Some(json) = &args.outputs.json {
        timing::write_json(json, &summary)?;
    }
    render::print_report(&summary);
    println!("wrote {}", out_dir.display());
    Ok(ExitCode::SUCCESS)
}

/// Real time: the floors before the swing-up (`--floor-s`); none in lockstep or at 0 s.
fn floors(args: &SwingupArgs, wait: WaitMode) -> anyhow::Result<Option<crate::report::Floors>> {
    if !(args.floor_s.is_finite() && args.floor_s >= 0.0) {
        bail!("--floor-s {}: must be 0 or more", args.floor_s);
    }
    if !(args.clock == Clock::Realtime && args.floor_s > 0.0) {
        return Ok(None);
    }
    eprintln!(
        "bench swingup: floors first, {} s each (bare periodic loop, raw iceoryx2 ping-pong)",
        args.floor_s
    );
    Ok(Some(crate::floors_cmd::measure_floors(
        args.floor_s,
        args.rate,
        wait,
        Some(args.plant_cpu),
        Some(args.controller_cpu),
        args.rt_priority,
        args.mlock,
    )?))
}
