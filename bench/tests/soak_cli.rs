//! `bench soak` through the real binary, on a 3 s run: both processes complete, every
//! accounting invariant holds (and is re-checked here from the raw counters), the JSON report
//! has its fields, and nothing is left behind (processes, iceoryx2 files).
//! Counts and invariants only: no wall-clock or memory threshold.

use std::path::Path;

use serde_json::Value;

mod common;

fn u(v: &Value, path: &str) -> u64 {
    path.split('.')
        .fold(v, |v, k| &v[k])
        .as_u64()
        .unwrap_or_else(|| panic!("{path} is not a count in the report"))
}

#[test]
fn a_short_soak_counts_everything_and_every_invariant_holds() {
    let dir = std::env::temp_dir().join(format!("bench-soak-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let json = dir.join("soak.json");
    let stdout = common::bench_ok(
        &["soak", "--duration-s", "3", "--floor-s", "0.5", "--quiet"],
        &[("--out-dir", &dir), ("--json", &json)],
    );
    let r = common::read_json(&json);
    // The copy in the output directory is the same report.
    let again = common::read_json(&dir.join("soak-summary.json"));
    assert_eq!(r, again);

    assert_eq!(r["command"], "soak");
    assert_eq!(r["ok"], true, "{stdout}");
    assert_eq!(r["failures"].as_array().map(Vec::len), Some(0), "{stdout}");
    assert_eq!(u(&r, "settings.planned_ticks"), 3000);
    // The floors of the same run: 0.5 s at 1 kHz each, every tick and ping counted.
    assert_eq!(u(&r, "floors.periodic.ticks"), 500);
    assert_eq!(u(&r, "floors.pingpong.pings"), 500);
    assert!(stdout.contains("beside the floors of this run"), "{stdout}");

    // The invariants: all there, none violated.
    let inv = r["invariants"].as_array().expect("invariants");
    for name in [
        "plant answered + missed == ticks",
        "plant missed == sum of its causes",
        "controller states_received + state_seq_gaps == last_seq - first_seq + 1",
        "controller commands_published == states_received",
        "plant answered <= controller commands_published",
        "plant-trajectory.csv rows == ticks + 1",
    ] {
        let i = inv
            .iter()
            .find(|i| i["name"] == name)
            .unwrap_or_else(|| panic!("no invariant {name:?} in {inv:#?}"));
        assert_eq!(i["status"], "ok", "{i:#}");
    }
    assert!(inv.iter().all(|i| i["status"] == "ok"), "{inv:#?}");
    assert!(stdout.contains("0 VIOLATED"), "{stdout}");

    // The same invariants from the raw counters.
    let ticks = u(&r, "plant.counters.ticks");
    assert_eq!(ticks, 3000);
    assert_eq!(u(&r, "plant.counters.states_published"), ticks + 1);
    assert_eq!(
        u(&r, "plant.counters.answered") + u(&r, "plant.counters.missed"),
        ticks
    );
    let causes: u64 = r["plant"]["counters"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| k.starts_with("missed_") || *k == "fault_commands_dropped")
        .map(|(_, v)| v.as_u64().unwrap())
        .sum();
    assert_eq!(causes, u(&r, "plant.counters.missed"));
    assert_eq!(u(&r, "plant.trajectory_rows"), ticks + 1);
    assert_eq!(u(&r, "plant.ticks_rows"), ticks + 1);
    assert_eq!(r["plant"]["ticks_seq_in_order"], true);
    let received = u(&r, "controller.counters.states_received");
    assert_eq!(u(&r, "controller.counters.state_seq_regressions"), 0);
    assert_eq!(
        received + u(&r, "controller.counters.state_seq_gaps"),
        u(&r, "controller.last_seq") - u(&r, "controller.first_seq") + 1
    );
    assert_eq!(u(&r, "controller.counters.commands_published"), received);
    assert!(u(&r, "plant.counters.answered") <= received);
    assert_eq!(u(&r, "controller.last_seq"), ticks);
    assert_eq!(r["controller"]["counters"]["end_of_run"], true);

    // Memory: sampled in the loop, with every figure present (values are reported, not judged).
    for who in ["plant", "controller"] {
        let m = &r["memory"][who];
        assert!(
            u(&r, &format!("memory.{who}.samples_in_loop")) >= 1,
            "{m:#}"
        );
        assert!(
            u(&r, &format!("memory.{who}.after_warmup.rss_kib")) > 0,
            "{m:#}"
        );
        assert!(u(&r, &format!("memory.{who}.end.rss_kib")) > 0, "{m:#}");
        assert!(u(&r, &format!("memory.{who}.end.hwm_kib")) > 0, "{m:#}");
        assert!(u(&r, &format!("memory.{who}.end.size_kib")) > 0, "{m:#}");
        assert!(m["growth_kib"].is_i64(), "{m:#}");
        assert!(m.get("slope_kib_per_min").is_some(), "{m:#}");
        assert!(u(&r, &format!("memory.{who}.peak_hwm_kib")) > 0, "{m:#}");
    }
    assert_eq!(r["memory"]["warmup_s"], 0.0);
    assert_eq!(
        u(&r, "memory.plant_log.record_bytes"),
        std::mem::size_of::<plant::runtime::stream::TickRecord>() as u64
    );
    assert_eq!(u(&r, "memory.plant_log.records"), ticks + 1);
    assert_eq!(r["memory"]["plant_log"]["expected_growth_kib"], 0.0);
    let csv = std::fs::read_to_string(dir.join("soak-memory.csv")).expect("soak-memory.csv");
    assert_eq!(
        csv.lines().count() as u64 - 1,
        u(&r, "memory.samples"),
        "one row per sample"
    );

    // Timing for context, from the summaries.
    assert_eq!(u(&r, "timing.tick_lateness.n"), ticks);
    let round_trips = u(&r, "timing.round_trip.n");
    assert!(round_trips > 0 && round_trips <= u(&r, "plant.counters.commands_received"));

    // Nothing left behind: both processes reaped, the iceoryx2 namespace removed.
    for role in ["plant", "controller"] {
        let s = common::read_json(&dir.join(format!("{role}-summary.json")));
        let pid = s["run"]["pid"].as_u64().unwrap();
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        assert!(
            !status
                .lines()
                .any(|l| l.starts_with("Name:") && l.contains(role)),
            "{role} (pid {pid}) is still there:\n{status}"
        );
    }
    let prefix = r["settings"]["iox_prefix"].as_str().unwrap().to_owned();
    for shared in [Path::new("/dev/shm"), &std::env::temp_dir()] {
        if let Ok(entries) = std::fs::read_dir(shared) {
            for e in entries.flatten() {
                assert!(
                    !e.file_name().to_string_lossy().starts_with(&prefix),
                    "left behind: {}",
                    e.path().display()
                );
            }
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
