//! `plant run`: the plant process on the bus (placeholder until issue 4 lands).

/// Arguments of `plant run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {}

/// Runs `plant run`.
pub fn run(_args: RunArgs) -> anyhow::Result<std::process::ExitCode> {
    anyhow::bail!("plant run is not implemented yet")
}
