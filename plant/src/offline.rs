//! `plant simulate`: offline open-loop integration of an input file.
//!
//! `u.csv` has the header `t,u`; `u` is held from each `t` to the next (zero-order hold).
//! `traj.csv` gets one row per input time holding the state at that time, then a last row at
//! the end of the last step (the last input's `t` plus one `--dt`).
//! `--backend rapier` integrates the same input on the rapier multibody instead of our
//! equations, for comparing the two engines (neither has a rail or an actuator limit here).

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::backend::BackendKind;
use crate::integrator::integrate;
use crate::model::{Model, Params, StateVector};
use crate::rapier_plant::{DEFAULT_ENGINE_SUBSTEPS, RapierPlant};
use crate::simulator::{DEFAULT_DT, DEFAULT_SUBSTEPS, Limits};

/// Arguments of `plant simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Initial state "x,x_dot,theta1,theta1_dot,theta2,theta2_dot" (SI units, angles from upright).
    #[arg(long, allow_hyphen_values = true)]
    pub init: String,
    /// Input file with header `t,u` (u in m/s^2, held from each t to the next).
    #[arg(long)]
    pub input: PathBuf,
    /// Output trajectory CSV.
    #[arg(long)]
    pub out: PathBuf,
    /// Plant parameters (TOML with any of m0, m1, l1, m2, l2, m3, g; Table 1 otherwise).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Integration period, s: the step between the time grid's points inside each input interval.
    #[arg(long, default_value_t = DEFAULT_DT)]
    pub dt: f64,
    /// RK4 sub-steps per period (`--backend sim`; `--backend rapier` takes engine steps per
    /// period, default 8).
    #[arg(long)]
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

/// Runs `plant simulate`; exit code 2 on bad input.
pub fn run(args: SimulateArgs) -> anyhow::Result<ExitCode> {
    match simulate_files(&args) {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(message) => {
            eprintln!("plant simulate: {message}");
            Ok(ExitCode::from(2))
        }
    }
}

fn simulate_files(args: &SimulateArgs) -> Result<(), String> {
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
    let init = parse_init(&args.init).map_err(|e| format!("--init: {e}"))?;
    let params = match &args.params {
        Some(path) => Params::from_file(path).map_err(|e| e.to_string())?,
        None => Params::TABLE_1,
    };
    let text = std::fs::read_to_string(&args.input)
        .map_err(|e| format!("{}: cannot read: {e}", args.input.display()))?;
    let input = parse_input(&text, &args.input).map_err(|e| e.to_string())?;
    let rows = match args.backend {
        BackendKind::Sim => simulate(&Model::new(params), init, &input, args.dt, substeps),
        BackendKind::Rapier => simulate_rapier(params, init, &input, args.dt, substeps),
    };
    write_trajectory(&args.out, &rows)
        .map_err(|e| format!("{}: cannot write: {e}", args.out.display()))
}

/// Parses the six comma-separated numbers of `--init`.
pub fn parse_init(text: &str) -> Result<StateVector, String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| {
            let v = v.trim();
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("{v:?} is not a finite number"))
        })
        .collect::<Result<_, _>>()?;
    if values.len() != 6 {
        return Err(format!(
            "expected 6 values x,x_dot,theta1,theta1_dot,theta2,theta2_dot, got {}",
            values.len()
        ));
    }
    Ok(StateVector::from_column_slice(&values))
}

/// Parses an input file: header `t,u`, then finite rows with strictly increasing `t`.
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

/// Integrates `input` from `init` at the first input time. Returns `(t, state)` at every input
/// time and at the end of the last step. Each interval `[t_i, t_i+1)` is crossed in steps of at
/// most `dt`; the last input is held for one `dt`.
pub fn simulate(
    model: &Model,
    init: StateVector,
    input: &[InputSample],
    dt: f64,
    substeps: u32,
) -> Vec<(f64, StateVector)> {
    let mut rows = Vec::with_capacity(input.len() + 1);
    let mut state = init;
    for (i, sample) in input.iter().enumerate() {
        rows.push((sample.t, state));
        let span = input.get(i + 1).map_or(dt, |next| next.t - sample.t);
        // Whole steps of dt where they fit, one shorter step for the remainder.
        let steps = (span / dt - 1e-9).ceil().max(1.0) as u64;
        let h = span / steps as f64;
        for _ in 0..steps {
            state = integrate(model, &state, sample.u, h, substeps);
        }
    }
    let last = input.last().expect("input is not empty");
    let span_last = dt;
    rows.push((last.t + span_last, state));
    rows
}

/// [`simulate`] on the rapier multibody, `substeps` engine steps per step, with no rail and no
/// actuator limit (as the RK4 path).
pub fn simulate_rapier(
    params: Params,
    init: StateVector,
    input: &[InputSample],
    dt: f64,
    substeps: u32,
) -> Vec<(f64, StateVector)> {
    let unlimited = Limits {
        rail_half_length: f64::INFINITY,
        u_max: f64::INFINITY,
    };
    let mut plant = RapierPlant::with_substeps(params, unlimited, substeps, init);
    let mut rows = Vec::with_capacity(input.len() + 1);
    for (i, sample) in input.iter().enumerate() {
        rows.push((sample.t, *plant.state()));
        let span = input.get(i + 1).map_or(dt, |next| next.t - sample.t);
        // The same time grid as `simulate`.
        let steps = (span / dt - 1e-9).ceil().max(1.0) as u64;
        let h = span / steps as f64;
        for _ in 0..steps {
            plant.step(sample.u, h);
        }
    }
    let last = input.last().expect("input is not empty");
    rows.push((last.t + dt, *plant.state()));
    rows
}

fn write_trajectory(path: &Path, rows: &[(f64, StateVector)]) -> std::io::Result<()> {
    let mut text = String::from("t,x,x_dot,theta1,theta1_dot,theta2,theta2_dot\n");
    for (t, s) in rows {
        let _ = write!(text, "{t}");
        for v in s.iter() {
            let _ = write!(text, ",{v}");
        }
        text.push('\n');
    }
    let mut file = std::fs::File::create(path)?;
    file.write_all(text.as_bytes())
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
        let rows = simulate(&Model::default(), StateVector::zeros(), &input, 0.001, 1);
        let times: Vec<f64> = rows.iter().map(|r| r.0).collect();
        assert_eq!(times, vec![0.0, 0.0105, 0.02, 0.021]);
        // u = 1 for 10.5 ms from rest: x = t^2 / 2 exactly (the cart is a double integrator).
        assert!((rows[1].1[0] - 0.5 * 0.0105f64.powi(2)).abs() < 1e-15);
    }

    #[test]
    fn init_is_parsed_and_checked() {
        assert_eq!(parse_init("0,0,3.5,0,-3.5,0").unwrap()[4], -3.5);
        assert!(parse_init("0,0,0").is_err());
        assert!(parse_init("0,0,0,0,0,inf").is_err());
    }
}
