//! The swing-up's two processes, with the live view until the plant's run ends.

use std::time::Duration;

use bus_types::{Command, LoopName, Stage, State, StateFlags};
use controller::closed_loop::stage_name;
use plant::model::wrap_angle;
use plant::runtime::bus::Observer;

use super::SwingupArgs;
use crate::harness::{Binaries, ControllerOptions, Launcher, Namespace, PlantOptions};

/// The live view: observers of the loop's state and command services.
struct Monitor {
    states: Observer<State>,
    commands: Observer<Command>,
}

impl Monitor {
    fn open(ns: &Namespace, loop_name: &LoopName) -> anyhow::Result<Self> {
        let args = ns.bus_args();
        Ok(Self {
            states: Observer::states(loop_name, &args)?,
            commands: Observer::commands(loop_name, &args)?,
        })
    }

    fn latest(&self) -> (Option<State>, Option<Command>) {
        (
            self.states.latest().ok().flatten(),
            self.commands.latest().ok().flatten(),
        )
    }
}

/// Runs the loop on its own namespace until both processes have exited (an error when
/// either failed), with a progress bar fed by the live view unless `--quiet`.
pub fn run_loop(
    binaries: &Binaries,
    ns: Namespace,
    loop_name: LoopName,
    plant_opts: &PlantOptions,
    controller_opts: &ControllerOptions,
    args: &SwingupArgs,
) -> anyhow::Result<()> {
    let launcher = Launcher {
        binaries,
        ns: &ns,
        loop_name: loop_name.clone(),
    };
    let mut lp = launcher.launch(plant_opts, controller_opts)?;

    // Live progress until the plant exits.
    let total_ticks = (args.duration * args.rate).round() as u64;
    let bar = (!args.quiet).then(|| {
        let bar = indicatif::ProgressBar::new(total_ticks);
        bar.set_style(
            indicatif::ProgressStyle::with_template("  [{bar:30}] {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar
    });
    let mut monitor: Option<Monitor> = None;
    let mut sampled_misses = 0u64;
    let limit = Duration::from_secs_f64(args.duration * 3.0 + 60.0);
    let plant_status = lp.wait_for_plant(
        limit,
        Duration::from_millis(100),
        |_| {
            if let Some(bar) = &bar {
                if monitor.is_none() {
                    monitor = Monitor::open(&ns, &loop_name).ok();
                }
                if let Some(m) = &monitor {
                    let (state, command) = m.latest();
                    if let Some(s) = state {
                        if s.flags & StateFlags::COMMAND_MISSED != 0 {
                            sampled_misses += 1;
                        }
                        let stage = command
                            .and_then(|c| Stage::from_wire(c.stage))
                            .map_or("-", stage_name);
                        bar.set_position(s.seq.min(total_ticks));
                        bar.set_message(format!(
                            "t {:5.2} s  stage {:<10}  theta1 {:+6.2}  theta2 {:+6.2} rad  x {:+5.2} m  {}{}",
                            s.plant_time_s,
                            stage,
                            wrap_angle(s.x[2]),
                            wrap_angle(s.x[4]),
                            s.x[0],
                            if s.flags & StateFlags::SAFE_STATE != 0 { "SAFE STATE  " } else { "" },
                            if sampled_misses > 0 {
                                format!("misses seen {sampled_misses}")
                            } else {
                                String::new()
                            }
                        ));
                    }
                }
            }
        },
    )?;
    drop(monitor);
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    lp.check_exits(plant_status)?;
    drop(lp);
    drop(launcher);
    drop(ns);
    Ok(())
}
