//! `controller excite`: a calibration run's controller process on the bus. It speaks the bus
//! as `controller run` does (the same loop, flags and outputs), answering each state with the
//! excitation of [`crate::excite_run`] instead of the swing-up, for `--duration` s; then it
//! asks the plant to end the run. Record the run on the plant's side (`plant run --record
//! FILE`) and give the file to `controller identify`.

use std::process::ExitCode;

use plant::runtime::flags::within;

use crate::excite_run::{CART_LIMIT_M, ExciteRun};
use crate::runner::{self, ProcessArgs};

/// Arguments of `controller excite`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExciteArgs {
    /// Loop name: picks the bus services (`dip/<loop>/...`).
    #[arg(long = "loop", default_value = "default")]
    pub loop_name: String,
    /// Seconds of excitation from the first state, then the run is ended [1, 3600].
    #[arg(long, default_value_t = crate::excite::DEFAULT_DURATION_S, value_parser = within(1.0, 3600.0))]
    pub duration: f64,
    /// Largest command, m/s^2 (the excitation needs about 5) [0.1, 1000].
    #[arg(long, default_value_t = plant::Limits::default().u_max, value_parser = within(0.1, 1000.0))]
    pub u_max: f64,
    #[command(flatten)]
    pub process: ProcessArgs,
}

/// Runs `controller excite`: exit 0 when the excitation ran its duration (or the plant ended
/// the run first, or a signal stopped it), 1 when it stopped for safety or the run failed, 2
/// on bad flags or no plant.
pub fn run(args: ExciteArgs) -> anyhow::Result<ExitCode> {
    let loop_name = runner::loop_name(&args.loop_name)?;
    // The excitation needs positions only: a driver without velocities serves it.
    let flags = args.process.flags(&loop_name, true);
    let what = format!(
        "excitation for {} s, stops if |x| reaches {CART_LIMIT_M} m or a rod comes above the horizontal",
        args.duration
    );
    let summary = runner::serve(
        &flags,
        "excite",
        &what,
        ExciteRun::new(args.duration, args.u_max),
    )?;
    Ok(runner::exit_code(&summary))
}
