//! The law's floor: the control law itself, timed on the controller's core after the loop's
//! own wait, with no bus. The states are those of the nominal swing-up from hanging (what
//! `bench loop`'s plant publishes, computed here in process), fed one per period: the
//! controller waits a period the loop's way (spinning on the clock, or asleep), rehearses the
//! rehearsal's lead before the state when the loop does, and steps. Beside it the same steps
//! back to back (the law hot, in the same run). What the law costs here beyond its hot figure
//! is what the wait leaves of its caches; what the loop's law costs beyond this floor is the
//! loop's own (the bus's receive between the rehearsal and the step, the records).
//!
//! A spinning loop's plant busy-polls the other core the whole period, while this floor runs
//! beside an idle one. So, in spin mode with the plant's core known, the paced steps are timed
//! once more with a thread busy-polling that core: the law with the same wait, the same
//! rehearsal and no bus, beside the neighbour the loop has.

use std::sync::atomic::{AtomicBool, Ordering};

use controller::closed_loop::{RunConfig, run};
use controller::{Config, Controller, Measurement};
use hdrhistogram::Histogram;
use plant::runtime::timing::monotonic_ns;
use serde::{Deserialize, Serialize};

use crate::WaitMode;
use crate::rt::wait_for_deadline;
use crate::stats::{self, Stats};

/// The most steps timed each way (one costs a period of waiting).
pub const MAX_SAMPLES: u64 = 4000;

/// A short gap between steps, ns, waited the same way without a rehearsal: what the law costs
/// in a loop this much faster (measured, the law's time grows with the gap).
pub const SHORT_GAP_NS: u64 = 50_000;

/// Settings of one law floor run.
#[derive(Debug, Clone)]
pub struct LawFloorConfig {
    pub cpu: Option<usize>,
    pub wait: WaitMode,
    /// The controller's preset (`controller run --preset`).
    pub preset: String,
    /// The loop's period, ns.
    pub period_ns: u64,
    /// Rehearse this long before each state (0: never, as the loop without `--rehearse-us`).
    pub rehearse_lead_ns: u64,
    pub samples: u64,
    /// The plant's core: in spin mode the paced steps are timed again beside a thread
    /// busy-polling it (`None`: not).
    pub neighbour_cpu: Option<usize>,
}

/// The report entry of the law floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LawFloorSummary {
    pub cpu: Option<usize>,
    /// How the thread waited: `spin` (busy-polling the clock) or `event` (asleep).
    pub wait: WaitMode,
    pub preset: String,
    /// Steps timed each way (consecutive states of the nominal swing-up from hanging).
    pub samples: u64,
    /// The rehearsal's lead before each state, ns (0: no rehearsal).
    pub rehearse_lead_ns: u64,
    /// The steps back to back.
    pub hot: Stats,
    /// The steps one period apart, waited the loop's way.
    pub after_wait: Stats,
    /// The steps [`SHORT_GAP_NS`] apart, waited the loop's way, not rehearsed.
    pub short_gap_ns: u64,
    pub after_short_wait: Stats,
    /// The core busy-polled beside [`Self::beside_spin`] (`None`: not measured).
    #[serde(default)]
    pub neighbour_cpu: Option<usize>,
    /// The steps one period apart as [`Self::after_wait`], with the neighbour core
    /// busy-polling as a spinning plant does.
    #[serde(default)]
    pub beside_spin: Option<Stats>,
}

/// The bus states of the nominal swing-up, as the controller sees them (measured rates).
fn nominal_states(config: &Config, samples: u64) -> anyhow::Result<Vec<Measurement>> {
    let mut rc = RunConfig::new(config.clone());
    rc.duration_s = samples as f64 * config.period_s;
    rc.record = true;
    let r = run(&rc)?;
    Ok(r.trajectory
        .iter()
        .take(samples as usize)
        .map(|s| Measurement {
            t: s.t,
            x: s.x,
            velocities_valid: true,
        })
        .collect())
}

/// Steps a fresh copy of `template` through `states`, timing each step; `paced`: one period
/// apart (`period_ns`), rehearsed `lead_ns` before each when nonzero; else back to back.
fn time_steps(
    template: &Controller,
    states: &[Measurement],
    wait: WaitMode,
    paced: Option<(u64, u64)>,
) -> Histogram<u64> {
    let mut law = template.clone();
    let mut scratch = template.clone();
    let mut h = stats::histogram();
    let mut due = monotonic_ns();
    for m in states {
        if let Some((period_ns, lead_ns)) = paced {
            due += period_ns;
            if lead_ns > 0 && lead_ns < period_ns {
                wait_for_deadline(wait, due - lead_ns);
                law.rehearse(&mut scratch);
            }
            wait_for_deadline(wait, due);
        }
        let t0 = monotonic_ns();
        std::hint::black_box(law.step(std::hint::black_box(m)));
        stats::record(&mut h, monotonic_ns() - t0);
    }
    h
}

/// Runs the law floor on `cfg.cpu` (this thread, pinned for the run).
pub fn measure(cfg: &LawFloorConfig) -> anyhow::Result<LawFloorSummary> {
    let config = Config::load(&cfg.preset)?;
    let template = Controller::new(config.clone())?;
    let samples = cfg.samples.clamp(1, MAX_SAMPLES);
    let states = nominal_states(&config, samples)?;
    let _pin = crate::environment::PinGuard::pin(cfg.cpu)?;
    if cfg.rehearse_lead_ns > 0 {
        // As the controller does when it rehearses: its timed waits keep to the nanosecond
        // (a normal thread's end up to 50 us late, as late as the state itself).
        // SAFETY: PR_SET_TIMERSLACK takes a plain integer and touches no memory of ours.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
    }
    let hot = Stats::of(&time_steps(&template, &states, cfg.wait, None));
    let paced = Some((cfg.period_ns, cfg.rehearse_lead_ns));
    let after_wait = Stats::of(&time_steps(&template, &states, cfg.wait, paced));
    let short = Some((SHORT_GAP_NS, 0));
    let after_short_wait = Stats::of(&time_steps(&template, &states, cfg.wait, short));
    let neighbour_cpu = cfg.neighbour_cpu.filter(|_| cfg.wait == WaitMode::Spin);
    let beside_spin = neighbour_cpu
        .map(|cpu| {
            beside_spinner(cpu, || {
                Stats::of(&time_steps(&template, &states, cfg.wait, paced))
            })
        })
        .transpose()?;
    if cfg.rehearse_lead_ns > 0 {
        // Back to the default slack (0 restores the thread's initial value).
        // SAFETY: as above.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 0 as libc::c_ulong) };
    }
    Ok(LawFloorSummary {
        cpu: cfg.cpu,
        wait: cfg.wait,
        preset: cfg.preset.clone(),
        samples: states.len() as u64,
        rehearse_lead_ns: cfg.rehearse_lead_ns,
        hot,
        after_wait,
        short_gap_ns: SHORT_GAP_NS,
        after_short_wait,
        neighbour_cpu,
        beside_spin,
    })
}

/// Runs `work` here while a thread pinned to `cpu` busy-polls a flag, as a spinning plant
/// polls its bus; the thread is stopped and joined before this returns.
fn beside_spinner<T>(cpu: usize, work: impl FnOnce() -> T) -> anyhow::Result<T> {
    let stop = AtomicBool::new(false);
    std::thread::scope(|scope| {
        let spinner = scope.spawn(|| -> anyhow::Result<()> {
            let _pin = crate::environment::PinGuard::pin(Some(cpu))?;
            while !stop.load(Ordering::Relaxed) {
                core::hint::spin_loop();
            }
            Ok(())
        });
        let out = work();
        stop.store(true, Ordering::Relaxed);
        let pinned = spinner
            .join()
            .map_err(|_| anyhow::anyhow!("the law floor's neighbour thread panicked"))?;
        pinned.map_err(|e| e.context(format!("the law floor's neighbour on CPU {cpu}")))?;
        Ok(out)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_floor_times_every_step_both_ways_on_the_swing_up() {
        let s = measure(&LawFloorConfig {
            cpu: None,
            wait: WaitMode::Spin,
            preset: "default".into(),
            period_ns: 20_000,
            rehearse_lead_ns: 5_000,
            samples: 50,
            neighbour_cpu: None,
        })
        .unwrap();
        assert_eq!((s.samples, s.hot.n, s.after_wait.n), (50, 50, 50));
        assert!(s.beside_spin.is_none() && s.neighbour_cpu.is_none());
        assert_eq!((s.short_gap_ns, s.after_short_wait.n), (SHORT_GAP_NS, 50));
        assert_eq!(s.rehearse_lead_ns, 5_000);
    }

    #[test]
    fn beside_a_spinning_neighbour_the_paced_steps_are_timed_again_in_spin_mode_only() {
        let cfg = |wait| LawFloorConfig {
            cpu: None,
            wait,
            preset: "default".into(),
            period_ns: 20_000,
            rehearse_lead_ns: 0,
            samples: 20,
            neighbour_cpu: Some(0),
        };
        let s = measure(&cfg(WaitMode::Spin)).unwrap();
        assert_eq!(s.neighbour_cpu, Some(0));
        assert_eq!(s.beside_spin.expect("measured").n, 20);
        let s = measure(&cfg(WaitMode::Event)).unwrap();
        assert!(s.beside_spin.is_none() && s.neighbour_cpu.is_none());
    }

    #[test]
    fn the_states_are_the_nominal_swing_up_from_hanging() {
        let config = Config::load("default").unwrap();
        let states = nominal_states(&config, 30).unwrap();
        assert_eq!(states.len(), 30);
        assert_eq!(states[0].x, plant::model::HANGING);
        // One period apart, the rods moving under the swing-up's first pushes.
        assert!((states[29].t - 29.0 * config.period_s).abs() < 1e-12);
        assert_ne!(states[29].x, states[0].x);
    }
}
