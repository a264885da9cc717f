//! `controller run`: the controller process on the bus (placeholder until issue 4 lands).

/// Arguments of `controller run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {}

/// Runs `controller run`.
pub fn run(_args: RunArgs) -> anyhow::Result<std::process::ExitCode> {
    anyhow::bail!("controller run is not implemented yet")
}
