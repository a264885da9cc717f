//! The real `plant` and `controller` processes closing the loop over iceoryx2.
//!
//! Timing is never asserted: lockstep runs check exact counts, real-time runs check the
//! invariants between the counters of both sides.

use std::time::Duration;

use bus_types::StateFlags;
use plant::runtime::timing::PlantEventKind;
use tests::{Fixture, TIMEOUT, controller_summary, plant_summary, trajectory};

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

#[test]
fn lockstep_loop_closes_with_exact_counts() {
    let fx = Fixture::new("lockstep");
    let name = fx.loop_name("a");
    let mut ctl = fx.spawn("controller", fx.controller(&name, "c", &["--wait", "spin"]));
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &["--clock", "lockstep", "--duration", "1", "--wait", "spin"],
        ),
    );
    plant.wait_success(TIMEOUT);
    ctl.wait_success(TIMEOUT);
    assert_exact_lockstep(&fx, "p", "c", 1000);
    let p = plant_summary(&fx.out_dir("p"));
    assert_eq!(p.clock, "lockstep");
    assert!(p.steps_per_s > 0.0);
}

#[test]
fn plant_may_start_first() {
    let fx = Fixture::new("order");
    let name = fx.loop_name("a");
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &[
                "--clock",
                "lockstep",
                "--duration",
                "0.5",
                "--wait",
                "event",
            ],
        ),
    );
    // The plant is waiting for its peer; the controller comes later.
    std::thread::sleep(Duration::from_millis(300));
    assert!(plant.running(), "plant gave up early:\n{}", plant.stderr());
    let mut ctl = fx.spawn(
        "controller",
        fx.controller(&name, "c", &["--wait", "event"]),
    );
    plant.wait_success(TIMEOUT);
    ctl.wait_success(TIMEOUT);
    assert_exact_lockstep(&fx, "p", "c", 500);
}

#[test]
fn two_loops_side_by_side_do_not_cross_talk() {
    // Same iceoryx2 namespace, different loop names, different lengths and initial states.
    let fx = Fixture::new("twoloops");
    let (a, b) = (fx.loop_name("a"), fx.loop_name("b"));
    let mut ca = fx.spawn("ctl-a", fx.controller(&a, "ca", &["--wait", "event"]));
    let mut cb = fx.spawn("ctl-b", fx.controller(&b, "cb", &["--wait", "event"]));
    let mut pa = fx.spawn(
        "plant-a",
        fx.plant(
            &a,
            "pa",
            &[
                "--clock",
                "lockstep",
                "--duration",
                "0.4",
                "--wait",
                "event",
            ],
        ),
    );
    let mut pb = fx.spawn(
        "plant-b",
        fx.plant(
            &b,
            "pb",
            &[
                "--clock",
                "lockstep",
                "--duration",
                "0.7",
                "--wait",
                "event",
                "--init",
                "0.1,0,pi,0,pi,0",
            ],
        ),
    );
    for p in [&mut pa, &mut pb, &mut ca, &mut cb] {
        p.wait_success(TIMEOUT);
    }
    assert_exact_lockstep(&fx, "pa", "ca", 400);
    assert_exact_lockstep(&fx, "pb", "cb", 700);
    let (ra, rb) = (trajectory(&fx.out_dir("pa")), trajectory(&fx.out_dir("pb")));
    assert_eq!(ra[0].x[0], 0.0);
    assert_eq!(rb[0].x[0], 0.1);
}

#[test]
fn realtime_run_counts_its_misses_honestly() {
    realtime_counts("realtime", "event", "event");
}

#[test]
fn realtime_run_with_a_spinning_plant_counts_its_misses_honestly() {
    realtime_counts("rtspin", "spin", "event");
}

fn realtime_counts(tag: &str, plant_wait: &str, controller_wait: &str) {
    let fx = Fixture::new(tag);
    let name = fx.loop_name("a");
    let mut ctl = fx.spawn(
        "controller",
        fx.controller(&name, "c", &["--wait", controller_wait]),
    );
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &[
                "--clock",
                "realtime",
                "--rate",
                "1000",
                "--duration",
                "1",
                "--wait",
                plant_wait,
            ],
        ),
    );
    plant.wait_success(TIMEOUT);
    ctl.wait_success(TIMEOUT);
    let p = plant_summary(&fx.out_dir("p"));
    let c = controller_summary(&fx.out_dir("c"));
    let pc = p.counters;
    assert_eq!(p.clock, "realtime");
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
        let flags: u32 = line.rsplit(',').next().unwrap().parse().unwrap();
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
    let mut ctl = fx.spawn(
        "controller",
        fx.controller(&name, "c", &["--wait", "event"]),
    );
    // Start with the cart moving: the safe state must bring it to rest inside the rail.
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &[
                "--clock",
                "realtime",
                "--duration",
                "2.5",
                "--wait",
                "event",
                "--watchdog-periods",
                "20",
                "--init",
                "0,0.8,pi,0,pi,0",
            ],
        ),
    );
    // Kill the controller while the loop runs.
    plant.wait_for_stderr("running", TIMEOUT);
    std::thread::sleep(Duration::from_millis(500));
    assert!(plant.running(), "plant ended early:\n{}", plant.stderr());
    ctl.signal(libc::SIGKILL);
    let _ = ctl.wait(TIMEOUT);
    plant.wait_success(TIMEOUT);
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
    let name = fx.loop_name("a");
    let mut ctl = fx.spawn(
        "controller",
        fx.controller(&name, "c", &["--wait", "event"]),
    );
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &["--clock", "realtime", "--duration", "60", "--wait", "event"],
        ),
    );
    plant.wait_for_stderr("running", TIMEOUT);
    ctl.wait_for_stderr("running", TIMEOUT);
    std::thread::sleep(Duration::from_millis(300));
    assert!(plant.running(), "plant ended early:\n{}", plant.stderr());
    plant.signal(libc::SIGINT);
    plant.wait_success(Duration::from_secs(10));
    // The plant's last state carried END_OF_RUN, so the controller ends on its own.
    ctl.wait_success(Duration::from_secs(10));
    let p = plant_summary(&fx.out_dir("p"));
    assert_eq!(p.run.outcome, plant::runtime::timing::Outcome::Signal);
    assert!(p.counters.ticks > 0 && p.counters.ticks < 60_000);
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
    let name = fx.loop_name("a");
    let mut ctl = fx.spawn(
        "controller",
        fx.controller(&name, "c", &["--wait", "event"]),
    );
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &["--clock", "realtime", "--duration", "60", "--wait", "event"],
        ),
    );
    plant.wait_for_stderr("running", TIMEOUT);
    ctl.wait_for_stderr("running", TIMEOUT);
    std::thread::sleep(Duration::from_millis(300));
    ctl.signal(libc::SIGTERM);
    ctl.wait_success(Duration::from_secs(10));
    let c = controller_summary(&fx.out_dir("c"));
    assert_eq!(c.run.outcome, plant::runtime::timing::Outcome::Signal);
    assert!(c.counters.states_received > 0);
    assert_eq!(c.metrics["control_law"].n, c.counters.states_answered);
    plant.signal(libc::SIGTERM);
    plant.wait_success(Duration::from_secs(10));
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
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &["--clock", "lockstep", "--peer-timeout", "0.5"],
        ),
    );
    let status = plant.wait(Duration::from_secs(30));
    assert!(!status.success());
    let err = plant.stderr();
    assert!(err.contains("no controller appeared"), "{err}");
    assert!(err.contains("--peer-timeout"), "{err}");
    assert_eq!(err.lines().count(), 1, "one line, no panic: {err}");
    // Generous bound: the timeout plus process start on a loaded machine.
    assert!(started.elapsed() < Duration::from_secs(20));
}

#[test]
fn missing_plant_is_a_clear_error_within_the_timeout() {
    let fx = Fixture::new("noplant");
    let name = fx.loop_name("a");
    let mut ctl = fx.spawn(
        "controller",
        fx.controller(&name, "c", &["--peer-timeout", "0.5"]),
    );
    let status = ctl.wait(Duration::from_secs(30));
    assert!(!status.success());
    let err = ctl.stderr();
    assert!(err.contains("no plant appeared"), "{err}");
    assert_eq!(err.lines().count(), 1, "one line, no panic: {err}");
}

#[test]
fn lockstep_plant_whose_controller_dies_brakes_then_fails_clearly() {
    let fx = Fixture::new("lockdead");
    let name = fx.loop_name("a");
    let mut ctl = fx.spawn(
        "controller",
        fx.controller(&name, "c", &["--wait", "event"]),
    );
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &[
                "--clock",
                "lockstep",
                "--duration",
                "200",
                "--wait",
                "event",
                "--peer-timeout",
                "0.5",
            ],
        ),
    );
    plant.wait_for_stderr("running", TIMEOUT);
    std::thread::sleep(Duration::from_millis(300));
    ctl.signal(libc::SIGKILL);
    let _ = ctl.wait(TIMEOUT);
    let status = plant.wait(TIMEOUT);
    assert_eq!(status.code(), Some(1), "{}", plant.stderr());
    let err = plant.stderr();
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
    let mut first = fx.spawn("ctl-1", fx.controller(&name, "c1", &["--wait", "event"]));
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &[
                "--clock",
                "lockstep",
                "--duration",
                "25",
                "--wait",
                "event",
                "--peer-timeout",
                "60",
            ],
        ),
    );
    let monitor = fx.state_monitor(&name);
    // Mid swing-up (stage 1 or 2, the cart moving): the hardest moment to lose the controller.
    monitor.wait_for("seq >= 3000", |s| s.seq >= 3000);
    first.signal(libc::SIGKILL);
    let _ = first.wait(TIMEOUT);
    // Restart only once the plant has braked the cart to rest.
    let parked = monitor.wait_for("the cart at rest in the safe state", |s| {
        s.flags & StateFlags::SAFE_STATE != 0 && s.x[1].abs() < 1e-9
    });
    assert!(
        parked.x[0].abs() < 0.5,
        "cart stopped outside the rail: {parked:?}"
    );
    let mut second = fx.spawn("ctl-2", fx.controller(&name, "c2", &["--wait", "event"]));
    plant.wait_success(TIMEOUT);
    second.wait_success(TIMEOUT);
    let p = plant_summary(&fx.out_dir("p"));
    let c = p.counters;
    assert_eq!(c.controller_losses, 1);
    assert_eq!(c.end_stop_hits, 0);
    assert_eq!(c.answered + c.missed, c.ticks);
    assert_eq!(c.missed, c.missed_peer_absent);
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
    let wrap = plant::model::wrap_angle;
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
    let mut ctl = fx.spawn(
        "controller",
        fx.controller(&name, "c", &["--wait", "event", "--cpu", "0"]),
    );
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &[
                "--clock",
                "lockstep",
                "--duration",
                "0.2",
                "--wait",
                "event",
                "--cpu",
                "0",
            ],
        ),
    );
    plant.wait_success(TIMEOUT);
    ctl.wait_success(TIMEOUT);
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
    let fx = Fixture::new("badname");
    for binary in ["plant", "controller"] {
        let mut cmd = if binary == "plant" {
            fx.plant("a/b", "p", &[])
        } else {
            fx.controller("a/b", "c", &[])
        };
        let out = cmd.output().expect("run");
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
    let mut first = fx.spawn(
        "plant-1",
        fx.plant(
            &name,
            "p1",
            &["--clock", "lockstep", "--peer-timeout", "20"],
        ),
    );
    std::thread::sleep(Duration::from_millis(300));
    let out = fx
        .plant(
            &name,
            "p2",
            &["--clock", "lockstep", "--peer-timeout", "20"],
        )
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
    let mut ctl = fx.spawn(
        "controller",
        fx.controller(&name, "c", &["--wait", "event", "--peer-timeout", "30"]),
    );
    let mut first = fx.spawn(
        "plant-1",
        fx.plant(
            &name,
            "p1",
            &["--clock", "realtime", "--duration", "60", "--wait", "event"],
        ),
    );
    first.wait_for_stderr("running", TIMEOUT);
    std::thread::sleep(Duration::from_millis(300));
    first.signal(libc::SIGKILL);
    let _ = first.wait(TIMEOUT);
    // The controller finds the plant dead (iceoryx2 liveness) and waits for another one.
    ctl.wait_for_stderr("the plant is gone", TIMEOUT);
    // The dead plant's ports are cleaned when the new one creates its node: no manual step.
    let mut second = fx.spawn(
        "plant-2",
        fx.plant(
            &name,
            "p2",
            &[
                "--clock",
                "lockstep",
                "--duration",
                "0.5",
                "--wait",
                "event",
            ],
        ),
    );
    second.wait_success(TIMEOUT);
    ctl.wait_success(TIMEOUT);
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
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &[
                "--clock",
                "realtime",
                "--duration",
                "4",
                "--wait",
                "event",
                "--watchdog-periods",
                "20",
                "--peer-timeout",
                "30",
            ],
        ),
    );
    let mut first = fx.spawn("ctl-1", fx.controller(&name, "c1", &["--wait", "event"]));
    plant.wait_for_stderr("running", TIMEOUT);
    std::thread::sleep(Duration::from_millis(300));
    first.signal(libc::SIGKILL);
    let _ = first.wait(TIMEOUT);
    std::thread::sleep(Duration::from_millis(300));
    let mut second = fx.spawn("ctl-2", fx.controller(&name, "c2", &["--wait", "event"]));
    plant.wait_success(TIMEOUT);
    second.wait_success(TIMEOUT);
    let p = plant_summary(&fx.out_dir("p"));
    let pc = p.counters;
    assert!(pc.safe_state_entries >= 1, "{pc:?}");
    assert_eq!(pc.answered + pc.missed, pc.ticks);
    // The new controller's answers took the plant out of the safe state: the last ticks ran
    // on its commands (stage not idle, SAFE_STATE clear).
    let ticks =
        std::fs::read_to_string(plant::runtime::timing::ticks_path(&fx.out_dir("p"))).unwrap();
    let last_flags: u32 = ticks
        .lines()
        .last()
        .unwrap()
        .rsplit(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(
        last_flags & StateFlags::SAFE_STATE,
        0,
        "still in the safe state"
    );
    let rows = trajectory(&fx.out_dir("p"));
    assert_ne!(rows[rows.len() - 2].stage, 0);
}

#[test]
fn a_monitor_on_the_bus_does_not_disturb_the_loop() {
    use iceoryx2::prelude::*;
    let fx = Fixture::new("monitor");
    let name = fx.loop_name("a");
    let mut plant = fx.spawn(
        "plant",
        fx.plant(
            &name,
            "p",
            &[
                "--clock",
                "lockstep",
                "--duration",
                "0.3",
                "--wait",
                "event",
            ],
        ),
    );
    // An observer subscribes to the states before the controller exists (as `bench swingup`'s
    // live view does); the plant must still wait for the controller itself.
    let config = plant::runtime::bus::iox_config(&plant::runtime::bus::BusArgs {
        iox_prefix: Some(fx.prefix.clone()),
        iox_root: Some(fx.iox_root.clone()),
        ..Default::default()
    })
    .unwrap();
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let services = bus_types::LoopName::new(&name).unwrap().services();
    let started = std::time::Instant::now();
    let state_service = loop {
        match node
            .service_builder(&ServiceName::new(&services.state).unwrap())
            .publish_subscribe::<bus_types::State>()
            .open()
        {
            Ok(s) => break s,
            Err(_) if started.elapsed() < TIMEOUT => std::thread::sleep(Duration::from_millis(10)),
            Err(e) => panic!("state service never appeared: {e:?}"),
        }
    };
    let monitor = state_service
        .subscriber_builder()
        .buffer_size(1)
        .create()
        .unwrap();
    std::thread::sleep(Duration::from_millis(200));
    assert!(plant.running());
    assert!(
        !plant.stderr().contains("running"),
        "plant started without a controller"
    );
    let mut ctl = fx.spawn(
        "controller",
        fx.controller(&name, "c", &["--wait", "event"]),
    );
    plant.wait_success(TIMEOUT);
    ctl.wait_success(TIMEOUT);
    assert_exact_lockstep(&fx, "p", "c", 300);
    drop(monitor);
}
