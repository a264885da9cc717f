//! Finding the workspace's binaries (`plant`, `controller`, `bench`) in the cargo profile
//! directory of the running executable, and building them there when asked to.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};

/// When the binaries are built before they are used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Build {
    /// `plant` and `controller` when missing or older than the running executable (a bench
    /// command); `BENCH_NO_BUILD` set skips the build if both exist.
    WhenStale,
    /// `plant`, `controller` and `bench` by cargo, which knows what is stale (a test
    /// executable, called once per process); `DIP_TESTS_NO_BUILD` set skips it.
    Always,
}

/// The workspace's binaries in one cargo profile directory.
#[derive(Debug, Clone)]
pub struct Binaries {
    /// The profile directory (`<target>/<profile>`).
    pub dir: PathBuf,
    pub plant: PathBuf,
    pub controller: PathBuf,
}

impl Binaries {
    /// The binaries next to the running executable, built first as `build` says.
    pub fn locate(build: Build) -> anyhow::Result<Self> {
        let dir = profile_dir()?;
        let found = Self {
            plant: dir.join("plant"),
            controller: dir.join("controller"),
            dir,
        };
        match build {
            Build::WhenStale => found.build_when_stale()?,
            Build::Always => {
                if std::env::var_os("DIP_TESTS_NO_BUILD").is_none() {
                    cargo_build(
                        &found.dir,
                        &["--quiet", "-p", "plant", "-p", "controller", "-p", "bench"],
                        &[&["--bins"], BENCH_FEATURES].concat(),
                    )?;
                }
            }
        }
        for path in [&found.plant, &found.controller] {
            if !path.exists() {
                bail!(
                    "{} not found; run `cargo build --workspace` (or `cargo test --workspace`)",
                    path.display()
                );
            }
        }
        Ok(found)
    }

    /// The path of the workspace binary `name` in this profile directory.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    fn build_when_stale(&self) -> anyhow::Result<()> {
        let this_time = std::env::current_exe()
            .ok()
            .and_then(|p| p.metadata().ok())
            .and_then(|m| m.modified().ok());
        let fresh = |p: &Path| {
            p.metadata()
                .ok()
                .and_then(|m| m.modified().ok())
                .is_some_and(|t| this_time.is_none_or(|b| t >= b))
        };
        if fresh(&self.plant) && fresh(&self.controller) {
            return Ok(());
        }
        if std::env::var_os("BENCH_NO_BUILD").is_some()
            && self.plant.exists()
            && self.controller.exists()
        {
            return Ok(());
        }
        eprintln!(
            "bench: building plant and controller ({}) next to the bench binary ...",
            profile_of(&self.dir)
        );
        // The build names the bench too: cargo unifies dependency features over the packages
        // it is asked for, so asking for `plant` and `controller` alone would compile the shared
        // dependencies a second time with another feature set. With `bench` in the set the
        // features are those of the build that made this binary, and only the two binaries are
        // left to build.
        let packages = [
            &["--bins", "-p", "plant", "-p", "controller", "-p", "bench"],
            BENCH_FEATURES,
        ]
        .concat();
        cargo_build(&self.dir, &packages, &[]).context("building plant and controller failed")
    }
}

/// The bench features of the running code, for the nested build: the same feature set as
/// the build that compiled this, so neither build undoes the other's `bench` binary.
const BENCH_FEATURES: &[&str] = if cfg!(feature = "bridge") {
    &["--features=bench/bridge"]
} else {
    &[]
};

/// A path that runs this very executable, for spawning its own hidden subcommands: the
/// running image through `/proc` (Linux), which stays valid when a nested build has replaced
/// the file on disk (a bench run from a stale binary rebuilds itself), else its path.
pub fn running_exe() -> anyhow::Result<PathBuf> {
    let image = PathBuf::from(format!("/proc/{}/exe", std::process::id()));
    if image.exists() {
        return Ok(image);
    }
    std::env::current_exe().context("cannot locate the running executable")
}

/// The cargo profile directory of the running executable: its own directory, or the parent of
/// `deps` for a test executable (`<target>/<profile>/deps/<test>`).
pub fn profile_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the running executable")?;
    let dir = exe
        .parent()
        .context("the running executable has no directory")?;
    Ok(if dir.ends_with("deps") {
        dir.parent().unwrap_or(dir).to_path_buf()
    } else {
        dir.to_path_buf()
    })
}

/// The cargo profile a profile directory stands for (`release`, `debug`, ...).
fn profile_of(dir: &Path) -> String {
    dir.file_name()
        .map_or_else(|| "release".into(), |s| s.to_string_lossy().into_owned())
}

/// `cargo build <before> <profile flag> <after>` into the target directory of `profile_dir`,
/// from the workspace.
fn cargo_build(profile_dir: &Path, before: &[&str], after: &[&str]) -> anyhow::Result<()> {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .context("no workspace directory")?;
    let target_dir = profile_dir.parent().context("no target directory")?;
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(workspace)
        .arg("build")
        .args(before)
        .env("CARGO_TARGET_DIR", target_dir);
    match profile_of(profile_dir).as_str() {
        "debug" => {}
        "release" => {
            cmd.arg("--release");
        }
        other => {
            cmd.args(["--profile", other]);
        }
    }
    cmd.args(after);
    let status = cmd.status().context("cannot run cargo build")?;
    if !status.success() {
        bail!("cargo build failed ({status})");
    }
    Ok(())
}
