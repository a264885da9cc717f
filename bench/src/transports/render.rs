//! The terminal table, the files (`report.json`, `--json`) and the plots of `bench transports`.

use std::path::Path;

use plant::runtime::timing;

use super::link::{ReadMode, Transport};
use super::report::{CaseRounds, TransportsReport};
use crate::WaitMode;
use crate::plot::{self, Series};
use crate::stats::{Spread, fmt_ratio, fmt_us};

/// The table: one line per case (with several rounds, the medians over them and the paired
/// ratio's quartiles), then one per side-by-side run.
pub fn table(r: &TransportsReport) -> String {
    let several = r.rounds > 1;
    let mut out = String::new();
    if several {
        out += &format!(
            "medians over {} rounds; vs floor: this round's floor, quartiles over the rounds\n",
            r.rounds
        );
    }
    out += &format!(
        "{:<5} {:<5} {:>9} {:<4} {:>10} {:>9} {:>9} {:>9} {:>8} {:>13} {:>5}  (us; {} lockstep steps)\n",
        "tr",
        "wait",
        "payload",
        "read",
        "steps/s",
        "rt p50",
        "rt p99",
        "ctl p50",
        "vs floor",
        if several { "q1-q3" } else { "" },
        "same",
        r.steps
    );
    let us = |s: &Option<Spread>| s.map_or_else(|| "-".to_owned(), |s| fmt_us(s.median as u64));
    for c in &r.over_rounds {
        let same = match (c.ok_rounds, c.all_match_reference) {
            (0, _) => "-",
            (_, true) => "yes",
            (_, false) => "NO",
        };
        let quartiles = match c.vs_floor_p50.filter(|_| several) {
            Some(v) => format!("{:.2}-{:.2}x", v.q1, v.q3),
            None => String::new(),
        };
        out += &format!(
            "{:<5} {:<5} {:>9} {:<4} {:>10} {:>9} {:>9} {:>9} {:>8} {:>13} {:>5}",
            c.transport.as_str(),
            c.wait.as_str(),
            c.payload_bytes,
            c.read.as_str(),
            c.steps_per_s
                .map_or_else(|| "-".to_owned(), |s| format!("{:.0}", s.median)),
            us(&c.round_trip_p50_ns),
            us(&c.round_trip_p99_ns),
            us(&c.controller_time_p50_ns),
            fmt_ratio(c.vs_floor_p50.map(|v| v.median)),
            quartiles,
            same,
        );
        if let Some(e) = &c.first_failure {
            out += &format!("  {}", e.lines().next().unwrap_or(""));
        }
        out.push('\n');
    }
    for s in &r.scale {
        let rt: Vec<String> = s
            .per_loop
            .iter()
            .map(|l| fmt_us(l.round_trip.p50))
            .collect();
        out += &format!(
            "{} iox loop(s), {}: aggregate {} steps/s, round trip p50 per loop {} us, all identical: {}",
            s.loops,
            s.wait.as_str(),
            s.aggregate_steps_per_s
                .map_or_else(|| "-".to_owned(), |v| format!("{v:.0}")),
            rt.join(" / "),
            s.all_match_reference
                .map_or("-", |b| if b { "yes" } else { "NO" }),
        );
        if let Some(e) = &s.error {
            out += &format!("  error: {}", e.lines().next().unwrap_or(""));
        }
        out.push('\n');
    }
    out
}

/// What makes the run fail: a case or loop that did not run, or did not reproduce the
/// reference, or saw a payload other than the one written.
pub fn problems(r: &TransportsReport) -> Vec<String> {
    let mut out = Vec::new();
    for c in &r.cases {
        let name = format!(
            "{} {} payload {} {}",
            c.transport.as_str(),
            c.wait.as_str(),
            c.payload_bytes,
            c.read.as_str()
        );
        if c.outcome == "error" {
            out.push(format!(
                "{name}: {}",
                c.error.as_deref().unwrap_or("failed")
            ));
        }
        if c.matches_reference == Some(false) {
            out.push(format!(
                "{name}: the loop did not reproduce the in-process run"
            ));
        }
        if c.payload_mismatches.is_some_and(|n| n > 0) {
            out.push(format!("{name}: payloads other than those written"));
        }
    }
    for s in &r.scale {
        if let Some(e) = &s.error {
            out.push(format!("{} loops: {e}", s.loops));
        }
        if s.all_match_reference == Some(false) {
            out.push(format!(
                "{} loops: a loop did not reproduce its solo run",
                s.loops
            ));
        }
    }
    out
}

/// Writes `report.json`, `--json` and the plots; the failures, each naming its file.
pub fn write_outputs(
    r: &TransportsReport,
    out_dir: &Path,
    json: Option<&Path>,
    no_plots: bool,
) -> Vec<String> {
    let mut failures = Vec::new();
    let mut note = |result: anyhow::Result<()>| {
        if let Err(e) = result {
            failures.push(format!("{e:#}"));
        }
    };
    note(timing::write_json(&out_dir.join("report.json"), r).map_err(Into::into));
    if let Some(json) = json {
        note(timing::write_json(json, r).map_err(Into::into));
    }
    if !no_plots {
        for read in [ReadMode::Full, ReadMode::Roi] {
            for (q, pick) in [("p50", Pick::P50), ("p99", Pick::P99)] {
                let series = payload_series(&r.over_rounds, read, pick);
                if series.is_empty() {
                    continue;
                }
                let name = format!("round-trip-{}-{q}.png", read.as_str());
                let title = format!(
                    "Round trip {q} against frame size, {} read (solid: spin, dashed: event)",
                    read.as_str()
                );
                let y = format!("round trip {q}, us");
                note(plot::xy_plot(
                    &out_dir.join(name),
                    &title,
                    "frame bytes",
                    &y,
                    &series,
                ));
            }
        }
        let series = scale_series(r);
        if !series.is_empty() {
            note(plot::xy_plot(
                &out_dir.join("scale.png"),
                "iceoryx2 loops side by side (lockstep)",
                "loops",
                "steps/s",
                &series,
            ));
        }
    }
    failures
}

/// Which percentile a plot shows.
#[derive(Debug, Clone, Copy)]
enum Pick {
    P50,
    P99,
}

/// The round trip (us) at `pick` (its median over the rounds) against frame bytes, one colour
/// per transport, solid for spin and dashed for event.
fn payload_series(cases: &[CaseRounds], read: ReadMode, pick: Pick) -> Vec<Series> {
    let transports = [
        Transport::Shm,
        Transport::Iox,
        Transport::Uds,
        Transport::Udp,
    ];
    let mut out = Vec::new();
    for (color, t) in transports.into_iter().enumerate() {
        for w in [WaitMode::Spin, WaitMode::Event] {
            let points: Vec<_> = cases
                .iter()
                .filter(|c| c.transport == t && c.wait == w && c.read == read)
                .filter_map(|c| {
                    let ns = match pick {
                        Pick::P50 => c.round_trip_p50_ns?,
                        Pick::P99 => c.round_trip_p99_ns?,
                    };
                    Some((c.frame_bytes as f64, ns.median / 1e3))
                })
                .collect();
            if !points.is_empty() {
                out.push(Series {
                    label: format!("{} {}", t.as_str(), w.as_str()),
                    points,
                    color,
                    dashed: w == WaitMode::Event,
                });
            }
        }
    }
    out
}

/// Aggregate and per-loop mean steps/s against the number of loops.
fn scale_series(r: &TransportsReport) -> Vec<Series> {
    let ok: Vec<_> = r
        .scale
        .iter()
        .filter_map(|s| Some((s.loops as f64, s.aggregate_steps_per_s?, &s.per_loop)))
        .collect();
    if ok.is_empty() {
        return Vec::new();
    }
    let per_loop = |l: &Vec<super::report::ScaleLoop>| {
        l.iter().map(|x| x.steps_per_s).sum::<f64>() / l.len().max(1) as f64
    };
    vec![
        Series {
            label: "aggregate".into(),
            points: ok.iter().map(|(n, a, _)| (*n, *a)).collect(),
            color: 0,
            dashed: false,
        },
        Series {
            label: "per loop (mean)".into(),
            points: ok.iter().map(|(n, _, l)| (*n, per_loop(l))).collect(),
            color: 1,
            dashed: true,
        },
    ]
}
