//! The `controller` command line.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "controller",
    version,
    about = "Three-stage swing-up controller for the cart with a double inverted pendulum"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the closed loop in-process (plant simulator + controller), no bus.
    Simulate(controller::simulate_cli::Args),
    /// Run the controller process on the iceoryx2 bus.
    Run(controller::runner::RunArgs),
    /// A calibration run on the bus: small safe cart motions around hanging, then the run ends.
    Excite(controller::excite_cli::ExciteArgs),
    /// Identify the rig from a calibration recording or trajectory CSV; write its model file.
    Identify(controller::identify_cli::IdentifyArgs),
}

fn main() -> std::process::ExitCode {
    let cli: Cli = plant::runtime::flags::parse("controller");
    let result = match cli.command {
        Cmd::Simulate(args) => controller::simulate_cli::run(args),
        Cmd::Run(args) => controller::runner::run(args),
        Cmd::Excite(args) => controller::excite_cli::run(args),
        Cmd::Identify(args) => controller::identify_cli::run(args),
    };
    plant::runtime::flags::exit_code("controller", result)
}
