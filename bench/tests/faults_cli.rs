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

#[test]
fn shards_merged_equal_the_whole_campaign_case_for_case() {
    let dir = std::env::temp_dir().join(format!("dip-faults-shard-{}", std::process::id()));
    let campaign = [
        "faults",
        "--classes",
        "nominal,noise",
        "--cases",
        "2",
        "--quiet",
    ];
    let run = |name: &str, shard: Option<&str>| {
        let json = dir.join(format!("{name}.json"));
        let out_dir = dir.join(name);
        let mut args = campaign.to_vec();
        if let Some(s) = shard {
            args.extend(["--shard", s]);
        }
        common::bench_ok(&args, &[("--json", &json), ("--out-dir", &out_dir)]);
        json
    };
    let whole = common::read_json(&run("whole", None));
    // Given out of order: the merge puts the cases back in the matrix's order.
    let second = run("shard-2", Some("2/2"));
    let first = run("shard-1", Some("1/2"));
    let shard = common::read_json(&first);
    let merged_path = dir.join("merged.json");
    common::bench_ok(
        &[
            "faults-merge",
            second.to_str().unwrap(),
            first.to_str().unwrap(),
        ],
        &[("--json", &merged_path)],
    );
    let merged = common::read_json(&merged_path);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(shard["shard"]["count"], 2, "{shard:#}");
    assert_eq!(shard["cases"].as_array().map(Vec::len), Some(2));
    assert!(whole.get("shard").is_none() && merged.get("shard").is_none());
    let cases = |r: &serde_json::Value| -> Vec<serde_json::Value> {
        let mut cases = r["cases"].as_array().expect("cases").clone();
        for c in &mut cases {
            // The only field that differs between two runs of a case.
            c.as_object_mut().expect("case").remove("wall_s");
        }
        cases
    };
    assert_eq!(cases(&whole).len(), 4);
    assert_eq!(cases(&merged), cases(&whole));
    assert_eq!(merged["classes"], whole["classes"]);
    for key in ["clock", "preset", "duration_s"] {
        assert_eq!(merged[key], whole[key], "{key}");
    }
}

#[test]
fn a_missing_or_repeated_shard_is_refused_by_name() {
    let dir = std::env::temp_dir().join(format!("dip-faults-merge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let report = |index: u64| {
        serde_json::json!({
            "command": "bench faults", "clock": "lockstep", "preset": "default",
            "duration_s": 25.0, "shard": {"index": index, "count": 3},
            "cases": [], "classes": []
        })
    };
    let path = |name: &str, index: u64| {
        let p = dir.join(name);
        std::fs::write(&p, report(index).to_string()).unwrap();
        p
    };
    let (a, b, again) = (path("a.json", 1), path("b.json", 2), path("again.json", 2));
    let merge = |files: &[&std::path::Path]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_bench"))
            .arg("faults-merge")
            .args(files)
            .output()
            .expect("bench runs");
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = merge(&[&a, &b]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("shard 3/3 is missing"), "{err}");
    let (code, err) = merge(&[&a, &b, &again]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("given twice") && err.contains("again.json"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
