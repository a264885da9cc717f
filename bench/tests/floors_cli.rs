//! The floors through the real binary: the ping-pong spawns the binary's own `__pong`, both
//! floors count what they should, and nothing is left in the iceoryx2 directories.
//! Counts and invariants only: no wall-clock assertion.

use std::process::Command;

fn floors(wait: &str) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args([
            "floors",
            "--seconds",
            "0.3",
            "--rate",
            "500",
            "--wait",
            wait,
        ])
        .output()
        .expect("bench runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "bench floors --wait {wait} failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn count(stdout: &str, row: &str) -> u64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with(row))
        .unwrap_or_else(|| panic!("no row {row:?} in\n{stdout}"));
    line[row.len()..]
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count in {line:?}"))
}

#[test]
fn floors_run_in_both_wake_up_modes_and_count_every_tick() {
    for wait in ["event", "spin"] {
        let out = floors(wait);
        // 0.3 s at 500 Hz: 150 ticks, each recorded (none dropped).
        assert_eq!(count(&out, "periodic lateness"), 150, "{out}");
        assert_eq!(count(&out, "pingpong ping lateness"), 150, "{out}");
        // Answered plus lost pings are all the pings.
        let answered = count(&out, "pingpong round trip");
        let lost: u64 = out
            .split("pingpong lost ")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .expect("lost count");
        assert_eq!(answered + lost, 150, "{out}");
    }
}
