//! `bench calibrate`: a rig's calibration in one command. Three steps, each over the bus or
//! on its files as a user would run them:
//! 1. the excitation run: `plant run --record` and `controller excite` as two processes
//!    (lockstep by default), the rig given to the plant with `--plant-params` and, with
//!    `--encoders`, its 4096-count encoders and positions only;
//! 2. identification of that recording (`controller identify`'s code), the model file written
//!    as `model.toml`, and its values printed beside the truth (the plant's parameters:
//!    `--plant-params`, or Table 1);
//! 3. the swing-up of the same plant with the identified model (`bench swingup --model`).
//!
//! Outputs under `--out-dir`: `excite/` (both processes' files and `calibration.diprec`),
//! `model.toml`, `swingup/` (as `bench swingup` writes it) and `calibrate-summary.json`.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use bus_types::LoopName;
use controller::identify_cli;
use plant::Params;
use plant::backend::BackendKind;
use plant::runtime::flags::within;
use plant::runtime::output::OutputFile;
use serde::{Deserialize, Serialize};

use crate::WaitMode;
use crate::harness::{
    Binaries, Build, ControllerOptions, Launcher, LoopFlags, Namespace, Options, PlantOptions,
};
use crate::swingup::{Clock, SwingupArgs, SwingupSummary};

/// Arguments of `bench calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The plant's clock in both runs.
    #[arg(long, value_enum, default_value_t = Clock::Lockstep)]
    pub clock: Clock,
    /// Control rate [100, 10000] Hz.
    #[arg(long, default_value_t = 1000.0, value_parser = within(100.0, 10_000.0))]
    pub rate: f64,
    /// Seconds of excitation [5, 600].
    #[arg(long, default_value_t = controller::excite::DEFAULT_DURATION_S, value_parser = within(5.0, 600.0))]
    pub duration: f64,
    /// Seconds of the swing-up with the identified model [1, 600].
    #[arg(long, default_value_t = 20.0, value_parser = within(1.0, 600.0))]
    pub swingup_duration: f64,
    /// Stop after identification (no swing-up).
    #[arg(long)]
    pub no_swingup: bool,
    /// The rig the plant simulates (`plant run --params`): the truth the values are shown
    /// beside (Table 1 when absent).
    #[arg(long, value_name = "FILE")]
    pub plant_params: Option<PathBuf>,
    /// The rig's encoders on the plant: 4096 counts per turn, 0.1 mm on the cart, positions
    /// only (`plant run --quantize ... --positions-only`).
    #[arg(long)]
    pub encoders: bool,
    /// The plant behind the bus: our RK4 simulator, or the independent rapier multibody.
    #[arg(long, value_enum, default_value_t = BackendKind::Sim)]
    pub backend: BackendKind,
    /// Controller preset of the swing-up.
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// Wake-up mode of both processes (default: spin in lockstep, event in real time).
    #[arg(long, value_enum)]
    pub wait: Option<WaitMode>,
    /// Output directory (default `out/calibrate-<UTC timestamp>`).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
}

/// What `bench calibrate` found (`calibrate-summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrateSummary {
    /// The plant's parameters, and the identified ones with their standard errors.
    pub truth: Params,
    pub identified: Params,
    pub std_errors: BTreeMap<String, f64>,
    /// RMS residuals: the cart's position (m), the rods' rows (m/s^2).
    pub cart_residual_m: f64,
    pub row_residuals: [f64; 2],
    /// The swing-up with the identified model, when it ran.
    pub swingup: Option<SwingupSummary>,
}

/// Runs `bench calibrate`.
pub fn run(args: CalibrateArgs) -> anyhow::Result<ExitCode> {
    let truth = match &args.plant_params {
        Some(p) => Params::from_file(p).context("--plant-params")?,
        None => Params::TABLE_1,
    };
    let out_dir = args
        .out_dir
        .clone()
        .unwrap_or_else(|| crate::outputs::default_out_dir("calibrate"));
    crate::outputs::prepare_outputs(&out_dir, None)?;
    let model_path = out_dir.join("model.toml");
    // Before the work: both files must be writable.
    let model_file = OutputFile::create(&model_path).context("model file")?;
    let summary_file =
        OutputFile::create(&out_dir.join("calibrate-summary.json")).context("summary file")?;
    let wait = args.wait.unwrap_or(match args.clock {
        Clock::Realtime => WaitMode::Event,
        Clock::Lockstep => WaitMode::Spin,
    });
    let recording = excite(&args, wait, &out_dir)?;

    let samples = identify_cli::read_recording(&recording)?;
    let id = identify_cli::identify_samples(samples)
        .with_context(|| format!("identifying {}", recording.display()))?;
    let text = identify_cli::model_file(&id, &recording.display().to_string());
    model_file
        .write(|w| std::io::Write::write_all(w, text.as_bytes()))
        .context("model file")?;
    println!("identified (model {}):", model_path.display());
    println!("{}", identify_cli::table(&id, Some(&truth)));

    let swingup = (!args.no_swingup)
        .then(|| swing_up(&args, wait, &out_dir, &model_path))
        .transpose()?;
    if let Some(s) = &swingup {
        println!(
            "swing-up with the identified model: {}  upright at {}  max |x| {:.3} m  rail touched {}",
            if s.success { "SUCCESS" } else { "no success" },
            s.upright_time_s
                .map_or_else(|| "never".to_owned(), |t| format!("{t:.2} s")),
            s.max_abs_x_m,
            s.rail_touched
        );
    }
    let se = controller::identify::std_errors(&id);
    let summary = CalibrateSummary {
        truth,
        identified: id.params,
        std_errors: Params::KEYS
            .iter()
            .zip(se)
            .map(|(k, v)| ((*k).to_owned(), v))
            .collect(),
        cart_residual_m: id.cart_residual_m,
        row_residuals: id.row_residuals,
        swingup,
    };
    summary_file
        .write(|w| plant::runtime::timing::write_json_to(w, &summary))
        .context("summary file")?;
    println!("wrote {}", out_dir.display());
    Ok(ExitCode::SUCCESS)
}

/// The plant's flags for the rig (`--params`, the encoders) and the backend.
fn rig_flags(args: &CalibrateArgs) -> Vec<OsString> {
    let mut flags: Vec<OsString> = vec!["--backend".into(), backend_name(args.backend).into()];
    if let Some(p) = &args.plant_params {
        flags.extend(["--params".into(), p.clone().into_os_string()]);
    }
    if args.encoders {
        let e = controller::campaign::RIG_ENCODERS;
        flags.push("--quantize".into());
        flags.push(format!("{},{}", e.angle_step_rad, e.cart_step_m).into());
        flags.push("--positions-only".into());
    }
    flags
}

fn backend_name(b: BackendKind) -> &'static str {
    match b {
        BackendKind::Sim => "sim",
        BackendKind::Rapier => "rapier",
    }
}

/// The excitation run over the bus; the path of its recording.
fn excite(args: &CalibrateArgs, wait: WaitMode, out_dir: &Path) -> anyhow::Result<PathBuf> {
    let binaries = Binaries::locate(Build::WhenStale)?;
    let ns = Namespace::new("ca")?;
    let loop_name = LoopName::new(&format!("calibrate-{}", std::process::id()))?;
    let dir = out_dir.join("excite");
    let recording = dir.join("calibration.diprec");
    eprintln!(
        "bench calibrate: excitation, {} at {:.0} Hz for {} s, recorded to {}",
        args.clock.as_str(),
        args.rate,
        args.duration,
        recording.display()
    );
    let launcher = Launcher {
        binaries: &binaries,
        ns: &ns,
        loop_name,
    };
    let flags = LoopFlags {
        wait,
        peer_timeout_s: 10.0,
        rt_priority: None,
        mlock: false,
    };
    // The plant runs past the excitation, which ends the run when it is done.
    let plant = PlantOptions::new(&dir)
        .clock(args.clock)
        .rate(args.rate)
        .duration(args.duration + 1.0)
        .args([
            OsString::from("--record"),
            recording.clone().into_os_string(),
        ])
        .args(rig_flags(args));
    let controller = ControllerOptions::new(&dir)
        .excite()
        .args(["--duration".to_owned(), args.duration.to_string()]);
    let mut lp = launcher.launch(
        &flags.apply(plant, Some(0)),
        &flags.apply(controller, Some(1)),
    )?;
    let limit = Duration::from_secs_f64(args.duration * 3.0 + 60.0);
    let status = lp
        .wait_for_plant(limit, Duration::from_millis(100), |_| {})
        .context("the excitation run")?;
    lp.check_exits(status).context("the excitation run")?;
    Ok(recording)
}

/// The swing-up with the identified model (`bench swingup --model`); its summary.
fn swing_up(
    args: &CalibrateArgs,
    wait: WaitMode,
    out_dir: &Path,
    model: &Path,
) -> anyhow::Result<SwingupSummary> {
    let dir = out_dir.join("swingup");
    let plant_args = rig_flags(args)
        .into_iter()
        .skip(2)
        .map(|s| s.to_string_lossy().into_owned())
        .collect();
    let swingup = SwingupArgs {
        clock: args.clock,
        rate: args.rate,
        duration: args.swingup_duration,
        wait: Some(wait),
        init: "0,0,pi,0,pi,0".to_owned(),
        preset: args.preset.clone(),
        model: Some(model.to_owned()),
        backend: args.backend,
        plant_params: None,
        plant_args,
        plant_cpu: 0,
        controller_cpu: 1,
        rt_priority: None,
        mlock: false,
        outputs: crate::outputs::OutputArgs {
            json: None,
            out_dir: Some(dir.clone()),
        },
        quiet: true,
        plots: crate::outputs::PlotArgs { no_plots: true },
        mcap: crate::outputs::McapArgs { no_mcap: true },
        live: crate::monitor::LiveArgs {
            live: false,
            port: crate::monitor::live::DEFAULT_PORT,
        },
        floor_s: 0.0,
    };
    eprintln!("bench calibrate: swing-up with the identified model");
    // It returns success or an error, never another code.
    crate::swingup::run(swingup).context("the swing-up")?;
    plant::runtime::timing::read_json(&dir.join("swingup-summary.json"))
        .context("the swing-up's summary")
}
