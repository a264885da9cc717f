//! Record a lockstep run, replay its states to a fresh controller, and get the same commands
//! bit for bit; a different controller is caught at the first command it changes.

use std::process::Command;

use plant::recording::Recording;
use tests::{Fixture, Options, TIMEOUT, bin};

/// `plant replay` with the fixture's bus flags.
fn replay(fx: &Fixture, loop_name: &str, recording: &std::path::Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(bin("plant"));
    cmd.arg("replay")
        .arg("--recording")
        .arg(recording)
        .args(["--loop", loop_name])
        .args(fx.ns.args())
        .args(extra);
    cmd
}

#[test]
fn a_replayed_lockstep_run_reproduces_every_command_and_catches_a_different_law() {
    let fx = Fixture::new("replay");
    let name = fx.loop_name("a");
    let rec_path = fx.dir.join("run.diprec");
    let rec_arg = rec_path.to_str().unwrap();

    // 1. The recorded run: 3 s of swing-up, measured velocities.
    fx.run_lockstep(3.0, &["--record", rec_arg], &[]);

    let rec = Recording::read(&rec_path).expect("recording readable");
    assert_eq!(
        rec.states().count(),
        3001,
        "one state per tick plus the initial one"
    );
    assert_eq!(
        rec.commands().count(),
        3001,
        "lockstep: one answer per state"
    );
    assert!(
        rec.states().zip(0u64..).all(|(s, k)| s.seq == k),
        "states in order, no gaps"
    );
    assert!(
        rec.commands().any(|c| c.u != 0.0),
        "the controller drove the cart"
    );

    // 2. Replay to a fresh controller with the same preset: identical.
    let mut ctl = fx.spawn_controller(&name, "controller2", fx.controller_opts("c2").spin());
    let mut rp = fx.spawn("replay", replay(&fx, &name, &rec_path, &[]));
    rp.wait_success(TIMEOUT).unwrap();
    ctl.wait_success(TIMEOUT).unwrap();
    assert!(
        rp.stderr_text()
            .contains("3001 commands compared, all identical"),
        "{}",
        rp.stderr_text()
    );

    // 3. Replay to a controller running another law: the difference is found and named.
    let mut ctl = fx.spawn_controller(
        &name,
        "controller3",
        fx.controller_opts("c3").spin().preset("paper"),
    );
    let mut rp = fx.spawn("replay2", replay(&fx, &name, &rec_path, &[]));
    let status = rp.wait_within(TIMEOUT).unwrap();
    ctl.wait_within(TIMEOUT).unwrap();
    assert_eq!(status.code(), Some(1), "{}", rp.stderr_text());
    assert!(
        rp.stderr_text().contains("differ from"),
        "{}",
        rp.stderr_text()
    );
}

#[test]
fn recordings_convert_to_csv_and_bad_files_are_named() {
    let fx = Fixture::new("reccsv");
    let rec_path = fx.dir.join("run.diprec");
    fx.run_lockstep(0.1, &["--record", rec_path.to_str().unwrap()], &[]);

    let prefix = fx.dir.join("conv");
    let out = Command::new(bin("plant"))
        .args(["recording"])
        .arg(&rec_path)
        .arg("--csv")
        .arg(&prefix)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let states = std::fs::read_to_string(fx.dir.join("conv-states.csv")).unwrap();
    let commands = std::fs::read_to_string(fx.dir.join("conv-commands.csv")).unwrap();
    assert_eq!(states.lines().count(), 1 + 101);
    assert_eq!(commands.lines().count(), 1 + 101);

    let bad = fx.dir.join("bad.diprec");
    std::fs::write(&bad, "not json\n").unwrap();
    let out = Command::new(bin("plant"))
        .args(["recording"])
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        err.contains("bad.diprec:1:") && err.lines().count() == 1,
        "{err}"
    );
}
