//! Starts the peers of one run of `bench transports` (one loop, or several side by side),
//! hands them their endpoints, starts them together and collects what they wrote.

use std::io::Write;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command as Process, Stdio};
use std::time::Duration;

use anyhow::{Context, bail};

use super::link::{ReadMode, Transport};
use super::peer::{ControllerResult, PlantResult};
use super::shm_floor::ShmFile;
use crate::WaitMode;
use crate::harness::{Namespace, Reaped};

/// How long a peer may take to come up.
const START_TIMEOUT: Duration = Duration::from_secs(30);

/// One loop of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopSpec {
    pub transport: Transport,
    pub wait: WaitMode,
    pub payload: usize,
    pub read: ReadMode,
}

/// Settings shared by every loop of a run.
#[derive(Debug, Clone, Copy)]
pub struct RunSettings {
    /// Lockstep steps, or real-time ticks.
    pub steps: u64,
    pub warmup: u64,
    pub plant_cpu: Option<usize>,
    pub controller_cpu: Option<usize>,
    /// Real time at this rate; `None`: lockstep.
    pub rate_hz: Option<f64>,
}

/// What both peers of one loop wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopOutcome {
    pub loop_name: String,
    pub plant: PlantResult,
    pub controller: ControllerResult,
}

/// The peers of one loop while they run, and what they were given.
struct Started {
    name: String,
    controller: Reaped,
    plant: Option<Reaped>,
    go: Option<std::process::ChildStdin>,
    plant_result: PathBuf,
    controller_result: PathBuf,
}

fn peer_command(
    role: &str,
    spec: &LoopSpec,
    settings: &RunSettings,
    name: &str,
    scope: &Namespace,
) -> anyhow::Result<Process> {
    let mut cmd = Process::new(crate::harness::binaries::running_exe()?);
    cmd.arg0("bench");
    cmd.arg("__transport-peer")
        .args(["--role", role])
        .args(["--transport", spec.transport.as_str()])
        .args(["--wait", spec.wait.as_str()])
        .args(["--read", spec.read.as_str()])
        .arg("--payload")
        .arg(spec.payload.to_string())
        .arg("--steps")
        .arg(settings.steps.to_string())
        .arg("--warmup")
        .arg(settings.warmup.to_string())
        .args(["--loop", name])
        .args(scope.args())
        .arg("--result")
        .arg(scope.root.join(format!("{name}-{role}.json")));
    let cpu = if role == "plant" {
        settings.plant_cpu
    } else {
        settings.controller_cpu
    };
    if let Some(cpu) = cpu {
        cmd.arg("--cpu").arg(cpu.to_string());
    }
    if let Some(rate) = settings.rate_hz {
        cmd.arg("--rate-hz").arg(rate.to_string());
    }
    Ok(cmd)
}

/// The address a controller printed after `ready` (UDP), if any.
fn ready_address(stderr: &str) -> Option<String> {
    stderr
        .lines()
        .find_map(|l| l.strip_prefix("ready "))
        .map(|a| a.trim().to_owned())
}

fn start_controller(
    spec: &LoopSpec,
    settings: &RunSettings,
    name: &str,
    scope: &Namespace,
    endpoint: Option<&Path>,
) -> anyhow::Result<Reaped> {
    let mut cmd = peer_command("controller", spec, settings, name, scope)?;
    if let Some(path) = endpoint {
        cmd.arg("--endpoint").arg(path);
    }
    let mut controller = crate::harness::reaper::spawn(&mut cmd, &format!("{name} controller"))?;
    controller.wait_for_stderr("ready", START_TIMEOUT)?;
    Ok(controller)
}

fn start_plant(
    spec: &LoopSpec,
    settings: &RunSettings,
    name: &str,
    scope: &Namespace,
    endpoint: Option<String>,
) -> anyhow::Result<(Reaped, std::process::ChildStdin)> {
    let mut cmd = peer_command("plant", spec, settings, name, scope)?;
    if let Some(e) = endpoint {
        cmd.arg("--endpoint").arg(e);
    }
    cmd.stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().context("cannot start a plant peer")?;
    let go = child.stdin.take().context("no stdin on the plant peer")?;
    let mut plant = Reaped::new(child, &format!("{name} plant"));
    plant.wait_for_stderr("ready", START_TIMEOUT)?;
    Ok((plant, go))
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not a peer result", path.display()))
}

/// Runs the loops of `specs` side by side (loop `i` named `<tag>-<i>`), each its plant on the
/// plant's core and its controller on the controller's, all started together; every loop's
/// outcome, in order, or the first failure (naming the loop, with its peers' stderr).
pub fn run_loops(
    tag: &str,
    specs: &[LoopSpec],
    settings: &RunSettings,
) -> anyhow::Result<Vec<LoopOutcome>> {
    let scope = Namespace::new("tr")?;
    // Owner-only files named with the namespace's prefix: its cleanup removes them too.
    let mut floors = Vec::new();
    let mut started = Vec::new();
    for (i, spec) in specs.iter().enumerate() {
        let name = format!("{tag}-{i}");
        let endpoint = match spec.transport {
            Transport::Uds => Some(scope.root.join(format!("{i}.sock"))),
            Transport::Shm => {
                let file = ShmFile::create(&format!("{}floor{i}", scope.prefix), spec.payload)?;
                let path = file.path.clone();
                floors.push(file);
                Some(path)
            }
            Transport::Iox | Transport::Udp => None,
        };
        let controller = start_controller(spec, settings, &name, &scope, endpoint.as_deref())?;
        let plant_endpoint = match spec.transport {
            Transport::Udp => Some(
                ready_address(&controller.stderr_text())
                    .context("the UDP controller printed no address")?,
            ),
            _ => endpoint.map(|p| p.display().to_string()),
        };
        started.push(Started {
            plant_result: scope.root.join(format!("{name}-plant.json")),
            controller_result: scope.root.join(format!("{name}-controller.json")),
            name,
            controller,
            plant: None,
            go: None,
        });
        let s = started.last_mut().context("a loop just started")?;
        let (plant, go) = start_plant(spec, settings, &s.name, &scope, plant_endpoint)?;
        s.plant = Some(plant);
        s.go = Some(go);
    }
    for s in &mut started {
        if let Some(mut go) = s.go.take() {
            go.write_all(b"g")
                .with_context(|| format!("cannot start loop {}", s.name))?;
        }
    }
    // Generous: the slowest case (4 MiB frames over a socket, under load) takes a few ms a step.
    let limit = Duration::from_secs(60) + Duration::from_millis(settings.steps * 20);
    let mut outcomes = Vec::new();
    for s in &mut started {
        let plant = s.plant.as_mut().context("a loop without a plant")?;
        let waited = plant.wait_success(limit);
        let answered = s.controller.wait_success(Duration::from_secs(15));
        if let Err(e) = waited.and(answered) {
            bail!(
                "loop {}: {e:#}\ncontroller stderr:\n{}",
                s.name,
                s.controller.stderr_text()
            );
        }
        outcomes.push(LoopOutcome {
            loop_name: s.name.clone(),
            plant: read_json(&s.plant_result)?,
            controller: read_json(&s.controller_result)?,
        });
    }
    drop(started);
    drop(floors);
    drop(scope);
    Ok(outcomes)
}
