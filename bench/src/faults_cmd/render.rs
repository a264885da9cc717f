//! The terminal view of a campaign: a progress line a case, the table of cases and rates.

use super::{CaseResult, ClassRate};

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.2}{unit}"))
}

fn yes_no(v: Option<bool>) -> &'static str {
    match v {
        Some(true) => "yes",
        Some(false) => "no",
        None => "-",
    }
}

/// The progress line of case `i` of `n` (stderr).
pub fn progress_line(i: usize, n: usize, r: &CaseResult) {
    eprintln!(
        "  [{:>3}/{}] {:<21} seed {:<4} {:<5} {} ({:.1} s)",
        i + 1,
        n,
        r.id.class.name(),
        r.id.seed,
        if r.success { "ok" } else { "FAIL" },
        r.id.fault,
        r.wall_s
    );
}

/// The table of every case, then the rate of every class (stdout).
pub fn print_table(results: &[CaseResult], rates: &[ClassRate]) {
    println!(
        "{:<21} {:>5} {:<52} {:>4} {:>8} {:>7} {:>4} {:>4} {:>9} {:>6} {:>7}",
        "class",
        "seed",
        "fault",
        "ok",
        "upright",
        "max|x|",
        "rail",
        "safe",
        "recovery",
        "missed",
        "in-proc"
    );
    for r in results {
        let in_proc = match (r.in_process_success, r.in_process_identical) {
            (Some(s), Some(same)) => format!(
                "{}{}",
                if s { "ok" } else { "fail" },
                if same { "=" } else { "!" }
            ),
            _ => "-".into(),
        };
        println!(
            "{:<21} {:>5} {:<52} {:>4} {:>8} {:>6.3}m {:>4} {:>4} {:>9} {:>6} {:>7}",
            r.id.class.name(),
            r.id.seed,
            r.id.fault,
            if r.success { "yes" } else { "no" },
            opt(r.upright_time_s, "s"),
            r.max_abs_x_m,
            yes_no(Some(r.rail_touched)),
            r.safe_state_entries,
            opt(r.recovery_s, "s"),
            r.missed,
            in_proc
        );
    }
    println!();
    println!(
        "{:<21} {:>6} {:>9} {:>8} {:>22}",
        "class", "cases", "successes", "rate", "in-process disagrees"
    );
    for r in rates {
        println!(
            "{:<21} {:>6} {:>9} {:>7.0}% {:>22}",
            r.class.name(),
            r.cases,
            r.successes,
            r.success_rate * 100.0,
            r.in_process_disagreements
        );
    }
}
