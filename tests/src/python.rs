//! Python readers the project did not write (the `hdrhistogram` and `mcap` packages), run on
//! the project's files by `tests/python/*.py`.
//!
//! The interpreter is `DIP_TEST_PYTHON` when set (CI installs the packages into a venv once
//! and sets it); otherwise a venv is made under the test's directory and the packages are
//! installed with pip, which needs the package index: without it the test fails saying so.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The packages the readers need, pinned (pip's requirements file).
fn requirements() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("python/requirements.txt")
}

/// A Python interpreter with the packages of `tests/python/requirements.txt`, made under
/// `dir` when `DIP_TEST_PYTHON` is unset.
pub fn python(dir: &Path) -> PathBuf {
    if let Some(p) = std::env::var_os("DIP_TEST_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = dir.join("venv");
    let status = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&venv)
        .status()
        .expect("python3 is needed to check the files with readers the project did not write");
    assert!(
        status.success(),
        "python3 -m venv {} failed",
        venv.display()
    );
    let python = venv.join("bin/python");
    let out = Command::new(&python)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
        ])
        .arg("-r")
        .arg(requirements())
        .output()
        .expect("run pip");
    assert!(
        out.status.success(),
        "pip install -r {} failed (is the package index reachable? or set DIP_TEST_PYTHON to an interpreter that has them):\n{}",
        requirements().display(),
        String::from_utf8_lossy(&out.stderr)
    );
    python
}

/// Runs `tests/python/<script>` on `file` and parses what it prints (JSON).
pub fn read_with(python: &Path, script: &str, file: &Path) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("python")
        .join(script);
    crate::run_json_reader(python.as_os_str(), &script, file, "run python")
}
