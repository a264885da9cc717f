//! The terminal table, the failures and the plot of the real-time part of `bench transports`.

use std::fmt::Write as _;
use std::path::Path;

use super::report::{RealtimeCase, RealtimeReport, RealtimeScale};
use crate::plot::{self, Series};
use crate::stats::{Stats, fmt_ratio, fmt_us};

fn pick(s: Option<&Stats>, f: fn(&Stats) -> u64) -> String {
    s.filter(|s| s.n > 0)
        .map_or_else(|| "-".to_owned(), |s| fmt_us(f(s)))
}

fn same(c: &RealtimeCase) -> &'static str {
    match (c.matches_reference, c.payload_mismatches) {
        (Some(false), _) => "NO",
        (_, Some(n)) if n > 0 => "NO",
        (Some(true), _) => "yes",
        // Ran with a miss: the plant held a command, the run differs by design.
        (None, Some(0)) => "held",
        _ => "-",
    }
}

fn case_line(c: &RealtimeCase) -> String {
    let f = c.figures.as_ref();
    let late = f.map(|f| &f.answer_lateness);
    let rt = c.round_trip.as_ref();
    let law = c.law.as_ref();
    let mut line = format!(
        "{:<5} {:<5} {:>7} {:>7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>5}",
        c.transport.as_str(),
        c.wait.as_str(),
        f.map_or_else(|| "-".to_owned(), |f| f.ticks.to_string()),
        f.map_or_else(|| "-".to_owned(), |f| f.misses.to_string()),
        f.map_or_else(|| "-".to_owned(), |f| f.overruns.to_string()),
        pick(rt, |s| s.p50),
        pick(rt, |s| s.p99),
        pick(rt, |s| s.max),
        fmt_ratio(c.vs_floor.and_then(|v| v.p50)),
        pick(late, |s| s.p50),
        pick(late, |s| s.p99),
        pick(late, |s| s.max),
        pick(law, |s| s.p50),
        pick(law, |s| s.p99),
        same(c),
    );
    if let Some(e) = &c.error {
        let _ = write!(line, "  {}: {}", c.outcome, e.lines().next().unwrap_or(""));
    }
    line
}

fn header() -> String {
    format!(
        "{:<5} {:<5} {:>7} {:>7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>5}",
        "tr",
        "wait",
        "ticks",
        "misses",
        "overrun",
        "rt p50",
        "rt p99",
        "rt max",
        "vs floor",
        "late p50",
        "late p99",
        "late max",
        "law p50",
        "law p99",
        "same"
    )
}

fn scale_line(s: &RealtimeScale) -> String {
    let per = |f: fn(&RealtimeCase) -> String| -> String {
        s.per_loop.iter().map(f).collect::<Vec<_>>().join(" / ")
    };
    let mut line = format!(
        "{} iox loop(s) at {} Hz, {}: misses per loop {}, answer lateness p99 per loop {} us",
        s.loops,
        s.rate_hz,
        s.wait.as_str(),
        per(|c| c
            .figures
            .as_ref()
            .map_or_else(|| "-".to_owned(), |f| f.misses.to_string())),
        per(|c| pick(c.figures.as_ref().map(|f| &f.answer_lateness), |s| s.p99)),
    );
    if let Some(e) = &s.error {
        let _ = write!(line, "  error: {}", e.lines().next().unwrap_or(""));
    }
    line
}

/// The real-time table: the cases, the side-by-side runs, the sweep's misses per rate.
pub fn table(r: &RealtimeReport) -> String {
    let mut out = format!(
        "real time at {} Hz, {} s per case, the State alone (us; misses: answers not taken \
         before the next tick's deadline, overrun: of them ticks that woke a period late or more; \
         late: answer taken after the tick's deadline; same: the in-process run's commands, \
         held: a miss held a command)\n{}\n",
        r.rate_hz,
        r.seconds,
        header()
    );
    for c in &r.cases {
        let _ = writeln!(out, "{}", case_line(c));
    }
    for s in &r.scale {
        let _ = writeln!(out, "{}", scale_line(s));
    }
    if let Some(sw) = &r.sweep {
        let _ = write!(
            out,
            "rate sweep, {} s per point: misses (* clean: at most {}% of ticks)\n{:<11}",
            sw.seconds_per_point,
            sw.max_miss_share * 100.0,
            "tr wait"
        );
        for rate in &sw.rates_hz {
            let _ = write!(out, " {:>9}", format!("{rate} Hz"));
        }
        let _ = writeln!(out, "  highest clean");
        for h in &sw.highest_clean {
            let _ = write!(
                out,
                "{:<11}",
                format!("{} {}", h.transport.as_str(), h.wait.as_str())
            );
            for rate in &sw.rates_hz {
                let p = sw.points.iter().find(|p| {
                    p.case.transport == h.transport
                        && p.case.wait == h.wait
                        && p.case.rate_hz == *rate
                });
                let cell = match p {
                    Some(p) => match &p.case.figures {
                        Some(f) => format!("{}{}", f.misses, if p.clean { "*" } else { "" }),
                        None => p.case.outcome.clone(),
                    },
                    None => "-".to_owned(),
                };
                let _ = write!(out, " {cell:>9}");
            }
            let best = h
                .rate_hz
                .map_or_else(|| "none".to_owned(), |r| format!("{r} Hz"));
            let _ = writeln!(out, "  {best}");
        }
    }
    out
}

fn case_problems(name: &str, c: &RealtimeCase, out: &mut Vec<String>) {
    if c.outcome == "error" {
        out.push(format!(
            "{name}: {}",
            c.error.as_deref().unwrap_or("failed")
        ));
    }
    if c.matches_reference == Some(false) {
        out.push(format!(
            "{name}: no tick missed, yet the loop did not reproduce the in-process run"
        ));
    }
    if c.payload_mismatches.is_some_and(|n| n > 0) {
        out.push(format!("{name}: payloads other than those written"));
    }
}

/// What makes the run fail: a case that did not run, a payload other than the one written,
/// or a run without a miss that differs from the in-process run. Misses are figures, not
/// failures.
pub fn problems(r: &RealtimeReport) -> Vec<String> {
    let mut out = Vec::new();
    let name = |c: &RealtimeCase| {
        format!(
            "real time {} {} at {} Hz",
            c.transport.as_str(),
            c.wait.as_str(),
            c.rate_hz
        )
    };
    for c in &r.cases {
        case_problems(&name(c), c, &mut out);
    }
    for s in &r.scale {
        if let Some(e) = &s.error {
            out.push(format!("real time, {} loops: {e}", s.loops));
        }
        for (i, c) in s.per_loop.iter().enumerate() {
            case_problems(
                &format!("real time, {} loops, loop {i}", s.loops),
                c,
                &mut out,
            );
        }
    }
    for p in r.sweep.iter().flat_map(|s| &s.points) {
        case_problems(&format!("sweep: {}", name(&p.case)), &p.case, &mut out);
    }
    out
}

/// `realtime-scale.png`: the answer's lateness (p50 and p99 of the worst loop, the period as
/// the line a miss crosses) against the number of loops side by side; empty without a
/// side-by-side run. Misses are in the table (a log axis has no 0).
pub fn write_plot(r: &RealtimeReport, out_dir: &Path) -> Vec<String> {
    let points = |f: fn(&Stats) -> u64| -> Vec<(f64, f64)> {
        r.scale
            .iter()
            .filter_map(|s| {
                let worst = s
                    .per_loop
                    .iter()
                    .filter_map(|c| c.figures.as_ref().map(|f| &f.answer_lateness))
                    .filter(|l| l.n > 0)
                    .map(f)
                    .max()?;
                Some((s.loops as f64, worst as f64 / 1e3))
            })
            .collect()
    };
    let p50 = points(|s| s.p50);
    if p50.is_empty() {
        return Vec::new();
    }
    let period_us = 1e6 / r.rate_hz;
    let xs: Vec<f64> = p50.iter().map(|p| p.0).collect();
    let series = [
        Series {
            label: "answer lateness p50 (worst loop)".into(),
            points: p50,
            color: 0,
            dashed: false,
        },
        Series {
            label: "answer lateness p99 (worst loop)".into(),
            points: points(|s| s.p99),
            color: 1,
            dashed: false,
        },
        Series {
            label: "the period (a miss beyond)".into(),
            points: xs.iter().map(|x| (*x, period_us)).collect(),
            color: 2,
            dashed: true,
        },
    ];
    let title = format!(
        "iceoryx2 loops side by side at {} Hz (real time)",
        r.rate_hz
    );
    match plot::xy_plot(
        &out_dir.join("realtime-scale.png"),
        &title,
        "loops",
        "answer after its tick's deadline, us",
        &series,
    ) {
        Ok(()) => Vec::new(),
        Err(e) => vec![format!("{e:#}")],
    }
}
