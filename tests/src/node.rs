//! Foxglove's TypeScript MCAP reader (`@mcap/core`, the reader of the Foxglove app), run with
//! the machine's Node.js on the project's MCAP files by `tests/node/read_mcap.mjs`.
//!
//! The packages are those of `tests/node/package-lock.json`: the `node_modules` directory that
//! `DIP_TEST_NODE_MODULES` names when set (CI runs `npm ci --prefix tests/node` once and sets
//! it); otherwise `npm ci` installs them under the test's directory, which needs the npm
//! registry or npm's cache: without either the test fails saying so.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The reader's own directory in the repository (script, `package.json`, lock file).
fn sources() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("node")
}

/// `read_mcap.mjs` beside its packages under `dir` (`dir/node`), ready for [`read_mcap`].
///
/// The script is copied rather than run in place because Node resolves a module's imports from
/// the module's own directory, and the packages are not always in the repository's.
pub fn mcap_reader(dir: &Path) -> PathBuf {
    let here = dir.join("node");
    std::fs::create_dir_all(&here).expect("the reader's directory");
    for file in ["read_mcap.mjs", "package.json", "package-lock.json"] {
        std::fs::copy(sources().join(file), here.join(file))
            .unwrap_or_else(|e| panic!("copy tests/node/{file}: {e}"));
    }
    if let Some(modules) = std::env::var_os("DIP_TEST_NODE_MODULES") {
        let modules = PathBuf::from(modules);
        assert!(
            modules.join("@mcap/core").is_dir(),
            "DIP_TEST_NODE_MODULES={} has no @mcap/core (run npm ci --prefix tests/node)",
            modules.display()
        );
        std::os::unix::fs::symlink(&modules, here.join("node_modules"))
            .expect("link the reader's packages");
    } else {
        let out = Command::new("npm")
            .args(["ci", "--no-audit", "--no-fund", "--silent"])
            .current_dir(&here)
            .output()
            .expect(
                "npm (with Node.js) is needed to check the files with Foxglove's TypeScript reader",
            );
        assert!(
            out.status.success(),
            "npm ci for tests/node failed (is the npm registry reachable? or set DIP_TEST_NODE_MODULES to a node_modules that has them):\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    here.join("read_mcap.mjs")
}

/// Runs the reader `script` (from [`mcap_reader`]) on `file` and parses what it prints (JSON).
pub fn read_mcap(script: &Path, file: &Path) -> serde_json::Value {
    crate::run_json_reader(
        "node".as_ref(),
        script,
        file,
        "node is needed to check the files with Foxglove's TypeScript reader",
    )
}
