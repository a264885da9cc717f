//! `bench transports` with tiny counts: the report's shape, and that every transport's loop
//! (iceoryx2, the Unix socket, UDP, the shared-memory floor; spin and event; payload read
//! whole and by region), and each of two iceoryx2 loops side by side, computed exactly the
//! in-process run's commands and final state, with every payload the bytes written; and a
//! tiny real-time part (every transport, two loops side by side, a one-rate sweep) whose
//! counts agree with each other. No timing is asserted: how many ticks miss is up to the
//! machine, only what the counts must satisfy whatever it is.

use std::process::Command;

use serde_json::Value;
use tests::bin;

const STEPS: u64 = 40;
/// Real-time ticks of every case at 1 kHz (`--realtime-s 0.05`), a tenth of them warm-up.
const RT_TICKS: u64 = 50;
/// The sweep's one rate and its ticks (`--sweep-s 0.02`).
const SWEEP_HZ: f64 = 2000.0;
const SWEEP_TICKS: u64 = 40;

fn run_bench(out: &std::path::Path) -> Value {
    let json = out.join("r.json");
    let output = Command::new(bin("bench"))
        .args(["transports", "--steps", &STEPS.to_string()])
        .args(["--payloads", "0,1024", "--loops", "2", "--no-plots"])
        .args([
            "--realtime-s",
            "0.05",
            "--sweep-s",
            "0.02",
            "--sweep-rates",
            "2000",
        ])
        .arg("--out-dir")
        .arg(out)
        .arg("--json")
        .arg(&json)
        .output()
        .expect("bench runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "bench transports failed:\n{stdout}\n{stderr}"
    );
    let text = std::fs::read_to_string(&json).expect("the --json report");
    assert_eq!(
        std::fs::read_to_string(out.join("report.json")).expect("report.json"),
        text
    );
    serde_json::from_str(&text).expect("JSON")
}

#[test]
fn every_transport_computes_the_in_process_commands() {
    let out = std::env::temp_dir().join(format!("dip-transports-test-{}", std::process::id()));
    let r = run_bench(&out);
    assert_eq!(r["schema"], "dip.bench.transports/2");
    assert_eq!(r["rounds"], 1);
    assert_eq!(r["steps"], STEPS);
    let warmup = r["warmup_steps"].as_u64().expect("warmup_steps");
    let digest = &r["reference"]["command_digest"];
    let final_state = &r["reference"]["final_state"];
    assert!(digest.is_u64());

    let cases = r["cases"].as_array().expect("cases");
    // 2 payloads x 2 reads x (the floor spinning + 3 transports x 2 wake-ups).
    assert_eq!(cases.len(), 2 * 2 * 7);
    let mut seen = std::collections::BTreeSet::new();
    for c in cases {
        let name = format!(
            "{} {} {} {}",
            c["transport"], c["wait"], c["payload_bytes"], c["read"]
        );
        assert!(seen.insert(name.clone()), "{name} twice");
        assert_eq!(c["outcome"], "ok", "{name}: {}", c["error"]);
        assert_eq!(c["command_digest"], *digest, "{name}");
        assert_eq!(c["final_state"], *final_state, "{name}");
        assert_eq!(c["matches_reference"], true, "{name}");
        assert_eq!(c["payload_mismatches"], 0, "{name}");
        let payload = c["payload_bytes"].as_u64().expect("payload");
        assert_eq!(
            c["frame_bytes"].as_u64(),
            Some(size_of::<bus_types::State>() as u64 + payload),
            "{name}"
        );
        assert_eq!(
            c["round_trip"]["n"].as_u64(),
            Some(STEPS - warmup),
            "{name}"
        );
        assert_eq!(c["controller_time"]["n"], c["round_trip"]["n"], "{name}");
        assert!(c["steps_per_s"].as_f64().is_some_and(|s| s > 0.0), "{name}");
        let is_floor = c["transport"] == "shm";
        assert!(
            c["vs_floor"]["p50"].as_f64().is_some_and(|v| v > 0.0),
            "{name}: a ratio to the floor (1 for the floor itself)"
        );
        if is_floor {
            assert_eq!(c["wait"], "spin", "{name}: the floor only spins");
        }
    }
    for t in ["shm", "iox", "uds", "udp"] {
        assert!(cases.iter().any(|c| c["transport"] == t), "{t} ran");
    }
    // One round: each case's figures over the rounds are its own.
    let over = r["over_rounds"].as_array().expect("over_rounds");
    assert_eq!(over.len(), cases.len());
    for (o, c) in over.iter().zip(cases) {
        assert_eq!(
            (&o["transport"], &o["payload_bytes"]),
            (&c["transport"], &c["payload_bytes"])
        );
        assert_eq!(
            o["round_trip_p50_ns"]["median"].as_f64(),
            c["round_trip"]["p50"].as_f64()
        );
        assert_eq!(o["all_match_reference"], true);
    }

    let scale = r["scale"].as_array().expect("scale");
    assert_eq!(scale.len(), 1);
    let s = &scale[0];
    assert_eq!(s["loops"], 2);
    assert_eq!(s["outcome"], "ok", "{}", s["error"]);
    assert_eq!(s["all_match_reference"], true);
    let per_loop = s["per_loop"].as_array().expect("per_loop");
    assert_eq!(per_loop.len(), 2);
    assert_ne!(per_loop[0]["loop_name"], per_loop[1]["loop_name"]);
    for l in per_loop {
        assert_eq!(l["matches_reference"], true);
        assert_eq!(l["payload_mismatches"], 0);
        assert_eq!(l["round_trip"]["n"].as_u64(), Some(STEPS - warmup));
    }
    assert!(r["environment"]["cpu_model"].is_string());
    check_realtime(&r["realtime"]);
    let _ = std::fs::remove_dir_all(&out);
}

/// With `--rounds 3` every case runs once a round, the floor first, and a case's ratio to the
/// floor is taken against the floor of its own round; the figures over the rounds are the
/// spread of those.
#[test]
fn rounds_pair_each_case_with_the_floor_of_its_own_round() {
    let dir = std::env::temp_dir().join(format!("dip-transports-rounds-{}", std::process::id()));
    let json = dir.join("r.json");
    let output = Command::new(bin("bench"))
        .args(["transports", "--steps", "40", "--rounds", "3"])
        .args(["--transports", "shm,iox", "--waits", "spin"])
        .args(["--payloads", "0", "--reads", "roi", "--loops", "0"])
        .args(["--realtime-s", "0", "--no-plots", "--out-dir"])
        .arg(&dir)
        .arg("--json")
        .arg(&json)
        .output()
        .expect("bench runs");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("report")).expect("JSON");
    assert_eq!(r["rounds"], 3);
    let cases = r["cases"].as_array().expect("cases");
    let order: Vec<(u64, &str)> = cases
        .iter()
        .map(|c| (n(&c["round"]), c["transport"].as_str().expect("transport")))
        .collect();
    let expected = [0, 1, 2].into_iter().flat_map(|k| [(k, "shm"), (k, "iox")]);
    assert_eq!(order, expected.collect::<Vec<_>>());
    let p50 = |c: &Value| n(&c["round_trip"]["p50"]) as f64;
    let mut ratios = Vec::new();
    for pair in cases.chunks(2) {
        let (floor, iox) = (&pair[0], &pair[1]);
        assert_eq!(iox["matches_reference"], true);
        assert_eq!(floor["vs_floor"]["p50"].as_f64(), Some(1.0));
        let ratio = p50(iox) / p50(floor);
        assert_eq!(
            iox["vs_floor"]["p50"].as_f64(),
            Some(ratio),
            "its own round's floor"
        );
        ratios.push(ratio);
    }
    ratios.sort_by(f64::total_cmp);
    let over = r["over_rounds"].as_array().expect("over_rounds");
    assert_eq!(over.len(), 2);
    let iox = &over[1];
    assert_eq!(iox["transport"], "iox");
    assert_eq!((n(&iox["rounds"]), n(&iox["ok_rounds"])), (3, 3));
    assert_eq!(iox["all_match_reference"], true);
    let spread = &iox["vs_floor_p50"];
    let got = ["min", "median", "max"].map(|k| spread[k].as_f64().expect("spread"));
    assert_eq!(got, [ratios[0], ratios[1], ratios[2]]);
    assert_eq!(over[0]["vs_floor_p50"]["max"].as_f64(), Some(1.0));
    let _ = std::fs::remove_dir_all(&dir);
}

fn n(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("{v} is not a count"))
}

/// What one real-time run's counts must satisfy, however many ticks missed.
fn check_counts(c: &Value, ticks: u64, period_ns: u64) {
    let name = format!(
        "real time {} {} {}",
        c["transport"], c["wait"], c["rate_hz"]
    );
    assert_eq!(c["outcome"], "ok", "{name}: {}", c["error"]);
    assert_eq!(c["payload_mismatches"], 0, "{name}");
    let f = &c["figures"];
    assert_eq!(n(&f["period_ns"]), period_ns, "{name}");
    assert_eq!(
        n(&f["ticks"]),
        ticks - ticks / 10,
        "{name}: after the warm-up"
    );
    let (answered, misses) = (n(&f["answered"]), n(&f["misses"]));
    assert_eq!(answered + misses, n(&f["ticks"]), "{name}");
    assert!(n(&f["withheld"]) + n(&f["overruns"]) <= misses, "{name}");
    if c["transport"] != "shm" {
        assert_eq!(n(&f["withheld"]), 0, "{name}: only the floor withholds");
    }
    assert_eq!(n(&f["wake_lateness"]["n"]), n(&f["ticks"]), "{name}");
    assert_eq!(n(&f["answer_lateness"]["n"]), answered, "{name}");
    assert_eq!(n(&c["round_trip"]["n"]), answered, "{name}");
    assert_eq!(n(&c["controller_time"]["n"]), answered, "{name}");
    if answered > 0 {
        // An answer counted is one taken before the next tick's deadline, by definition.
        assert!(n(&f["answer_lateness"]["max"]) < period_ns, "{name}");
    }
    // The controller timed every frame it answered: all the answers taken, perhaps more.
    let law = n(&c["law"]["n"]);
    assert!(
        answered <= law && law <= n(&f["ticks"]),
        "{name}: law n {law}"
    );
    if misses + n(&f["warmup_misses"]) == 0 {
        assert_eq!(c["matches_reference"], true, "{name}");
    } else {
        assert!(
            c["matches_reference"].is_null(),
            "{name}: a miss held a command"
        );
    }
}

fn check_realtime(rt: &Value) {
    assert_eq!(rt["rate_hz"], 1000.0);
    assert_eq!(n(&rt["warmup_ticks"]), RT_TICKS / 10);
    let cases = rt["cases"].as_array().expect("realtime cases");
    // The floor spinning + 3 transports x 2 wake-ups, the floor first.
    assert_eq!(cases.len(), 7);
    assert_eq!(cases[0]["transport"], "shm");
    for c in cases {
        check_counts(c, RT_TICKS, 1_000_000);
    }
    let scale = rt["scale"].as_array().expect("realtime scale");
    assert_eq!(scale.len(), 1);
    assert_eq!(scale[0]["loops"], 2);
    assert_eq!(scale[0]["outcome"], "ok", "{}", scale[0]["error"]);
    let per_loop = scale[0]["per_loop"].as_array().expect("per_loop");
    assert_eq!(per_loop.len(), 2);
    let mut total = 0;
    for l in per_loop {
        check_counts(l, RT_TICKS, 1_000_000);
        total += n(&l["figures"]["misses"]);
    }
    assert_eq!(n(&scale[0]["total_misses"]), total);

    let sweep = &rt["sweep"];
    let share = sweep["max_miss_share"].as_f64().expect("max_miss_share");
    let points = sweep["points"].as_array().expect("sweep points");
    assert_eq!(points.len(), 7, "every mode at the one rate");
    for p in points {
        assert_eq!(p["rate_hz"], SWEEP_HZ);
        check_counts(p, SWEEP_TICKS, 500_000);
        let ticks = n(&p["figures"]["ticks"]) as f64;
        let misses = n(&p["figures"]["misses"]) as f64;
        assert_eq!(p["clean"], misses <= share * ticks, "{p}");
    }
    let highest = sweep["highest_clean"].as_array().expect("highest_clean");
    assert_eq!(highest.len(), 7);
    for h in highest {
        let clean = points.iter().any(|p| {
            p["transport"] == h["transport"] && p["wait"] == h["wait"] && p["clean"] == true
        });
        assert_eq!(h["rate_hz"].as_f64(), clean.then_some(SWEEP_HZ), "{h}");
    }
}
