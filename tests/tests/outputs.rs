//! Output paths: refused before any work when they cannot be written, and a write that fails
//! at the end (a full disk: a file linked to /dev/full) is an error naming the path, recorded
//! in the summary, with every other file still complete.
//!
//! "Before any work" is asserted without timing: the process is started alone with a peer
//! timeout longer than the test's, so it can only exit with the path's error if it never
//! waited for its peer, and its private iceoryx2 namespace stays empty (nothing was opened,
//! nothing published).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use plant::runtime::timing::{self, Outcome, Role};
use tests::{
    ControllerOptions, Fixture, Loop, Options, PlantOptions, TIMEOUT, bin, controller_summary,
    plant_summary,
};

const ENOSPC: &str = "No space left on device";

/// Longer than [`TIMEOUT`]: a process that waited for its peer would be killed by the test.
const NEVER: &str = "600";

fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn running_as_root() -> bool {
    // SAFETY: no arguments, no side effects.
    unsafe { libc::geteuid() == 0 }
}

/// Places where no output can go: `(label, path)`. Permission bits do not stop root, so the
/// read-only directory is only a case for other users; the rest refuse everyone.
fn unwritable_dirs(fx: &Fixture) -> Vec<(&'static str, PathBuf)> {
    let file = fx.dir.join("a-file");
    fs::write(&file, "not a directory\n").unwrap();
    let mut cases = vec![
        ("a regular file", file.clone()),
        ("under a regular file", file.join("sub")),
        ("under /proc", PathBuf::from("/proc/self/dip-out")),
        ("/proc itself", PathBuf::from("/proc/self")),
    ];
    if !running_as_root() {
        use std::os::unix::fs::PermissionsExt;
        let ro = fx.dir.join("read-only");
        fs::create_dir_all(&ro).unwrap();
        fs::set_permissions(&ro, fs::Permissions::from_mode(0o555)).unwrap();
        cases.push(("under a read-only directory", ro.join("sub")));
        cases.push(("a read-only directory", ro));
    }
    cases
}

/// `<binary> run` on `fx`'s private bus, without `--out-dir` (the test gives its own).
fn bare(fx: &Fixture, binary: &str, loop_name: &str, extra: &[&str]) -> Command {
    let mut cmd = Command::new(bin(binary));
    cmd.args(["run", "--loop", loop_name])
        .args(fx.ns.args())
        .args(extra);
    cmd
}

/// Runs `cmd` alone in `fx` and asserts the up-front refusal: exit 2, one line naming `flag`
/// and `path`, nothing on the bus.
fn assert_refused_up_front(fx: &Fixture, what: &str, cmd: Command, flag: &str, path: &Path) {
    let log: String = what
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    let mut proc = fx.spawn(&log, cmd);
    let status = proc.wait_within(TIMEOUT).unwrap();
    let err = proc.stderr_text();
    assert_eq!(status.code(), Some(2), "{what}: {err}");
    assert_eq!(err.lines().count(), 1, "{what}: not one line: {err}");
    let named = format!("{flag} {}", path.display());
    assert!(err.contains(&named), "{what}: {named:?} not in {err}");
    assert!(!err.contains("running"), "{what}: {err}");
    assert!(
        fx.shm_files().is_empty() && entries(&fx.ns.root).is_empty(),
        "{what}: the bus was opened"
    );
}

#[test]
fn plant_run_refuses_an_unwritable_out_dir_or_record_before_the_run() {
    let fx = Fixture::new("outref");
    let name = fx.loop_name("a");
    let plant = |extra: &[&str]| {
        let mut cmd = bare(
            &fx,
            "plant",
            &name,
            &["--clock", "lockstep", "--duration", "5"],
        );
        cmd.args(["--peer-timeout", NEVER]).args(extra);
        cmd
    };
    for (label, dir) in unwritable_dirs(&fx) {
        let cmd = plant(&["--out-dir", dir.to_str().unwrap()]);
        assert_refused_up_front(
            &fx,
            &format!("plant, out-dir {label}"),
            cmd,
            "--out-dir",
            &dir,
        );
    }
    // A recording that would land on a directory, or under a file.
    let file = fx.dir.join("a-file");
    for (label, rec) in [
        ("a directory", fx.dir.clone()),
        ("under a file", file.join("r")),
    ] {
        let cmd = plant(&["--record", rec.to_str().unwrap()]);
        assert_refused_up_front(
            &fx,
            &format!("plant, record {label}"),
            cmd,
            "--record",
            &rec,
        );
    }
    // The file in the way is untouched, and no probe or temporary file was left anywhere.
    assert_eq!(fs::read_to_string(&file).unwrap(), "not a directory\n");
    assert!(entries(&fx.dir).iter().all(|n| !n.contains(".tmp")));
}

#[test]
fn controller_run_refuses_an_unwritable_out_dir_before_the_run() {
    let fx = Fixture::new("outrefc");
    let name = fx.loop_name("a");
    for (label, dir) in unwritable_dirs(&fx) {
        let mut cmd = bare(&fx, "controller", &name, &["--peer-timeout", NEVER]);
        cmd.arg("--out-dir").arg(&dir);
        let what = format!("controller, out-dir {label}");
        assert_refused_up_front(&fx, &what, cmd, "--out-dir", &dir);
    }
}

#[test]
fn missing_parents_of_every_output_are_created() {
    let fx = Fixture::new("outdeep");
    let name = fx.loop_name("a");
    let (p, c) = (fx.dir.join("deep/p/q"), fx.dir.join("deep/c/d"));
    let rec = fx.dir.join("deep/r/run.diprec");
    fx.run(
        &name,
        PlantOptions::new(&p)
            .lockstep(0.2)
            .event()
            .args([std::ffi::OsStr::new("--record"), rec.as_os_str()]),
        ControllerOptions::new(&c).event(),
    );
    assert_eq!(
        entries(&p),
        [
            "plant-histograms.hlog",
            "plant-summary.json",
            "plant-ticks.csv",
            "plant-trajectory.csv"
        ]
    );
    assert_eq!(
        entries(&c),
        ["controller-histograms.hlog", "controller-summary.json"]
    );
    assert_eq!(plant_summary(&p).run.outcome, Outcome::Completed);
    assert_eq!(controller_summary(&c).run.outcome, Outcome::Completed);
    let recording = plant::recording::Recording::read(&rec).expect("recording");
    assert_eq!(recording.states().count(), 201);
}

/// Parses the tick CSV: header, then `rows` rows of integer fields, one per column.
fn assert_ticks_complete(path: &Path, rows: usize) {
    let text = fs::read_to_string(path).expect("ticks csv");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(timing::TICKS_HEADER));
    let body: Vec<&str> = lines.collect();
    assert_eq!(body.len(), rows);
    for line in body {
        let fields: Vec<&str> = line.split(',').collect();
        assert_eq!(
            fields.len(),
            timing::TICKS_HEADER.split(',').count(),
            "{line:?}"
        );
        assert!(fields.iter().all(|f| f.parse::<i64>().is_ok()), "{line:?}");
    }
}

#[test]
fn a_full_disk_fails_the_run_naming_the_file_and_keeps_every_other_output() {
    let fx = Fixture::new("outfull");
    let name = fx.loop_name("a");
    let (p, c) = (fx.out_dir("p"), fx.out_dir("c"));
    fs::create_dir_all(&p).unwrap();
    fs::create_dir_all(&c).unwrap();
    // Writing to /dev/full fails with ENOSPC, as a full disk does.
    let traj = timing::trajectory_path(&p);
    let hlog = timing::histograms_path(&c, Role::Controller);
    std::os::unix::fs::symlink("/dev/full", &traj).unwrap();
    std::os::unix::fs::symlink("/dev/full", &hlog).unwrap();
    let Loop {
        mut plant,
        controller: mut ctl,
    } = fx.launch(
        &name,
        fx.plant_opts("p").lockstep(0.3).event(),
        fx.controller_opts("c").event(),
    );
    let plant_status = plant.wait_within(TIMEOUT).unwrap();
    let ctl_status = ctl.wait_within(TIMEOUT).unwrap();

    for (who, status, stderr, file) in [
        ("plant", plant_status, plant.stderr_text(), &traj),
        ("controller", ctl_status, ctl.stderr_text(), &hlog),
    ] {
        assert_eq!(status.code(), Some(1), "{who}: {stderr}");
        let named = format!("cannot write {}: {ENOSPC}", file.display());
        assert!(stderr.contains(&named), "{who}: {named:?} not in {stderr}");
        assert!(stderr.contains("failed"), "{who}: {stderr}");
    }
    let ps = plant_summary(&p);
    assert_eq!(ps.run.outcome, Outcome::Error);
    let error = ps.run.error.expect("the summary names the failure");
    assert!(
        error.contains(&traj.display().to_string()) && error.contains(ENOSPC),
        "{error}"
    );
    // The loop itself ran to its end: the counts are whole.
    assert_eq!(ps.counters.ticks, 300);
    assert_ticks_complete(&timing::ticks_path(&p), 301);
    let h = timing::read_interval_log(&timing::histograms_path(&p, Role::Plant)).unwrap();
    assert_eq!(h["plant_step"].len(), 300);

    let cs = controller_summary(&c);
    assert_eq!(cs.run.outcome, Outcome::Error);
    let error = cs.run.error.expect("the summary names the failure");
    assert!(
        error.contains(&hlog.display().to_string()) && error.contains(ENOSPC),
        "{error}"
    );
    assert!(cs.counters.end_of_run);
    // No temporary file is left; the links to the device are still there.
    assert!(
        entries(&p)
            .iter()
            .chain(&entries(&c))
            .all(|n| !n.contains(".tmp"))
    );
    assert!(fs::symlink_metadata(&traj).unwrap().is_symlink());
}

#[test]
fn a_full_disk_under_the_recording_keeps_the_out_dir_complete() {
    let fx = Fixture::new("outfullr");
    let name = fx.loop_name("a");
    let rec = fx.dir.join("run.diprec");
    std::os::unix::fs::symlink("/dev/full", &rec).unwrap();
    let mut lp = fx.launch(
        &name,
        fx.plant_opts("p")
            .lockstep(0.2)
            .event()
            .args([std::ffi::OsStr::new("--record"), rec.as_os_str()]),
        fx.controller_opts("c").event(),
    );
    let status = lp.plant.wait_within(TIMEOUT).unwrap();
    lp.controller.wait_success(TIMEOUT).unwrap();
    let plant = &lp.plant;
    let err = plant.stderr_text();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("cannot write {}: {ENOSPC}", rec.display())),
        "{err}"
    );
    let p = fx.out_dir("p");
    let ps = plant_summary(&p);
    assert_eq!(ps.run.outcome, Outcome::Error);
    assert!(ps.run.error.unwrap().contains(ENOSPC));
    assert_eq!(tests::trajectory(&p).len(), 201);
    assert_ticks_complete(&timing::ticks_path(&p), 201);
}

/// `plant simulate` of `input` into `out`.
fn simulate(input: &Path, out: &Path) -> std::process::Output {
    Command::new(bin("plant"))
        .args(["simulate", "--init", "0,0,3,0,3,0", "--input"])
        .arg(input)
        .arg("--out")
        .arg(out)
        .output()
        .expect("plant simulate")
}

#[test]
fn plant_simulate_checks_its_output_before_the_input_and_reports_a_full_disk() {
    let fx = Fixture::new("outsim");
    let input = fx.dir.join("u.csv");
    fs::write(&input, "t,u\n0,1\n0.01,0\n").unwrap();
    let mut cases = unwritable_dirs(&fx)
        .into_iter()
        .map(|(label, dir)| (label, dir.join("traj.csv")))
        .collect::<Vec<_>>();
    cases.push(("a directory", fx.dir.clone()));
    for (label, out) in cases {
        // A missing input as well: the output is the first thing refused.
        let o = simulate(&fx.dir.join("missing.csv"), &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{label}: {err}");
        assert_eq!(err.lines().count(), 1, "{label}: {err}");
        let named = format!("--out {}: cannot create", out.display());
        assert!(err.contains(&named), "{label}: {named:?} not in {err}");
        assert!(!err.contains("missing.csv"), "{label}: {err}");
    }
    // A missing parent is created.
    let deep = fx.dir.join("x/y/traj.csv");
    let o = simulate(&input, &deep);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(fs::read_to_string(&deep).unwrap().lines().count(), 4);
    // A full disk: exit 1, naming the path and the cause.
    let full = fx.dir.join("full.csv");
    std::os::unix::fs::symlink("/dev/full", &full).unwrap();
    let o = simulate(&input, &full);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("cannot write {}: {ENOSPC}", full.display())),
        "{err}"
    );
}

#[test]
fn controller_simulate_refuses_a_bad_output_first_and_writes_the_other_on_a_full_disk() {
    let fx = Fixture::new("outcsim");
    let controller = |extra: &[&std::ffi::OsStr]| {
        Command::new(bin("controller"))
            .args(["simulate", "--duration", "0.5"])
            .args(extra)
            .output()
            .expect("controller simulate")
    };
    let file = fx.dir.join("a-file");
    fs::write(&file, "x").unwrap();
    for (flag, path) in [("--csv", fx.dir.clone()), ("--json", file.join("s.json"))] {
        let o = controller(&[flag.as_ref(), path.as_os_str()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{flag}: {err}");
        assert_eq!(err.lines().count(), 1, "{flag}: {err}");
        assert!(err.contains(&format!("{flag} {}", path.display())), "{err}");
        // Refused before the run: no summary line.
        assert!(o.stdout.is_empty(), "{flag}: ran anyway");
    }
    let (json, csv) = (fx.dir.join("s.json"), fx.dir.join("t.csv"));
    std::os::unix::fs::symlink("/dev/full", &json).unwrap();
    let o = controller(&[
        "--json".as_ref(),
        json.as_os_str(),
        "--csv".as_ref(),
        csv.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("cannot write {}: {ENOSPC}", json.display())),
        "{err}"
    );
    let rows = fs::read_to_string(&csv).unwrap();
    assert_eq!(rows.lines().count(), 501, "the CSV is complete");
    assert!(rows.lines().skip(1).all(|l| l.split(',').count() == 9));
}
