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
}

fn main() -> std::process::ExitCode {
    let cli: Cli = plant::runtime::flags::parse("controller");
    let result = match cli.command {
        Cmd::Simulate(args) => controller::simulate_cli::run(args),
        Cmd::Run(args) => controller::runner::run(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("controller: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
