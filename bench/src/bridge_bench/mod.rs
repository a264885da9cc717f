//! `bench bridge-bench`: the loop across two hosts over Zenoh, measured on one machine. Two
//! network namespaces joined by a veth pair stand for the hosts ([`netns`]): the plant and
//! its bridge in one, the controller and its bridge in the other. For each one-way delay
//! (`bench bridge --delay-ms` on both bridges, since this kernel has no netem) it runs a
//! lockstep loop (steps/s, and the final state against the local run's, bit for bit) and a
//! real-time swing-up (success, upright time, round trip, misses, safe-state entries), beside
//! the same loop on one bus without bridges; then a real-time run whose link is taken down in
//! namespace B mid-balance and brought back (the watchdog's brake, then the resume). Over a
//! delayed link the plant counts answers up to [`command_max_age`] periods old: a round trip
//! longer than the period can never bring the answer to the newest state.
//!
//! Needs root (namespaces and links); refuses otherwise.

pub mod figures;
pub mod loops;
pub mod netns;

use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use bus_types::LoopName;
use plant::runtime::bus::shutdown;
use plant::runtime::flags::within;
use serde::Serialize;

use crate::harness::{Binaries, Build, Options, PlantOptions, StateWatch};
use crate::outputs::OutputArgs;
use figures::{Cut, OverLocal, Row};
use loops::{Context, LOOP, check_stop};
use netns::VethPair;

/// `bench bridge-bench`'s flags.
#[derive(Debug, Clone, clap::Args)]
pub struct BridgeBenchArgs {
    /// One-way delays to run, ms [0, 1000], comma separated.
    #[arg(long, value_delimiter = ',', default_value = "0,0.2,1,2", value_parser = within(0.0, 1000.0))]
    pub delays_ms: Vec<f64>,
    /// Plant time of each lockstep run, s [0.01, 600].
    #[arg(long, default_value_t = 2.0, value_parser = within(0.01, 600.0))]
    pub lockstep_s: f64,
    /// Plant time of each real-time swing-up, s [1, 600] (the default preset balances after
    /// about 16 s).
    #[arg(long, default_value_t = 20.0, value_parser = within(1.0, 600.0))]
    pub realtime_s: f64,
    /// How long the link is down in the cut run, ms [1, 10000].
    #[arg(long, default_value_t = 100.0, value_parser = within(1.0, 10_000.0))]
    pub cut_ms: f64,
    /// Skip the cut run.
    #[arg(long)]
    pub no_cut: bool,
    /// The controller's preset.
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// SCHED_FIFO priority of the plant, the controller and the bridges (through `chrt`) [1, 99].
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub rt_priority: Option<i32>,
    #[command(flatten)]
    pub out: OutputArgs,
}

/// The JSON report.
#[derive(Debug, Serialize)]
pub struct Report {
    pub rate_hz: f64,
    pub lockstep_s: f64,
    pub realtime_s: f64,
    pub preset: String,
    pub rt_priority: Option<i32>,
    pub rows: Vec<Row>,
    pub cut: Option<Cut>,
    pub environment: crate::environment::Environment,
}

/// Runs `bench bridge-bench`.
pub fn run(args: BridgeBenchArgs) -> anyhow::Result<ExitCode> {
    netns::require_root()?;
    controller::Config::load(&args.preset)
        .with_context(|| format!("--preset {:?}", args.preset))?;
    let dir = args.out.prepare("bridge-bench")?;
    shutdown::install();
    let binaries = Binaries::locate(Build::WhenStale)?;
    let bench = crate::harness::binaries::running_exe()?;
    let pair = VethPair::make()?;
    eprintln!(
        "bench bridge-bench: namespaces {} and {} joined by {} / {}; outputs in {}",
        pair.a.netns,
        pair.b.netns,
        pair.a.device,
        pair.b.device,
        dir.display()
    );
    let ctx = Context {
        binaries: &binaries,
        bench,
        pair: &pair,
        preset: args.preset.clone(),
        rt_priority: args.rt_priority,
    };
    let rows = all_rows(&ctx, &args, &dir)?;
    let cut = if args.no_cut {
        None
    } else {
        let local = rows.first().map(|r| &r.realtime);
        Some(cut(&ctx, &args, &dir.join("cut"), local)?)
    };
    print!("{}", figures::table(&rows, cut.as_ref()));
    let report = Report {
        rate_hz: 1000.0 / PERIOD_MS,
        lockstep_s: args.lockstep_s,
        realtime_s: args.realtime_s,
        preset: args.preset,
        rt_priority: args.rt_priority,
        rows,
        cut,
        environment: crate::environment::capture(None, None, Default::default()),
    };
    let json = dir.join("bridge-bench.json");
    plant::runtime::summary::write_json(&json, &report)?;
    if let Some(extra) = &args.out.json {
        plant::runtime::summary::write_json(extra, &report)?;
    }
    eprintln!("bench bridge-bench: report in {}", json.display());
    Ok(ExitCode::SUCCESS)
}

/// The local row, then one row per delay.
fn all_rows(ctx: &Context, args: &BridgeBenchArgs, dir: &Path) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    let mut port = 7447;
    let mut local_final = None;
    for delay in std::iter::once(None).chain(args.delays_ms.iter().copied().map(Some)) {
        let name = delay.map_or("local".into(), |d| format!("delay-{d}ms"));
        eprintln!("bench bridge-bench: {name}: lockstep, then real time");
        let lock_dir = dir.join(&name).join("lockstep");
        let rt_dir = dir.join(&name).join("realtime");
        for (sub, plant) in [
            (&lock_dir, plant_opts(&lock_dir).lockstep(args.lockstep_s)),
            (
                &rt_dir,
                plant_opts(&rt_dir).realtime(args.realtime_s).args([
                    "--command-max-age".to_owned(),
                    command_max_age(delay).to_string(),
                ]),
            ),
        ] {
            check_stop()?;
            let running = match delay {
                None => loops::local(ctx, sub, plant)?,
                Some(d) => loops::across(ctx, sub, plant, d, next(&mut port))?,
            };
            running.finish(limit(args))?;
        }
        let lockstep = figures::lockstep(&lock_dir.join("plant"), local_final.as_ref())?;
        local_final.get_or_insert(lockstep.final_state);
        let mut realtime =
            figures::realtime(&rt_dir.join("plant"), delay.map(|_| rt_dir.as_path()))?;
        if let Some(local) = rows.first().map(|r: &Row| &r.realtime) {
            realtime.over_local = Some(OverLocal::of(&realtime, local));
        }
        rows.push(Row {
            delay_ms: delay,
            lockstep,
            realtime,
        });
    }
    Ok(rows)
}

/// The period of every run, ms (the plant's and the default preset's 1 kHz).
const PERIOD_MS: f64 = 1.0;

/// The plant's `--command-max-age` across a link of one-way `delay_ms`: the periods its round
/// trip takes, and one more for the bridges, the controller and the wake-ups; 0 without a
/// delay of our own (the local loop and the bare veth pair keep the contract's default, 0).
pub fn command_max_age(delay_ms: Option<f64>) -> u64 {
    match delay_ms {
        Some(d) if d > 0.0 => (2.0 * d / PERIOD_MS).ceil() as u64 + 1,
        _ => 0,
    }
}

fn plant_opts(dir: &Path) -> PlantOptions {
    PlantOptions::new(dir.join("plant"))
}

fn next(port: &mut u16) -> u16 {
    *port += 1;
    *port
}

/// How long one run may take: the slowest lockstep run (2 ms each way) needs over 4 ms a step.
fn limit(args: &BridgeBenchArgs) -> Duration {
    let slowest = args.delays_ms.iter().copied().fold(0.0, f64::max);
    let lockstep = args.lockstep_s * 1000.0 * (4.0 * slowest + 2.0) / 1000.0;
    Duration::from_secs_f64(60.0 + 2.0 * args.realtime_s.max(lockstep))
}

/// The real-time loop across the pair (no delay), its link cut in namespace B once the rods
/// have been upright for a second (or at 80 % of the run), for `--cut-ms`, then restored.
fn cut(
    ctx: &Context,
    args: &BridgeBenchArgs,
    dir: &Path,
    local: Option<&figures::Realtime>,
) -> anyhow::Result<Cut> {
    eprintln!("bench bridge-bench: link cut of {} ms", args.cut_ms);
    let plant = plant_opts(dir).realtime(args.realtime_s + 10.0);
    let running = loops::across(ctx, dir, plant, 0.0, 7400)?;
    let loop_name = LoopName::new(LOOP).expect("a valid loop name");
    let mut watch = StateWatch::open(&running.host_a, &loop_name)?;
    let cut_by = (0.8 * args.realtime_s * 1000.0) as u64;
    let mut upright_since = None;
    let started = Instant::now();
    let before = watch.wait_until(limit(args), shutdown::requested, |s| {
        let up = controller::judge::upright(&s.x);
        if !up {
            upright_since = None;
        } else if upright_since.is_none() {
            upright_since = Some(s.seq);
        }
        s.seq >= cut_by || upright_since.is_some_and(|at| s.seq >= at + 1000)
    })?;
    check_stop()?;
    let Some(before) = before else {
        bail!(
            "the loop across the pair did not run within {:?}",
            started.elapsed()
        );
    };
    ctx.pair.b.set_link(false)?;
    // The newest state once the link is down: the last the controller could have answered.
    let down_seq = watch.poll()?.map_or(before.seq, |s| s.seq);
    std::thread::sleep(Duration::from_secs_f64(args.cut_ms / 1e3));
    ctx.pair.b.set_link(true)?;
    let up_seq = watch.poll()?.map_or(before.seq, |s| s.seq);
    // Off the bus before the run's namespaces go with it.
    drop(watch);
    running.finish(limit(args))?;
    let plant_dir = dir.join("plant");
    let p = figures::plant_summary(&plant_dir)?;
    let (braked, resumed) = figures::brake_and_resume(&p, down_seq);
    // The watchdog brakes on its `watchdog_periods`-th tick in a row without an answer; the
    // answer to `down_seq` itself may or may not have crossed: one period of slack.
    let within = braked.is_some_and(|b| b <= down_seq + p.watchdog_periods + 1);
    let cart = match (braked, resumed) {
        (Some(b), Some(r)) => figures::cart_between(&plant_dir, b, r)?,
        (Some(b), None) => figures::cart_between(&plant_dir, b, u64::MAX)?,
        _ => None,
    };
    let mut realtime = figures::realtime(&plant_dir, Some(dir))?;
    realtime.over_local = local.map(|l| OverLocal::of(&realtime, l));
    Ok(Cut {
        down_ms: args.cut_ms,
        down_at_seq: down_seq,
        up_at_seq: up_seq,
        braked_at_seq: braked,
        resumed_at_seq: resumed,
        watchdog_periods: p.watchdog_periods,
        braked_within_watchdog: within,
        cart_max_abs_in_safe_state_m: cart.map(|c| c.0),
        cart_min_speed_in_safe_state_m_s: cart.map(|c| c.1),
        rail_half_length_m: plant::Limits::default().rail_half_length,
        realtime,
    })
}
