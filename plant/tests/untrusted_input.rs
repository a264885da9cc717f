//! What the plant reads from a user: files that are not regular or too large, and inputs the
//! integrator cannot follow. Each is refused in one line naming it, and nothing non-finite is
//! ever written.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

use plant::faults::FaultSpec;
use plant::input_file::CONFIG_LIMIT;
use plant::model::{Model, Params, StateVector};
use plant::offline::{InputSample, simulate};

/// A fresh directory for one test, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> Self {
        static COUNT: AtomicU32 = AtomicU32::new(0);
        let n = COUNT.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("plant-untrusted-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn file(&self, name: &str, contents: &[u8]) -> PathBuf {
        let path = self.0.join(name);
        std::fs::write(&path, contents).unwrap();
        path
    }

    fn fifo(&self, name: &str) -> PathBuf {
        let path = self.0.join(name);
        let status = Command::new("mkfifo").arg(&path).status().unwrap();
        assert!(status.success());
        path
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

fn params_error(path: &Path) -> String {
    Params::from_file(path).unwrap_err().to_string()
}

#[test]
fn dev_zero_as_a_parameter_file_is_refused_naming_it() {
    assert_eq!(
        params_error(Path::new("/dev/zero")),
        "cannot read parameter file /dev/zero: it is a character device, not a regular file"
    );
}

#[test]
fn a_fifo_as_a_parameter_or_fault_file_is_refused_without_blocking() {
    let dir = TempDir::new();
    let fifo = dir.fifo("p.toml");
    let err = params_error(&fifo);
    assert!(
        err.ends_with("p.toml: it is a FIFO, not a regular file"),
        "{err}"
    );
    let err = FaultSpec::from_file(&fifo).unwrap_err().to_string();
    assert!(err.starts_with("cannot read fault file "), "{err}");
    assert!(err.ends_with("it is a FIFO, not a regular file"), "{err}");
}

#[test]
fn a_parameter_file_just_over_the_limit_is_refused_and_one_at_it_is_read() {
    let dir = TempDir::new();
    // A valid file padded with a comment to exactly the limit, then one byte more.
    let mut text = b"m2 = 0.15\n#".to_vec();
    text.resize(CONFIG_LIMIT as usize - 1, b'x');
    text.push(b'\n');
    let at = dir.file("at.toml", &text);
    assert_eq!(Params::from_file(&at).unwrap().m2, 0.15);
    text.push(b'\n');
    let over = dir.file("over.toml", &text);
    let err = params_error(&over);
    assert!(
        err.ends_with("over.toml: it is 1048577 bytes, over the limit of 1048576 bytes"),
        "{err}"
    );
}

#[test]
fn a_non_utf8_parameter_file_is_refused_naming_the_line() {
    let dir = TempDir::new();
    let path = dir.file("p.toml", b"m2 = 0.15\n\xc3\x28 = 1\n");
    assert!(params_error(&path).ends_with("p.toml: it is not UTF-8 text (line 2)"));
}

#[test]
fn a_state_that_stops_being_finite_ends_the_integration_with_the_rows_before_it() {
    // A rod rate whose square overflows: the first step cannot be finite.
    let start = StateVector::new(0.0, 0.0, 0.0, 1e200, 0.0, 0.0);
    let input = [
        InputSample { t: 0.0, u: 0.0 },
        InputSample { t: 0.5, u: 0.0 },
    ];
    let err = simulate(&Model::default(), start, &input, 0.001, 4).unwrap_err();
    assert_eq!((err.step, err.t), (1, 0.001));
    assert_eq!(err.rows.len(), 1);
    assert_eq!(err.rows[0].x, start);
    assert!(
        err.to_string()
            .starts_with("the state is not finite after step 1 (t = 0.001 s)")
    );
}

fn plant_simulate(dir: &TempDir, input: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_plant"))
        .args(["simulate", "--init", "0,0,3.14159,0,3.14159,0", "--input"])
        .arg(input)
        .arg("--out")
        .arg(dir.0.join("traj.csv"))
        .args(extra)
        .output()
        .unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn plant_simulate_refuses_an_absurd_input_naming_its_line() {
    let dir = TempDir::new();
    let input = dir.file("u.csv", b"t,u\n0,1\n0.5,1e308\n");
    let out = plant_simulate(&dir, &input, &[]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("u.csv:3: u = 1e308 is beyond +-10000 m/s^2"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(!dir.0.join("traj.csv").exists());
}

#[test]
fn plant_simulate_refuses_a_fifo_or_a_device_as_input() {
    let dir = TempDir::new();
    let fifo = dir.fifo("u.csv");
    for input in [fifo.as_path(), Path::new("/dev/zero")] {
        let out = plant_simulate(&dir, input, &[]);
        assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
        assert!(
            stderr(&out).contains("not a regular file"),
            "{}",
            stderr(&out)
        );
    }
}

#[test]
fn plant_simulate_fails_when_the_state_stops_being_finite_and_keeps_the_rows_before() {
    let dir = TempDir::new();
    // The largest input held over long steps: the rods' rates outrun the integrator.
    let input = dir.file("u.csv", b"t,u\n0,0\n0.05,10000\n10,0\n");
    let out = plant_simulate(&dir, &input, &["--dt", "0.05"]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("the state is not finite after step 2 (t = 0.1 s)"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    let text = std::fs::read_to_string(dir.0.join("traj.csv")).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "{text}");
    for row in rows {
        assert!(
            row.split(',')
                .all(|v| v.parse::<f64>().unwrap().is_finite()),
            "{row}"
        );
    }
}

#[test]
fn plant_simulate_refuses_a_step_of_1e9_s() {
    let dir = TempDir::new();
    let input = dir.file("u.csv", b"t,u\n0,0\n0.5,1\n1,0\n");
    let out = plant_simulate(&dir, &input, &["--dt", "1e9"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--dt"), "{}", stderr(&out));
    assert!(!dir.0.join("traj.csv").exists());
}

#[test]
fn plant_simulate_refuses_an_input_too_long_to_integrate() {
    let dir = TempDir::new();
    let input = dir.file("u.csv", b"t,u\n0,0\n1e9,0\n");
    let out = plant_simulate(&dir, &input, &[]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("steps; at most 100000000"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(!dir.0.join("traj.csv").exists());
}

#[test]
fn plant_simulate_refuses_a_parameter_of_1e_minus_300() {
    let dir = TempDir::new();
    let input = dir.file("u.csv", b"t,u\n0,1\n");
    let params = dir.file("p.toml", b"l2 = 1e-300\n");
    let out = plant_simulate(&dir, &input, &["--params", params.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("parameter l2 = 1e-300 is not physical"),
        "{}",
        stderr(&out)
    );
}
