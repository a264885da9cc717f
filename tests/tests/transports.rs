//! `bench transports` with tiny counts: the report's shape, and that every transport's loop
//! (iceoryx2, the Unix socket, UDP, the shared-memory floor; spin and event; payload read
//! whole and by region), and each of two iceoryx2 loops side by side, computed exactly the
//! in-process run's commands and final state, with every payload the bytes written. No
//! timing is asserted.

use std::process::Command;

use serde_json::Value;
use tests::bin;

const STEPS: u64 = 40;

fn run_bench(out: &std::path::Path) -> Value {
    let json = out.join("r.json");
    let output = Command::new(bin("bench"))
        .args(["transports", "--steps", &STEPS.to_string()])
        .args(["--payloads", "0,1024", "--loops", "2", "--no-plots"])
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
    assert_eq!(r["schema"], "dip.bench.transports/1");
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
    let _ = std::fs::remove_dir_all(&out);
}
