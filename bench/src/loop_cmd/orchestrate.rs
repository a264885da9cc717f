//! The processes of `bench loop`: the floors (in this process and its pong), then the plant
//! and the controller, pinned, until the plant's run ends.

use std::path::Path;
use std::time::Duration;

use bus_types::LoopName;
use plant::runner::ClockMode;

use super::LoopOptions;
use crate::WaitMode;
use crate::environment::Granted;
use crate::floor_cache::{self, CacheFloorConfig, CacheFloorSummary};
use crate::floor_law::{self, LawFloorConfig, LawFloorSummary};
use crate::floor_periodic::{self, PeriodicRecord, SleepMethod};
use crate::floor_pingpong::{self, PingPongConfig, PingPongRecord};
use crate::harness::{
    Binaries, ControllerOptions, Launcher, Loop, LoopFlags, Namespace, Options, PlantOptions,
};
use crate::monitor::{Background, Recording};
use crate::report::Floors;

/// The tick schedule both the floors and the loop keep.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    pub rate: f64,
    pub wait: WaitMode,
    pub period_ns: u64,
    pub warmup_ticks: u64,
    pub ticks: u64,
}

/// The floors: their summaries for the report, and the runs behind them (histograms, series).
#[derive(Debug)]
pub struct MeasuredFloors {
    pub summaries: Floors,
    pub periodic: PeriodicRecord,
    pub pingpong: PingPongRecord,
}

fn say(progress: bool, what: &str) {
    if progress {
        eprintln!("bench: {what}");
    }
}

/// The floors, on the same cores, at the same rate, with the same wake-up; records in
/// `granted` whether SCHED_FIFO was granted.
pub fn measure_floors(
    opts: &LoopOptions,
    schedule: &Schedule,
    granted: &mut Granted,
    progress: bool,
) -> anyhow::Result<MeasuredFloors> {
    let &Schedule {
        rate,
        wait,
        period_ns,
        warmup_ticks,
        ticks,
    } = schedule;
    let method = SleepMethod::for_wait(wait);
    if let Some(p) = opts.rt_priority {
        granted.rt_priority_granted = crate::rt::try_rt_priority(p);
    }
    say(
        progress,
        &format!(
            "periodic floor ({} s + {} s warm-up, {method:?}, cpu {})",
            opts.seconds, opts.warmup, opts.plant_cpu
        ),
    );
    let periodic =
        floor_periodic::measure(method, Some(opts.plant_cpu), period_ns, warmup_ticks, ticks)?;
    let pp_cfg = PingPongConfig {
        wait,
        rate_hz: rate,
        warmup_ticks,
        ticks,
        ping_cpu: Some(opts.plant_cpu),
        pong_cpu: Some(opts.controller_cpu),
        rt_priority: opts.rt_priority,
        mlock: opts.mlock,
    };
    say(
        progress,
        &format!(
            "ping-pong floor ({} s, {}, cpus {} <-> {})",
            opts.seconds,
            wait.as_str(),
            opts.plant_cpu,
            opts.controller_cpu
        ),
    );
    let pingpong = floor_pingpong::measure(&pp_cfg)?;
    let cache = measure_cache_floor(opts, schedule, progress)?;
    let law = measure_law_floor(opts, schedule, progress)?;
    if opts.rt_priority.is_some() {
        crate::rt::reset_scheduler();
    }
    Ok(MeasuredFloors {
        summaries: Floors {
            periodic: periodic.summary(method, Some(opts.plant_cpu), warmup_ticks),
            pingpong: pingpong.summary(&pp_cfg),
            cache: Some(cache),
            law: Some(law),
        },
        periodic,
        pingpong,
    })
}

/// The cache floor on the controller's core: the re-read after one period of the loop's wait,
/// and after the rehearsal's lead when the law rehearses (the gap its data then sees).
fn measure_cache_floor(
    opts: &LoopOptions,
    schedule: &Schedule,
    progress: bool,
) -> anyhow::Result<CacheFloorSummary> {
    let law_gap = floor_cache::law_gap_ns(schedule.period_ns, opts.rehearse_us);
    let mut gaps_ns = vec![schedule.period_ns];
    if law_gap != schedule.period_ns {
        gaps_ns.insert(0, law_gap);
    }
    let cfg = CacheFloorConfig {
        cpu: Some(opts.controller_cpu),
        wait: schedule.wait,
        gaps_ns,
        samples: schedule.ticks,
    };
    say(
        progress,
        &format!(
            "cache floor ({} KiB, {} samples per gap, {}, cpu {})",
            floor_cache::WORKING_SET_BYTES / 1024,
            cfg.samples.min(floor_cache::MAX_SAMPLES),
            schedule.wait.as_str(),
            opts.controller_cpu
        ),
    );
    floor_cache::measure(&cfg)
}

/// The law floor on the controller's core: the law stepped through the nominal swing-up one
/// period apart, waited and rehearsed the loop's way, with no bus; and back to back.
fn measure_law_floor(
    opts: &LoopOptions,
    schedule: &Schedule,
    progress: bool,
) -> anyhow::Result<LawFloorSummary> {
    let lead_ns = (opts.rehearse_us * 1e3).round() as u64;
    let cfg = LawFloorConfig {
        cpu: Some(opts.controller_cpu),
        wait: schedule.wait,
        preset: opts.preset.clone(),
        period_ns: schedule.period_ns,
        rehearse_lead_ns: if lead_ns < schedule.period_ns {
            lead_ns
        } else {
            0
        },
        samples: schedule.ticks,
        neighbour_cpu: Some(opts.plant_cpu),
    };
    say(
        progress,
        &format!(
            "law floor ({} steps, {}, cpu {})",
            cfg.samples.min(floor_law::MAX_SAMPLES),
            schedule.wait.as_str(),
            opts.controller_cpu
        ),
    );
    floor_law::measure(&cfg)
}

/// Runs the loop's two processes on a loop name of their own until the plant ends, recorded
/// to the MCAP file `record_to` when given (by `bench monitor`'s recorder on a thread of this
/// process, subscribed before the processes start); returns the loop name and the recording.
pub fn run_loop(
    opts: &LoopOptions,
    schedule: &Schedule,
    binaries: &Binaries,
    out_dir: &Path,
    record_to: Option<&Path>,
    progress: bool,
) -> anyhow::Result<(String, Option<Recording>)> {
    say(
        progress,
        &format!(
            "loop: plant on cpu {}, controller on cpu {}, {} s + {} s warm-up",
            opts.plant_cpu, opts.controller_cpu, opts.seconds, opts.warmup
        ),
    );
    let ns = Namespace::new("lp")?;
    let loop_name = LoopName::new(&format!("bench-{}", std::process::id()))?;
    let duration = opts.seconds + opts.warmup;
    let launcher = Launcher {
        binaries,
        ns: &ns,
        loop_name: loop_name.clone(),
    };
    let flags = LoopFlags {
        wait: schedule.wait,
        peer_timeout_s: 10.0,
        rt_priority: opts.rt_priority,
        mlock: opts.mlock,
    };
    let plant_opts = PlantOptions::new(out_dir)
        .clock(ClockMode::Realtime)
        .rate(schedule.rate)
        .duration(duration);
    let recorder = record_to
        .map(|path| {
            let geometry = crate::monitor::geometry(None)?;
            Background::start(&loop_name, &ns.bus_args(), Some(path), None, geometry)
                .map(|(started, _)| started)
        })
        .transpose()?;
    let probe: &[&str] = if opts.probe_floor {
        &["--probe-floor"]
    } else {
        &[]
    };
    let phase = opts
        .phase_us
        .map(|us| ["--phase-us".to_owned(), us.to_string()]);
    let mut lp = launcher.launch(
        &flags.apply(
            plant_opts.args(probe).args(phase.into_iter().flatten()),
            Some(opts.plant_cpu),
        ),
        &flags.apply(
            ControllerOptions::new(out_dir)
                .preset(&opts.preset)
                .args(["--rehearse-us".to_owned(), opts.rehearse_us.to_string()]),
            Some(opts.controller_cpu),
        ),
    )?;
    wait_for_loop(&mut lp, duration, progress)?;
    let recording = recorder.map(Background::finish).transpose()?;
    drop(lp);
    drop(launcher);
    drop(ns);
    Ok((loop_name.as_str().to_owned(), recording))
}

/// Waits for the plant to finish (with a progress bar), then for the controller.
fn wait_for_loop(lp: &mut Loop, duration: f64, progress: bool) -> anyhow::Result<()> {
    let bar = if progress && duration >= 3.0 {
        let bar = indicatif::ProgressBar::new((duration * 10.0).ceil() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("  loop [{bar:40}] {elapsed}/{msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_message(format!("{duration:.0}s"));
        Some(bar)
    } else {
        None
    };
    // Peer discovery, start-up and the run itself, with room for a loaded machine.
    let limit = Duration::from_secs_f64(duration + 30.0);
    let plant_status = lp.wait_for_plant(limit, Duration::from_millis(50), |elapsed| {
        if let Some(bar) = &bar {
            bar.set_position((elapsed.as_secs_f64() * 10.0) as u64);
        }
    })?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    lp.check_exits(plant_status)
}
