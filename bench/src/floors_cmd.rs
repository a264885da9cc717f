//! `bench floors`: the floors alone.

use plant::runtime::flags::within;
use std::process::ExitCode;

use crate::WaitMode;
use crate::floor_periodic::{self, SleepMethod};
use crate::floor_pingpong::{self, PingPongConfig};
use crate::stats::{Stats, fmt_us};

/// Arguments of `bench floors`.
#[derive(Debug, clap::Args)]
pub struct FloorsArgs {
    /// Seconds of each floor (after the warm-up) [0.01, 86400] s.
    #[arg(long, default_value_t = 3.0, value_parser = within(0.01, 86_400.0))]
    pub seconds: f64,
    /// Tick rate [1, 100000] Hz.
    #[arg(long, default_value_t = 1000.0, value_parser = within(1.0, 100_000.0))]
    pub rate: f64,
    #[arg(long, value_enum, default_value_t = WaitMode::Spin)]
    pub wait: WaitMode,
    /// CPU of the plant [0, 1023].
    #[arg(long, default_value_t = 0, value_parser = within(0usize, 1023))]
    pub plant_cpu: usize,
    /// CPU of the controller [0, 1023].
    #[arg(long, default_value_t = 1, value_parser = within(0usize, 1023))]
    pub controller_cpu: usize,
}

fn line(name: &str, s: &Stats) {
    println!(
        "{name:<28} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        s.n,
        fmt_us(s.min),
        fmt_us(s.p50),
        fmt_us(s.p90),
        fmt_us(s.p99),
        fmt_us(s.p999),
        fmt_us(s.max),
        ""
    );
}

/// Runs `bench floors`.
pub fn run(args: FloorsArgs) -> anyhow::Result<ExitCode> {
    let period_ns = (1e9 / args.rate).round() as u64;
    let ticks = plant::runner::ticks_for("--seconds", args.seconds, args.rate)?;
    let warmup = (args.rate * 0.5) as u64;
    let bare = floor_periodic::measure(
        SleepMethod::for_wait(args.wait),
        Some(args.plant_cpu),
        period_ns,
        warmup,
        ticks,
    )?;
    let cfg = PingPongConfig {
        wait: args.wait,
        rate_hz: args.rate,
        warmup_ticks: warmup,
        ticks,
        ping_cpu: Some(args.plant_cpu),
        pong_cpu: Some(args.controller_cpu),
        rt_priority: None,
        mlock: false,
    };
    let pp = floor_pingpong::measure(&cfg)?;
    let s = pp.summary(&cfg);
    let b = bare.summary(
        SleepMethod::for_wait(args.wait),
        Some(args.plant_cpu),
        warmup,
    );
    println!(
        "{:<28} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}  (us)",
        "figure", "n", "min", "p50", "p90", "p99", "p99.9", "max"
    );
    line("periodic lateness", &b.lateness);
    line("periodic interval jitter", &b.interval_jitter);
    line("pingpong round trip", &s.round_trip);
    line("pingpong ping->pong", &s.ping_to_pong);
    line("pingpong pong->ping", &s.pong_to_ping);
    line("pingpong ping lateness", &s.ping_ticks.lateness);
    println!(
        "periodic missed {} of {}; pingpong lost {} ping-side missed {}",
        b.missed, b.ticks, s.lost, s.ping_ticks.missed
    );
    Ok(ExitCode::SUCCESS)
}

/// Measures both floors for `seconds` (plus a second's warm-up) with a loop's settings: the
/// bare periodic loop on the plant's core, the ping-pong between the two cores, at `rate_hz`
/// with the same wake-up and priority. Used by `bench soak` and `bench swingup`.
pub fn measure_floors(
    seconds: f64,
    rate_hz: f64,
    wait: WaitMode,
    plant_cpu: Option<usize>,
    controller_cpu: Option<usize>,
    rt_priority: Option<i32>,
    mlock: bool,
) -> anyhow::Result<crate::report::Floors> {
    let period_ns = (1e9 / rate_hz).round() as u64;
    let ticks = (seconds * rate_hz).round().max(1.0) as u64;
    let warmup_ticks = (rate_hz.round() as u64).min(ticks);
    let method = SleepMethod::for_wait(wait);
    if let Some(p) = rt_priority {
        crate::rt::try_rt_priority(p);
    }
    let periodic = floor_periodic::measure(method, plant_cpu, period_ns, warmup_ticks, ticks)?;
    let cfg = PingPongConfig {
        wait,
        rate_hz,
        warmup_ticks,
        ticks,
        ping_cpu: plant_cpu,
        pong_cpu: controller_cpu,
        rt_priority,
        mlock,
    };
    let pingpong = floor_pingpong::measure(&cfg)?;
    if rt_priority.is_some() {
        crate::rt::reset_scheduler();
    }
    Ok(crate::report::Floors {
        periodic: periodic.summary(method, plant_cpu, warmup_ticks),
        pingpong: pingpong.summary(&cfg),
        cache: None,
        law: None,
    })
}
