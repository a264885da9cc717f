//! The typed launcher of a loop's two processes: `plant run` and `controller run` on one loop
//! name and namespace, with their options as types, both handles returned and waited for
//! with a timeout.

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::{Command, ExitStatus};
use std::time::{Duration, Instant};

use anyhow::bail;
use bus_types::LoopName;
use plant::runner::ClockMode;

use super::binaries::Binaries;
use super::namespace::Namespace;
use super::reaper::{self, Reaped};
use crate::WaitMode;

/// The options either process of a loop takes; a flag left `None` keeps the process's default.
#[derive(Debug, Clone, Default)]
pub struct Common {
    /// `--out-dir`.
    pub out_dir: PathBuf,
    /// `--wait`.
    pub wait: Option<WaitMode>,
    /// `--cpu`.
    pub cpu: Option<usize>,
    /// `--peer-timeout`, s.
    pub peer_timeout_s: Option<f64>,
    /// `--rt-priority`.
    pub rt_priority: Option<i32>,
    /// `--mlock`.
    pub mlock: bool,
    /// Any other flags, last on the command line.
    pub extra: Vec<OsString>,
}

/// `plant run`'s options.
#[derive(Debug, Clone, Default)]
pub struct PlantOptions {
    /// `--clock`.
    pub clock: Option<ClockMode>,
    /// `--rate`, Hz.
    pub rate_hz: Option<f64>,
    /// `--duration`, s.
    pub duration_s: Option<f64>,
    pub common: Common,
}

/// `controller run`'s options (or another subcommand's that speaks the bus alike).
#[derive(Debug, Clone, Default)]
pub struct ControllerOptions {
    /// The subcommand, `run` when `None` (`excite`: a calibration run).
    pub subcommand: Option<&'static str>,
    /// `--preset`.
    pub preset: Option<String>,
    pub common: Common,
}

/// Builder methods shared by both processes' options.
pub trait Options: Sized {
    /// The options both processes take.
    fn common(&mut self) -> &mut Common;

    /// `--wait`.
    fn wait(mut self, wait: WaitMode) -> Self {
        self.common().wait = Some(wait);
        self
    }
    /// `--wait spin`.
    fn spin(self) -> Self {
        self.wait(WaitMode::Spin)
    }
    /// `--wait event`.
    fn event(self) -> Self {
        self.wait(WaitMode::Event)
    }
    /// `--cpu`.
    fn cpu(mut self, cpu: Option<usize>) -> Self {
        self.common().cpu = cpu;
        self
    }
    /// `--peer-timeout`, s.
    fn peer_timeout(mut self, seconds: f64) -> Self {
        self.common().peer_timeout_s = Some(seconds);
        self
    }
    /// `--rt-priority` and `--mlock`.
    fn realtime_grants(mut self, rt_priority: Option<i32>, mlock: bool) -> Self {
        let common = self.common();
        common.rt_priority = rt_priority;
        common.mlock = mlock;
        self
    }
    /// More flags, after the typed ones.
    fn args<S: Into<OsString>>(mut self, args: impl IntoIterator<Item = S>) -> Self {
        self.common().extra.extend(args.into_iter().map(Into::into));
        self
    }
}

impl Options for PlantOptions {
    fn common(&mut self) -> &mut Common {
        &mut self.common
    }
}

impl Options for ControllerOptions {
    fn common(&mut self) -> &mut Common {
        &mut self.common
    }
}

impl PlantOptions {
    /// A plant writing to `out_dir`, every other flag at its default.
    pub fn new(out_dir: impl Into<PathBuf>) -> Self {
        Self {
            common: Common {
                out_dir: out_dir.into(),
                ..Common::default()
            },
            ..Self::default()
        }
    }
    /// `--clock`.
    pub fn clock(mut self, clock: ClockMode) -> Self {
        self.clock = Some(clock);
        self
    }
    /// `--clock lockstep --duration SECONDS`.
    pub fn lockstep(self, seconds: f64) -> Self {
        self.clock(ClockMode::Lockstep).duration(seconds)
    }
    /// `--clock realtime --duration SECONDS`.
    pub fn realtime(self, seconds: f64) -> Self {
        self.clock(ClockMode::Realtime).duration(seconds)
    }
    /// `--duration`, s.
    pub fn duration(mut self, seconds: f64) -> Self {
        self.duration_s = Some(seconds);
        self
    }
    /// `--rate`, Hz.
    pub fn rate(mut self, hz: f64) -> Self {
        self.rate_hz = Some(hz);
        self
    }
}

impl ControllerOptions {
    /// A controller writing to `out_dir`, every other flag at its default.
    pub fn new(out_dir: impl Into<PathBuf>) -> Self {
        Self {
            common: Common {
                out_dir: out_dir.into(),
                ..Common::default()
            },
            ..Self::default()
        }
    }
    /// `--preset`.
    pub fn preset(mut self, preset: impl Into<String>) -> Self {
        self.preset = Some(preset.into());
        self
    }
    /// `controller excite` instead of `controller run` (a calibration run; no preset).
    pub fn excite(mut self) -> Self {
        self.subcommand = Some("excite");
        self
    }
}

/// The flags both processes of a loop get alike (a bench command's loop).
#[derive(Debug, Clone, Copy)]
pub struct LoopFlags {
    pub wait: WaitMode,
    /// `--peer-timeout`, s.
    pub peer_timeout_s: f64,
    pub rt_priority: Option<i32>,
    pub mlock: bool,
}

impl LoopFlags {
    /// `options` with these flags, pinned to `cpu` if given.
    pub fn apply<O: Options>(&self, options: O, cpu: Option<usize>) -> O {
        options
            .wait(self.wait)
            .cpu(cpu)
            .peer_timeout(self.peer_timeout_s)
            .realtime_grants(self.rt_priority, self.mlock)
    }
}

/// Starts the processes of one loop: its binaries, namespace and loop name.
#[derive(Debug, Clone)]
pub struct Launcher<'a> {
    pub binaries: &'a Binaries,
    pub ns: &'a Namespace,
    pub loop_name: LoopName,
}

impl Launcher<'_> {
    /// `plant run` with `options` (not started).
    pub fn plant_command(&self, options: &PlantOptions) -> Command {
        let mut cmd = Command::new(&self.binaries.plant);
        cmd.arg("run");
        if let Some(clock) = options.clock {
            cmd.args(["--clock", clock.as_str()]);
        }
        if let Some(hz) = options.rate_hz {
            cmd.arg("--rate").arg(hz.to_string());
        }
        if let Some(seconds) = options.duration_s {
            cmd.arg("--duration").arg(seconds.to_string());
        }
        self.apply(&mut cmd, &options.common);
        cmd
    }

    /// `controller run` (or `options`' subcommand) with `options` (not started).
    pub fn controller_command(&self, options: &ControllerOptions) -> Command {
        let mut cmd = Command::new(&self.binaries.controller);
        cmd.arg(options.subcommand.unwrap_or("run"));
        if let Some(preset) = &options.preset {
            cmd.arg("--preset").arg(preset);
        }
        self.apply(&mut cmd, &options.common);
        cmd
    }

    fn apply(&self, cmd: &mut Command, common: &Common) {
        cmd.arg("--loop").arg(self.loop_name.as_str());
        if let Some(cpu) = common.cpu {
            cmd.arg("--cpu").arg(cpu.to_string());
        }
        if let Some(wait) = common.wait {
            cmd.args(["--wait", wait.as_str()]);
        }
        cmd.arg("--out-dir").arg(&common.out_dir);
        if let Some(seconds) = common.peer_timeout_s {
            cmd.arg("--peer-timeout").arg(seconds.to_string());
        }
        cmd.args(self.ns.args());
        if let Some(p) = common.rt_priority {
            cmd.arg("--rt-priority").arg(p.to_string());
        }
        if common.mlock {
            cmd.arg("--mlock");
        }
        cmd.args(&common.extra);
    }

    /// Starts a plant called `name`.
    pub fn spawn_plant(&self, name: &str, options: &PlantOptions) -> anyhow::Result<Reaped> {
        reaper::spawn(&mut self.plant_command(options), name)
    }

    /// Starts a controller called `name`.
    pub fn spawn_controller(
        &self,
        name: &str,
        options: &ControllerOptions,
    ) -> anyhow::Result<Reaped> {
        reaper::spawn(&mut self.controller_command(options), name)
    }

    /// Starts the controller, then the plant.
    pub fn launch(
        &self,
        plant: &PlantOptions,
        controller: &ControllerOptions,
    ) -> anyhow::Result<Loop> {
        let controller = self.spawn_controller("controller", controller)?;
        let plant = self.spawn_plant("plant", plant)?;
        Ok(Loop { plant, controller })
    }
}

/// A loop's two running processes (killed and reaped when dropped).
#[derive(Debug)]
pub struct Loop {
    pub plant: Reaped,
    pub controller: Reaped,
}

impl Loop {
    /// Waits at most `timeout` for each process to exit successfully, the plant first (it
    /// ends the run); fails with the stderr of the one that did not.
    pub fn wait_success(&mut self, timeout: Duration) -> anyhow::Result<()> {
        self.plant.wait_success(timeout)?;
        self.controller.wait_success(timeout)
    }

    /// Waits for the plant to exit, at most `limit`, calling `each` every `poll` meanwhile
    /// (progress, a live view). A controller that fails first ends the wait with its error;
    /// at the limit the plant gets SIGTERM and 5 s more. The plant's status, if it exited.
    pub fn wait_for_plant(
        &mut self,
        limit: Duration,
        poll: Duration,
        mut each: impl FnMut(Duration),
    ) -> anyhow::Result<Option<ExitStatus>> {
        let started = Instant::now();
        loop {
            if let Some(status) = self.plant.try_wait()? {
                return Ok(Some(status));
            }
            if let Some(status) = self.controller.try_wait()?
                && !status.success()
            {
                bail!(
                    "the controller exited early ({status}):\n{}",
                    self.controller.stderr_text()
                );
            }
            if started.elapsed() > limit {
                self.plant.terminate();
                return self.plant.wait_timeout(Duration::from_secs(5));
            }
            each(started.elapsed());
            std::thread::sleep(poll);
        }
    }

    /// After [`Loop::wait_for_plant`]: gives the controller 10 s to follow (then SIGTERM),
    /// and fails with the stderr of either process unless both succeeded.
    pub fn check_exits(&mut self, plant_status: Option<ExitStatus>) -> anyhow::Result<()> {
        let controller_status = self.controller.wait_or_terminate(Duration::from_secs(10))?;
        if !plant_status.is_some_and(|s| s.success()) {
            bail!(
                "the plant failed ({plant_status:?}):\n{}",
                self.plant.stderr_text()
            );
        }
        if !controller_status.is_some_and(|s| s.success()) {
            bail!(
                "the controller failed ({controller_status:?}):\n{}",
                self.controller.stderr_text()
            );
        }
        Ok(())
    }
}
