//! Starting one loop for the benchmark: on one bus (the local loop), or across the veth pair
//! (the plant and its bridge in namespace A, the controller and its bridge in B, each side on
//! an iceoryx2 namespace of its own), and waiting for it with an eye on the stop flag.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::bail;
use bus_types::LoopName;
use plant::runtime::bus::shutdown;

use super::netns::{End, HOST_A, VethPair};
use crate::harness::{
    Binaries, ControllerOptions, Launcher, Namespace, Options, PlantOptions, Reaped, reaper,
};

/// The loop name every run uses: each run has namespaces of its own, so names never meet.
pub const LOOP: &str = "bb";

/// What every run of the benchmark shares.
#[derive(Debug)]
pub struct Context<'a> {
    pub binaries: &'a Binaries,
    /// This executable (it has the feature `bridge`, so it is the bridge too).
    pub bench: PathBuf,
    pub pair: &'a VethPair,
    pub preset: String,
    pub rt_priority: Option<i32>,
}

/// One running loop: its processes (killed and reaped when dropped, the bridges last) and
/// the iceoryx2 namespaces they use.
#[derive(Debug)]
pub struct Running {
    pub plant: Reaped,
    pub controller: Reaped,
    pub bridges: Vec<Reaped>,
    /// Host A's bus (the plant's), for a watch on the states.
    pub host_a: Namespace,
    _host_b: Option<Namespace>,
}

/// The plant's options with the benchmark's own, and the controller's, writing into `dir`.
fn options(ctx: &Context, dir: &Path, plant: PlantOptions) -> (PlantOptions, ControllerOptions) {
    let plant = plant
        .event()
        .peer_timeout(60.0)
        .realtime_grants(ctx.rt_priority, false);
    let controller = ControllerOptions::new(dir.join("controller"))
        .preset(ctx.preset.clone())
        .event()
        .peer_timeout(60.0)
        .realtime_grants(ctx.rt_priority, false);
    (plant, controller)
}

/// The loop on one bus, no bridge: the reference figures.
pub fn local(ctx: &Context, dir: &Path, plant: PlantOptions) -> anyhow::Result<Running> {
    let host_a = Namespace::new("bl")?;
    let (plant, controller) = options(ctx, dir, plant);
    let launcher = launcher(ctx, &host_a);
    let controller = launcher.spawn_controller("controller", &controller)?;
    let plant = launcher.spawn_plant("plant", &plant)?;
    Ok(Running {
        plant,
        controller,
        bridges: Vec::new(),
        host_a,
        _host_b: None,
    })
}

/// The loop across the pair, each bridge delaying what comes off the link by `delay_ms`;
/// the bridges talk on `port` (a fresh one per run, so no socket of the last run is in the
/// way).
pub fn across(
    ctx: &Context,
    dir: &Path,
    plant: PlantOptions,
    delay_ms: f64,
    port: u16,
) -> anyhow::Result<Running> {
    let host_a = Namespace::new("ba")?;
    let host_b = Namespace::new("bb")?;
    let endpoint = format!("tcp/{HOST_A}:{port}");
    let (plant, controller) = options(ctx, dir, plant);
    let delay = delay_ms.to_string();
    let bridge = |side: &str, flag: &str, ns: &Namespace, end: &End| {
        // With a real-time priority for the loop, the bridges (and the Zenoh threads they
        // start, which inherit it) get it too: a hop that waits behind other work stalls the
        // loop as surely as the plant would.
        let mut cmd = match ctx.rt_priority {
            Some(p) => {
                let mut c = Command::new("chrt");
                c.args(["-f", &p.to_string()]).arg(&ctx.bench);
                c
            }
            None => Command::new(&ctx.bench),
        };
        cmd.args(["bridge", "--loop", LOOP, "--side", side, flag, &endpoint])
            .args(["--delay-ms", &delay])
            .arg("--out-dir")
            .arg(dir.join(format!("bridge-{side}")))
            .args(ns.args());
        reaper::spawn(&mut end.wrap(&cmd), &format!("bridge ({side} side)"))
    };
    let bridges = vec![
        bridge("plant", "--listen", &host_a, &ctx.pair.a)?,
        bridge("controller", "--connect", &host_b, &ctx.pair.b)?,
    ];
    let controller_cmd = launcher(ctx, &host_b).controller_command(&controller);
    let controller = reaper::spawn(&mut ctx.pair.b.wrap(&controller_cmd), "controller")?;
    let plant_cmd = launcher(ctx, &host_a).plant_command(&plant);
    let plant = reaper::spawn(&mut ctx.pair.a.wrap(&plant_cmd), "plant")?;
    Ok(Running {
        plant,
        controller,
        bridges,
        host_a,
        _host_b: Some(host_b),
    })
}

fn launcher<'a>(ctx: &'a Context, ns: &'a Namespace) -> Launcher<'a> {
    Launcher {
        binaries: ctx.binaries,
        ns,
        loop_name: LoopName::new(LOOP).expect("a valid loop name"),
    }
}

impl Running {
    /// Waits for the plant to end its run (at most `limit`), the controller to follow, and
    /// stops the bridges; fails with the stderr of a process that failed, or on a signal.
    pub fn finish(mut self, limit: Duration) -> anyhow::Result<()> {
        let ended = wait_exit(&mut self.plant, limit)
            .and_then(|()| wait_exit(&mut self.controller, Duration::from_secs(10)));
        // A loop that did not run is most often a bridge that did not: say what they said.
        if let Err(e) = ended {
            let said = self.bridges_said();
            return Err(if said.is_empty() { e } else { e.context(said) });
        }
        self.stop_bridges()
    }

    /// The stderr of each bridge that ended or wrote anything (nothing after a signal).
    fn bridges_said(&mut self) -> String {
        let mut said = String::new();
        if shutdown::requested() {
            return said;
        }
        for b in &mut self.bridges {
            let status = b.try_wait().ok().flatten();
            let text = b.stderr_text();
            if status.is_some() || !text.trim().is_empty() {
                let state = status.map_or("running".into(), |s| s.to_string());
                said += &format!("{} ({state}): {}\n", b.name(), text.trim());
            }
        }
        said
    }

    /// Stops the bridges (SIGTERM) and waits for their summaries.
    pub fn stop_bridges(&mut self) -> anyhow::Result<()> {
        for b in &self.bridges {
            b.terminate();
        }
        for b in &mut self.bridges {
            wait_exit(b, Duration::from_secs(10))?;
        }
        Ok(())
    }
}

/// Waits for `p` to exit successfully within `limit`; a signal to the benchmark ends the wait
/// with an error (the caller's guards then stop every process and remove the namespaces).
pub fn wait_exit(p: &mut Reaped, limit: Duration) -> anyhow::Result<()> {
    let started = Instant::now();
    loop {
        if let Some(status) = p.try_wait()? {
            if status.success() {
                return Ok(());
            }
            bail!("{} failed ({status}):\n{}", p.name(), p.stderr_text());
        }
        check_stop()?;
        if started.elapsed() > limit {
            bail!(
                "{} did not end within {limit:?}:\n{}",
                p.name(),
                p.stderr_text()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// An error once SIGINT/SIGTERM came.
pub fn check_stop() -> anyhow::Result<()> {
    if shutdown::requested() {
        bail!("interrupted");
    }
    Ok(())
}
