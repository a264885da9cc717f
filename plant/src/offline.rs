//! `plant simulate`: offline open-loop integration of an input file.
//!
//! `u.csv` has the header `t,u`; `u` is held from each `t` to the next (zero-order hold).
//! `traj.csv` (header `t,x,x_dot,theta1,theta1_dot,theta2,theta2_dot,u_delivered`) gets one row
//! per input time holding the state at that time, then a last row at the end of the last step
//! (the last input's `t` plus one `--dt`). `u_delivered` is the cart acceleration the actuator
//! delivers at `t`, m/s^2: its lag state behind `actuator_tau` and `actuator_gain`, and for an
//! ideal actuator the input held up to `t` (0 in the first row).
//! `--backend rapier` integrates the same input on the rapier multibody instead of our
//! equations, for comparing the two engines (neither has a rail or an actuator limit here);
//! rapier models neither joint friction nor the actuator's lag and gain, so parameters with
//! them are refused up front.
//!
//! `u.csv` is read from a regular file of at most [`DATA_LIMIT`](crate::input_file::DATA_LIMIT)
//! bytes (64 MiB); `|u|` is at most [`U_LIMIT`] (1e4 m/s^2). Exit 2: bad input, refused before
//! anything is integrated. Exit 1: the state
//! stopped being finite (an input, a `--dt` or parameters beyond what the integrator follows);
//! the error names the step, `traj.csv` holds the rows before it and no non-finite row.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::backend::BackendKind;
use crate::model::{Model, Params, StateVector};
use crate::rapier_plant::{self, DEFAULT_ENGINE_SUBSTEPS, RapierPlant};
use crate::runtime::output::OutputFile;
use crate::simulator::{DEFAULT_DT, DEFAULT_SUBSTEPS, Limits, Simulator};

/// Arguments of `plant simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Initial state "x,x_dot,theta1,theta1_dot,theta2,theta2_dot" (SI units, angles from upright;
    /// |x| <= 0.5 m (on the rail), |x_dot| <= 10 m/s, |theta| <= 1000 rad,
    /// |theta_dot| <= 100 rad/s).
    #[arg(long, allow_hyphen_values = true)]
    pub init: String,
    /// Input file with header `t,u` (u in m/s^2, held from each t to the next).
    #[arg(long)]
    pub input: PathBuf,
    /// Output trajectory CSV.
    #[arg(long)]
    pub out: PathBuf,
    /// Plant parameters (TOML with any of m0, m1, l1, m2, l2, m3, g, joint1_viscous,
    /// joint2_viscous, joint1_coulomb, joint2_coulomb, actuator_tau, actuator_gain; Table 1,
    /// no friction and an ideal actuator otherwise).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Integration period [1e-6, 0.1] s: the step between the time grid's points inside each
    /// input interval.
    #[arg(long, default_value_t = DEFAULT_DT, value_parser = crate::runtime::flags::within(1e-6, 0.1))]
    pub dt: f64,
    /// RK4 sub-steps per period [1, 1000] (`--backend sim`; `--backend rapier` takes engine
    /// steps per period, default 8).
    #[arg(long, value_parser = crate::runtime::flags::within(1u32, 1000))]
    pub substeps: Option<u32>,
    /// The engine that integrates.
    #[arg(long, value_enum, default_value_t = BackendKind::Sim)]
    pub backend: BackendKind,
}

/// A bad input, reported in one line naming the file and line.
#[derive(Debug, thiserror::Error)]
#[error("{file}:{line}: {message}")]
pub struct InputError {
    pub file: String,
    pub line: usize,
    pub message: String,
}

/// One input sample: `u` from time `t` on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputSample {
    pub t: f64,
    pub u: f64,
}

/// Runs `plant simulate`; exit code 2 on bad input, 1 when the state stops being finite or the
/// trajectory cannot be written.
pub fn run(args: SimulateArgs) -> anyhow::Result<ExitCode> {
    match simulate_files(&args) {
        Ok(code) => Ok(code),
        Err(message) => {
            eprintln!("plant simulate: {message}");
            Ok(ExitCode::from(2))
        }
    }
}

/// Most integration steps one `plant simulate` takes (about a minute of computing).
pub const MAX_STEPS: u64 = 100_000_000;

fn simulate_files(args: &SimulateArgs) -> Result<ExitCode, String> {
    if !(args.dt.is_finite() && args.dt > 0.0) {
        return Err(format!(
            "--dt {} must be a positive number of seconds",
            args.dt
        ));
    }
    let substeps = args.substeps.unwrap_or(match args.backend {
        BackendKind::Sim => DEFAULT_SUBSTEPS,
        BackendKind::Rapier => DEFAULT_ENGINE_SUBSTEPS,
    });
    if substeps == 0 {
        return Err("--substeps must be at least 1".to_owned());
    }
    let init = parse_init(&args.init)?;
    let params = match &args.params {
        Some(path) => Params::from_file(path).map_err(|e| e.to_string())?,
        None => Params::TABLE_1,
    };
    if args.backend == BackendKind::Rapier {
        rapier_plant::check_params(&params)?;
    }
    // Opened before the input is read and integrated, so a bad --out is refused first.
    let out =
        OutputFile::create(&args.out).map_err(|e| format!("--out {}: {e}", args.out.display()))?;
    let text = crate::input_file::read_to_string(&args.input, crate::input_file::DATA_LIMIT)
        .map_err(|e| format!("{}: cannot read: {e}", args.input.display()))?;
    let input = parse_input(&text, &args.input).map_err(|e| e.to_string())?;
    let steps: u64 = (0..input.len()).map(|i| grid(&input, i, args.dt).0).sum();
    if steps > MAX_STEPS {
        return Err(format!(
            "{} at --dt {} is {steps} steps; at most {MAX_STEPS} (a coarser --dt, or a shorter input)",
            args.input.display(),
            args.dt
        ));
    }
    let rows = match args.backend {
        BackendKind::Sim => simulate(&Model::new(params), init, &input, args.dt, substeps),
        BackendKind::Rapier => simulate_rapier(params, init, &input, args.dt, substeps),
    };
    Ok(write_rows(out, rows))
}

/// Writes the trajectory, or the finite rows before a divergence (they show how the run got
/// there); exit 1 when it diverged or cannot be written.
fn write_rows(out: OutputFile, rows: Result<Vec<Row>, Diverged>) -> ExitCode {
    let (rows, diverged) = match rows {
        Ok(rows) => (rows, None),
        Err(mut d) => (std::mem::take(&mut d.rows), Some(d)),
    };
    let path = out.path().display().to_string();
    if let Err(e) = out.write(|w| write_trajectory(w, &rows)) {
        eprintln!("plant simulate: {e}");
        return ExitCode::from(1);
    }
    match diverged {
        None => ExitCode::SUCCESS,
        Some(d) => {
            eprintln!("plant simulate: {d}; the trajectory up to then is in {path}");
            ExitCode::from(1)
        }
    }
}

/// Parses `--init` exactly as `plant run` does (numbers, `pi`, `-pi`, `pi/N`).
pub fn parse_init(text: &str) -> Result<StateVector, String> {
    crate::runner::parse_init(text)
        .map(|v| StateVector::from_row_slice(&v))
        .map_err(|e| e.to_string())
}

/// Largest cart acceleration an input may ask for, m/s^2 (about 1000 g, far beyond any drive).
pub const U_LIMIT: f64 = 1e4;

/// Parses an input file: header `t,u`, then finite rows with strictly increasing `t` and
/// `|u| <=` [`U_LIMIT`].
pub fn parse_input(text: &str, path: &Path) -> Result<Vec<InputSample>, InputError> {
    let file = path.display().to_string();
    let error = |line: usize, message: String| InputError {
        file: file.clone(),
        line,
        message,
    };
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
    match lines.next() {
        Some((_, header)) if header.replace(' ', "") == "t,u" => {}
        Some((n, header)) => {
            return Err(error(
                n,
                format!("header must be \"t,u\", found {header:?}"),
            ));
        }
        None => {
            return Err(error(
                1,
                "file is empty; expected the header \"t,u\"".to_owned(),
            ));
        }
    }
    let mut samples: Vec<InputSample> = Vec::new();
    for (n, line) in lines {
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != 2 {
            return Err(error(
                n,
                format!("expected 2 fields t,u, found {}", fields.len()),
            ));
        }
        let number = |name: &str, s: &str| {
            s.parse::<f64>()
                .map_err(|_| error(n, format!("{name} = {s:?} is not a number")))
                .and_then(|v| {
                    if v.is_finite() {
                        Ok(v)
                    } else {
                        Err(error(n, format!("{name} = {s} is not finite")))
                    }
                })
        };
        let sample = InputSample {
            t: number("t", fields[0])?,
            u: number("u", fields[1])?,
        };
        if sample.u.abs() > U_LIMIT {
            return Err(error(
                n,
                format!("u = {s} is beyond +-{U_LIMIT} m/s^2", s = fields[1]),
            ));
        }
        if let Some(last) = samples.last()
            && sample.t <= last.t
        {
            return Err(error(
                n,
                format!(
                    "t = {} does not increase (previous t = {})",
                    sample.t, last.t
                ),
            ));
        }
        samples.push(sample);
    }
    if samples.is_empty() {
        return Err(error(1, "no input rows after the header".to_owned()));
    }
    Ok(samples)
}

/// One row of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub t: f64,
    pub x: StateVector,
    /// The delivered cart acceleration at `t`, m/s^2 (the actuator's lag state; for an ideal
    /// actuator the input held up to `t`, 0 at the start).
    pub u_delivered: f64,
}

/// The state stopped being finite: where, and the rows before it (all finite).
#[derive(Debug, thiserror::Error)]
#[error(
    "the state is not finite after step {step} (t = {t} s): the input, --dt or the parameters \
     are beyond what the integrator follows"
)]
pub struct Diverged {
    /// The first step whose result is not finite, counted from 1.
    pub step: u64,
    /// The time at its end, s.
    pub t: f64,
    /// The rows before it.
    pub rows: Vec<Row>,
}

/// Fails with the rows so far when the state `x` or the delivered `u` after a step (its number
/// and end time `at`) is not finite.
fn check_finite(
    x: &StateVector,
    delivered: f64,
    at: (u64, f64),
    rows: &mut Vec<Row>,
) -> Result<(), Diverged> {
    if delivered.is_finite() && x.iter().all(|v| v.is_finite()) {
        return Ok(());
    }
    Err(Diverged {
        step: at.0,
        t: at.1,
        rows: std::mem::take(rows),
    })
}

/// The steps across input interval `i`: whole steps of `dt` where they fit, one shorter step
/// for the remainder; the last input is held for one `dt`. Returns their count and length.
fn grid(input: &[InputSample], i: usize, dt: f64) -> (u64, f64) {
    let span = input.get(i + 1).map_or(dt, |next| next.t - input[i].t);
    let steps = (span / dt - 1e-9).ceil().max(1.0) as u64;
    (steps, span / steps as f64)
}

/// No rail and no actuator limit: the input is integrated as it is.
const UNLIMITED: Limits = Limits {
    rail_half_length: f64::INFINITY,
    u_max: f64::INFINITY,
};

/// Integrates `input` from `init` at the first input time, through the actuator's lag and gain
/// when the model's parameters have them. Returns a row at every input time and at the end of
/// the last step, or [`Diverged`] at the first step whose state is not finite. Each interval
/// `[t_i, t_i+1)` is crossed in steps of at most `dt`; the last input is held for one `dt`.
pub fn simulate(
    model: &Model,
    init: StateVector,
    input: &[InputSample],
    dt: f64,
    substeps: u32,
) -> Result<Vec<Row>, Diverged> {
    // The simulator without limits: an ideal actuator is then the plain RK4 step, bit for bit.
    let mut sim = Simulator::new(*model, UNLIMITED, substeps, init);
    let mut rows = Vec::with_capacity(input.len() + 1);
    let row = |t: f64, sim: &Simulator| Row {
        t,
        x: *sim.state(),
        u_delivered: sim.delivered(),
    };
    let mut step = 0;
    for (i, sample) in input.iter().enumerate() {
        rows.push(row(sample.t, &sim));
        let (steps, h) = grid(input, i, dt);
        for j in 1..=steps {
            sim.step(sample.u, h);
            step += 1;
            let at = (step, sample.t + j as f64 * h);
            check_finite(sim.state(), sim.delivered(), at, &mut rows)?;
        }
    }
    let last = input.last().expect("input is not empty");
    rows.push(row(last.t + dt, &sim));
    Ok(rows)
}

/// [`simulate`] on the rapier multibody, `substeps` engine steps per step, with no rail and no
/// actuator limit (as the RK4 path). Rapier has no actuator lag: `u_delivered` is the input
/// held up to each row.
pub fn simulate_rapier(
    params: Params,
    init: StateVector,
    input: &[InputSample],
    dt: f64,
    substeps: u32,
) -> Result<Vec<Row>, Diverged> {
    let mut plant = RapierPlant::with_substeps(params, UNLIMITED, substeps, init);
    let mut rows = Vec::with_capacity(input.len() + 1);
    let mut delivered = 0.0;
    let mut step = 0;
    for (i, sample) in input.iter().enumerate() {
        rows.push(Row {
            t: sample.t,
            x: *plant.state(),
            u_delivered: delivered,
        });
        // The same time grid as `simulate`.
        let (steps, h) = grid(input, i, dt);
        for j in 1..=steps {
            plant.step(sample.u, h);
            step += 1;
            let at = (step, sample.t + j as f64 * h);
            check_finite(plant.state(), sample.u, at, &mut rows)?;
        }
        delivered = sample.u;
    }
    let last = input.last().expect("input is not empty");
    rows.push(Row {
        t: last.t + dt,
        x: *plant.state(),
        u_delivered: delivered,
    });
    Ok(rows)
}

/// The header of the trajectory CSV.
pub const TRAJECTORY_HEADER: &str = "t,x,x_dot,theta1,theta1_dot,theta2,theta2_dot,u_delivered";

fn write_trajectory(out: &mut impl std::io::Write, rows: &[Row]) -> std::io::Result<()> {
    let mut text = String::from(TRAJECTORY_HEADER);
    text.push('\n');
    for r in rows {
        let _ = write!(text, "{}", r.t);
        for v in r.x.iter() {
            let _ = write!(text, ",{v}");
        }
        let _ = writeln!(text, ",{}", r.u_delivered);
    }
    out.write_all(text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<InputSample>, InputError> {
        parse_input(text, Path::new("u.csv"))
    }

    #[test]
    fn input_errors_name_file_and_line() {
        assert_eq!(
            parse("x,y\n0,1\n").unwrap_err().to_string(),
            "u.csv:1: header must be \"t,u\", found \"x,y\""
        );
        assert_eq!(parse("t,u\n0,1\n0.1,NaN\n").unwrap_err().line, 3);
        assert!(
            parse("t,u\n0,1\n0.1,abc\n")
                .unwrap_err()
                .message
                .contains("not a number")
        );
        let e = parse("t,u\n0,1\n0.2,0\n0.1,0\n").unwrap_err();
        assert_eq!((e.line, e.message.contains("does not increase")), (4, true));
        assert_eq!(parse("t,u\n0,1,2\n").unwrap_err().line, 2);
        assert!(parse("t,u\n").is_err());
        assert!(parse("").is_err());
    }

    #[test]
    fn rows_are_at_input_times_plus_one_final_step() {
        let input = parse("t,u\n0,1\n0.0105,0\n0.02,-1\n").unwrap();
        let rows = simulate(&Model::default(), StateVector::zeros(), &input, 0.001, 1).unwrap();
        let times: Vec<f64> = rows.iter().map(|r| r.t).collect();
        assert_eq!(times, vec![0.0, 0.0105, 0.02, 0.021]);
        // u = 1 for 10.5 ms from rest: x = t^2 / 2 exactly (the cart is a double integrator).
        assert!((rows[1].x[0] - 0.5 * 0.0105f64.powi(2)).abs() < 1e-15);
        // An ideal actuator delivers the input held up to each row.
        let delivered: Vec<f64> = rows.iter().map(|r| r.u_delivered).collect();
        assert_eq!(delivered, vec![0.0, 1.0, 0.0, -1.0]);
    }

    #[test]
    fn an_ideal_actuator_integrates_exactly_as_the_plain_rk4_step() {
        use crate::integrator::integrate;
        let input = parse("t,u\n0,2\n0.3,-2\n0.7,0\n").unwrap();
        let model = Model::default();
        let start = StateVector::new(0.0, 0.0, 3.0, 0.0, 3.1, 0.0);
        let rows = simulate(&model, start, &input, 0.001, 4).unwrap();
        let mut s = start;
        for (i, sample) in input.iter().enumerate() {
            assert_eq!(rows[i].x, s, "row {i}");
            let span = input.get(i + 1).map_or(0.001, |n| n.t - sample.t);
            let steps = (span / 0.001 - 1e-9).ceil().max(1.0) as u64;
            for _ in 0..steps {
                s = integrate(&model, &s, sample.u, span / steps as f64, 4);
            }
        }
        assert_eq!(rows[input.len()].x, s);
    }

    #[test]
    fn a_lagging_actuator_delivers_the_first_order_step_response() {
        let params = Params {
            actuator_tau: 0.02,
            actuator_gain: 0.8,
            ..Params::TABLE_1
        };
        let input = parse("t,u\n0,2\n0.05,2\n0.1,0\n").unwrap();
        let rows = simulate(&Model::new(params), StateVector::zeros(), &input, 0.001, 4).unwrap();
        let step = |t: f64| 0.8 * 2.0 * (1.0 - (-t / 0.02f64).exp());
        assert_eq!(rows[0].u_delivered, 0.0);
        assert!((rows[1].u_delivered - step(0.05)).abs() < 1e-12);
        assert!((rows[2].u_delivered - step(0.1)).abs() < 1e-12);
        // Then u = 0 for one step: the lag decays from where it was.
        let decayed = step(0.1) * (-0.001 / 0.02f64).exp();
        assert!((rows[3].u_delivered - decayed).abs() < 1e-12);
    }

    #[test]
    fn the_csv_has_the_delivered_acceleration_last() {
        let dir = std::env::temp_dir().join(format!("offline-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("traj.csv");
        let input = parse("t,u\n0,1.5\n").unwrap();
        let rows = simulate(&Model::default(), StateVector::zeros(), &input, 0.001, 1).unwrap();
        OutputFile::create(&path)
            .unwrap()
            .write(|w| write_trajectory(w, &rows))
            .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], TRAJECTORY_HEADER);
        assert_eq!(lines.len(), 3);
        assert!(
            lines[1].ends_with(",0") && lines[2].ends_with(",1.5"),
            "{text}"
        );
        assert!(lines.iter().all(|l| l.split(',').count() == 8));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn init_is_parsed_and_checked() {
        assert_eq!(parse_init("0,0,3.5,0,-3.5,0").unwrap()[4], -3.5);
        assert!(parse_init("0,0,0").is_err());
        assert!(parse_init("0,0,0,0,0,inf").is_err());
    }
}
