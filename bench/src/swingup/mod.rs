//! `bench swingup`: the one-command demo. The swing-up from hanging with the plant and the
//! controller as two pinned processes over iceoryx2, real-time at 1 kHz (or lockstep, as fast
//! as the machine allows), live progress, a short report, the trajectory, histograms and plots.
//!
//! Live progress comes from an extra subscriber on the loop's state and command services,
//! polled 10 times a second from this (unpinned, mostly sleeping) process: the publishers
//! deliver one more copy per sample, nothing waits for it. `--quiet` leaves it out.

use plant::runtime::flags::within;
use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, anyhow, bail};
use bus_types::{Command, LoopName, Stage, State, StateFlags};
use controller::closed_loop::stage_name;
use controller::judge::Judge;
use plant::model::wrap_angle;
use plant::runner::ClockMode;
use plant::runtime::bus::Observer;
use plant::runtime::timing::{self, ControllerSummary, Metric, PlantSummary, Role, Stats};
use serde::{Deserialize, Serialize};

use crate::WaitMode;
use crate::harness::{
    Binaries, Build, ControllerOptions, Launcher, LoopFlags, Namespace, Options, PlantOptions,
};
use crate::stats::fmt_us;

/// The plant's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// Absolute-deadline ticks at `--rate`.
    Realtime,
    /// The plant waits for each answer: deterministic, as fast as possible.
    Lockstep,
}

impl Clock {
    /// The plant's clock mode.
    pub const fn mode(self) -> ClockMode {
        match self {
            Clock::Realtime => ClockMode::Realtime,
            Clock::Lockstep => ClockMode::Lockstep,
        }
    }
}

/// Arguments of `bench swingup`.
#[derive(Debug, clap::Args)]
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
    /// Also write the JSON summary here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Output directory (default `out/swingup-<UTC timestamp>`).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// No live progress (no extra subscriber on the bus).
    #[arg(long)]
    pub quiet: bool,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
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

/// One trajectory row (`plant-trajectory.csv`).
#[derive(Debug, Clone, Copy)]
pub struct TrajRow {
    pub t: f64,
    pub x: [f64; 6],
    pub u: f64,
    pub stage: u32,
}

/// Reads `plant-trajectory.csv` ([`timing::TRAJECTORY_HEADER`]).
pub fn read_trajectory(path: &Path) -> anyhow::Result<Vec<TrajRow>> {
    let text = plant::input_file::read_to_string(path, plant::input_file::DATA_LIMIT)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let mut rows = Vec::new();
    // A streamed file may end in a cut line (the plant was killed): only whole lines count.
    for (i, line) in timing::complete_lines(&text).enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| anyhow!("{} line {}: {e}", path.display(), i + 1))?;
        if v.len() < 9 {
            bail!("{} line {}: expected 9 fields", path.display(), i + 1);
        }
        rows.push(TrajRow {
            t: v[0],
            x: [v[1], v[2], v[3], v[4], v[5], v[6]],
            u: v[7],
            stage: v[8] as u32,
        });
    }
    Ok(rows)
}

/// The outcome figures of a trajectory, by the rules of `controller simulate`
/// ([`controller::closed_loop`]: upright band, hold times, rail).
pub fn judge(
    rows: &[TrajRow],
    dt: f64,
    rail_half_length: f64,
    end_stop_hits: u64,
) -> SwingupSummary {
    let mut max_u = 0.0f64;
    let mut judge = Judge::new(rail_half_length);
    let mut stage_steps: BTreeMap<String, u64> = BTreeMap::new();
    // The last row is the END_OF_RUN state: its command was not applied.
    let applied = rows.len().saturating_sub(1);
    for (k, r) in rows.iter().enumerate() {
        if k < applied {
            max_u = max_u.max(r.u.abs());
            let name = Stage::from_wire(r.stage).map_or("unknown", stage_name);
            *stage_steps.entry(name.to_owned()).or_default() += 1;
        }
        judge.sample(r.t, &r.x);
    }
    let end_t = rows.last().map_or(0.0, |r| r.t);
    let verdict = judge.verdict(end_t, end_stop_hits);
    SwingupSummary {
        success: verdict.success,
        upright_time_s: verdict.upright_time_s,
        max_abs_x_m: verdict.max_abs_x_m,
        max_abs_u: max_u,
        stage_times_s: stage_steps
            .into_iter()
            .map(|(k, n)| (k, n as f64 * dt))
            .collect(),
        rail_touched: verdict.rail_touched,
        end_stop_hits,
        held_at_end: verdict.held_at_end,
        duration_s: end_t,
        final_state: rows.last().map_or([0.0; 6], |r| r.x),
        steps_per_s: 0.0,
        clock: Clock::Realtime,
        wait: WaitMode::Event,
        rate_hz: 1.0 / dt,
        missed: 0,
        safe_state_entries: 0,
        round_trip: Stats::default(),
        control_law: Stats::default(),
        tick_lateness: Stats::default(),
        plant_cpu: 0,
        controller_cpu: 0,
        rt_priority_granted: false,
        mlock_granted: false,
        floors: None,
        files: BTreeMap::new(),
    }
}

/// The live view: observers of the loop's state and command services.
struct Monitor {
    states: Observer<State>,
    commands: Observer<Command>,
}

impl Monitor {
    fn open(ns: &Namespace, loop_name: &LoopName) -> anyhow::Result<Self> {
        let args = ns.bus_args();
        Ok(Self {
            states: Observer::states(loop_name, &args)?,
            commands: Observer::commands(loop_name, &args)?,
        })
    }

    fn latest(&self) -> (Option<State>, Option<Command>) {
        (
            self.states.latest().ok().flatten(),
            self.commands.latest().ok().flatten(),
        )
    }
}

/// Runs `bench swingup`.
pub fn run(args: SwingupArgs) -> anyhow::Result<ExitCode> {
    plant::runner::ticks_for("--duration", args.duration, args.rate)?;
    // The controller would refuse a bad model file too, but only after the floors ran.
    controller::Config::load_with_model(&args.preset, args.model.as_deref())
        .with_context(|| format!("--preset {:?}", args.preset))?;
    let wait = args.wait.unwrap_or(match args.clock {
        Clock::Realtime => WaitMode::Event,
        Clock::Lockstep => WaitMode::Spin,
    });
    let out_dir = args
        .out_dir
        .clone()
        .unwrap_or_else(|| crate::loop_cmd::default_out_dir("swingup"));
    crate::loop_cmd::prepare_outputs(&out_dir, args.json.as_deref())?;
    let binaries = Binaries::locate(Build::WhenStale)?;
    let ns = Namespace::new("su")?;
    let loop_name = LoopName::new(&format!("swingup-{}", std::process::id()))?;
    let clock_name = args.clock.mode().as_str();
    eprintln!(
        "bench swingup: {clock_name} at {:.0} Hz for {:.1} s of plant time, wait {}, plant on cpu {}, controller on cpu {}",
        args.rate,
        args.duration,
        wait.as_str(),
        args.plant_cpu,
        args.controller_cpu
    );
    if !(args.floor_s.is_finite() && args.floor_s >= 0.0) {
        bail!("--floor-s {}: must be 0 or more", args.floor_s);
    }
    let floors = if args.clock == Clock::Realtime && args.floor_s > 0.0 {
        eprintln!(
            "bench swingup: floors first, {} s each (bare periodic loop, raw iceoryx2 ping-pong)",
            args.floor_s
        );
        Some(crate::floors_cmd::measure_floors(
            args.floor_s,
            args.rate,
            wait,
            Some(args.plant_cpu),
            Some(args.controller_cpu),
            args.rt_priority,
            args.mlock,
        )?)
    } else {
        None
    };
    let launcher = Launcher {
        binaries: &binaries,
        ns: &ns,
        loop_name: loop_name.clone(),
    };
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
    let plant_opts = PlantOptions::new(&out_dir)
        .clock(args.clock.mode())
        .rate(args.rate)
        .duration(args.duration)
        .args(["--init", args.init.as_str(), "--backend", backend]);
    let mut lp = launcher.launch(
        &flags.apply(plant_opts, Some(args.plant_cpu)),
        &flags.apply(controller_opts, Some(args.controller_cpu)),
    )?;

    // Live progress until the plant exits.
    let total_ticks = (args.duration * args.rate).round() as u64;
    let bar = (!args.quiet).then(|| {
        let bar = indicatif::ProgressBar::new(total_ticks);
        bar.set_style(
            indicatif::ProgressStyle::with_template("  [{bar:30}] {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar
    });
    let mut monitor: Option<Monitor> = None;
    let mut sampled_misses = 0u64;
    let limit = Duration::from_secs_f64(args.duration * 3.0 + 60.0);
    let plant_status = lp.wait_for_plant(
        limit,
        Duration::from_millis(100),
        |_| {
            if let Some(bar) = &bar {
                if monitor.is_none() {
                    monitor = Monitor::open(&ns, &loop_name).ok();
                }
                if let Some(m) = &monitor {
                    let (state, command) = m.latest();
                    if let Some(s) = state {
                        if s.flags & StateFlags::COMMAND_MISSED != 0 {
                            sampled_misses += 1;
                        }
                        let stage = command
                            .and_then(|c| Stage::from_wire(c.stage))
                            .map_or("-", stage_name);
                        bar.set_position(s.seq.min(total_ticks));
                        bar.set_message(format!(
                            "t {:5.2} s  stage {:<10}  theta1 {:+6.2}  theta2 {:+6.2} rad  x {:+5.2} m  {}{}",
                            s.plant_time_s,
                            stage,
                            wrap_angle(s.x[2]),
                            wrap_angle(s.x[4]),
                            s.x[0],
                            if s.flags & StateFlags::SAFE_STATE != 0 { "SAFE STATE  " } else { "" },
                            if sampled_misses > 0 {
                                format!("misses seen {sampled_misses}")
                            } else {
                                String::new()
                            }
                        ));
                    }
                }
            }
        },
    )?;
    drop(monitor);
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    lp.check_exits(plant_status)?;
    drop(ns);

    // The report.
    let ps: PlantSummary = timing::read_json(&timing::summary_path(&out_dir, Role::Plant))?;
    let cs: ControllerSummary =
        timing::read_json(&timing::summary_path(&out_dir, Role::Controller))?;
    let rows = read_trajectory(&timing::trajectory_path(&out_dir))?;
    let dt = 1.0 / args.rate;
    let mut summary = judge(
        &rows,
        dt,
        plant::Limits::default().rail_half_length,
        ps.counters.end_stop_hits,
    );
    let plant_h = timing::read_interval_log(&timing::histograms_path(&out_dir, Role::Plant))
        .unwrap_or_default();
    let controller_h =
        timing::read_interval_log(&timing::histograms_path(&out_dir, Role::Controller))
            .unwrap_or_default();
    let stat = |map: &BTreeMap<String, hdrhistogram::Histogram<u64>>, m: Metric| {
        map.get(m.name()).map(Stats::of).unwrap_or_default()
    };
    summary.steps_per_s = ps.steps_per_s;
    summary.clock = args.clock;
    summary.wait = wait;
    summary.missed = ps.counters.missed;
    summary.safe_state_entries = ps.counters.safe_state_entries;
    summary.round_trip = stat(&plant_h, Metric::RoundTrip);
    summary.control_law = stat(&controller_h, Metric::ControlLaw);
    summary.tick_lateness = stat(&plant_h, Metric::TickLateness);
    summary.plant_cpu = args.plant_cpu;
    summary.controller_cpu = args.controller_cpu;
    summary.rt_priority_granted = ps.run.rt_priority_granted && cs.run.rt_priority_granted;
    summary.mlock_granted = ps.run.mlock_granted && cs.run.mlock_granted;
    summary.floors = floors;
    let files = &mut summary.files;
    files.insert("trajectory".into(), "plant-trajectory.csv".into());
    files.insert("ticks".into(), "plant-ticks.csv".into());
    files.insert("plant_histograms".into(), "plant-histograms.hlog".into());
    files.insert(
        "controller_histograms".into(),
        "controller-histograms.hlog".into(),
    );
    files.insert("summary".into(), "swingup-summary.json".into());
    if !args.no_plots {
        let t: Vec<f64> = rows.iter().map(|r| r.t).collect();
        let col = |f: &dyn Fn(&TrajRow) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
        crate::plot::stacked_time_plot(
            &out_dir.join("swingup.png"),
            &format!(
                "Swing-up over iceoryx2 ({clock_name}, {:.0} Hz): {}",
                args.rate,
                if summary.success {
                    "success"
                } else {
                    "no success"
                }
            ),
            &t,
            &[
                crate::plot::Panel {
                    label: "x, m",
                    values: col(&|r| r.x[0]),
                },
                crate::plot::Panel {
                    label: "theta1, rad",
                    values: col(&|r| r.x[2]),
                },
                crate::plot::Panel {
                    label: "theta2, rad",
                    values: col(&|r| r.x[4]),
                },
                crate::plot::Panel {
                    label: "u, m/s^2",
                    values: col(&|r| r.u),
                },
                crate::plot::Panel {
                    label: "stage",
                    values: col(&|r| r.stage as f64),
                },
            ],
        )
        .with_context(|| format!("cannot write {}", out_dir.join("swingup.png").display()))?;
        files.insert("plot_trajectory".into(), "swingup.png".into());
        let curves: Vec<(&str, &hdrhistogram::Histogram<u64>)> = [
            ("round trip", plant_h.get(Metric::RoundTrip.name())),
            (
                "state -> controller",
                controller_h.get(Metric::StateToController.name()),
            ),
            (
                "command -> plant",
                plant_h.get(Metric::CommandToPlant.name()),
            ),
            ("control law", controller_h.get(Metric::ControlLaw.name())),
            ("tick lateness", plant_h.get(Metric::TickLateness.name())),
        ]
        .into_iter()
        .filter_map(|(l, h)| h.map(|h| (l, h)))
        .collect();
        crate::plot::percentile_plot(
            &out_dir.join("latency.png"),
            "Swing-up loop: latency distribution",
            &curves,
        )
        .with_context(|| format!("cannot write {}", out_dir.join("latency.png").display()))?;
        files.insert("plot_latency".into(), "latency.png".into());
    }
    timing::write_json(&out_dir.join("swingup-summary.json"), &summary)?;
    if let Some(json) = &args.json {
        timing::write_json(json, &summary)?;
    }
    print_report(&summary);
    println!("wrote {}", out_dir.display());
    Ok(ExitCode::SUCCESS)
}

fn print_report(s: &SwingupSummary) {
    println!(
        "swing-up: {}  upright at {}  max |x| {:.3} m  max |u| {:.2} m/s^2  rail touched {}",
        if s.success { "SUCCESS" } else { "no success" },
        s.upright_time_s
            .map_or_else(|| "never".to_owned(), |t| format!("{t:.2} s")),
        s.max_abs_x_m,
        s.max_abs_u,
        s.rail_touched
    );
    let stages: Vec<String> = s
        .stage_times_s
        .iter()
        .map(|(k, v)| format!("{k} {v:.2} s"))
        .collect();
    println!("stages: {}", stages.join(", "));
    println!(
        "loop: {:?} at {:.0} Hz, wait {}, {:.0} steps/s; deadline misses {} (held the last command), safe-state entries {}",
        s.clock,
        s.rate_hz,
        s.wait.as_str(),
        s.steps_per_s,
        s.missed,
        s.safe_state_entries
    );
    let line = |name: &str, st: &Stats| {
        println!(
            "  {name:<14} n {:>7}  p50 {:>8} us  p99 {:>8} us  p99.9 {:>8} us  max {:>8} us",
            st.n,
            fmt_us(st.p50),
            fmt_us(st.p99),
            fmt_us(st.p999),
            fmt_us(st.max)
        );
    };
    line("round trip", &s.round_trip);
    line("control law", &s.control_law);
    if s.clock == Clock::Realtime {
        line("tick lateness", &s.tick_lateness);
    }
    if let Some(f) = &s.floors {
        let seconds = f.periodic.ticks as f64 / f.periodic.rate_hz;
        println!(
            "floors of this run ({seconds} s each before the swing-up, same cores, rate, wake-up, priority):"
        );
        line("ping-pong RT", &f.pingpong.round_trip);
        line("periodic late", &f.periodic.lateness);
        let ratio = |a: &Stats, b: &Stats| a.p50 as f64 / b.p50.max(1) as f64;
        println!(
            "  loop over floor, p50: round trip {:.2}x, tick lateness {:.2}x; misses {:.2} % of ticks against the periodic floor's {:.2} %",
            ratio(&s.round_trip, &f.pingpong.round_trip),
            ratio(&s.tick_lateness, &f.periodic.lateness),
            100.0 * s.missed as f64 / (s.duration_s * s.rate_hz).max(1.0),
            100.0 * f.periodic.miss_share
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: f64, x: f64, th1: f64, th2: f64, stage: u32) -> TrajRow {
        TrajRow {
            t,
            x: [x, 0.0, th1, 0.0, th2, 0.0],
            u: 1.0,
            stage,
        }
    }

    #[test]
    fn judge_finds_the_upright_time_and_stage_times() {
        let dt = 0.01;
        let rows: Vec<TrajRow> = (0..=1000)
            .map(|k| {
                let t = k as f64 * dt;
                if t < 2.0 {
                    row(t, 0.1, 3.0, 3.0, 1)
                } else {
                    // 2 pi is upright after wrapping.
                    row(t, -0.2, std::f64::consts::TAU, 0.01, 3)
                }
            })
            .collect();
        let s = judge(&rows, dt, 0.5, 0);
        assert!(s.success);
        assert!((s.upright_time_s.unwrap() - 2.0).abs() < 1e-9);
        assert!((s.max_abs_x_m - 0.2).abs() < 1e-12);
        assert!((s.stage_times_s["swing_rod1"] - 2.0).abs() < 1e-9);
        assert!((s.stage_times_s["balance"] - 8.0).abs() < 1e-9);
    }

    #[test]
    fn touching_the_rail_is_no_success() {
        let rows: Vec<TrajRow> = (0..=1000)
            .map(|k| row(k as f64 * 0.01, 0.5, 0.0, 0.0, 3))
            .collect();
        let s = judge(&rows, 0.01, 0.5, 0);
        assert!(s.rail_touched && !s.success);
    }
}
