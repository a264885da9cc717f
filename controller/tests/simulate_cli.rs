//! `controller simulate` as a command: its files and its errors.

use std::process::Command;

fn controller() -> Command {
    Command::new(env!("CARGO_BIN_EXE_controller"))
}

#[test]
fn writes_the_summary_json_and_the_trajectory_csv() {
    let dir = std::env::temp_dir().join(format!("ctrl-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (json, csv) = (dir.join("s.json"), dir.join("t.csv"));
    let csv_arg = csv.display().to_string();
    let v = simulate_ok(
        &["--duration", "2", "--kick", "1,2,0.5", "--csv", &csv_arg],
        &json,
    );
    for key in [
        "success",
        "upright_time_s",
        "max_abs_x_m",
        "max_abs_u",
        "stage_times_s",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t,x,x_dot,theta1,theta1_dot,theta2,theta2_dot,u,stage")
    );
    assert_eq!(lines.count(), 2000);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_gets_a_one_line_error_and_exit_code_2() {
    let dir = std::env::temp_dir().join(format!("ctrl-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad_params = dir.join("p.toml");
    std::fs::write(&bad_params, "m2 = 0.1\nmass = 3\n").unwrap();
    let bad_rig = dir.join("rig.toml");
    std::fs::write(&bad_rig, "actuator_tau = 2\n").unwrap();
    let cases: Vec<Vec<String>> = vec![
        vec!["--preset".into(), "nope".into()],
        vec!["--kick".into(), "1,3,2".into()],
        vec!["--delay-ms=-1".into()],
        vec!["--duration".into(), "NaN".into()],
        vec!["--plant-params".into(), "/nonexistent/p.toml".into()],
        vec!["--plant-params".into(), bad_params.display().to_string()],
        vec!["--plant-params".into(), bad_rig.display().to_string()],
        vec!["--quantize".into(), "0.001".into()],
        vec!["--quantize=-0.001,0".into()],
        vec!["--quantize".into(), "0,inf".into()],
        vec!["--model".into(), "/nonexistent/m.toml".into()],
        vec!["--model".into(), bad_rig.display().to_string()],
    ];
    for args in cases {
        let out = controller().arg("simulate").args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_rig_with_friction_a_lag_and_positions_only_encoders_runs() {
    let (dir, rig_arg) = rig_file(
        "ctrl-rig",
        "joint1_viscous = 0.001\njoint2_coulomb = 0.0015\nactuator_tau = 0.01\nactuator_gain = 0.9\n",
    );
    let run = |extra: &[&str], name: &str| {
        let mut args = vec!["--duration", "2", "--plant-params", &rig_arg];
        args.extend_from_slice(extra);
        final_state(&dir, &args, name)
    };
    let measured = run(&[], "measured.json");
    let encoders = run(
        &[
            "--quantize",
            "0.0015339807878856412,0.0001",
            "--positions-only",
        ],
        "encoders.json",
    );
    let estimated = run(&["--estimate-velocities"], "estimated.json");
    // The counts and the observer change the run; positions only is more than estimating.
    assert_ne!(measured, encoders);
    assert_ne!(estimated, encoders);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_model_file_replaces_what_the_controller_believes() {
    let (dir, rig_arg) = rig_file(
        "ctrl-model",
        "l2 = 0.2\nactuator_tau = 0.005\njoint1_viscous = 0.001\n",
    );
    let untold = ["--duration", "3", "--plant-params", &rig_arg];
    let told = [
        "--duration",
        "3",
        "--plant-params",
        &rig_arg,
        "--model",
        &rig_arg,
    ];
    // Told the rig's values, the controller computes other commands from the same start.
    assert_ne!(
        final_state(&dir, &untold, "untold.json"),
        final_state(&dir, &told, "told.json")
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A fresh directory `<name>-<pid>` under the temporary directory holding `rig.toml` with
/// `text`, and the file's path as a flag value.
fn rig_file(name: &str, text: &str) -> (std::path::PathBuf, String) {
    let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rig = dir.join("rig.toml");
    std::fs::write(&rig, text).unwrap();
    let rig_arg = rig.display().to_string();
    (dir, rig_arg)
}

/// The final state of `controller simulate ARGS`, from its JSON summary written into `dir`.
fn final_state(dir: &std::path::Path, args: &[&str], name: &str) -> serde_json::Value {
    simulate_ok(args, &dir.join(name))["final_state"].clone()
}

/// The JSON summary of `controller simulate ARGS --json JSON`, which must exit 0.
fn simulate_ok(args: &[&str], json: &std::path::Path) -> serde_json::Value {
    let out = controller()
        .arg("simulate")
        .args(args)
        .arg("--json")
        .arg(json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}
