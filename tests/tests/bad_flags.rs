//! Every numeric flag of every binary is bounded: its help states `[LO, HI]`, and NaN, the
//! infinities, huge values and values just outside the range are refused up front with one
//! line naming the flag and exit 2, never a panic.

use std::process::Command;

/// The numeric flags each subcommand must document with a range (so a flag that loses its
/// bound, or its help, is caught).
const SUBCOMMANDS: &[(&str, &str, &[&str])] = &[
    ("plant", "simulate", &["dt", "substeps"]),
    (
        "plant",
        "run",
        &[
            "rate",
            "duration",
            "phase-us",
            "substeps",
            "engine-substeps",
            "cpu",
            "watchdog-periods",
            "peer-timeout",
            "rt-priority",
        ],
    ),
    ("plant", "replay", &["peer-timeout"]),
    (
        "controller",
        "simulate",
        &["delay-ms", "noise-rad", "duration"],
    ),
    (
        "controller",
        "run",
        &["cpu", "peer-timeout", "state-timeout", "rt-priority"],
    ),
    (
        "controller",
        "excite",
        &[
            "duration",
            "u-max",
            "cpu",
            "peer-timeout",
            "state-timeout",
            "rt-priority",
        ],
    ),
    (
        "bench",
        "sweep",
        &[
            "seconds",
            "warmup",
            "plant-cpu",
            "controller-cpu",
            "rt-priority",
            "cpu-dma-latency",
            "deadline-us",
            "rates",
        ],
    ),
    (
        "bench",
        "swingup",
        &[
            "rate",
            "duration",
            "plant-cpu",
            "controller-cpu",
            "rt-priority",
            "floor-s",
        ],
    ),
    (
        "bench",
        "loop",
        &[
            "seconds",
            "warmup",
            "plant-cpu",
            "controller-cpu",
            "rt-priority",
            "cpu-dma-latency",
            "deadline-us",
            "phase-us",
            "rate",
        ],
    ),
    (
        "bench",
        "floors",
        &["seconds", "rate", "plant-cpu", "controller-cpu"],
    ),
    (
        "bench",
        "soak",
        &[
            "minutes",
            "duration-s",
            "rate",
            "plant-cpu",
            "controller-cpu",
            "rt-priority",
            "floor-s",
        ],
    ),
    ("bench", "faults", &["cases"]),
    (
        "bench",
        "transports",
        &[
            "steps",
            "rounds",
            "payloads",
            "loops",
            "plant-cpu",
            "controller-cpu",
        ],
    ),
    (
        "bench",
        "calibrate",
        &["rate", "duration", "swingup-duration"],
    ),
];

/// A flag's documented range, as its help states it.
#[derive(Debug)]
struct Ranged {
    flag: String,
    lo: String,
    hi: String,
}

/// The flags of `bin sub --help` whose description states a range `[LO, HI]`.
fn ranged_flags(help: &str) -> Vec<Ranged> {
    let mut out = Vec::new();
    let mut current: Option<String> = None;
    for line in help.lines() {
        let trimmed = line.trim_start();
        if let Some(rest) = trimmed
            .strip_prefix("--")
            .or_else(|| trimmed.get(4..).and_then(|r| r.strip_prefix("--")))
            .filter(|_| line.starts_with("  ") && !line.starts_with("          "))
        {
            current = rest.split_whitespace().next().map(str::to_owned);
        }
        let (Some(flag), Some(open)) = (&current, line.find('[')) else {
            continue;
        };
        let Some(close) = line[open..].find(']') else {
            continue;
        };
        let inside = &line[open + 1..open + close];
        if let Some((lo, hi)) = inside.split_once(", ")
            && lo.parse::<f64>().is_ok()
            && hi.parse::<f64>().is_ok()
        {
            out.push(Ranged {
                flag: flag.clone(),
                lo: lo.to_owned(),
                hi: hi.to_owned(),
            });
            current = None;
        }
    }
    out
}

/// Values that must be refused for a flag documented as `[lo, hi]`.
fn refused_values(r: &Ranged) -> Vec<String> {
    let (lo, hi): (f64, f64) = (r.lo.parse().unwrap(), r.hi.parse().unwrap());
    let integer = !r.lo.contains('.') && !r.hi.contains('.') && !r.lo.contains('e');
    let (below, above) = if integer {
        (format!("{}", lo as i64 - 1), format!("{}", hi as i64 + 1))
    } else {
        let step = |v: f64| (v.abs() * 0.01).max(1e-9);
        (format!("{}", lo - step(lo)), format!("{}", hi + step(hi)))
    };
    let mut values: Vec<String> = ["nan", "inf", "-inf", "1e300", "-1e300"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    values.extend([
        "99999999999999999999".to_owned(),
        "x".to_owned(),
        below,
        above,
    ]);
    values
}

#[test]
fn every_numeric_flag_is_bounded_and_refused_outside_its_range_in_one_line() {
    let mut cases = 0;
    for (bin, sub, expected) in SUBCOMMANDS {
        let path = tests::bin(bin);
        let help = Command::new(&path).args([sub, "--help"]).output().unwrap();
        assert!(help.status.success(), "{bin} {sub} --help");
        let help = String::from_utf8_lossy(&help.stdout);
        let ranged = ranged_flags(&help);
        for flag in *expected {
            assert!(
                ranged.iter().any(|r| r.flag == *flag),
                "{bin} {sub}: --{flag} states no range in its help; found {ranged:?}"
            );
        }
        for r in &ranged {
            for value in refused_values(r) {
                let arg = format!("--{}={value}", r.flag);
                let out = Command::new(&path).args([*sub, &arg]).output().unwrap();
                let err = String::from_utf8_lossy(&out.stderr);
                let what = format!("{bin} {sub} {arg}");
                assert_eq!(out.status.code(), Some(2), "{what}: {err}");
                assert!(!err.contains("panicked"), "{what}: {err}");
                assert_eq!(err.trim_end().lines().count(), 1, "{what}: {err}");
                assert!(err.contains(&format!("--{}", r.flag)), "{what}: {err}");
                cases += 1;
            }
        }
    }
    assert!(cases > 400, "only {cases} cases");
}

#[test]
fn a_watchdog_longer_than_a_quarter_second_is_refused() {
    let out = Command::new(tests::bin("plant"))
        .args(["run", "--rate", "100", "--watchdog-periods", "30"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--watchdog-periods 30") && err.contains("0.25 s"),
        "{err}"
    );
}

#[test]
fn a_phase_of_a_whole_period_or_more_is_refused_before_the_bus() {
    for (bin, args) in [
        ("plant", &["run", "--rate", "2000", "--phase-us", "500"][..]),
        (
            "bench",
            &["loop", "--rate", "2000", "--phase-us", "500"][..],
        ),
    ] {
        let out = Command::new(tests::bin(bin)).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bin}: {err}");
        assert!(
            err.contains("--phase-us 500: must be below the period, 500 us"),
            "{bin}: {err}"
        );
    }
}

/// `--init` states a range per entry (the cart on the rail, the rest believable): a start
/// off the rail or beyond belief is refused in one line naming the entry, before anything is
/// integrated or opened.
#[test]
fn an_initial_state_beyond_its_range_is_refused_by_both_plant_commands() {
    let dir = std::env::temp_dir().join(format!("dip-init-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("u.csv");
    std::fs::write(&input, "t,u\n0,0\n0.01,0\n").unwrap();
    let out_csv = dir.join("traj.csv");
    let cases = [
        ("-1,0,pi,0,pi,0", "x = -1"),
        ("1e300,0,pi,0,pi,0", "x = 1e300"),
        ("0,1e300,pi,0,pi,0", "x_dot = 1e300"),
        ("0,0,1e300,0,pi,0", "theta1 = 1e300"),
        ("0,0,pi,0,pi,-101", "theta2_dot = -101"),
    ];
    for (init, named) in cases {
        let simulate = Command::new(tests::bin("plant"))
            .args(["simulate", "--init", init, "--input"])
            .arg(&input)
            .arg("--out")
            .arg(&out_csv)
            .output()
            .unwrap();
        // `plant run` would otherwise fail later, for want of a controller.
        let run = Command::new(tests::bin("plant"))
            .args(["run", "--peer-timeout", "0.2", "--iox-root"])
            .arg(dir.join("iox"))
            .args(["--init", init])
            .output()
            .unwrap();
        for (what, out) in [("simulate", simulate), ("run", run)] {
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(
                out.status.code(),
                Some(2),
                "plant {what} --init {init}: {err}"
            );
            assert_eq!(err.trim_end().lines().count(), 1, "{err}");
            assert!(
                err.contains("--init") && err.contains(named) && err.contains("out of range"),
                "plant {what} --init {init}: {err}"
            );
        }
        assert!(!out_csv.exists(), "--init {init}: a trajectory was written");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A fault timed at or after the run's end would never act: `plant run` and `controller
/// simulate` refuse it before anything runs, in one line naming the flag (or the fault file's
/// field) and the duration, exit 2.
#[test]
fn a_fault_timed_after_the_run_is_refused_naming_the_flag_and_the_duration() {
    let dir = std::env::temp_dir().join(format!("dip-late-fault-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("faults.toml");
    std::fs::write(&file, "[[kicks]]\nt_s = 7.5\nrod = 2\nrate = 1.0\n").unwrap();
    let plant_run = |extra: &[&str]| {
        // A short peer timeout: were the fault accepted, the run would fail later, for want
        // of a controller, with another message.
        Command::new(tests::bin("plant"))
            .args([
                "run",
                "--duration",
                "5",
                "--peer-timeout",
                "0.2",
                "--iox-root",
            ])
            .arg(dir.join("iox"))
            .args(extra)
            .output()
            .unwrap()
    };
    let faults = file.display().to_string();
    let cases = [
        (plant_run(&["--kick", "20,2,2"]), "--kick \"20,2,2\""),
        (plant_run(&["--kick", "5,1,1"]), "--kick \"5,1,1\""),
        (plant_run(&["--stuck", "theta1,6"]), "--stuck \"theta1,6\""),
        (
            plant_run(&["--state-drop-burst", "9,3"]),
            "--state-drop-burst \"9,3\"",
        ),
        (
            plant_run(&["--command-drop-burst", "5.5,3"]),
            "--command-drop-burst \"5.5,3\"",
        ),
        (plant_run(&["--faults", &faults]), "fault kicks[0].t_s"),
        (
            Command::new(tests::bin("controller"))
                .args(["simulate", "--duration", "5", "--kick", "12,2,2"])
                .output()
                .unwrap(),
            "--kick \"12,2,2\"",
        ),
    ];
    for (out, named) in cases {
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{named}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{named}: {err}");
        assert!(
            err.contains(named) && err.contains("--duration 5 s"),
            "{named}: {err}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The in-loop floor busy-polls between real-time ticks: asked for with another clock or
/// wake-up, it is refused in one line before the bus is opened.
#[test]
fn the_in_loop_floor_is_refused_outside_real_time_spin() {
    for (bin, args, needs) in [
        (
            "plant",
            &[
                "run",
                "--probe-floor",
                "--clock",
                "lockstep",
                "--wait",
                "spin",
            ][..],
            "--clock realtime and --wait spin",
        ),
        (
            "plant",
            &["run", "--probe-floor", "--wait", "event"][..],
            "--clock realtime and --wait spin",
        ),
    ] {
        let out = Command::new(tests::bin(bin)).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bin} {args:?}: {err}");
        assert!(
            err.contains("--probe-floor needs") && err.contains(needs),
            "{bin} {args:?}: {err}"
        );
        assert_eq!(err.trim().lines().count(), 1, "{bin} {args:?}: {err}");
    }
}
