//! `controller identify`: the rig's model from a calibration run, written as a parameter file
//! the controller (`--model`) and the plant (`--params`) load.
//!
//! Input, one of:
//! * `--recording FILE`: the plant's recording of the run (`plant run --record`). Sample k is
//!   state k's positions; the command held from k to k + 1 is what state k + 1 says the plant
//!   applied (`u_applied`). A state on the end stop (`RAIL_END_STOP`), saturated
//!   (`ACTUATOR_SATURATED`) or in the safe state, or a gap in the seqs, is refused.
//! * `--csv FILE`: a trajectory with a header line naming at least the columns `t`, `x`,
//!   `theta1`, `theta2` and `u`, in any order, others ignored (the CSV of `controller simulate
//!   --csv` and the plant's `plant-trajectory.csv` both qualify): `t` in s at a constant step,
//!   `x` in m, the angles in rad from upright, `u` the commanded cart acceleration (m/s^2) held
//!   from that row to the next. With no flags to read, a cart within 1 mm of the rail's end
//!   (0.5 m) is on the end stop and a `|u|` at the actuator limit (15 m/s^2) is saturated.
//!
//! The angles are unwrapped (a jump of more than pi between samples is a turn), then checked:
//! long enough, finite, the rods and the cart moving, the encoders fine enough. What
//! identification finds is written with the keys of the parameter file, each with its standard
//! error in a comment, and the fits' residuals at the top.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, anyhow, bail};
use bus_types::StateFlags;
use plant::Params;
use plant::runtime::output::OutputFile;

use crate::identify::{self, Identified, Recording};

/// Arguments of `controller identify`.
#[derive(Debug, Clone, clap::Args)]
pub struct IdentifyArgs {
    /// The plant's recording of a calibration run (`plant run --record FILE`).
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present = "csv",
        conflicts_with = "csv"
    )]
    pub recording: Option<PathBuf>,
    /// A trajectory CSV with the columns t, x, theta1, theta2, u (`controller simulate --csv`).
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Write the identified model here (a parameter file: `--model FILE`, `--params FILE`).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// The largest angle step accepted, rad: an encoder of 1024 counts per turn. Measured on a rig
/// with friction and a 12 ms drive (20 s of `controller excite`, lockstep): with 1024 counts
/// `l1`, `l2` and the four ratios came within 0.7 % of the truth, with 512 counts 4-7 % off.
pub const MAX_ANGLE_STEP: f64 = std::f64::consts::TAU / 1024.0;
/// The largest cart step accepted, m.
pub const MAX_CART_STEP: f64 = 1e-3;
/// The smallest peak-to-peak motion of each rod, rad, and of the cart, m.
pub const MIN_ANGLE_SWING: f64 = 0.05;
pub const MIN_CART_TRAVEL: f64 = 0.005;
/// A CSV's cart within this of the rail's end is on the end stop, m.
const END_STOP_MARGIN: f64 = 1e-3;

/// A calibration run's samples, as read (angles not yet unwrapped).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Samples {
    pub dt: f64,
    pub x: Vec<f64>,
    pub th1: Vec<f64>,
    pub th2: Vec<f64>,
    pub u: Vec<f64>,
}

/// Reads the plant's recording at `path` (see the module docs).
pub fn read_recording(path: &Path) -> anyhow::Result<Samples> {
    let rec = plant::recording::Recording::read(path)?;
    let name = path.display();
    let states: Vec<_> = rec.states().copied().collect();
    let dt = rec.header.period_s;
    if !(dt.is_finite() && dt > 0.0) {
        bail!("{name}: the header's period {dt} s is not a positive number");
    }
    let mut s = Samples {
        dt,
        ..Samples::default()
    };
    for pair in states.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if b.seq != a.seq + 1 {
            bail!("{name}: the states jump from seq {} to {}", a.seq, b.seq);
        }
        let t = a.plant_time_s;
        for (flag, what) in [
            (StateFlags::RAIL_END_STOP, "the cart is on the end stop"),
            (StateFlags::ACTUATOR_SATURATED, "the command is saturated"),
            (StateFlags::SAFE_STATE, "the plant is in its safe state"),
        ] {
            if (a.flags | b.flags) & flag != 0 {
                bail!(
                    "{name}: {what} at seq {} (t = {t:.3} s): the recording cannot identify the rig; record a run that stays clear of it",
                    b.seq
                );
            }
        }
        s.x.push(a.x[0]);
        s.th1.push(a.x[2]);
        s.th2.push(a.x[4]);
        s.u.push(b.u_applied);
    }
    Ok(s)
}

/// Reads a trajectory CSV at `path` (see the module docs).
pub fn read_csv(path: &Path) -> anyhow::Result<Samples> {
    let name = path.display();
    let text = plant::input_file::read_to_string(path, plant::input_file::DATA_LIMIT)
        .map_err(|e| anyhow!("cannot read {name}: {e}"))?;
    let mut lines = text.lines().enumerate();
    let header = lines.next().map_or("", |(_, l)| l);
    let columns: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut at = [0usize; 5];
    for (slot, want) in at.iter_mut().zip(["t", "x", "theta1", "theta2", "u"]) {
        *slot = columns.iter().position(|c| *c == want).ok_or_else(|| {
            anyhow!("{name}:1: no column {want:?} in the header (needs t, x, theta1, theta2, u)")
        })?;
    }
    let mut t = Vec::new();
    let mut s = Samples::default();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut v = [0.0f64; 5];
        for (value, (&col, what)) in v
            .iter_mut()
            .zip(at.iter().zip(["t", "x", "theta1", "theta2", "u"]))
        {
            let field = fields
                .get(col)
                .ok_or_else(|| anyhow!("{name}:{}: no {what} field", i + 1))?;
            *value = field
                .parse()
                .map_err(|e| anyhow!("{name}:{}: {what} {field:?}: {e}", i + 1))?;
            if !value.is_finite() {
                bail!("{name}:{}: {what} is {field}, not a finite number", i + 1);
            }
        }
        t.push(v[0]);
        s.x.push(v[1]);
        s.th1.push(v[2]);
        s.th2.push(v[3]);
        s.u.push(v[4]);
    }
    s.dt = uniform_step(&t).map_err(|why| anyhow!("{name}: {why}"))?;
    let limits = plant::Limits::default();
    if let Some(k) =
        s.x.iter()
            .position(|x| x.abs() >= limits.rail_half_length - END_STOP_MARGIN)
    {
        bail!(
            "{name}:{}: the cart is on the end stop (x = {}): the recording cannot identify the rig; record a run that stays clear of it",
            k + 2,
            s.x[k]
        );
    }
    if let Some(k) = s.u.iter().position(|u| u.abs() >= limits.u_max) {
        bail!(
            "{name}:{}: the command is saturated (u = {}, the actuator's limit is {} m/s^2): the recording cannot identify the rig",
            k + 2,
            s.u[k],
            limits.u_max
        );
    }
    Ok(s)
}

/// The constant step of the times `t`, or why there is none.
fn uniform_step(t: &[f64]) -> Result<f64, String> {
    if t.len() < 2 {
        return Err(format!("{} rows: too short to identify anything", t.len()));
    }
    let dt = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    if dt.is_nan() || dt <= 0.0 {
        return Err("t does not increase".to_owned());
    }
    match t
        .windows(2)
        .position(|w| ((w[1] - w[0]) - dt).abs() > 0.01 * dt)
    {
        Some(k) => Err(format!(
            "t steps by {} s at line {}, not the run's constant {dt} s",
            t[k + 1] - t[k],
            k + 3
        )),
        None => Ok(dt),
    }
}

/// `angles` made continuous: a jump of more than pi between samples is a turn.
pub fn unwrap(angles: &mut [f64]) {
    let mut offset = 0.0;
    let mut last = match angles.first() {
        Some(&a) => a,
        None => return,
    };
    for a in angles.iter_mut() {
        let raw = *a;
        let step = raw - last;
        offset -= std::f64::consts::TAU * (step / std::f64::consts::TAU).round();
        last = raw;
        *a = raw + offset;
    }
}

/// Refuses samples that cannot identify the rig: too short, a rod or the cart not moving, an
/// encoder too coarse. The message says which and by how much.
pub fn check(s: &Samples) -> anyhow::Result<()> {
    let seconds = s.x.len() as f64 * s.dt;
    if seconds < identify::MIN_SECONDS {
        bail!(
            "the recording is {seconds:.2} s long: too short, identification needs at least {} s",
            identify::MIN_SECONDS
        );
    }
    let motion = [
        ("theta1", &s.th1, MIN_ANGLE_SWING, MAX_ANGLE_STEP, "rad"),
        ("theta2", &s.th2, MIN_ANGLE_SWING, MAX_ANGLE_STEP, "rad"),
        ("x", &s.x, MIN_CART_TRAVEL, MAX_CART_STEP, "m"),
    ];
    for (what, v, min_swing, max_step, unit) in motion {
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &a| {
                (l.min(a), h.max(a))
            });
        if hi - lo < min_swing {
            bail!(
                "{what} moves only {:.4} {unit} peak to peak: not excited enough to identify (needs {min_swing} {unit}; run `controller excite`)",
                hi - lo
            );
        }
        let step = v
            .windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .filter(|d| *d > 0.0)
            .fold(f64::INFINITY, f64::min);
        // A whole count, give or take the rounding of the counts times their size.
        if step > max_step * (1.0 + 1e-6) {
            bail!(
                "{what}'s encoder is too coarse: it moves in steps of {step:.3e} {unit} (needs {max_step:.3e} {unit} or finer)"
            );
        }
    }
    Ok(())
}

/// Identifies the rig from `s` (angles unwrapped here, then [`check`]ed).
pub fn identify_samples(mut s: Samples) -> anyhow::Result<Identified> {
    unwrap(&mut s.th1);
    unwrap(&mut s.th2);
    check(&s)?;
    Ok(identify::identify(&Recording {
        dt: s.dt,
        x: &s.x,
        th1: &s.th1,
        th2: &s.th2,
        u: &s.u,
    })?)
}

/// What each key of the model file is, beside its standard error.
fn note(key: &str) -> &'static str {
    match key {
        "m0" => "Table 1's: the cart's mass never enters (the input is its acceleration)",
        "g" => "Table 1's: assumed, not fitted",
        "m1" | "m2" | "m3" => "the masses' ratios are fitted; their total is Table 1's",
        _ => "",
    }
}

/// The model file: the keys of the parameter file with their standard errors and the fits'
/// residuals, loadable by `--model` and `--params` (values clamped into their ranges, which
/// a comment says).
pub fn model_file(id: &Identified, source: &str) -> String {
    let se = identify::std_errors(id);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# The rig as identified by `controller identify` from {source}."
    );
    let _ = writeln!(
        out,
        "# Fit residuals (RMS): the cart's position {:.3e} m (the drive's output error); the rods' equations {:.3e} and {:.3e} m/s^2 (rod 1's and rod 2's rows).",
        id.cart_residual_m, id.row_residuals[0], id.row_residuals[1]
    );
    let _ = writeln!(
        out,
        "# Each value: its standard error from the fits, carried to first order through the formulas."
    );
    for (((key, lower, upper, unit), value), err) in
        Params::RANGES.into_iter().zip(id.params.values()).zip(se)
    {
        let clamped = value.clamp(lower, upper);
        let mut comment = if key == "m0" || key == "g" {
            String::new()
        } else {
            format!("+- {err:.2e}{unit}")
        };
        if clamped != value {
            let _ = write!(
                comment,
                " (fit {value:.4e}, clamped into [{lower}, {upper}])"
            );
        }
        let extra = note(key);
        let sep = if comment.is_empty() || extra.is_empty() {
            ""
        } else {
            "; "
        };
        let _ = writeln!(
            out,
            "{key} = {clamped}  # {}{sep}{extra}",
            comment.trim_start()
        );
    }
    out
}

/// `truth` at the scale identification returns (module docs of [`identify`]): the masses and
/// the joints' friction scaled so that `m1 + m2 + m3` is Table 1's, which moves the rods the
/// same.
pub fn at_identified_scale(truth: &Params) -> Params {
    let t = Params::TABLE_1;
    let k = (t.m1 + t.m2 + t.m3) / (truth.m1 + truth.m2 + truth.m3);
    Params {
        m1: truth.m1 * k,
        m2: truth.m2 * k,
        m3: truth.m3 * k,
        joint1_viscous: truth.joint1_viscous * k,
        joint2_viscous: truth.joint2_viscous * k,
        joint1_coulomb: truth.joint1_coulomb * k,
        joint2_coulomb: truth.joint2_coulomb * k,
        ..*truth
    }
}

/// A short table of the identified values, their errors and (when known) the truth, its
/// masses and friction [`at_identified_scale`].
pub fn table(id: &Identified, truth: Option<&Params>) -> String {
    let se = identify::std_errors(id);
    let truth = truth.map(at_identified_scale);
    let truth = truth.as_ref();
    let mut out = format!(
        "{:<15} {:>12} {:>11}{}\n",
        "key",
        "identified",
        "std error",
        if truth.is_some() {
            "        truth   error"
        } else {
            ""
        }
    );
    for (i, key) in Params::KEYS.into_iter().enumerate() {
        if key == "m0" || key == "g" {
            continue;
        }
        let v = id.params.values()[i];
        let _ = write!(out, "{key:<15} {v:>12.5} {:>11.2e}", se[i]);
        if let Some(t) = truth {
            let t = t.values()[i];
            let rel = if t != 0.0 {
                format!("{:+.1} %", 100.0 * (v - t) / t)
            } else {
                "-".to_owned()
            };
            let _ = write!(out, " {t:>12.5} {rel:>7}");
        }
        out.push('\n');
    }
    // What the rods' fit actually fixes (the masses above follow from these).
    let ratio = |p: &Params| {
        let c = p.coefficients();
        [c.a / c.p1, c.b / c.p1, c.b / c.p2, c.d / c.p2]
    };
    let truth_ratios = truth.map(ratio);
    for (j, name) in ["a/p1", "b/p1", "b/p2", "d/p2"].into_iter().enumerate() {
        let e = id.ratios[j];
        let _ = write!(out, "{name:<15} {:>12.5} {:>11.2e}", e.value, e.std_error);
        if let Some(t) = truth_ratios {
            let _ = write!(
                out,
                " {:>12.5} {:>7}",
                t[j],
                format!("{:+.1} %", 100.0 * (e.value - t[j]) / t[j])
            );
        }
        out.push('\n');
    }
    let _ = write!(
        out,
        "residuals: cart {:.3e} m, rod rows {:.3e} {:.3e} m/s^2 (RMS)",
        id.cart_residual_m, id.row_residuals[0], id.row_residuals[1]
    );
    if truth.is_some() {
        out += "\n(truth: masses and friction scaled to Table 1's m1 + m2 + m3, as identified; any scale moves the rods alike)";
    }
    out
}

/// Prints `text` and a newline on stdout; a closed stdout (`| head`) is not an error here.
fn say(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = std::io::Write::write_all(&mut out, text.as_bytes())
        .and_then(|()| std::io::Write::write_all(&mut out, b"\n"));
}

/// Runs `controller identify`: exit 0 with the model written, 1 when it could not be written
/// at the end, 2 on bad input (refused before or instead of the fit).
pub fn run(args: IdentifyArgs) -> anyhow::Result<ExitCode> {
    // Before the work: an output that cannot be written is refused now.
    let out = args
        .out
        .as_deref()
        .map(|p| OutputFile::create(p).with_context(|| format!("--out {}", p.display())))
        .transpose()?;
    let (samples, source) = match (&args.recording, &args.csv) {
        (Some(p), _) => (read_recording(p)?, p),
        (None, Some(p)) => (read_csv(p)?, p),
        (None, None) => bail!("give --recording FILE or --csv FILE"),
    };
    let id = identify_samples(samples).with_context(|| source.display().to_string())?;
    say(&table(&id, None));
    let Some(out) = out else {
        return Ok(ExitCode::SUCCESS);
    };
    let text = model_file(&id, &source.display().to_string());
    let path = out.path().to_owned();
    match out.write(|w| std::io::Write::write_all(w, text.as_bytes())) {
        Ok(()) => {
            say(&format!("wrote {}", path.display()));
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("controller: error: {e}");
            Ok(ExitCode::from(1))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwrapping_makes_turns_continuous() {
        let pi = std::f64::consts::PI;
        let mut a = [pi - 0.1, -pi + 0.1, -pi + 0.3, pi - 0.05];
        unwrap(&mut a);
        let want = [pi - 0.1, pi + 0.1, pi + 0.3, pi - 0.05];
        for (a, w) in a.iter().zip(want) {
            assert!((a - w).abs() < 1e-12, "{a} {w}");
        }
    }

    fn swinging(n: usize, angle_step: f64) -> Samples {
        let dt = 0.001;
        let q = |v: f64| plant::faults::quantize(v, angle_step);
        Samples {
            dt,
            x: (0..n).map(|k| 0.05 * (k as f64 * dt * 3.0).sin()).collect(),
            th1: (0..n)
                .map(|k| q(3.0 + 0.3 * (k as f64 * dt * 5.0).sin()))
                .collect(),
            th2: (0..n)
                .map(|k| q(3.0 + 0.3 * (k as f64 * dt * 7.0).cos()))
                .collect(),
            u: vec![0.0; n],
        }
    }

    #[test]
    fn short_still_or_coarse_samples_are_refused_naming_why() {
        let e = |s: &Samples| check(s).unwrap_err().to_string();
        assert!(check(&swinging(10_000, 0.0)).is_ok());
        assert!(e(&swinging(1000, 0.0)).contains("too short"));
        let mut still = swinging(10_000, 0.0);
        still.th2.iter_mut().for_each(|a| *a = 3.1);
        assert!(e(&still).contains("theta2 moves only"), "{}", e(&still));
        let coarse = swinging(10_000, std::f64::consts::TAU / 256.0);
        assert!(e(&coarse).contains("too coarse"), "{}", e(&coarse));
        assert!(check(&swinging(10_000, std::f64::consts::TAU / 4096.0)).is_ok());
    }

    #[test]
    fn csv_steps_must_be_constant() {
        assert_eq!(uniform_step(&[0.0, 0.001, 0.002]), Ok(0.001));
        assert!(uniform_step(&[0.0, 0.001, 0.003]).is_err());
        assert!(uniform_step(&[0.0]).is_err());
        assert!(uniform_step(&[0.0, 0.0]).is_err());
    }
}
