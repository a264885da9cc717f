//! `bench campaign` through the real binary: a campaign run whole and as shards merged gives the
//! same cases and summary (the rig runs are in-process simulations, deterministic to the bit).

mod common;

#[test]
fn campaign_shards_merged_equal_the_whole_run_case_for_case() {
    let dir = std::env::temp_dir().join(format!("dip-campaign-shard-{}", std::process::id()));
    let campaign = ["campaign", "--kind", "rigs", "--cases", "5", "--seed", "3"];
    let run = |name: &str, shard: Option<&str>| {
        let json = dir.join(format!("{name}.json"));
        let mut args = campaign.to_vec();
        if let Some(s) = shard {
            args.extend(["--shard", s]);
        }
        common::bench_ok(&args, &[("--json", &json)]);
        json
    };
    std::fs::create_dir_all(&dir).unwrap();
    let whole = common::read_json(&run("whole", None));
    let parts: Vec<_> = ["3/3", "1/3", "2/3"]
        .iter()
        .map(|s| run(&format!("shard-{}", &s[..1]), Some(s)))
        .collect();
    let first = common::read_json(&parts[1]);
    let merged_path = dir.join("merged.json");
    let mut args = vec!["campaign-merge"];
    args.extend(parts.iter().map(|p| p.to_str().unwrap()));
    common::bench_ok(&args, &[("--json", &merged_path)]);
    let merged = common::read_json(&merged_path);
    let _ = std::fs::remove_dir_all(&dir);

    let positions: Vec<_> = first["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .map(|c| c["position"].as_u64().expect("position"))
        .collect();
    assert_eq!(positions, [0, 3], "{first:#}");
    assert_eq!(whole["cases"].as_array().map(Vec::len), Some(5));
    assert_eq!(merged["cases"], whole["cases"]);
    assert_eq!(merged["summary"], whole["summary"]);
    assert!(merged["shard"].is_null() && whole["shard"].is_null());
    let successes = whole["cases"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["success"] == true)
        .count();
    assert_eq!(whole["summary"]["successes"], successes);
}
