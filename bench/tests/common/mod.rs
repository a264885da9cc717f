//! What the bench's command-line tests share: the real binary run to its end, and the JSON
//! it wrote.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

/// Runs `bench ARGS` with each `(flag, path)` of `paths` after them, and asserts it exits 0
/// (a failure shows its status and both streams); returns its stdout.
pub fn bench_ok(args: &[&str], paths: &[(&str, &Path)]) -> String {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_bench"));
    cmd.args(args);
    for (flag, path) in paths {
        cmd.arg(flag).arg(path);
    }
    let out = cmd.output().expect("bench runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "bench failed ({}):\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// A JSON file the bench wrote.
pub fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{} not written: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()))
}
