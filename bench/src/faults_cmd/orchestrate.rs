//! The processes of one case (the plant, the controller, the kill and the restart) and the
//! in-process reference run of the same case.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use bus_types::{LoopName, StateFlags};
use controller::closed_loop;
use plant::runner::ClockMode;

use super::{FaultCase, FaultsArgs, KillPlan, KillTarget, RESTARTED_PLANT_S};
use crate::harness::{
    Binaries, ControllerOptions, Launcher, LoopFlags, Namespace, Options, PlantOptions, Reaped,
    StateWatch,
};
use crate::monitor::Background;

/// What the harness did beyond starting the two processes.
#[derive(Debug)]
pub struct Ran {
    /// Where the processes wrote their outputs.
    pub dir: PathBuf,
    /// Kill cases: the newest seq seen on the bus before the kill.
    pub kill_seq: Option<u64>,
    /// Plant kills: wall time from the kill to the replacement's start, s.
    pub plant_outage_s: Option<f64>,
}

/// The in-process closed loop on the same case and seed: its success (by the case's own
/// judge where the case says so) and its final state.
#[derive(Debug)]
pub struct Reference {
    pub success: bool,
    pub final_state: [f64; 6],
}

/// Runs case `index` on the bus: both processes, the kill and restart of a kill case, until the
/// plant ends its run (an error when a process fails or hangs).
/// Each case is recorded to its directory's `run.mcap` unless `--no-mcap`.
pub fn run_processes(
    bins: &Binaries,
    args: &FaultsArgs,
    case: &FaultCase,
    index: usize,
    out_root: &Path,
) -> anyhow::Result<Ran> {
    let (clock, preset) = (args.clock, args.preset.as_str());
    let ns = Namespace::new("fa")?;
    let loop_name = LoopName::new(&format!("faults-{}-{index}", std::process::id()))?;
    let dir = out_root.join(format!("{index:03}-{}-{}", case.id.class, case.id.seed));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let wait = match clock {
        ClockMode::Lockstep => crate::WaitMode::Spin,
        ClockMode::Realtime => crate::WaitMode::Event,
    };
    let flags = LoopFlags {
        wait,
        peer_timeout_s: 20.0,
        rt_priority: None,
        mlock: false,
    };
    let launcher = Launcher {
        binaries: bins,
        ns: &ns,
        loop_name: loop_name.clone(),
    };
    let mut controller_opts = flags.apply(ControllerOptions::new(&dir).preset(preset), None);
    if case.estimate_velocities {
        controller_opts = controller_opts.args(["--estimate-velocities"]);
    }
    let spawn_controller = || launcher.spawn_controller("controller", &controller_opts);
    let plant_params = write_plant_params(case, &dir)?;
    let spawn_plant = |duration_s: f64| -> anyhow::Result<Reaped> {
        let mut options = PlantOptions::new(&dir)
            .duration(duration_s)
            .args(["--clock", clock.as_str()])
            .args(&case.plant_flags);
        if let Some(path) = &plant_params {
            options = options.args([OsStr::new("--params"), path.as_os_str()]);
        }
        launcher.spawn_plant("plant", &flags.apply(options, None))
    };
    let recording = Background::start_in(
        args.mcap.no_mcap,
        None,
        &loop_name,
        &ns.bus_args(),
        &dir,
        plant_params.as_deref(),
    )?;
    let mut controller = spawn_controller()?;
    let mut plant = spawn_plant(case.duration_s)?;
    let limit = Duration::from_secs_f64(case.duration_s * 3.0 + 60.0);
    let mut ran = Ran {
        dir: dir.clone(),
        kill_seq: None,
        plant_outage_s: None,
    };
    if let Some(kill) = case.kill {
        let mut watch = StateWatch::open(&ns, &loop_name)?;
        ran.kill_seq = wait_for_kill_time(&mut watch, &mut plant, &kill, limit, case, index)?;
        let victim = match kill.target {
            KillTarget::Controller => &mut controller,
            KillTarget::Plant => &mut plant,
        };
        victim.signal(libc::SIGKILL);
        let _ = victim.wait_timeout(Duration::from_secs(20))?;
        let killed_at = Instant::now();
        let restart_at = killed_at + Duration::from_secs_f64(kill.restart_after_s);
        match kill.target {
            KillTarget::Controller => {
                wait_for_brake(&mut watch, &mut plant, limit, case, index)?;
                std::thread::sleep(restart_at.saturating_duration_since(Instant::now()));
                controller = spawn_controller()?;
            }
            KillTarget::Plant => {
                std::thread::sleep(restart_at.saturating_duration_since(Instant::now()));
                // The replacement is a plant lost and found again only once the controller
                // has seen the loss; before, it would pass for the same plant's next states.
                controller
                    .wait_for_stderr(PLANT_GONE, limit)
                    .with_context(|| format!("case {index} ({})", case.id.fault))?;
                plant = spawn_plant(RESTARTED_PLANT_S)?;
                ran.plant_outage_s = Some(killed_at.elapsed().as_secs_f64());
            }
        }
    }
    wait_for_end(&mut plant, &mut controller, limit, case, index)?;
    Background::finish_some(recording, "bench faults", true)?;
    Ok(ran)
}

/// The plant's true parameters as a file for `--params`, when they differ from the model's.
fn write_plant_params(case: &FaultCase, dir: &Path) -> anyhow::Result<Option<PathBuf>> {
    let Some(params) = &case.plant_params else {
        return Ok(None);
    };
    let path = dir.join("plant-params.toml");
    std::fs::write(&path, toml::to_string(params)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(Some(path))
}

/// What the controller prints when it finds the plant gone (its node dead or closed).
const PLANT_GONE: &str = "the plant is gone";

/// Waits until the plant, its controller killed, is in the safe state with the cart at rest
/// inside the rail: the restarted controller comes back to a braked cart however slowly the
/// host let the plant tick meanwhile. An error when the plant ends first or at `limit`.
fn wait_for_brake(
    watch: &mut StateWatch,
    plant: &mut Reaped,
    limit: Duration,
    case: &FaultCase,
    index: usize,
) -> anyhow::Result<()> {
    let rail = plant::Limits::default().rail_half_length;
    let mut plant_ended = || plant.try_wait().ok().flatten().is_some();
    let braked = watch.wait_until(limit, &mut plant_ended, |s| {
        s.flags & StateFlags::SAFE_STATE != 0 && s.x[1].abs() < 1e-9 && s.x[0].abs() < rail
    })?;
    if braked.is_none() {
        bail!(
            "case {index} ({}): the plant never braked the cart in its safe state:\n{}",
            case.id.fault,
            plant.stderr_text()
        );
    }
    Ok(())
}

/// Waits until the plant's state reaches the kill's time; returns the newest seq seen then
/// (the loss lands at or just after it). An error when the plant ends first.
fn wait_for_kill_time(
    watch: &mut StateWatch,
    plant: &mut Reaped,
    kill: &KillPlan,
    limit: Duration,
    case: &FaultCase,
    index: usize,
) -> anyhow::Result<Option<u64>> {
    // The default rate: 1 kHz (the campaign runs the plant at its default).
    let target = (kill.at_s * 1000.0).round() as u64;
    let mut plant_ended = || plant.try_wait().ok().flatten().is_some();
    if watch
        .wait_until(limit, &mut plant_ended, |s| s.seq >= target)?
        .is_none()
    {
        bail!(
            "case {index} ({}): the plant never reached {} s:\n{}",
            case.id.fault,
            kill.at_s,
            plant.stderr_text()
        );
    }
    Ok(watch.poll()?.map(|s| s.seq))
}

/// Waits for the plant's end of run (it must succeed), then gives the controller 20 s to
/// answer END_OF_RUN and exit before it is stopped.
fn wait_for_end(
    plant: &mut Reaped,
    controller: &mut Reaped,
    limit: Duration,
    case: &FaultCase,
    index: usize,
) -> anyhow::Result<()> {
    let Some(status) = plant.wait_timeout(limit)? else {
        plant.terminate();
        bail!(
            "case {index} ({}): the plant did not finish within {limit:?}",
            case.id.fault
        );
    };
    if !status.success() {
        bail!(
            "case {index} ({}): the plant exited with {status}:\n{}",
            case.id.fault,
            plant.stderr_text()
        );
    }
    if controller.wait_timeout(Duration::from_secs(20))?.is_none() {
        controller.terminate();
    }
    Ok(())
}

/// The in-process closed loop on the case's reference, when it has one.
pub fn run_reference(case: &FaultCase, preset: &str) -> anyhow::Result<Option<Reference>> {
    let Some(reference) = &case.reference else {
        return Ok(None);
    };
    let config = controller::Config::load(preset)?;
    let mut rc = reference.run_config(&config);
    rc.duration_s = case.duration_s;
    let local = closed_loop::run(&rc)?;
    let success = if case.judged_by_case {
        reference.judge(&local.summary)
    } else {
        local.summary.success
    };
    Ok(Some(Reference {
        success,
        final_state: local.summary.final_state,
    }))
}
