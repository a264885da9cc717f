//! `controller simulate`: the in-process closed loop (placeholder until issue 3 lands).

/// Arguments of `controller simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `controller simulate`.
pub fn run(_args: Args) -> anyhow::Result<std::process::ExitCode> {
    anyhow::bail!("controller simulate is not implemented yet")
}
