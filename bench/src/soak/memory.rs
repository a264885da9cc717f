//! Memory of both processes: the samples from `/proc/<pid>/status`, and the figures over the
//! plant's loop (baseline after the warm-up, growth, slope, the per-tick log's share).

use plant::runtime::stream::TickRecord;
use serde::{Deserialize, Serialize};

use super::{SAMPLE_INTERVAL, WARMUP_S};

/// One process's memory from `/proc/<pid>/status`, KiB.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ProcMem {
    pub rss_kib: u64,
    pub hwm_kib: u64,
    pub size_kib: u64,
    pub rss_anon_kib: u64,
    pub rss_file_kib: u64,
    pub rss_shmem_kib: u64,
}

impl ProcMem {
    /// Parses the text of `/proc/<pid>/status`; `None` without a `VmRSS` line (a zombie, a
    /// kernel thread).
    pub fn parse(status: &str) -> Option<Self> {
        let mut out = Self::default();
        let mut rss_seen = false;
        for line in status.lines() {
            let Some((key, value)) = line.split_once(':') else {
                continue;
            };
            let slot = match key {
                "VmRSS" => {
                    rss_seen = true;
                    &mut out.rss_kib
                }
                "VmHWM" => &mut out.hwm_kib,
                "VmSize" => &mut out.size_kib,
                "RssAnon" => &mut out.rss_anon_kib,
                "RssFile" => &mut out.rss_file_kib,
                "RssShmem" => &mut out.rss_shmem_kib,
                _ => continue,
            };
            *slot = value
                .split_whitespace()
                .next()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
        }
        rss_seen.then_some(out)
    }

    /// Reads `/proc/<pid>/status`.
    pub fn read(pid: u32) -> Option<Self> {
        std::fs::read_to_string(format!("/proc/{pid}/status"))
            .ok()
            .as_deref()
            .and_then(Self::parse)
    }
}

/// One sample of both processes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemSample {
    /// Seconds since the processes were started.
    pub t_s: f64,
    /// CLOCK_MONOTONIC, ns (the clock of the summaries' `started_ns` / `ended_ns`).
    pub mono_ns: u64,
    pub plant: Option<ProcMem>,
    pub controller: Option<ProcMem>,
}

/// One process's memory over the loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemFigures {
    /// Samples taken while the plant's loop ran.
    pub samples_in_loop: usize,
    /// The baseline: the first sample at or after the warm-up (seconds into the loop).
    pub after_warmup_t_s: Option<f64>,
    pub after_warmup: Option<ProcMem>,
    /// The last sample in the loop.
    pub end_t_s: Option<f64>,
    pub end: Option<ProcMem>,
    /// RSS at the end minus RSS after the warm-up, KiB.
    pub growth_kib: Option<i64>,
    /// Least-squares slope of RSS over the samples from the baseline to the end, KiB/min.
    pub slope_kib_per_min: Option<f64>,
    pub slope_samples: usize,
    /// Lowest and highest RSS from the baseline to the end, KiB.
    pub min_rss_kib: Option<u64>,
    pub max_rss_kib: Option<u64>,
    /// Highest VmHWM of any sample (the whole process life, start-up included), KiB.
    pub peak_hwm_kib: Option<u64>,
}

/// Least-squares slope of `y` over `x`; `None` with fewer than two distinct `x`.
pub fn slope(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// The memory figures of one process from its samples in the loop (`t` seconds into the loop,
/// ascending), with the baseline at the first sample at or after `warmup_s` (or the first
/// sample when none is). `peak_hwm_kib` is the highest VmHWM of `all`.
pub fn mem_figures(in_loop: &[(f64, ProcMem)], warmup_s: f64, all: &[ProcMem]) -> MemFigures {
    let start = in_loop
        .iter()
        .position(|(t, _)| *t >= warmup_s)
        .unwrap_or(0);
    let window = in_loop.get(start..).unwrap_or(&[]);
    let first = window.first();
    let last = window.last();
    let points: Vec<(f64, f64)> = window
        .iter()
        .map(|(t, m)| (t / 60.0, m.rss_kib as f64))
        .collect();
    MemFigures {
        samples_in_loop: in_loop.len(),
        after_warmup_t_s: first.map(|s| s.0),
        after_warmup: first.map(|s| s.1),
        end_t_s: last.map(|s| s.0),
        end: last.map(|s| s.1),
        growth_kib: first
            .zip(last)
            .map(|(a, b)| b.1.rss_kib as i64 - a.1.rss_kib as i64),
        slope_kib_per_min: slope(&points),
        slope_samples: points.len(),
        min_rss_kib: window.iter().map(|s| s.1.rss_kib).min(),
        max_rss_kib: window.iter().map(|s| s.1.rss_kib).max(),
        peak_hwm_kib: all.iter().map(|m| m.hwm_kib).max(),
    }
}

/// What the plant's per-tick log (`plant::runtime::stream::TickRecord`, one per state) accounts for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogFigures {
    /// `size_of::<TickRecord>()`.
    pub record_bytes: u64,
    /// Records allocated: planned ticks + 1.
    pub records: u64,
    pub total_kib: f64,
    /// Ticks between the plant's after-warm-up sample and its end sample.
    pub ticks_in_window: u64,
    /// The growth the log would show in that window had its pages been touched as it fills
    /// (`ticks_in_window x record_bytes`), KiB.
    pub growth_if_touched_as_filled_kib: f64,
    /// The growth the log is expected to show in the loop as the plant allocates it, KiB: 0,
    /// `PlantLoop::new` fills the whole log (`vec![TickRecord::default(); ticks + 1]`) before
    /// the loop starts, so all of it is already in the baseline.
    pub expected_growth_kib: f64,
    /// The plant's RSS after the warm-up is at least the log's size (the log is resident).
    pub resident_in_baseline: Option<bool>,
}

/// The memory section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemoryReport {
    pub warmup_s: f64,
    pub sample_interval_s: f64,
    /// Samples taken over the whole run (start-up and shut-down included; all in
    /// `soak-memory.csv`).
    pub samples: usize,
    /// The plant's loop window the figures use (CLOCK_MONOTONIC ns), when its summary was read.
    pub loop_started_ns: Option<u64>,
    pub loop_ended_ns: Option<u64>,
    pub plant: MemFigures,
    pub controller: MemFigures,
    pub plant_log: LogFigures,
}

/// The memory figures of the run: the samples inside the plant's loop window
/// (`window`, CLOCK_MONOTONIC ns, from its summary; every sample when it was not read), seconds
/// counted from the window's start, with the warm-up of a run at least twice [`WARMUP_S`] long.
pub fn memory_report(
    samples: &[MemSample],
    window: Option<(u64, u64)>,
    duration_s: f64,
    rate_hz: f64,
    planned_ticks: u64,
) -> MemoryReport {
    let loop_start_ns = loop_start_ns(samples, window);
    let in_window = |s: &MemSample| window.is_none_or(|(a, b)| s.mono_ns >= a && s.mono_ns <= b);
    let loop_t = |s: &MemSample| (s.mono_ns as f64 - loop_start_ns as f64) / 1e9;
    let warmup_s = if duration_s >= 2.0 * WARMUP_S {
        WARMUP_S
    } else {
        0.0
    };
    let series = |pick: &dyn Fn(&MemSample) -> Option<ProcMem>| {
        let in_loop: Vec<(f64, ProcMem)> = samples
            .iter()
            .filter(|s| in_window(s))
            .filter_map(|s| pick(s).map(|m| (loop_t(s), m)))
            .collect();
        let all: Vec<ProcMem> = samples.iter().filter_map(pick).collect();
        mem_figures(&in_loop, warmup_s, &all)
    };
    let plant = series(&|s| s.plant);
    let controller = series(&|s| s.controller);
    let plant_log = log_figures(&plant, rate_hz, planned_ticks);
    MemoryReport {
        warmup_s,
        sample_interval_s: SAMPLE_INTERVAL.as_secs_f64(),
        samples: samples.len(),
        loop_started_ns: window.map(|w| w.0),
        loop_ended_ns: window.map(|w| w.1),
        plant,
        controller,
        plant_log,
    }
}

/// Where loop time 0 is: the window's start, or the first sample without a window.
pub fn loop_start_ns(samples: &[MemSample], window: Option<(u64, u64)>) -> u64 {
    window.map_or_else(|| samples.first().map_or(0, |s| s.mono_ns), |w| w.0)
}

/// What the plant's per-tick log accounts for, beside the plant's memory figures.
fn log_figures(plant_mem: &MemFigures, rate_hz: f64, planned_ticks: u64) -> LogFigures {
    let record_bytes = std::mem::size_of::<TickRecord>() as u64;
    let records = planned_ticks + 1;
    let ticks_in_window = match (plant_mem.after_warmup_t_s, plant_mem.end_t_s) {
        (Some(a), Some(b)) => ((b - a).max(0.0) * rate_hz).round() as u64,
        _ => 0,
    };
    let total_kib = (records * record_bytes) as f64 / 1024.0;
    LogFigures {
        record_bytes,
        records,
        total_kib,
        ticks_in_window,
        growth_if_touched_as_filled_kib: (ticks_in_window * record_bytes) as f64 / 1024.0,
        expected_growth_kib: 0.0,
        resident_in_baseline: plant_mem
            .after_warmup
            .map(|m| m.rss_kib as f64 >= total_kib),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STATUS: &str = "Name:\tplant\nVmPeak:\t  200000 kB\nVmSize:\t  180000 kB\nVmHWM:\t   71000 kB\nVmRSS:\t   70500 kB\nRssAnon:\t   66000 kB\nRssFile:\t    4000 kB\nRssShmem:\t     500 kB\nThreads:\t1\n";

    #[test]
    fn proc_status_is_parsed_and_a_zombie_has_no_rss() {
        let m = ProcMem::parse(STATUS).unwrap();
        assert_eq!(
            m,
            ProcMem {
                rss_kib: 70500,
                hwm_kib: 71000,
                size_kib: 180000,
                rss_anon_kib: 66000,
                rss_file_kib: 4000,
                rss_shmem_kib: 500,
            }
        );
        assert_eq!(ProcMem::parse("Name:\tplant\nState:\tZ (zombie)\n"), None);
        let own = ProcMem::read(std::process::id()).unwrap();
        assert!(own.rss_kib > 0 && own.hwm_kib >= own.rss_kib);
    }

    #[test]
    fn the_slope_is_exact_on_a_line_and_needs_two_points() {
        let pts: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, 3.0 * i as f64 + 7.0)).collect();
        assert!((slope(&pts).unwrap() - 3.0).abs() < 1e-12);
        assert_eq!(slope(&pts[..1]), None);
        assert_eq!(slope(&[(1.0, 1.0), (1.0, 2.0)]), None);
    }

    fn mem(rss: u64) -> ProcMem {
        ProcMem {
            rss_kib: rss,
            hwm_kib: rss + 10,
            ..ProcMem::default()
        }
    }

    #[test]
    fn the_baseline_is_the_first_sample_after_the_warm_up() {
        // 1 s samples, RSS rising 60 KiB/min after a start-up step.
        let samples: Vec<(f64, ProcMem)> = (0..=60)
            .map(|t| {
                let rss = if t < 5 { 1000 } else { 5000 + t };
                (t as f64 + 0.25, mem(rss))
            })
            .collect();
        let all: Vec<ProcMem> = samples.iter().map(|s| s.1).collect();
        let f = mem_figures(&samples, 10.0, &all);
        assert_eq!(f.samples_in_loop, 61);
        assert_eq!(f.after_warmup_t_s, Some(10.25));
        assert_eq!(f.after_warmup.unwrap().rss_kib, 5010);
        assert_eq!(f.end.unwrap().rss_kib, 5060);
        assert_eq!(f.growth_kib, Some(50));
        assert_eq!(f.slope_samples, 51);
        assert!((f.slope_kib_per_min.unwrap() - 60.0).abs() < 1e-9);
        assert_eq!(f.peak_hwm_kib, Some(5070));
        // A short run: the first sample is the baseline.
        let f = mem_figures(&samples[..3], 0.0, &all[..3]);
        assert_eq!(f.after_warmup.unwrap().rss_kib, 1000);
        assert_eq!(f.growth_kib, Some(0));
        // Nothing sampled in the loop.
        let f = mem_figures(&[], 10.0, &[]);
        assert_eq!(
            (f.after_warmup, f.growth_kib, f.slope_kib_per_min),
            (None, None, None)
        );
    }
}
