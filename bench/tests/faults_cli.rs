//! `bench faults` through the real binary, with the kill classes: the harness SIGKILLs the
//! controller (in stage 3) and the plant at a plant time read off the bus, restarts them, and
//! judges each case. Lockstep; counts, events and verdicts only, no wall-clock assertion.

use std::process::Command;

#[test]
fn kill_cases_are_braked_detected_and_recovered() {
    let dir = std::env::temp_dir().join(format!("dip-faults-cli-{}", std::process::id()));
    let json = dir.join("faults.json");
    let out = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args([
            "faults",
            "--classes",
            "controller-kill,plant-kill,command-burst",
            "--cases",
            "1",
            "--quiet",
            "--json",
        ])
        .arg(&json)
        .arg("--out-dir")
        .arg(dir.join("out"))
        .output()
        .expect("bench runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "bench faults failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written"))
            .expect("json parses");
    let _ = std::fs::remove_dir_all(&dir);
    let cases = report["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 3, "{report:#}");
    let case = |class: &str| {
        cases
            .iter()
            .find(|c| c["class"] == class)
            .unwrap_or_else(|| panic!("no {class} case in {report:#}"))
    };

    let ck = case("controller-kill");
    assert_eq!(ck["success"], true, "{ck:#}");
    // The watchdog's limit is 20 periods; the plant found the dead controller in the first.
    let safe_after = ck["safe_after_periods"]
        .as_u64()
        .expect("safe state reached");
    assert!(safe_after <= 20, "{ck:#}");
    assert_eq!(ck["cart_stopped"], true, "{ck:#}");
    assert!(
        ck["kill_seq"].as_u64().expect("kill seq") >= 12_000,
        "{ck:#}"
    );
    assert!(ck["outage_s"].as_f64().expect("outage") > 0.0, "{ck:#}");
    assert_eq!(ck["safe_state_entries"], 1, "{ck:#}");

    let pk = case("plant-kill");
    assert_eq!(pk["success"], true, "{pk:#}");
    assert_eq!(pk["plant_losses"], 1, "{pk:#}");
    assert!(pk["recovery_s"].as_f64().is_some(), "{pk:#}");

    // A bus-only class in the same run has no kill fields.
    let cb = case("command-burst");
    assert!(
        cb["kill_seq"].is_null() && cb["plant_losses"].is_null(),
        "{cb:#}"
    );

    let classes = report["classes"].as_array().expect("classes");
    assert_eq!(classes.len(), 3);
    for c in classes {
        assert_eq!(c["cases"], 1, "{c:#}");
    }
}
