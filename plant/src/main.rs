//! The `plant` command line.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "plant",
    version,
    about = "Cart with a double inverted pendulum: simulator and plant process"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
#[allow(
    clippy::large_enum_variant,
    reason = "parsed once at start-up; `run`'s many flags are no cost"
)]
enum Cmd {
    /// Integrate an open-loop input file offline and write the trajectory.
    Simulate(plant::offline::SimulateArgs),
    /// Run the plant process on the iceoryx2 bus.
    Run(plant::runner::RunArgs),
    /// Feed a recording's states to a controller (lockstep) and compare its commands bit for bit.
    Replay(plant::replay::ReplayArgs),
    /// Summarise a recording, or convert it to CSV or MCAP.
    Recording(plant::replay::RecordingArgs),
}

fn main() -> std::process::ExitCode {
    let cli: Cli = plant::runtime::flags::parse("plant");
    let result = match cli.command {
        Cmd::Simulate(args) => plant::offline::run(args),
        Cmd::Run(args) => plant::runner::run(args),
        Cmd::Replay(args) => plant::replay::run(args),
        Cmd::Recording(args) => plant::replay::recording_command(args),
    };
    plant::runtime::flags::exit_code("plant", result)
}
