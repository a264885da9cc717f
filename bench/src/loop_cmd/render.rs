//! The bench's own files of a loop run: its histogram log, the plots, `report.json`.

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use hdrhistogram::Histogram;
use plant::runtime::timing;

use super::LoopRun;
use crate::report;

/// Writes the report, the harness's histograms and (unless `no_plots`) the plots.
/// Writes the bench's own files beside the processes'; every one is tried whatever happened
/// to the others, and the failures (each naming its file) are returned.
pub fn write_outputs(run: &mut LoopRun, out_dir: &Path, no_plots: bool) -> Vec<String> {
    let mut failures = Vec::new();
    let mut note = |result: anyhow::Result<()>| {
        if let Err(e) = result {
            failures.push(format!("{e:#}"));
        }
    };
    let hlog = out_dir.join("bench-histograms.hlog");
    let tagged: Vec<(&str, &Histogram<u64>)> = run
        .histograms
        .iter()
        .map(|(k, v)| (k.as_str(), v))
        .collect();
    note(
        report::write_interval_log(
            &hlog,
            "bench loop: loop figures (warm-up excluded where the report says so) and floors, ns",
            Duration::from_secs_f64(run.report.settings.seconds),
            &tagged,
        )
        .map_err(anyhow::Error::from),
    );
    let files = &mut run.report.files;
    files.insert("report".into(), "report.json".into());
    files.insert("bench_histograms".into(), "bench-histograms.hlog".into());
    files.insert("plant_histograms".into(), "plant-histograms.hlog".into());
    files.insert(
        "controller_histograms".into(),
        "controller-histograms.hlog".into(),
    );
    files.insert("plant_ticks".into(), "plant-ticks.csv".into());
    files.insert("plant_summary".into(), "plant-summary.json".into());
    files.insert(
        "controller_summary".into(),
        "controller-summary.json".into(),
    );
    if !no_plots {
        let percentiles = out_dir.join("latency-percentiles.png");
        let curves: Vec<(&str, &Histogram<u64>)> = [
            ("loop round trip", "loop_round_trip"),
            ("ping-pong round trip (floor)", "floor_pingpong_round_trip"),
            ("loop tick lateness", "loop_tick_lateness"),
            ("periodic lateness (floor)", "floor_periodic_lateness"),
            ("loop control law", "loop_control_law"),
        ]
        .iter()
        .filter_map(|(label, tag)| run.histograms.get(*tag).map(|h| (*label, h)))
        .collect();
        note(
            crate::plot::percentile_plot(
                &percentiles,
                "Latency by percentile: loop vs floors",
                &curves,
            )
            .with_context(|| format!("cannot write {}", percentiles.display())),
        );
        files.insert("plot_percentiles".into(), "latency-percentiles.png".into());
        let lateness = out_dir.join("lateness-over-time.png");
        note(
            crate::plot::lateness_over_time(
                &lateness,
                run.report.settings.period_ns,
                &[
                    ("loop tick lateness", &run.lateness_series),
                    ("periodic floor lateness", &run.floor_lateness_series),
                ],
            )
            .with_context(|| format!("cannot write {}", lateness.display())),
        );
        files.insert("plot_lateness".into(), "lateness-over-time.png".into());
    }
    note(
        timing::write_json(&out_dir.join("report.json"), &run.report).map_err(anyhow::Error::from),
    );
    failures
}
