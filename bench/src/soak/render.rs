//! The soak's files and terminal table: `soak-memory.csv` and the report as text.

use std::fmt::Write as _;
use std::path::Path;

use plant::runtime::timing::Stats;

use super::analyse::{counter_fields, is_miss_cause, miss_causes};
use super::memory::{MemFigures, MemSample};
use super::report::{Check, SoakReport, TIMING_ROWS};
use crate::stats::fmt_us;

/// Writes every memory sample (empty fields where a process was not running).
pub fn write_samples(
    path: &Path,
    samples: &[MemSample],
    loop_start_ns: u64,
) -> Result<(), plant::runtime::output::OutputError> {
    plant::runtime::output::write_file(path, |out| write_samples_to(out, samples, loop_start_ns))
}

fn write_samples_to(
    out: &mut impl std::io::Write,
    samples: &[MemSample],
    loop_start_ns: u64,
) -> std::io::Result<()> {
    let cols = [
        "rss_kib",
        "hwm_kib",
        "size_kib",
        "anon_kib",
        "file_kib",
        "shmem_kib",
    ];
    let mut header = String::from("t_s,t_loop_s,mono_ns");
    for who in ["plant", "controller"] {
        for c in cols {
            let _ = write!(header, ",{who}_{c}");
        }
    }
    writeln!(out, "{header}")?;
    for s in samples {
        let mut row = format!(
            "{:.3},{:.3},{}",
            s.t_s,
            (s.mono_ns as f64 - loop_start_ns as f64) / 1e9,
            s.mono_ns
        );
        for m in [s.plant, s.controller] {
            match m {
                Some(m) => {
                    let _ = write!(
                        row,
                        ",{},{},{},{},{},{}",
                        m.rss_kib,
                        m.hwm_kib,
                        m.size_kib,
                        m.rss_anon_kib,
                        m.rss_file_kib,
                        m.rss_shmem_kib
                    );
                }
                None => row.push_str(",,,,,,"),
            }
        }
        writeln!(out, "{row}")?;
    }
    Ok(())
}

/// Appends `name value` pairs, indented, a few to a line.
fn wrap_counters(s: &mut String, fields: &[(String, u64)]) {
    let mut line = String::from(" ");
    for (k, n) in fields {
        let item = format!(" {k} {n},");
        if line.len() + item.len() > 110 {
            let _ = writeln!(s, "{}", line.trim_end_matches(','));
            line = String::from(" ");
        }
        line.push_str(&item);
    }
    if !line.trim().is_empty() {
        let _ = writeln!(s, "{}", line.trim_end_matches(','));
    }
}

/// `cpu N`, or `unpinned`.
pub fn cpu_name(c: Option<usize>) -> String {
    c.map_or_else(|| "unpinned".to_owned(), |c| format!("cpu {c}"))
}

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(|| "-".to_owned(), |v| v.to_string())
}

/// The terminal table.
pub fn table(r: &SoakReport) -> String {
    let mut s = String::new();
    settings(&mut s, r);
    memory(&mut s, r);
    plant(&mut s, r);
    controller(&mut s, r);
    timing(&mut s, r);
    floors(&mut s, r);
    invariants(&mut s, r);
    s
}

/// What was asked for and the machine it ran on.
fn settings(s: &mut String, r: &SoakReport) {
    let st = &r.settings;
    let _ = writeln!(
        s,
        "soak: {} s real time at {} Hz ({} ticks), wait {}, plant {}, controller {}, rt priority {}, mlock {}",
        st.duration_s,
        st.rate_hz,
        st.planned_ticks,
        st.wait.as_str(),
        cpu_name(st.plant_cpu),
        cpu_name(st.controller_cpu),
        opt(st.rt_priority),
        st.mlock
    );
    let e = &r.environment;
    let _ = writeln!(
        s,
        "machine: {} CPUs ({}), kernel {}{}{}, load average at the end {}",
        e.cpus_online,
        e.cpu_model,
        e.kernel_release,
        if e.preempt_rt { " PREEMPT_RT" } else { "" },
        if e.hypervisor {
            ", virtual machine"
        } else {
            ""
        },
        e.loadavg
    );
}

/// Memory of both processes over the loop, and the per-tick log's share.
fn memory(s: &mut String, r: &SoakReport) {
    let m = &r.memory;
    let _ = writeln!(
        s,
        "\nmemory (KiB; {} samples, {} in the loop; warm-up {} s)",
        m.samples,
        m.plant.samples_in_loop.max(m.controller.samples_in_loop),
        m.warmup_s
    );
    let _ = writeln!(s, "  {:<30} {:>14} {:>14}", "", "plant", "controller");
    let row = |s: &mut String, name: &str, f: &dyn Fn(&MemFigures) -> String| {
        let _ = writeln!(
            s,
            "  {name:<30} {:>14} {:>14}",
            f(&m.plant),
            f(&m.controller)
        );
    };
    row(s, "RSS after warm-up", &|f| {
        opt(f.after_warmup.map(|m| m.rss_kib))
    });
    row(s, "  at (s into the loop)", &|f| {
        opt(f.after_warmup_t_s.map(|t| format!("{t:.1}")))
    });
    row(s, "RSS at the end", &|f| opt(f.end.map(|m| m.rss_kib)));
    row(s, "  at (s into the loop)", &|f| {
        opt(f.end_t_s.map(|t| format!("{t:.1}")))
    });
    row(s, "growth", &|f| {
        opt(f.growth_kib.map(|g| format!("{g:+}")))
    });
    row(s, "slope, KiB/min (least squares)", &|f| {
        opt(f.slope_kib_per_min.map(|v| format!("{v:+.2}")))
    });
    row(s, "  over samples", &|f| f.slope_samples.to_string());
    row(s, "RSS min / max after warm-up", &|f| {
        format!("{}/{}", opt(f.min_rss_kib), opt(f.max_rss_kib))
    });
    row(s, "RssAnon / RssShmem at end", &|f| {
        f.end.map_or_else(
            || "-".to_owned(),
            |m| format!("{}/{}", m.rss_anon_kib, m.rss_shmem_kib),
        )
    });
    row(s, "VmHWM (peak of the process)", &|f| opt(f.peak_hwm_kib));
    row(s, "VmSize at the end", &|f| opt(f.end.map(|m| m.size_kib)));
    let l = &m.plant_log;
    let _ = writeln!(
        s,
        "  plant per-tick log: {} records x {} B = {:.0} KiB, filled before the loop (PlantLoop::new),\n    so expected growth from it in the loop: {:.0} KiB (had it been touched as it fills: {:.0} KiB over the {} ticks measured); resident in the baseline: {}",
        l.records,
        l.record_bytes,
        l.total_kib,
        l.expected_growth_kib,
        l.growth_if_touched_as_filled_kib,
        l.ticks_in_window,
        opt(l.resident_in_baseline.map(|b| if b { "yes" } else { "no" }))
    );
}

/// The plant's counters, the misses by cause first.
fn plant(s: &mut String, r: &SoakReport) {
    if let Some(p) = &r.plant {
        let c = &p.counters;
        let _ = writeln!(
            s,
            "\nplant: {:?}, {} ticks, {} states published, {} commands received, {:.0} steps/s, rt priority granted {}, mlock granted {}",
            p.outcome,
            c.ticks,
            c.states_published,
            c.commands_received,
            p.steps_per_s,
            p.rt_priority_granted,
            p.mlock_granted
        );
        let causes: Vec<String> = miss_causes(c)
            .into_iter()
            .map(|(k, n)| format!("{} {n}", k.trim_start_matches("missed_")))
            .collect();
        let _ = writeln!(
            s,
            "  answered {}  missed {}: {}",
            c.answered,
            c.missed,
            causes.join(", ")
        );
        let shown = [
            "ticks",
            "states_published",
            "commands_received",
            "answered",
            "missed",
        ];
        let rest: Vec<(String, u64)> = counter_fields(c)
            .into_iter()
            .filter(|(k, _)| !is_miss_cause(k) && !shown.contains(&k.as_str()))
            .collect();
        wrap_counters(s, &rest);
        if let Some(e) = &p.error {
            let _ = writeln!(s, "  error: {e}");
        }
    }
}

/// The controller's counters.
fn controller(s: &mut String, r: &SoakReport) {
    if let Some(cp) = &r.controller {
        let c = &cp.counters;
        let _ = writeln!(
            s,
            "controller: {:?}, states received {} (seq {}..={}), commands published {}, answered {}, END_OF_RUN answered {}",
            cp.outcome,
            c.states_received,
            opt(cp.first_seq),
            opt(cp.last_seq),
            c.commands_published,
            c.states_answered,
            c.end_of_run
        );
        let shown = ["states_received", "commands_published", "states_answered"];
        let rest: Vec<(String, u64)> = counter_fields(c)
            .into_iter()
            .filter(|(k, _)| !shown.contains(&k.as_str()))
            .collect();
        wrap_counters(s, &rest);
        if let Some(e) = &cp.error {
            let _ = writeln!(s, "  error: {e}");
        }
    }
}

/// The timing percentiles of both summaries.
fn timing(s: &mut String, r: &SoakReport) {
    if !r.timing.is_empty() {
        let _ = writeln!(
            s,
            "\ntiming (us)                 {:>9} {:>9} {:>9} {:>9} {:>9}",
            "n", "p50", "p99", "p99.9", "max"
        );
        for (name, _) in TIMING_ROWS {
            if let Some(t) = r.timing.get(name) {
                let _ = writeln!(
                    s,
                    "  {name:<25} {:>9} {:>9} {:>9} {:>9} {:>9}",
                    t.n,
                    fmt_us(t.p50),
                    fmt_us(t.p99),
                    fmt_us(t.p999),
                    fmt_us(t.max)
                );
            }
        }
    }
}

/// The loop's figures beside the floors measured before it.
fn floors(s: &mut String, r: &SoakReport) {
    if let (Some(f), Some(p)) = (&r.floors, &r.plant) {
        let _ = writeln!(
            s,
            "\nbeside the floors of this run ({} s each before the soak, same cores, rate, wake-up, priority)",
            f.periodic.ticks as f64 / f.periodic.rate_hz
        );
        let _ = writeln!(
            s,
            "  {:<34} {:>9} {:>9} {:>9} {:>9} {:>11}",
            "", "p50", "p99", "p99.9", "max", "p50 ratio"
        );
        let row = |s: &mut String, name: &str, loop_stats: Option<&Stats>, floor: &Stats| {
            if let Some(l) = loop_stats {
                let _ = writeln!(
                    s,
                    "  {name:<34} {:>9} {:>9} {:>9} {:>9} {:>10.2}x",
                    fmt_us(l.p50),
                    fmt_us(l.p99),
                    fmt_us(l.p999),
                    fmt_us(l.max),
                    l.p50 as f64 / floor.p50.max(1) as f64
                );
            }
            let _ = writeln!(
                s,
                "  {:<34} {:>9} {:>9} {:>9} {:>9}",
                "  floor",
                fmt_us(floor.p50),
                fmt_us(floor.p99),
                fmt_us(floor.p999),
                fmt_us(floor.max)
            );
        };
        row(
            s,
            "tick lateness (periodic floor)",
            r.timing.get("tick_lateness"),
            &f.periodic.lateness,
        );
        row(
            s,
            "round trip (ping-pong floor)",
            r.timing.get("round_trip"),
            &f.pingpong.round_trip,
        );
        let ticks = p.counters.ticks.max(1) as f64;
        let _ = writeln!(
            s,
            "  misses: loop {:.4} % of ticks (overrun {:.4} %); periodic floor {:.4} %; ping-pong floor lost {:.4} %",
            100.0 * p.counters.missed as f64 / ticks,
            100.0 * p.counters.ticks_overrun as f64 / ticks,
            100.0 * f.periodic.miss_share,
            100.0 * f.pingpong.lost as f64 / f.pingpong.pings.max(1) as f64
        );
    }
}

/// Every invariant, the process failures, and the verdict.
fn invariants(s: &mut String, r: &SoakReport) {
    let _ = writeln!(s, "\ninvariants");
    for inv in &r.invariants {
        let _ = writeln!(
            s,
            "  {:<9} {:<72} {}",
            inv.status.as_str(),
            inv.name,
            inv.values
        );
    }
    for f in &r.failures {
        let _ = writeln!(s, "  FAILED    {f}");
    }
    let violated = r
        .invariants
        .iter()
        .filter(|i| i.status == Check::Violated)
        .count();
    let held = r
        .invariants
        .iter()
        .filter(|i| i.status == Check::Ok)
        .count();
    let _ = writeln!(
        s,
        "result: {}: {held} invariants hold, {violated} VIOLATED, {} process failures",
        if r.ok { "OK" } else { "NOT OK" },
        r.failures.len()
    );
}
