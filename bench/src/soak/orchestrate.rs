//! The soak's processes: both started on their own loop and namespace, sampled once a second
//! until the plant exits, then reaped.

use std::path::Path;
use std::process::ExitStatus;
use std::time::{Duration, Instant};

use bus_types::LoopName;
use plant::runner::ClockMode;
use plant::runtime::timing;

use super::memory::{MemSample, ProcMem};
use super::{PROGRESS_EVERY_S, SAMPLE_INTERVAL, SoakArgs};
use crate::harness::{
    Binaries, ControllerOptions, Launcher, Loop, LoopFlags, Namespace, PlantOptions, Reaped,
};

/// Where the loop runs and for how long.
#[derive(Debug, Clone, Copy)]
pub struct Plan {
    pub duration_s: f64,
    pub plant_cpu: Option<usize>,
    pub controller_cpu: Option<usize>,
}

/// What the run left beyond the processes' own files.
#[derive(Debug)]
pub struct Sampled {
    pub samples: Vec<MemSample>,
    /// Processes that failed, each in one line.
    pub failures: Vec<String>,
}

/// Starts both processes and samples them until the plant exits (or the limit), then reaps
/// both; the namespace is gone when this returns.
pub fn run_loop(
    args: &SoakArgs,
    plan: Plan,
    binaries: &Binaries,
    ns: Namespace,
    loop_name: LoopName,
    out_dir: &Path,
) -> anyhow::Result<Sampled> {
    let flags = LoopFlags {
        wait: args.wait,
        peer_timeout_s: 10.0,
        rt_priority: args.rt_priority,
        mlock: args.mlock,
    };
    let launcher = Launcher {
        binaries,
        ns: &ns,
        loop_name,
    };
    let plant_opts = PlantOptions::new(out_dir)
        .clock(ClockMode::Realtime)
        .rate(args.rate)
        .duration(plan.duration_s);
    let Loop {
        mut plant,
        mut controller,
    } = launcher.launch(
        &flags.apply(plant_opts, plan.plant_cpu),
        &flags.apply(
            ControllerOptions::new(out_dir).preset(&args.preset),
            plan.controller_cpu,
        ),
    )?;
    let mut failures = Vec::new();
    let (samples, plant_status, controller_status) = sample_until_plant_exits(
        &mut plant,
        &mut controller,
        plan.duration_s,
        args.quiet,
        &mut failures,
    )?;
    let controller_status = match controller_status {
        Some(s) => Some(s),
        None => controller.wait_or_terminate(Duration::from_secs(10))?,
    };
    if !plant_status.is_some_and(|s| s.success()) {
        failures.push(format!("the plant failed ({plant_status:?})"));
        eprintln!("bench soak: plant stderr:\n{}", plant.stderr_text());
    }
    if !controller_status.is_some_and(|s| s.success()) {
        failures.push(format!("the controller failed ({controller_status:?})"));
        eprintln!(
            "bench soak: controller stderr:\n{}",
            controller.stderr_text()
        );
    }
    drop(controller);
    drop(plant);
    drop(launcher);
    drop(ns);
    Ok(Sampled { samples, failures })
}

/// The statuses the sampling loop ends with: the plant's, and the controller's when it exited
/// first.
type Statuses = (Vec<MemSample>, Option<ExitStatus>, Option<ExitStatus>);

/// Samples both processes once a second until the plant exits; stops the plant when the
/// controller fails first or the run outlives its limit.
fn sample_until_plant_exits(
    plant: &mut Reaped,
    controller: &mut Reaped,
    duration_s: f64,
    quiet: bool,
    failures: &mut Vec<String>,
) -> anyhow::Result<Statuses> {
    let started = Instant::now();
    let limit = Duration::from_secs_f64(duration_s + 60.0);
    let mut samples: Vec<MemSample> = Vec::with_capacity(duration_s as usize + 128);
    let mut next_sample = Duration::ZERO;
    let mut next_progress = PROGRESS_EVERY_S;
    let mut controller_status: Option<ExitStatus> = None;
    let plant_status = loop {
        let elapsed = started.elapsed();
        if elapsed >= next_sample {
            // Neither child is reaped before it is sampled, so both pids are still theirs
            // (an exited, unreaped child has no VmRSS line and samples as `None`).
            let sample = MemSample {
                t_s: elapsed.as_secs_f64(),
                mono_ns: timing::monotonic_ns(),
                plant: plant.id().and_then(ProcMem::read),
                controller: if controller_status.is_none() {
                    controller.id().and_then(ProcMem::read)
                } else {
                    None
                },
            };
            samples.push(sample);
            while next_sample <= elapsed {
                next_sample += SAMPLE_INTERVAL;
            }
            if !quiet && sample.t_s >= next_progress {
                next_progress += PROGRESS_EVERY_S;
                progress_line(&sample, duration_s);
            }
        }
        if let Some(status) = plant.try_wait()? {
            break Some(status);
        }
        if controller_status.is_none()
            && let Some(status) = controller.try_wait()?
        {
            controller_status = Some(status);
            if !status.success() {
                failures.push(format!("the controller exited early ({status})"));
                plant.terminate();
                break plant.wait_timeout(Duration::from_secs(10))?;
            }
        }
        if started.elapsed() > limit {
            failures.push(format!(
                "the plant did not finish within {} s; stopped with SIGTERM",
                limit.as_secs()
            ));
            plant.terminate();
            break plant.wait_timeout(Duration::from_secs(10))?;
        }
        let to_next = next_sample.saturating_sub(started.elapsed());
        std::thread::sleep(to_next.clamp(Duration::from_millis(1), Duration::from_millis(50)));
    };
    Ok((samples, plant_status, controller_status))
}

fn progress_line(sample: &MemSample, duration_s: f64) {
    let rss =
        |m: Option<ProcMem>| m.map_or_else(|| "-".to_owned(), |m| format!("{} KiB", m.rss_kib));
    eprintln!(
        "  soak {:>5.0}/{duration_s:.0} s  plant RSS {}  controller RSS {}",
        sample.t_s,
        rss(sample.plant),
        rss(sample.controller)
    );
}
