//! `bench loop --slices` refuses what cannot give a figure before it measures or spawns
//! anything: exit 2 and one line naming the flag.

use std::process::Command;

fn bench_loop(args: &[&str], out_dir: &std::path::Path) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_bench"))
        .arg("loop")
        .arg("--out-dir")
        .arg(out_dir)
        .args(args)
        .output()
        .expect("bench runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn slices_too_short_for_a_p50_or_beside_the_monitor_are_refused_up_front() {
    let dir = std::env::temp_dir().join(format!("dip-bench-slices-{}", std::process::id()));
    let out_dir = dir.join("out");
    let cases: [(&[&str], &str); 5] = [
        (&["--probe-floor", "--wait", "event"], "--probe-floor"),
        (&["--slices", "100", "--seconds", "1"], "--slices 100"),
        (&["--slices", "2", "--with-monitor"], "--with-monitor"),
        (&["--slices", "0"], "--slices"),
        (&["--slices", "1001"], "--slices"),
    ];
    for (args, named) in cases {
        let (code, err) = bench_loop(args, &out_dir);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(named), "{args:?}: {named:?} not in {err}");
        assert!(!out_dir.exists(), "{args:?}: wrote {}", out_dir.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
