//! The real `plant` and `controller` processes closing the loop over iceoryx2.
//!
//! Timing is never asserted: lockstep runs check exact counts, real-time runs check the
//! invariants between the counters of both sides. A test that acts mid-run (a kill, a signal)
//! waits for the plant time it needs, seen on the bus, not for wall time.

use bus_types::StateFlags;
use plant::runner::ClockMode;
use plant::runtime::timing::PlantEventKind;
use tests::{
    ControllerOptions, Fixture, Loop, Options, PlantOptions, StateWatch, TIMEOUT,
    controller_summary, plant_summary, trajectory,
};

fn assert_exact_lockstep(fx: &Fixture, out_p: &str, out_c: &str, ticks: u64) {
    let p = plant_summary(&fx.out_dir(out_p));
    let c = controller_summary(&fx.out_dir(out_c));
    assert_eq!(p.run.outcome, plant::runtime::timing::Outcome::Completed);
    assert_eq!(c.run.outcome, plant::runtime::timing::Outcome::Completed);
    let pc = p.counters;
    assert_eq!(pc.ticks, ticks);
    assert_eq!(pc.states_published, ticks + 1);
    assert_eq!(pc.answered, ticks);
    assert_eq!(pc.missed, 0);
    assert_eq!(pc.late_commands, 0);
    assert_eq!(pc.command_seq_gaps, 0);
    assert_eq!(pc.unexpected_commands, 0);
    // Every state answered, including the END_OF_RUN one (after the last tick).
    assert_eq!(pc.commands_received, ticks + 1);
    assert_eq!(p.last_seq, ticks);
    let cc = c.counters;
    assert_eq!(cc.states_received, ticks + 1);
    assert_eq!(cc.states_answered, ticks + 1);
    assert_eq!(cc.commands_published, ticks + 1);
    assert_eq!(cc.state_seq_gaps, 0);
    assert_eq!(cc.state_seq_regressions, 0);
    assert!(cc.end_of_run);
    assert_eq!(c.last_seq, Some(ticks));
    assert_eq!(c.first_seq, Some(0));
    // The timing records have one entry per command (state, law) or per tick.
    assert_eq!(p.metrics["round_trip"].n, ticks + 1);
    assert_eq!(p.metrics["plant_step"].n, ticks);
    assert_eq!(c.metrics["control_law"].n, ticks + 1);
    // The controller reads command -> plant and the round trip off the plant's report of each
    // applied command in the next state: every command but the last (never applied).
    assert_eq!(c.metrics["command_to_plant"].n, ticks);
    assert_eq!(c.metrics["round_trip"].n, ticks);

    let rows = trajectory(&fx.out_dir(out_p));
    assert_eq!(rows.len() as u64, ticks + 1);
    let dt = 1.0 / 1000.0;
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row.t, k as f64 * dt, "plant time of row {k}");
        assert!(row.u.is_finite(), "u of row {k}");
    }
}

/// The seq of the newest state seen, once it is at least `seq`.
fn wait_for_seq(watch: &mut StateWatch, seq: u64) -> u64 {
    watch
        .expect(&format!("seq >= {seq}"), TIMEOUT, |s| s.seq >= seq)
        .expect("the loop runs")
        .seq
}

/// `name`'s loop started, once its plant has published state 300.
fn under_way(fx: &Fixture, name: &str, plant: PlantOptions, controller: ControllerOptions) -> Loop {
    let mut watch = fx.watch(name);
    let lp = fx.launch(name, plant, controller);
    wait_for_seq(&mut watch, 300);
    lp
}

/// Loop `a` in real time, 60 s long with outputs in `p` and `c`, once 300 ticks have run.
fn realtime_under_way(fx: &Fixture) -> Loop {
    under_way(
        fx,
        &fx.loop_name("a"),
        fx.plant_opts("p").realtime(60.0).event(),
        fx.controller_opts("c").event(),
    )
}

/// The `flags` field of a row of the plant's per-tick file.
fn tick_flags(row: &str) -> u32 {
    let at = plant::runtime::timing::TICKS_HEADER
        .split(',')
        .position(|c| c == "flags")
        .unwrap();
    row.split(',').nth(at).unwrap().parse().unwrap()
}

/// The last tick's flags in the plant's per-tick file.
fn last_tick_flags(fx: &Fixture, out: &str) -> u32 {
    let ticks =
        std::fs::read_to_string(plant::runtime::timing::ticks_path(&fx.out_dir(out))).unwrap();
    let last = ticks.lines().last().unwrap();
    tick_flags(last)
}

#[test]
fn lockstep_loop_closes_with_exact_counts() {
    let fx = Fixture::new("lockstep");
    fx.run_lockstep(1.0, &[], &[]);
    assert_exact_lockstep(&fx, "p", "c", 1000);
    let p = plant_summary(&fx.out_dir("p"));
    assert_eq!(p.clock, ClockMode::Lockstep);
    assert!(p.steps_per_s > 0.0);
}

#[test]
fn plant_may_start_first() {
    let fx = Fixture::new("order");
    let name = fx.loop_name("a");
    let watch = fx.watch(&name);
    let mut plant = fx.spawn_plant(&name, "plant", fx.plant_opts("p").lockstep(0.5).event());
    // The plant is up and waiting for its peer; the controller comes later.
    watch
        .wait_for_publisher(TIMEOUT)
        .expect("the plant's ports");
    assert!(
        plant.running(),
        "plant gave up early:\n{}",
        plant.stderr_text()
    );
    let mut ctl = fx.spawn_controller(&name, "controller", fx.controller_opts("c").event());
    plant.wait_success(TIMEOUT).unwrap();
    ctl.wait_success(TIMEOUT).unwrap();
    assert_exact_lockstep(&fx, "p", "c", 500);
}

#[test]
fn two_loops_side_by_side_do_not_cross_talk() {
    // Same iceoryx2 namespace, different loop names, different lengths and initial states.
    let fx = Fixture::new("twoloops");
    let (a, b) = (fx.loop_name("a"), fx.loop_name("b"));
    let mut la = fx.launch(
        &a,
        fx.plant_opts("pa").lockstep(0.4).event(),
        fx.controller_opts("ca").event(),
    );
    let mut lb = fx.launch(
        &b,
        fx.plant_opts("pb")
            .lockstep(0.7)
            .event()
            .args(["--init", "0.1,0,pi,0,pi,0"]),
        fx.controller_opts("cb").event(),
    );
    la.wait_success(TIMEOUT).unwrap();
    lb.wait_success(TIMEOUT).unwrap();
    assert_exact_lockstep(&fx, "pa", "ca", 400);
    assert_exact_lockstep(&fx, "pb", "cb", 700);
    let (ra, rb) = (trajectory(&fx.out_dir("pa")), trajectory(&fx.out_dir("pb")));
    assert_eq!(ra[0].x[0], 0.0);
    assert_eq!(rb[0].x[0], 0.1);
}

#[test]
fn realtime_run_counts_its_misses_honestly() {
    realtime_counts("realtime", bench::WaitMode::Event);
}

#[test]
fn realtime_run_with_a_spinning_plant_counts_its_misses_honestly() {
    realtime_counts("rtspin", bench::WaitMode::Spin);
}

fn realtime_counts(tag: &str, plant_wait: bench::WaitMode) {
    let fx = Fixture::new(tag);
    let name = fx.loop_name("a");
    fx.run(
        &name,
        fx.plant_opts("p")
            .realtime(1.0)
            .rate(1000.0)
            .wait(plant_wait),
        fx.controller_opts("c").event(),
    );
    let p = plant_summary(&fx.out_dir("p"));
    let c = controller_summary(&fx.out_dir("c"));
    let pc = p.counters;
    assert_eq!(p.clock, ClockMode::Realtime);
    assert_eq!(pc.ticks, 1000);
    assert_eq!(pc.states_published, 1001);
    assert_eq!(pc.answered + pc.missed, pc.ticks);
    assert_eq!(
        pc.missed,
        pc.missed_no_command + pc.missed_stale_command + pc.missed_rejected + pc.missed_tick_late
    );
    // A refused answer is a HOLD the controller sent, in a clean run only for a stale state
    // (the host kept it from the controller for longer than the preset's max age).
    let cc = c.counters;
    assert_eq!(cc.hold_commands, cc.stale_states);
    assert!(pc.missed_rejected <= cc.hold_commands);
    assert_eq!(pc.unexpected_commands, 0);
    assert!(pc.max_consecutive_misses <= pc.missed);
    // Every tick's lateness is recorded, late or not (no coordinated omission).
    assert_eq!(p.metrics["tick_lateness"].n, pc.ticks);
    assert_eq!(p.metrics["tick_interval"].n, pc.ticks);
    // Every command the plant took off the bus has a round trip.
    assert_eq!(p.metrics["round_trip"].n, pc.commands_received);
    // The controller cannot answer more than it published; the plant cannot take more.
    assert!(pc.commands_received <= cc.commands_published);
    assert!(pc.answered <= cc.commands_published);
    // The controller saw every state or counted it as a gap; END_OF_RUN is the last one.
    assert!(cc.end_of_run);
    assert_eq!(c.last_seq, Some(1000));
    assert_eq!(cc.state_seq_regressions, 0);
    let first = c.first_seq.unwrap();
    assert_eq!(cc.states_received + cc.state_seq_gaps, 1001 - first);
    // The per-tick CSV agrees with the counters.
    let ticks =
        std::fs::read_to_string(plant::runtime::timing::ticks_path(&fx.out_dir("p"))).unwrap();
    let mut missed_flags = 0;
    for line in ticks.lines().skip(1) {
        let flags = tick_flags(line);
        if flags & StateFlags::COMMAND_MISSED != 0 {
            missed_flags += 1;
        }
    }
    assert_eq!(missed_flags, pc.missed);
}

#[test]
fn killed_controller_sends_the_plant_to_its_safe_state() {
    let fx = Fixture::new("watchdog");
    let name = fx.loop_name("a");
    let mut watch = fx.watch(&name);
    // Start with the cart moving: the safe state must bring it to rest inside the rail.
    let mut lp = fx.launch(
        &name,
        fx.plant_opts("p").realtime(2.5).event().args([
            "--watchdog-periods",
            "20",
            "--init",
            "0,0.8,pi,0,pi,0",
        ]),
        fx.controller_opts("c").event(),
    );
    // Kill the controller half a second into the run (plant time), the cart still moving.
    wait_for_seq(&mut watch, 500);
    lp.controller.signal(libc::SIGKILL);
    let _ = lp.controller.wait_within(TIMEOUT);
    lp.plant.wait_success(TIMEOUT).unwrap();
    let p = plant_summary(&fx.out_dir("p"));
    let pc = p.counters;
    assert_eq!(pc.answered + pc.missed, pc.ticks);
    assert!(pc.safe_state_entries >= 1, "{pc:?}");
    assert!(pc.max_consecutive_misses >= 20);
    assert!(pc.safe_state_ticks > 0);
    let [x, x_dot, ..] = p.final_state;
    assert!(x_dot.abs() < 1e-9, "cart still moving: {x_dot}");
    assert!(x.abs() <= 0.5, "cart outside the rail: {x}");
    let rows = trajectory(&fx.out_dir("p"));
    let last = rows.last().unwrap();
    assert_eq!(last.x[1], x_dot);
}

#[test]
fn sigint_ends_both_processes_cleanly_with_everything_written() {
    let fx = Fixture::new("sigint");
    let mut lp = realtime_under_way(&fx);
    lp.plant.signal(libc::SIGINT);
    // The plant's last state carried END_OF_RUN, so the controller ends on its own.
    lp.wait_success(TIMEOUT).unwrap();
    let p = plant_summary(&fx.out_dir("p"));
    assert_eq!(p.run.outcome, plant::runtime::timing::Outcome::Signal);
    assert!(p.counters.ticks >= 300 && p.counters.ticks < 60_000);
    assert_eq!(p.counters.answered + p.counters.missed, p.counters.ticks);
    assert_eq!(trajectory(&fx.out_dir("p")).len() as u64, p.last_seq + 1);
    let c = controller_summary(&fx.out_dir("c"));
    assert!(c.counters.end_of_run);
    assert_eq!(c.last_seq, Some(p.last_seq));
    let logged =
        plant::runtime::timing::read_interval_log(&plant::runtime::timing::histograms_path(
            &fx.out_dir("p"),
            plant::runtime::timing::Role::Plant,
        ))
        .unwrap();
    assert_eq!(logged["tick_lateness"].len(), p.counters.ticks);
}

#[test]
fn sigterm_ends_the_controller_cleanly() {
    let fx = Fixture::new("sigterm");
    let mut lp = realtime_under_way(&fx);
    lp.controller.signal(libc::SIGTERM);
    lp.controller.wait_success(TIMEOUT).unwrap();
    let c = controller_summary(&fx.out_dir("c"));
    assert_eq!(c.run.outcome, plant::runtime::timing::Outcome::Signal);
    assert!(c.counters.states_received > 0);
    assert_eq!(c.metrics["control_law"].n, c.counters.states_answered);
    lp.plant.signal(libc::SIGTERM);
    lp.plant.wait_success(TIMEOUT).unwrap();
    assert_eq!(
        plant_summary(&fx.out_dir("p")).run.outcome,
        plant::runtime::timing::Outcome::Signal
    );
}

#[test]
fn missing_controller_is_a_clear_error_within_the_timeout() {
    let fx = Fixture::new("nopeer");
    let name = fx.loop_name("a");
    let started = std::time::Instant::now();
    let mut plant = fx.spawn_plant(
        &name,
        "plant",
        fx.plant_opts("p")
            .clock(ClockMode::Lockstep)
            .peer_timeout(0.5),
    );
    let status = plant.wait_within(TIMEOUT).unwrap();
    assert!(!status.success());
    let err = plant.stderr_text();
    assert!(err.contains("no controller appeared"), "{err}");
    assert!(err.contains("--peer-timeout"), "{err}");
    assert_eq!(err.lines().count(), 1, "one line, no panic: {err}");
    // Generous bound: the timeout plus process start on a loaded machine.
    assert!(started.elapsed() < std::time::Duration::from_secs(20));
}

#[test]
fn missing_plant_is_a_clear_error_within_the_timeout() {
    let fx = Fixture::new("noplant");
    let name = fx.loop_name("a");
    let mut ctl = fx.spawn_controller(
        &name,
        "controller",
        fx.controller_opts("c").peer_timeout(0.5),
    );
    let status = ctl.wait_within(TIMEOUT).unwrap();
    assert!(!status.success());
    let err = ctl.stderr_text();
    assert!(err.contains("no plant appeared"), "{err}");
    assert_eq!(err.lines().count(), 1, "one line, no panic: {err}");
}

#[test]
fn lockstep_plant_whose_controller_dies_brakes_then_fails_clearly() {
    let fx = Fixture::new("lockdead");
    let name = fx.loop_name("a");
    let mut lp = under_way(
        &fx,
        &name,
        fx.plant_opts("p").lockstep(200.0).event().peer_timeout(0.5),
        fx.controller_opts("c").event(),
    );
    lp.controller.signal(libc::SIGKILL);
    let _ = lp.controller.wait_within(TIMEOUT);
    let status = lp.plant.wait_within(TIMEOUT).unwrap();
    let err = lp.plant.stderr_text();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("lockstep: the controller is gone"), "{err}");
    let p = plant_summary(&fx.out_dir("p"));
    assert_eq!(p.run.outcome, plant::runtime::timing::Outcome::Error);
    assert!(p.run.error.unwrap().contains("--peer-timeout"));
    let c = p.counters;
    // Found dead by liveness, not by a timeout: every miss is put down to the lost controller,
    // and the watchdog braked after exactly its limit.
    assert_eq!(c.controller_losses, 1);
    assert_eq!(c.answered + c.missed, c.ticks);
    assert_eq!(c.missed, c.missed_peer_absent);
    assert_eq!(c.safe_state_entries, 1);
    let kinds: Vec<_> = p.events.iter().map(|e| e.kind).collect();
    assert_eq!(
        kinds,
        [
            PlantEventKind::ControllerLost,
            PlantEventKind::SafeStateEntered
        ]
    );
    assert_eq!(p.events[1].seq - p.events[0].seq + 1, p.watchdog_periods);
}

#[test]
fn a_controller_killed_mid_swing_is_braked_out_and_a_restarted_one_swings_up_again() {
    let fx = Fixture::new("ctlkill");
    let name = fx.loop_name("a");
    let mut watch = fx.watch(&name);
    // Long enough in plant time for any kill seq; the run is ended once the new controller has
    // caught the rods, so nothing depends on how fast the machine is.
    let mut lp = fx.launch(
        &name,
        fx.plant_opts("p")
            .lockstep(600.0)
            .event()
            .peer_timeout(60.0),
        fx.controller_opts("c1").event(),
    );
    // Mid swing-up (stage 1 or 2, the cart moving): the hardest moment to lose the controller.
    wait_for_seq(&mut watch, 3000);
    lp.controller.signal(libc::SIGKILL);
    let _ = lp.controller.wait_within(TIMEOUT);
    // Restart only once the plant has braked the cart to rest.
    let parked = watch
        .expect("the cart at rest in the safe state", TIMEOUT, |s| {
            s.flags & StateFlags::SAFE_STATE != 0 && s.x[1].abs() < 1e-9
        })
        .unwrap();
    assert!(
        parked.x[0].abs() < 0.5,
        "cart stopped outside the rail: {parked:?}"
    );
    let mut second = fx.spawn_controller(&name, "ctl-2", fx.controller_opts("c2").event());
    // Caught: both rods near upright and nearly still (a rod swinging through upright is
    // fast), then three more seconds of plant time to show that it holds.
    let wrap = plant::model::wrap_angle;
    let caught = watch
        .expect("both rods caught upright", TIMEOUT, |s| {
            s.seq > parked.seq
                && wrap(s.x[2]).abs() < 0.2
                && wrap(s.x[4]).abs() < 0.2
                && s.x[3].abs() < 1.0
                && s.x[5].abs() < 1.0
        })
        .unwrap();
    wait_for_seq(&mut watch, caught.seq + 3000);
    lp.plant.signal(libc::SIGINT);
    lp.plant.wait_success(TIMEOUT).unwrap();
    second.wait_success(TIMEOUT).unwrap();
    let p = plant_summary(&fx.out_dir("p"));
    let c = p.counters;
    assert_eq!(c.controller_losses, 1);
    assert_eq!(c.end_stop_hits, 0);
    assert_eq!(c.answered + c.missed, c.ticks);
    // Every miss is put down to the lost controller, but for the tick the signal ended (its
    // answer may not have come).
    assert_eq!(c.missed, c.missed_peer_absent + c.missed_no_command);
    assert!(c.missed_no_command <= 1, "{c:?}");
    let kinds: Vec<_> = p.events.iter().map(|e| e.kind).collect();
    assert_eq!(
        kinds,
        [
            PlantEventKind::ControllerLost,
            PlantEventKind::SafeStateEntered,
            PlantEventKind::ControllerBack,
            PlantEventKind::SafeStateLeft
        ]
    );
    assert_eq!(p.events[1].seq - p.events[0].seq + 1, p.watchdog_periods);
    // The new controller swung the rods up again: upright for the last second.
    let rows = trajectory(&fx.out_dir("p"));
    let tail = &rows[rows.len() - 1000..];
    assert!(
        tail.iter()
            .all(|r| wrap(r.x[2]).abs() < 0.2 && wrap(r.x[4]).abs() < 0.2),
        "not upright at the end: {:?}",
        rows.last()
    );
    assert!(rows.iter().all(|r| r.x[0].abs() <= 0.5));
    // The second controller's first state came after the outage.
    let c2 = controller_summary(&fx.out_dir("c2"));
    assert!(c2.first_seq.unwrap() > p.events[0].seq);
    assert!(c2.counters.end_of_run);
}

#[test]
fn pinned_processes_close_the_loop_and_a_bad_cpu_is_refused() {
    let fx = Fixture::new("pinned");
    let name = fx.loop_name("a");
    fx.run(
        &name,
        fx.plant_opts("p").lockstep(0.2).event().cpu(Some(0)),
        fx.controller_opts("c").event().cpu(Some(0)),
    );
    assert_eq!(plant_summary(&fx.out_dir("p")).run.cpu, Some(0));
    assert_exact_lockstep(&fx, "p", "c", 200);
    let out = fx
        .plant(&name, "p2", &["--cpu", "100000"])
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--cpu 100000"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn bad_loop_name_is_refused_with_the_reason() {
    for binary in ["plant", "controller"] {
        let out = std::process::Command::new(tests::bin(binary))
            .args(["run", "--loop", "a/b"])
            .output()
            .expect("run");
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--loop \"a/b\""), "{binary}: {err}");
        assert!(err.contains("'/'"), "{binary}: {err}");
        assert_eq!(err.lines().count(), 1, "{binary}: {err}");
    }
}

#[test]
fn second_plant_on_the_same_loop_is_refused() {
    let fx = Fixture::new("twoplants");
    let name = fx.loop_name("a");
    let watch = fx.watch(&name);
    let waiting = |out: &str| {
        fx.plant_opts(out)
            .clock(ClockMode::Lockstep)
            .peer_timeout(20.0)
    };
    let mut first = fx.spawn_plant(&name, "plant-1", waiting("p1"));
    watch
        .wait_for_publisher(TIMEOUT)
        .expect("the first plant's ports");
    let out = fx
        .launcher(&name)
        .plant_command(&waiting("p2"))
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is another plant running"), "{err}");
    assert!(first.running());
}

#[test]
fn a_killed_plant_is_replaced_and_the_controller_starts_over() {
    let fx = Fixture::new("restart");
    let name = fx.loop_name("a");
    let mut lp = under_way(
        &fx,
        &name,
        fx.plant_opts("p1").realtime(60.0).event(),
        fx.controller_opts("c").event().peer_timeout(30.0),
    );
    lp.plant.signal(libc::SIGKILL);
    let _ = lp.plant.wait_within(TIMEOUT);
    // The controller finds the plant dead (iceoryx2 liveness) and waits for another one.
    lp.controller
        .wait_for_stderr("the plant is gone", TIMEOUT)
        .unwrap();
    // The dead plant's ports are cleaned when the new one creates its node: no manual step.
    lp.plant = fx.spawn_plant(&name, "plant-2", fx.plant_opts("p2").lockstep(0.5).event());
    lp.wait_success(TIMEOUT).unwrap();
    let c = controller_summary(&fx.out_dir("c"));
    assert_eq!(c.counters.plant_losses, 1);
    // Forgotten at the loss, so the new plant's seq 0 is a fresh start, not a regression.
    assert_eq!(c.counters.state_seq_regressions, 0);
    assert!(c.counters.end_of_run);
    assert_eq!(c.last_seq, Some(500));
    let p = plant_summary(&fx.out_dir("p2"));
    assert_eq!(p.counters.answered, 500);
    assert_eq!(p.counters.missed, 0);
    // The controller started over on the new plant: its commands are those of a fresh run.
    let mut cfg = controller::closed_loop::RunConfig::new(
        controller::Config::load("default").expect("default preset"),
    );
    cfg.duration_s = 0.5;
    cfg.record = true;
    let reference = controller::closed_loop::run(&cfg).expect("in-process run");
    let rows = trajectory(&fx.out_dir("p2"));
    for (k, (bus, local)) in rows.iter().zip(&reference.trajectory).enumerate() {
        assert_eq!(bus.u.to_bits(), local.u.to_bits(), "u at step {k}");
    }
}

#[test]
fn plant_leaves_the_safe_state_when_a_new_controller_answers() {
    let fx = Fixture::new("resume");
    let name = fx.loop_name("a");
    let mut watch = fx.watch(&name);
    // A long run, ended by a signal once the plant has left the safe state: how long the
    // second controller takes to start does not matter.
    let mut plant = fx.spawn_plant(
        &name,
        "plant",
        fx.plant_opts("p")
            .realtime(600.0)
            .event()
            .peer_timeout(30.0)
            .args(["--watchdog-periods", "20"]),
    );
    let mut first = fx.spawn_controller(&name, "ctl-1", fx.controller_opts("c1").event());
    wait_for_seq(&mut watch, 300);
    first.signal(libc::SIGKILL);
    let _ = first.wait_within(TIMEOUT);
    let safe = watch
        .expect("the safe state", TIMEOUT, |s| {
            s.flags & StateFlags::SAFE_STATE != 0
        })
        .unwrap();
    let mut second = fx.spawn_controller(&name, "ctl-2", fx.controller_opts("c2").event());
    let left = watch
        .expect("the safe state left", TIMEOUT, |s| {
            s.seq > safe.seq && s.flags & StateFlags::SAFE_STATE == 0
        })
        .unwrap();
    wait_for_seq(&mut watch, left.seq + 100);
    plant.signal(libc::SIGINT);
    plant.wait_success(TIMEOUT).unwrap();
    second.wait_success(TIMEOUT).unwrap();
    let p = plant_summary(&fx.out_dir("p"));
    let pc = p.counters;
    assert!(pc.safe_state_entries >= 1, "{pc:?}");
    assert_eq!(pc.answered + pc.missed, pc.ticks);
    // The new controller's answers took the plant out of the safe state: the last ticks ran
    // on its commands (stage not idle, SAFE_STATE clear).
    assert_eq!(
        last_tick_flags(&fx, "p") & StateFlags::SAFE_STATE,
        0,
        "still in the safe state"
    );
    let rows = trajectory(&fx.out_dir("p"));
    assert_ne!(rows[rows.len() - 2].stage, 0);
}

#[test]
fn a_monitor_on_the_bus_does_not_disturb_the_loop() {
    let fx = Fixture::new("monitor");
    let name = fx.loop_name("a");
    // An observer subscribes to the states before the controller exists (as `bench swingup`'s
    // live view does); the plant must still wait for the controller itself.
    let mut watch = fx.watch(&name);
    let mut plant = fx.spawn_plant(&name, "plant", fx.plant_opts("p").lockstep(0.3).event());
    watch
        .wait_for_publisher(TIMEOUT)
        .expect("the plant's ports");
    assert!(plant.running());
    assert!(
        !plant.stderr_text().contains("running"),
        "plant started without a controller"
    );
    assert_eq!(watch.poll().unwrap(), None, "a state before the controller");
    let mut ctl = fx.spawn_controller(&name, "controller", fx.controller_opts("c").event());
    plant.wait_success(TIMEOUT).unwrap();
    ctl.wait_success(TIMEOUT).unwrap();
    // Exact counts from seq 0: the plant published nothing before the controller was there.
    assert_exact_lockstep(&fx, "p", "c", 300);
    drop(watch);
}
