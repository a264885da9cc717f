//! The swing-up's files and report: the list of files, the plots, the terminal report.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use plant::runtime::timing::{Metric, Stats};

use super::collect::Written;
use super::{Clock, SwingupArgs, SwingupSummary, TrajRow};
use crate::stats::fmt_us;

/// The files of a swing-up, by their key in the summary (the plots are added as they are
/// written).
pub fn list_files(files: &mut BTreeMap<String, String>) {
    files.insert("trajectory".into(), "plant-trajectory.csv".into());
    files.insert("ticks".into(), "plant-ticks.csv".into());
    files.insert("plant_histograms".into(), "plant-histograms.hlog".into());
    files.insert(
        "controller_histograms".into(),
        "controller-histograms.hlog".into(),
    );
    files.insert("summary".into(), "swingup-summary.json".into());
}

/// The trajectory plot and the latency distribution, each added to `summary.files`.
pub fn plots(
    out_dir: &Path,
    args: &SwingupArgs,
    summary: &mut SwingupSummary,
    written: &Written,
) -> anyhow::Result<()> {
    let rows = &written.rows;
    let h = &written.histograms;
    let t: Vec<f64> = rows.iter().map(|r| r.t).collect();
    let col = |f: &dyn Fn(&TrajRow) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
    crate::plot::stacked_time_plot(
        &out_dir.join("swingup.png"),
        &format!(
            "Swing-up over iceoryx2 ({}, {:.0} Hz): {}",
            args.clock.as_str(),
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
    summary
        .files
        .insert("plot_trajectory".into(), "swingup.png".into());
    let curves: Vec<(&str, &hdrhistogram::Histogram<u64>)> = [
        ("round trip", h.plant(Metric::RoundTrip)),
        (
            "state -> controller",
            h.controller(Metric::StateToController),
        ),
        ("command -> plant", h.plant(Metric::CommandToPlant)),
        ("control law", h.controller(Metric::ControlLaw)),
        ("tick lateness", h.plant(Metric::TickLateness)),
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
    summary
        .files
        .insert("plot_latency".into(), "latency.png".into());
    Ok(())
}

/// The terminal report.
pub fn print_report(s: &SwingupSummary) {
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
