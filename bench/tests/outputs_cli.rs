//! Every bench command refuses an output directory or `--json` it cannot write before it
//! measures or spawns anything: exit 2, one line naming the flag, the path and the cause.

use std::path::PathBuf;
use std::process::Command;

#[test]
fn unwritable_outputs_are_refused_before_any_work() {
    let dir = std::env::temp_dir().join(format!("dip-bench-outputs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let writable = dir.join("out");
    // `/proc/self` exists, so only a write into it shows that nothing can go there.
    let cases: Vec<(&str, PathBuf, Option<PathBuf>)> = vec![
        ("--out-dir", PathBuf::from("/proc/self"), None),
        ("--out-dir", file.join("sub"), None),
        (
            "--json",
            writable.clone(),
            Some(PathBuf::from("/proc/self/r.json")),
        ),
        ("--json", writable.clone(), Some(dir.clone())),
    ];
    for command in ["swingup", "loop", "soak", "sweep", "faults"] {
        for (flag, out_dir, json) in &cases {
            let mut cmd = Command::new(env!("CARGO_BIN_EXE_bench"));
            cmd.arg(command).arg("--out-dir").arg(out_dir);
            if let Some(json) = json {
                cmd.arg("--json").arg(json);
            }
            let out = cmd.output().expect("bench runs");
            let err = String::from_utf8_lossy(&out.stderr);
            let what = format!("bench {command} {flag}");
            assert_eq!(out.status.code(), Some(2), "{what}: {err}");
            assert_eq!(err.lines().count(), 1, "{what}: {err}");
            let path = json.as_ref().unwrap_or(out_dir);
            let named = format!("{flag} {}: cannot create", path.display());
            assert!(err.contains(&named), "{what}: {named:?} not in {err}");
        }
    }
    // The probe leaves nothing behind in a directory it could write.
    let left: Vec<_> = std::fs::read_dir(&writable).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
    let _ = std::fs::remove_dir_all(&dir);
}
