//! The bad-input campaign: every kind of file a user names (parameters, presets, fault specs,
//! the controller's model, input CSVs), every kind of output path and the bus's own settings,
//! each fed broken in every way a file or path can be broken. Each case must be refused up
//! front: exit 2, one line on stderr that names the problem, no panic, and no output that
//! claims a run. (Numeric flags have their own campaign in `bad_flags.rs`, bus samples in
//! `faults.rs`.)

use std::os::unix::fs::{PermissionsExt, symlink};
use std::path::{Path, PathBuf};
use std::process::Command;

use tests::{Fixture, bin};

/// One bad input: the command that gets it, and what its one-line error must name.
struct Case {
    what: String,
    cmd: Command,
    names: String,
}

/// Broken versions of a text file with a valid `good` content, each as (label, path).
fn broken_files(dir: &Path, stem: &str, ext: &str, bad_value: &str) -> Vec<(String, PathBuf)> {
    let file = |name: &str, bytes: &[u8]| {
        let p = dir.join(format!("{stem}-{name}.{ext}"));
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let zero = dir.join(format!("{stem}-zero.{ext}"));
    symlink("/dev/zero", &zero).unwrap();
    let fifo = dir.join(format!("{stem}-fifo.{ext}"));
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let directory = dir.join(format!("{stem}-dir.{ext}"));
    std::fs::create_dir_all(&directory).unwrap();
    let mut huge = b"# padding\n".repeat(110_000);
    huge.extend_from_slice(b"\n");
    vec![
        ("missing".into(), dir.join(format!("{stem}-missing.{ext}"))),
        ("/dev/zero".into(), zero),
        ("a FIFO".into(), fifo),
        ("a directory".into(), directory),
        ("over 1 MiB".into(), file("huge", &huge)),
        ("not UTF-8".into(), file("latin1", b"m1 = 0.04 # \xe9\n")),
        (
            "malformed".into(),
            file("malformed", b"this is = = not toml [\n"),
        ),
        (
            "an unknown key".into(),
            file("unknown", b"no_such_key = 1.0\n"),
        ),
        (
            "a value out of range".into(),
            file("range", bad_value.as_bytes()),
        ),
    ]
}

fn plant_simulate(dir: &Path, extra: &[&OsArg]) -> Command {
    let input = dir.join("u.csv");
    if !input.exists() {
        std::fs::write(&input, "t,u\n0,0\n0.01,0\n").unwrap();
    }
    let mut cmd = Command::new(bin("plant"));
    cmd.args(["simulate", "--init", "0,0,pi,0,pi,0", "--input"])
        .arg(&input)
        .arg("--out")
        .arg(dir.join("out/traj.csv"));
    for a in extra {
        cmd.arg(a);
    }
    cmd
}

type OsArg = std::ffi::OsStr;

/// How a case hands its broken file to a binary: (scratch directory, file) -> command.
type MakeCommand = fn(&Path, &Path) -> Command;

fn controller_simulate(dir: &Path, extra: &[&OsArg]) -> Command {
    let mut cmd = Command::new(bin("controller"));
    cmd.args(["simulate", "--duration", "0.1", "--json"])
        .arg(dir.join("out/summary.json"));
    for a in extra {
        cmd.arg(a);
    }
    cmd
}

fn os(s: &str) -> &OsArg {
    OsArg::new(s)
}

fn file_cases(fx: &Fixture) -> Vec<Case> {
    let dir = &fx.dir;
    let mut cases = Vec::new();
    let kinds: [(&str, &str, &str, &str, MakeCommand); 4] = [
        ("params", "toml", "m1 = 1e-300\n", "m1", |d, p| {
            plant_simulate(d, &[os("--params"), p.as_os_str()])
        }),
        ("model", "toml", "l2 = 1e9\n", "l2", |d, p| {
            controller_simulate(d, &[os("--model"), p.as_os_str()])
        }),
        ("preset", "toml", "[stage2]\nkp = 1e308\n", "kp", |d, p| {
            controller_simulate(d, &[os("--preset"), p.as_os_str()])
        }),
        (
            "faults",
            "toml",
            "[noise]\nx = 1e300\n",
            "noise.x",
            |d, p| {
                let mut cmd = Command::new(bin("plant"));
                cmd.args(["run", "--peer-timeout", "0.2", "--faults"])
                    .arg(p);
                cmd.arg("--out-dir").arg(d.join("out"));
                cmd
            },
        ),
    ];
    for (stem, ext, bad_value, bad_key, command) in kinds {
        for (label, path) in broken_files(dir, stem, ext, bad_value) {
            let mut cmd = command(dir, &path);
            if stem == "faults" {
                cmd.args(fx.ns.args());
            }
            let names = if label == "an unknown key" {
                "no_such_key".to_owned()
            } else if label == "a value out of range" {
                bad_key.to_owned()
            } else {
                path.file_name().unwrap().to_string_lossy().into_owned()
            };
            cases.push(Case {
                what: format!("{stem} file {label}"),
                cmd,
                names,
            });
        }
    }
    // The input CSV of `plant simulate`: the same broken files, and rows that cannot mean
    // anything.
    for (label, path) in broken_files(dir, "input", "csv", "t,u\n0,1e308\n") {
        let mut cmd = Command::new(bin("plant"));
        cmd.args(["simulate", "--init", "0,0,pi,0,pi,0", "--input"])
            .arg(&path)
            .arg("--out")
            .arg(dir.join("out/traj.csv"));
        let names = path.file_name().unwrap().to_string_lossy().into_owned();
        cases.push(Case {
            what: format!("input CSV {label}"),
            cmd,
            names,
        });
    }
    cases
}

fn output_cases(fx: &Fixture) -> Vec<Case> {
    let dir = &fx.dir;
    let a_file = dir.join("a-file");
    std::fs::write(&a_file, "x").unwrap();
    let a_dir = dir.join("a-dir");
    std::fs::create_dir_all(&a_dir).unwrap();
    let bad: [(&str, PathBuf); 4] = [
        ("under a file", a_file.join("x")),
        ("a directory", a_dir.clone()),
        ("under /proc", PathBuf::from("/proc/self/no/such/dir/x")),
        ("a file where a directory must be", a_file.clone()),
    ];
    let mut cases = Vec::new();
    for (label, path) in &bad {
        let file_path = *label != "a file where a directory must be";
        if file_path {
            let mut cmd = Command::new(bin("plant"));
            cmd.args(["simulate", "--init", "0,0,pi,0,pi,0", "--input"])
                .arg(dir.join("u.csv"))
                .arg("--out")
                .arg(path);
            cases.push(Case {
                what: format!("plant simulate --out {label}"),
                cmd,
                names: path.display().to_string(),
            });
            let mut cmd = Command::new(bin("controller"));
            cmd.args(["simulate", "--duration", "0.1", "--csv"])
                .arg(path);
            cases.push(Case {
                what: format!("controller simulate --csv {label}"),
                cmd,
                names: path.display().to_string(),
            });
        }
        if *label != "a directory" {
            for binary in ["plant", "controller"] {
                let mut cmd = Command::new(bin(binary));
                cmd.args(["run", "--peer-timeout", "0.2"])
                    .args(fx.ns.args())
                    .arg("--out-dir")
                    .arg(path);
                cases.push(Case {
                    what: format!("{binary} run --out-dir {label}"),
                    cmd,
                    names: "--out-dir".to_owned(),
                });
            }
        }
    }
    cases
}

fn bus_cases(fx: &Fixture) -> Vec<Case> {
    let shared = fx.dir.join("shared-root");
    std::fs::create_dir_all(&shared).unwrap();
    std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o777)).unwrap();
    let a_file = fx.dir.join("root-file");
    std::fs::write(&a_file, "x").unwrap();
    let run = |args: &[&OsArg]| {
        let mut cmd = Command::new(bin("plant"));
        cmd.args(["run", "--peer-timeout", "0.2"]);
        for a in args {
            cmd.arg(a);
        }
        cmd
    };
    vec![
        Case {
            what: "an iceoryx2 root others may write".into(),
            cmd: run(&[
                os("--iox-root"),
                shared.as_os_str(),
                os("--iox-prefix"),
                os(&fx.ns.prefix),
            ]),
            names: "iceoryx2 root".into(),
        },
        Case {
            what: "an iceoryx2 root that is a file".into(),
            cmd: run(&[
                os("--iox-root"),
                a_file.as_os_str(),
                os("--iox-prefix"),
                os(&fx.ns.prefix),
            ]),
            names: "--iox-root".into(),
        },
        Case {
            what: "an iceoryx2 prefix with a slash".into(),
            cmd: run(&[os("--iox-prefix"), os("a/b")]),
            names: "--iox-prefix".into(),
        },
        Case {
            what: "a loop name with a space".into(),
            cmd: run(&[os("--loop"), os("two words")]),
            names: "--loop".into(),
        },
    ]
}

#[test]
fn every_bad_file_output_path_and_bus_setting_is_refused_up_front_in_one_line() {
    let fx = Fixture::new("campaign");
    let mut cases = file_cases(&fx);
    cases.extend(output_cases(&fx));
    cases.extend(bus_cases(&fx));
    let out_dir = fx.dir.join("out");
    let mut panics = 0;
    for case in &mut cases {
        let out = case.cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        panics += usize::from(err.contains("panicked"));
        let what = &case.what;
        if std::env::var_os("CAMPAIGN_VERBOSE").is_some() {
            eprintln!("{what}: {}", err.trim_end());
        }
        assert_eq!(out.status.code(), Some(2), "{what}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{what}: {err}");
        assert!(
            err.contains(&case.names),
            "{what}: the error does not name {}: {err}",
            case.names
        );
        // Refused before any work: nothing under the run's own output directory claims a run.
        for name in ["traj.csv", "summary.json", "plant-summary.json"] {
            assert!(!out_dir.join(name).exists(), "{what}: left {name}");
        }
    }
    assert_eq!(panics, 0);
    eprintln!(
        "bad-input campaign: {} cases refused up front, 0 panics",
        cases.len()
    );
    assert!(cases.len() >= 60, "{} cases", cases.len());
}
