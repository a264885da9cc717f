//! Calibration as processes: `controller excite` against a plant with friction, a drive lag and
//! rig encoders (lockstep, recorded), `controller identify` on the recording and on the plant's
//! trajectory CSV, the refusals of inputs that cannot identify a rig, the safety stop of the
//! excitation, and `bench calibrate` end to end.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use bus_types::{State, StateFlags};
use plant::Params;
use plant::recording::{Entry, Recording, RecordingHeader};
use tests::{Fixture, Options, TIMEOUT, bin, trajectory};

/// A rig off Table 1 in every identifiable value, with joint friction and a 12 ms drive.
const RIG: &str = "m1 = 0.046\nl1 = 0.07\nm2 = 0.12\nl2 = 0.28\nm3 = 0.23\n\
    joint1_viscous = 8e-4\njoint1_coulomb = 1e-3\njoint2_viscous = 6e-4\n\
    joint2_coulomb = 5e-4\nactuator_tau = 0.012\nactuator_gain = 0.9\n";

fn rig_file(fx: &Fixture) -> PathBuf {
    let path = fx.dir.join("rig.toml");
    std::fs::write(&path, RIG).unwrap();
    path
}

/// `plant run --quantize` for 4096-count angle encoders and a 0.1 mm cart encoder.
fn encoders() -> String {
    format!("{},0.0001", std::f64::consts::TAU / 4096.0)
}

fn identify(args: &[&str]) -> Output {
    Command::new(bin("controller"))
        .arg("identify")
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn rel(found: f64, truth: f64) -> f64 {
    (found - truth).abs() / truth.abs()
}

#[test]
fn excite_over_the_bus_stays_safe_and_its_recording_identifies_the_rig() {
    let fx = Fixture::new("calexc");
    let rig = rig_file(&fx);
    let rec = fx.dir.join("cal.diprec");
    let (q, rec_s, rig_s) = (encoders(), rec.to_str().unwrap(), rig.to_str().unwrap());
    fx.run(
        &fx.loop_name("a"),
        fx.plant_opts("p").lockstep(21.0).spin().args([
            "--record",
            rec_s,
            "--params",
            rig_s,
            "--quantize",
            &q,
            "--positions-only",
        ]),
        fx.controller_opts("c")
            .excite()
            .spin()
            .args(["--duration", "20"]),
    );
    // The excitation ended the run at 20 s, not the plant's 21 s.
    let rows = trajectory(&fx.out_dir("p"));
    let end = rows.last().unwrap().t;
    assert!((end - 20.0).abs() < 0.01, "ended at {end} s");
    let (mut max_x, mut swing) = (0.0f64, [0.0f64; 2]);
    for r in &rows {
        max_x = max_x.max(r.x[0].abs());
        for (i, th) in [r.x[2], r.x[4]].into_iter().enumerate() {
            assert!(
                th.cos() <= 0.0,
                "rod {} above horizontal at {} s",
                i + 1,
                r.t
            );
            swing[i] = swing[i].max(plant::model::wrap_angle(th - std::f64::consts::PI).abs());
        }
    }
    assert!(max_x < 0.3, "max |x| {max_x}");
    assert!(swing[0] > 0.1 && swing[1] > 0.1, "swings {swing:?}");

    let truth = Params::from_toml_str(RIG, "rig").unwrap();
    let model = fx.dir.join("model.toml");
    let out = identify(&["--recording", rec_s, "--out", model.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&model).unwrap();
    assert!(
        text.contains("# Fit residuals") && text.contains("l1 = "),
        "{text}"
    );
    assert!(
        text.lines().filter(|l| l.contains("# +- ")).count() >= 9,
        "{text}"
    );
    // Loadable as the controller's model and as a plant's parameters.
    let p = Params::from_file(&model).unwrap();
    controller::Config::load_with_model("default", Some(&model)).unwrap();
    assert!(rel(p.l1, truth.l1) < 0.03, "l1 {} vs {}", p.l1, truth.l1);
    assert!(rel(p.l2, truth.l2) < 0.03, "l2 {} vs {}", p.l2, truth.l2);
    assert!(
        (p.actuator_tau - truth.actuator_tau).abs() < 2e-3,
        "tau {} vs {}",
        p.actuator_tau,
        truth.actuator_tau
    );
    // Joint friction over p1 (joint 1) or p2 (joint 2), the scale the rods fix.
    let (ct, cp) = (truth.coefficients(), p.coefficients());
    for (name, found, want) in [
        (
            "joint1_viscous",
            p.joint1_viscous / cp.p1,
            truth.joint1_viscous / ct.p1,
        ),
        (
            "joint1_coulomb",
            p.joint1_coulomb / cp.p1,
            truth.joint1_coulomb / ct.p1,
        ),
        (
            "joint2_viscous",
            p.joint2_viscous / cp.p2,
            truth.joint2_viscous / ct.p2,
        ),
        (
            "joint2_coulomb",
            p.joint2_coulomb / cp.p2,
            truth.joint2_coulomb / ct.p2,
        ),
    ] {
        assert!(rel(found, want) < 0.2, "{name}: {found} vs {want}");
    }

    // The plant's trajectory CSV (true positions) identifies the rig too.
    let csv = plant::runtime::timing::trajectory_path(&fx.out_dir("p"));
    let out = identify(&["--csv", csv.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let table = String::from_utf8_lossy(&out.stdout).into_owned();
    let l1: f64 = table
        .lines()
        .find_map(|l| l.strip_prefix("l1 "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no l1 in {table}"));
    assert!(rel(l1, truth.l1) < 0.03, "l1 {l1} from the CSV");
}

#[test]
fn an_excitation_that_trips_ends_the_run_and_exits_1_naming_why() {
    let fx = Fixture::new("caltrip");
    for (i, (init, why)) in [
        ("0,0,1.0,0,pi,0", "rod 1 came above the horizontal"),
        ("0.31,0,pi,0,pi,0", "the cart reached x = +0.3100 m"),
    ]
    .into_iter()
    .enumerate()
    {
        let name = fx.loop_name(&format!("t{i}"));
        let (p, c) = (format!("p{i}"), format!("c{i}"));
        let mut lp = fx.launch(
            &name,
            fx.plant_opts(&p)
                .lockstep(20.0)
                .spin()
                .args(["--init", init]),
            fx.controller_opts(&c).excite().spin(),
        );
        // The plant ends the run at the excitation's request and exits 0.
        lp.plant.wait_success(TIMEOUT).unwrap();
        let status = lp.controller.wait_within(TIMEOUT).unwrap();
        let err = lp.controller.stderr_text();
        assert_eq!(status.code(), Some(1), "{err}");
        assert!(err.contains(why), "{err}");
        let rows = trajectory(&fx.out_dir(&p));
        assert!(rows.len() <= 3, "the run went on: {} rows", rows.len());
    }
}

/// A CSV of `seconds` of swinging rods (t, x, theta1, theta2, u), with `edit` applied to each
/// row's values.
fn csv(dir: &Path, name: &str, seconds: f64, edit: impl Fn(usize, &mut [f64; 5])) -> PathBuf {
    let mut text = String::from("t,x,theta1,theta2,u\n");
    for k in 0..(seconds * 1000.0) as usize {
        let t = k as f64 * 0.001;
        let mut v = [
            t,
            0.05 * (3.0 * t).sin(),
            3.0 + 0.3 * (5.0 * t).sin(),
            3.0 + 0.3 * (7.0 * t).cos(),
            (2.0 * t).sin(),
        ];
        edit(k, &mut v);
        text += &format!("{},{},{},{},{}\n", v[0], v[1], v[2], v[3], v[4]);
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// Runs `controller identify` on `args`: it must exit 2 with one line saying `want`.
fn refused(args: &[&str], want: &str) {
    let out = identify(args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(
        err.contains(want) && err.trim().lines().count() == 1,
        "{args:?}: {err}"
    );
}

#[test]
fn inputs_that_cannot_identify_a_rig_are_refused_in_one_line() {
    let fx = Fixture::new("calbad");
    let d = &fx.dir;
    let p = |p: &PathBuf| p.to_str().unwrap().to_owned();
    let short = p(&csv(d, "short.csv", 1.0, |_, _| {}));
    refused(&["--csv", &short], "too short");
    let nan = p(&csv(d, "nan.csv", 10.0, |k, v| {
        if k == 500 {
            v[2] = f64::NAN;
        }
    }));
    refused(&["--csv", &nan], "theta1 is NaN, not a finite number");
    let sat = p(&csv(d, "sat.csv", 10.0, |k, v| {
        if k == 700 {
            v[4] = 15.0;
        }
    }));
    refused(&["--csv", &sat], "the command is saturated");
    let stop = p(&csv(d, "stop.csv", 10.0, |k, v| {
        if k == 900 {
            v[1] = 0.5;
        }
    }));
    refused(&["--csv", &stop], "the cart is on the end stop");
    let still = p(&csv(d, "still.csv", 10.0, |_, v| v[3] = 3.1));
    refused(&["--csv", &still], "theta2 moves only");
    let coarse = p(&csv(d, "coarse.csv", 10.0, |_, v| {
        v[2] = plant::faults::quantize(v[2], std::f64::consts::TAU / 256.0);
    }));
    refused(&["--csv", &coarse], "encoder is too coarse");
    refused(&["--csv", &p(&d.join("missing.csv"))], "cannot read");
    refused(
        &["--recording", &p(&d.join("missing.diprec"))],
        "missing.diprec",
    );
    // The output is checked before any reading or fitting.
    refused(
        &["--csv", &short, "--out", "/proc/no/model.toml"],
        "--out /proc/no/model.toml",
    );
    // A recording whose plant saturated the actuator.
    let rec = d.join("sat.diprec");
    let mut r = Recording::with_capacity(RecordingHeader::new("t", 0.001, "test"), 3);
    for seq in 0..3 {
        let mut s = State::zeroed();
        s.seq = seq;
        s.x = plant::model::HANGING;
        s.flags = if seq == 2 {
            StateFlags::ACTUATOR_SATURATED
        } else {
            0
        };
        r.entries.push(Entry::State(s));
    }
    r.write(&rec).unwrap();
    refused(
        &["--recording", &p(&rec)],
        "the command is saturated at seq 2",
    );
}

#[test]
fn bench_calibrate_identifies_a_rig_and_swings_it_up_with_the_model() {
    let fx = Fixture::new("calbench");
    let rig = rig_file(&fx);
    let out_dir = fx.out_dir("cal");
    let out = Command::new(bin("bench"))
        .arg("calibrate")
        .arg("--plant-params")
        .arg(&rig)
        .arg("--encoders")
        .arg("--out-dir")
        .arg(&out_dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{stdout}\n{}", stderr(&out));
    let s: bench::calibrate::CalibrateSummary =
        plant::runtime::timing::read_json(&out_dir.join("calibrate-summary.json")).unwrap();
    let truth = Params::from_toml_str(RIG, "rig").unwrap();
    assert_eq!(s.truth, truth);
    assert!(rel(s.identified.l1, truth.l1) < 0.03, "{stdout}");
    assert!(rel(s.identified.l2, truth.l2) < 0.03, "{stdout}");
    assert!(
        (s.identified.actuator_tau - truth.actuator_tau).abs() < 2e-3,
        "{stdout}"
    );
    assert_eq!(Params::from_file(&out_dir.join("model.toml")).unwrap(), {
        // The file holds the identified values (friction clamped at 0 where the fit is below).
        let mut p = s.identified;
        for f in [
            &mut p.joint1_viscous,
            &mut p.joint1_coulomb,
            &mut p.joint2_viscous,
            &mut p.joint2_coulomb,
        ] {
            *f = f.max(0.0);
        }
        p
    });
    // The swing-up ran with that model and its result is printed.
    let swingup = s.swingup.expect("a swing-up");
    assert!(swingup.duration_s > 19.0, "{swingup:?}");
    assert!(
        stdout.contains("swing-up with the identified model:"),
        "{stdout}"
    );
    assert!(stdout.contains("truth"), "{stdout}");
}
