//! `bench faults` through the real binary, with the kill classes: the harness SIGKILLs the
//! controller (in stage 3) and the plant at a plant time read off the bus, restarts them, and
//! judges each case. Lockstep; counts, events and verdicts only, no wall-clock assertion.

mod common;

#[test]
fn kill_cases_are_braked_detected_and_recovered() {
    let dir = std::env::temp_dir().join(format!("dip-faults-cli-{}", std::process::id()));
    let json = dir.join("faults.json");
    let out_dir = dir.join("out");
    common::bench_ok(
        &[
            "faults",
            "--classes",
            "controller-kill,plant-kill,command-burst",
            "--cases",
            "1",
            "--quiet",
        ],
        &[("--json", &json), ("--out-dir", &out_dir)],
    );
    let report = common::read_json(&json);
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
