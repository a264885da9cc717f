//! `plant simulate`: offline open-loop integration of an input file.

/// Arguments of `plant simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {}

/// Runs `plant simulate`.
pub fn run(_args: SimulateArgs) -> anyhow::Result<std::process::ExitCode> {
    anyhow::bail!("not yet")
}
