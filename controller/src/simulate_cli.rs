//! `controller simulate`: the in-process closed loop from hanging at rest.
//!
//! Prints a one-line summary, optionally writes the JSON summary and the trajectory CSV. Exit
//! code 0 when the run completed (whether or not it succeeded: `success` says that), 1 when an
//! output could not be written (the other one still is), 2 on bad input, a bad output path
//! included, refused before the run (one-line error).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use plant::Params;
use plant::faults::Encoders;
use plant::runtime::flags::within;
use plant::runtime::output::OutputFile;

use crate::Config;
use crate::closed_loop::{self, Kick, RunConfig, RunResult};

/// Arguments of `controller simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Controller preset: `default`, `paper`, or a preset file ending in `.toml`.
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// The rig as the controller believes it: a parameter file (the plant's keys, friction and
    /// drive included) that replaces the preset's model whole: a key it leaves out means what
    /// it means for the plant (Table 1, no friction, an ideal drive), not the preset's belief.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// The plant's true parameters: TOML with any of m0, m1, l1, m2, l2, m3, g (kg, m, m/s^2),
    /// joint1_viscous, joint2_viscous (N m s/rad), joint1_coulomb, joint2_coulomb (N m),
    /// actuator_tau (s), actuator_gain; default Table 1, no friction, an ideal actuator.
    #[arg(long, value_name = "FILE")]
    pub plant_params: Option<PathBuf>,
    /// Pure command delay [0, 1000] ms (rounded to whole control periods).
    #[arg(long, value_name = "MS", default_value_t = 0.0, value_parser = within(0.0, 1000.0))]
    pub delay_ms: f64,
    /// Standard deviation of the angle measurement noise [0, 1] rad.
    #[arg(long, value_name = "SD", default_value_t = 0.0, value_parser = within(0.0, 1.0))]
    pub noise_rad: f64,
    /// Measure positions only; the controller estimates the velocities.
    #[arg(long)]
    pub estimate_velocities: bool,
    /// Encoder counts: one count of the angle encoders, rad, and of the cart encoder, m (either
    /// 0 = exact); positions are read to the nearest count.
    #[arg(long, value_name = "ANGLE_RAD,CART_M", allow_hyphen_values = true)]
    pub quantize: Option<String>,
    /// The encoders measure positions only (implies --estimate-velocities).
    #[arg(long)]
    pub positions_only: bool,
    /// An impulse on a rod's rate: time s, rod (1 or 2), added rate rad/s.
    #[arg(long, value_name = "T,ROD,RATE")]
    pub kick: Option<String>,
    /// Seed of the noise generator.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
    /// Simulated time [0.001, 3600] s.
    #[arg(long, value_name = "S", default_value_t = 20.0, value_parser = within(0.001, 3600.0))]
    pub duration: f64,
    /// Write the summary as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write the trajectory as CSV.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
}

/// Parses `T,ROD,RATE`.
pub fn parse_kick(text: &str) -> anyhow::Result<Kick> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [t, rod, rate] = parts[..] else {
        bail!("--kick {text:?}: expected T,ROD,RATE (e.g. 12,2,2.0)");
    };
    let num = |name: &str, s: &str| -> anyhow::Result<f64> {
        let v: f64 = s
            .parse()
            .map_err(|_| anyhow::anyhow!("--kick {text:?}: {name} {s:?} is not a number"))?;
        if !v.is_finite() {
            bail!("--kick {text:?}: {name} must be finite");
        }
        Ok(v)
    };
    let t = num("time", t)?;
    if t < 0.0 {
        bail!("--kick {text:?}: time must be >= 0");
    }
    let rod = match rod {
        "1" => 1,
        "2" => 2,
        _ => bail!("--kick {text:?}: rod must be 1 or 2, not {rod:?}"),
    };
    Ok(Kick {
        t,
        rod,
        rate: num("rate", rate)?,
    })
}

/// Parses `ANGLE_RAD,CART_M` into the encoders' counts, refusing what `plant run --quantize`
/// refuses.
pub fn parse_quantize(text: &str, positions_only: bool) -> anyhow::Result<Encoders> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [angle, cart] = parts[..] else {
        bail!("--quantize {text:?}: expected ANGLE_RAD,CART_M (e.g. 0.0015,0.0001)");
    };
    let num = |s: &str| -> anyhow::Result<f64> {
        s.parse()
            .map_err(|_| anyhow::anyhow!("--quantize {text:?}: {s:?} is not a number"))
    };
    let encoders = Encoders {
        angle_step_rad: num(angle)?,
        cart_step_m: num(cart)?,
        positions_only,
    };
    encoders
        .validate()
        .map_err(|e| anyhow::anyhow!("--quantize {text:?}: {e}"))?;
    Ok(encoders)
}

/// Builds the run from the arguments, refusing bad input.
pub fn run_config(args: &Args) -> anyhow::Result<RunConfig> {
    let controller = Config::load_with_model(&args.preset, args.model.as_deref())?;
    let plant = match &args.plant_params {
        Some(path) => Params::from_file(path)?,
        None => Params::TABLE_1,
    };
    let encoders = match &args.quantize {
        Some(text) => parse_quantize(text, args.positions_only)?,
        None => Encoders {
            positions_only: args.positions_only,
            ..Encoders::default()
        },
    };
    let mut cfg = RunConfig::new(controller).with_delay_ms(args.delay_ms);
    cfg.plant = plant;
    cfg.noise_rad = args.noise_rad;
    cfg.estimate_velocities = args.estimate_velocities || args.positions_only;
    cfg.encoders = encoders;
    cfg.kick = args.kick.as_deref().map(parse_kick).transpose()?;
    if let (Some(kick), Some(text)) = (cfg.kick, &args.kick)
        && kick.t >= args.duration
    {
        // It would never fire: the run ends first.
        bail!(
            "--kick {text:?}: at {} s, not within the run (--duration {} s)",
            kick.t,
            args.duration
        );
    }
    cfg.seed = args.seed;
    cfg.duration_s = args.duration;
    cfg.record = args.csv.is_some();
    Ok(cfg)
}

/// Writes the trajectory CSV (`t,x,x_dot,theta1,theta1_dot,theta2,theta2_dot,u,stage`; angles
/// not wrapped, stage as its wire value).
pub fn write_csv(w: &mut impl Write, result: &RunResult) -> std::io::Result<()> {
    writeln!(w, "t,x,x_dot,theta1,theta1_dot,theta2,theta2_dot,u,stage")?;
    for r in &result.trajectory {
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{}",
            r.t, r.x[0], r.x[1], r.x[2], r.x[3], r.x[4], r.x[5], r.u, r.stage as u32
        )?;
    }
    Ok(())
}

/// Opens an output up front; the error names the flag, the path and the cause.
fn open_output(flag: &str, path: Option<&Path>) -> anyhow::Result<Option<OutputFile>> {
    path.map(|p| OutputFile::create(p).with_context(|| format!("{flag} {}", p.display())))
        .transpose()
}

/// Runs `controller simulate`: exit 0 when the run completed, 1 when an output could not be
/// written (the other is still written), 2 on bad input.
pub fn run(args: Args) -> anyhow::Result<std::process::ExitCode> {
    let cfg = run_config(&args)?;
    // Before the run: a bad --json or --csv is refused now, not after the simulation.
    let json = open_output("--json", args.json.as_deref())?;
    let csv = open_output("--csv", args.csv.as_deref())?;
    let result = closed_loop::run(&cfg)?;
    let s = &result.summary;
    let failures: Vec<_> = [
        json.map(|f| f.write(|w| plant::runtime::timing::write_json_to(w, s))),
        csv.map(|f| f.write(|w| write_csv(w, &result))),
    ]
    .into_iter()
    .flatten()
    .filter_map(Result::err)
    .collect();
    let upright = s
        .upright_time_s
        .map_or_else(|| "never".to_owned(), |t| format!("{t:.3} s"));
    println!(
        "success: {}  upright: {upright}  max |x|: {:.3} m  max |u|: {:.2} m/s^2  rail touched: {}  transitions: {}",
        s.success, s.max_abs_x_m, s.max_abs_u, s.rail_touched, s.transitions_total
    );
    for e in &failures {
        eprintln!("controller simulate: error: {e}");
    }
    Ok(if failures.is_empty() {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::from(1)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kick_parsing() {
        assert_eq!(
            parse_kick("12, 2, -2.5").unwrap(),
            Kick {
                t: 12.0,
                rod: 2,
                rate: -2.5
            }
        );
        for bad in ["1,3,2", "x,1,2", "1,1", "1,1,inf", "-1,1,2"] {
            let e = parse_kick(bad).unwrap_err().to_string();
            assert!(e.starts_with("--kick") && !e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn quantize_parsing() {
        assert_eq!(
            parse_quantize("0.0015, 0", true).unwrap(),
            Encoders {
                angle_step_rad: 0.0015,
                cart_step_m: 0.0,
                positions_only: true
            }
        );
        for (bad, field) in [
            ("0.001", "expected"),
            ("x,0", "not a number"),
            ("-0.001,0", "encoders.angle_step_rad"),
            ("0.9,0", "encoders.angle_step_rad"),
            ("0,nan", "encoders.cart_step_m"),
        ] {
            let e = parse_quantize(bad, false).unwrap_err().to_string();
            assert!(
                e.starts_with("--quantize") && e.contains(field) && !e.contains('\n'),
                "{e}"
            );
        }
    }

    #[test]
    fn positions_only_makes_the_controller_estimate() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            args: Args,
        }
        let cfg = run_config(
            &Cli::parse_from([
                "simulate",
                "--positions-only",
                "--quantize",
                "0.0015,0.0001",
            ])
            .args,
        )
        .unwrap();
        assert!(cfg.estimate_velocities && cfg.encoders.positions_only);
        assert_eq!(
            (cfg.encoders.angle_step_rad, cfg.encoders.cart_step_m),
            (0.0015, 0.0001)
        );
        let cfg = run_config(&Cli::parse_from(["simulate", "--positions-only"]).args).unwrap();
        assert!(cfg.estimate_velocities && cfg.encoders.positions_only);
        assert_eq!(cfg.encoders.angle_step_rad, 0.0);
    }
}
