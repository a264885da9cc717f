//! Every `.hlog` the project writes is read by the Python `hdrhistogram` package, a reader the
//! project did not write: the plant's and the controller's streamed logs of a lockstep run,
//! and the harness's own log (`bench loop`'s `bench-histograms.hlog`, written by
//! `bench::report::write_interval_log`). Its per-tag counts equal the run's, and its p50 and p99
//! fall in the same histogram bucket as the figures of the JSON summaries.

use std::path::Path;
use std::time::Duration;

use hdrhistogram::Histogram;
use plant::runtime::timing::{self, Role, Stats};
use tests::Fixture;
use tests::python::{python, read_with};

/// `ours` and `theirs` are the same value to the histogram's precision: one bucket of `h`.
fn same_bucket(h: &Histogram<u64>, ours: u64, theirs: u64) -> bool {
    h.lowest_equivalent(ours) <= theirs && theirs <= h.highest_equivalent(ours)
}

/// Checks the Python reading of `path` against the summary's `metrics` for every tag of the
/// log; returns how many tags were compared.
fn check_log(py: &Path, path: &Path, metrics: &std::collections::BTreeMap<String, Stats>) -> usize {
    let ours = timing::read_interval_log(path).expect("our reader parses the log");
    let theirs = read_with(py, "read_hlog.py", path);
    let tags = theirs["tags"].as_object().expect("tags");
    assert_eq!(tags.len(), ours.len(), "{}: the same tags", path.display());
    for (tag, h) in &ours {
        let t = &tags[tag.as_str()];
        let stats = metrics
            .get(tag)
            .unwrap_or_else(|| panic!("{tag} in the summary"));
        assert_eq!(t["n"].as_u64(), Some(stats.n), "{tag}: n");
        for (q, ours) in [("p50", stats.p50), ("p99", stats.p99)] {
            let theirs = t[q].as_u64().expect("a number");
            assert!(
                same_bucket(h, ours, theirs),
                "{tag} {q}: summary {ours}, Python {theirs}"
            );
        }
    }
    ours.len()
}

#[test]
fn the_python_hdrhistogram_package_reads_every_log_and_agrees_with_the_summaries() {
    let fx = Fixture::new("hlog");
    let py = python(&fx.dir);
    fx.run_lockstep(1.0, &[], &[]);

    let plant = tests::plant_summary(&fx.out_dir("p"));
    let plant_log = timing::histograms_path(&fx.out_dir("p"), Role::Plant);
    assert!(
        check_log(&py, &plant_log, &plant.metrics) > 0,
        "the plant logged metrics"
    );
    let controller = tests::controller_summary(&fx.out_dir("c"));
    let controller_log = timing::histograms_path(&fx.out_dir("c"), Role::Controller);
    assert!(check_log(&py, &controller_log, &controller.metrics) > 0);

    // The harness's log, as `bench loop` writes it, against the figures its report takes.
    let mut a = bench::stats::histogram();
    let mut b = bench::stats::histogram();
    for v in 1..=20_000u64 {
        bench::stats::record(&mut a, 1_000 + v * 37 % 9_000);
        bench::stats::record(&mut b, v * v % 1_000_003);
    }
    let path = fx.dir.join("bench-histograms.hlog");
    bench::report::write_interval_log(
        &path,
        "test",
        Duration::from_secs(20),
        &[("round_trip", &a), ("floor", &b)],
    )
    .expect("write the log");
    let metrics = [("round_trip", &a), ("floor", &b)]
        .into_iter()
        .map(|(t, h)| (t.to_owned(), Stats::of(h)))
        .collect();
    assert_eq!(check_log(&py, &path, &metrics), 2);
}
