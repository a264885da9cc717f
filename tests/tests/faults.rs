//! Fault injection on the real processes: each fault class does what it says and is
//! counted. Lockstep runs only, checked by exact counts or bit for bit against the in-process
//! closed loop (same seed, same faults), never by wall time.

use std::time::{Duration, Instant};

use bus_types::{CONTRACT_VERSION, CommandFlags, HoldReason, LoopName, State, StateFlags};
use controller::closed_loop::{self, Kick, RunConfig};
use plant::runtime::bus::{PlantEndpoint, WaitMode};
use tests::{
    Fixture, Options, TIMEOUT, TrajectoryRow, controller_summary, plant_summary, trajectory,
};

/// Long enough for the default preset to swing up and hold (it balances after about 16 s).
const SWING_UP_S: f64 = 30.0;

fn in_process(f: impl FnOnce(&mut RunConfig)) -> closed_loop::RunResult {
    let mut cfg = RunConfig::new(controller::Config::load("default").expect("default preset"));
    cfg.duration_s = SWING_UP_S;
    cfg.record = true;
    f(&mut cfg);
    closed_loop::run(&cfg).expect("in-process run")
}

/// Runs a lockstep loop with `plant_extra` flags; returns the plant's trajectory.
fn lockstep(fx: &Fixture, duration_s: f64, plant_extra: &[&str]) -> Vec<TrajectoryRow> {
    fx.run_lockstep(duration_s, plant_extra, &[]);
    trajectory(&fx.out_dir("p"))
}

fn assert_states_bit_identical(bus: &[TrajectoryRow], local: &[closed_loop::Row]) {
    assert_eq!(bus.len(), local.len() + 1, "bus rows: the states 0..=N");
    for (k, (b, l)) in bus.iter().zip(local).enumerate() {
        for i in 0..6 {
            assert_eq!(
                b.x[i].to_bits(),
                l.x[i].to_bits(),
                "state[{i}] at step {k}: bus {} vs in-process {}",
                b.x[i],
                l.x[i]
            );
        }
    }
}

fn upright_at_end(rows: &[TrajectoryRow]) -> bool {
    rows[rows.len() - 2000..]
        .iter()
        .all(|r| controller::judge::upright(&r.x))
}

#[test]
fn noise_changes_the_commands_but_the_swing_up_still_succeeds() {
    let clean = in_process(|_| {});
    let noisy = in_process(|c| {
        c.noise_rad = 0.001;
        c.seed = 5;
    });
    let fx = Fixture::new("fnoise");
    let rows = lockstep(
        &fx,
        SWING_UP_S,
        &["--noise-rad", "0.001", "--fault-seed", "5"],
    );
    // Same seed, same noise: the bus run is the in-process noisy run, bit for bit.
    assert_states_bit_identical(&rows, &noisy.trajectory);
    for (k, (b, l)) in rows.iter().zip(&noisy.trajectory).enumerate() {
        assert_eq!(b.u.to_bits(), l.u.to_bits(), "u at step {k}");
    }
    let differing = rows
        .iter()
        .zip(&clean.trajectory)
        .filter(|(b, c)| b.u != c.u)
        .count();
    assert!(
        differing > rows.len() / 2,
        "noise changed only {differing} commands"
    );
    assert!(upright_at_end(&rows), "not upright over the last 2 s");
    assert!(rows.iter().all(|r| r.x[0].abs() < 0.5), "rail touched");
    let p = plant_summary(&fx.out_dir("p"));
    let pc = p.counters;
    assert_eq!(pc.missed, 0);
    // Every state carries noise on both angles.
    assert_eq!(pc.fault_states_altered, pc.states_published);
    assert_eq!(pc.fault_states_dropped, 0);
}

#[test]
fn a_burst_of_dropped_states_is_a_gap_for_the_controller_and_misses_for_the_plant() {
    let fx = Fixture::new("fsdrop");
    lockstep(&fx, 1.0, &["--state-drop-burst", "0.5,7"]);
    let pc = plant_summary(&fx.out_dir("p")).counters;
    let cc = controller_summary(&fx.out_dir("c")).counters;
    assert_eq!(pc.ticks, 1000);
    assert_eq!(pc.fault_states_dropped, 7);
    assert_eq!(pc.states_published, 1001 - 7);
    assert_eq!(pc.missed, 7);
    assert_eq!(pc.missed_state_dropped, 7);
    assert_eq!(pc.answered, 1000 - 7);
    assert_eq!(pc.max_consecutive_misses, 7);
    assert_eq!(pc.safe_state_entries, 0);
    assert_eq!(cc.state_seq_gaps, 7);
    assert_eq!(cc.states_received, 1001 - 7);
    assert!(cc.end_of_run);
}

#[test]
fn random_state_drops_are_counted_the_same_on_both_sides() {
    let fx = Fixture::new("fsrate");
    lockstep(
        &fx,
        1.0,
        &["--state-drop-rate", "0.05", "--fault-seed", "11"],
    );
    let pc = plant_summary(&fx.out_dir("p")).counters;
    let c = controller_summary(&fx.out_dir("c"));
    let cc = c.counters;
    assert!(
        (20..=90).contains(&pc.fault_states_dropped),
        "{} of 1001 dropped at 5 %",
        pc.fault_states_dropped
    );
    assert_eq!(pc.missed, pc.fault_states_dropped);
    assert_eq!(pc.missed_state_dropped, pc.fault_states_dropped);
    assert_eq!(pc.states_published + pc.fault_states_dropped, 1001);
    assert_eq!(cc.states_received, pc.states_published);
    // Every drop is a gap, except drops before the controller's first state.
    assert_eq!(
        cc.state_seq_gaps + c.first_seq.unwrap(),
        pc.fault_states_dropped
    );
}

#[test]
fn a_state_delay_withholds_the_first_samples_and_alters_the_rest() {
    let fx = Fixture::new("fsdelay");
    lockstep(&fx, 1.0, &["--state-delay", "2"]);
    let pc = plant_summary(&fx.out_dir("p")).counters;
    let c = controller_summary(&fx.out_dir("c"));
    // The delay line fills over states 0 and 1: no answer is expected for them.
    assert_eq!(pc.fault_states_dropped, 2);
    assert_eq!(pc.missed_state_dropped, 2);
    assert_eq!(pc.missed, 2);
    assert_eq!(c.first_seq, Some(2));
    assert_eq!(c.counters.state_seq_gaps, 0);
    assert_eq!(c.counters.states_received, 1001 - 2);
    // Once the cart moves, every sample differs from the true state of its seq.
    assert!(pc.fault_states_altered > 900, "{}", pc.fault_states_altered);
}

#[test]
fn a_command_delay_applies_every_command_n_periods_late() {
    let local = in_process(|c| c.delay_steps = 3);
    let fx = Fixture::new("fcdelay");
    let rows = lockstep(&fx, SWING_UP_S, &["--command-delay", "3"]);
    // The bus plant applies what the in-process loop applies: the command of 3 periods ago.
    assert_states_bit_identical(&rows, &local.trajectory);
    for (k, row) in rows.iter().enumerate().take(local.trajectory.len()) {
        let expected = if k < 3 {
            0.0
        } else {
            local.trajectory[k - 3].u
        };
        assert_eq!(row.u.to_bits(), expected.to_bits(), "u applied at step {k}");
    }
    let pc = plant_summary(&fx.out_dir("p")).counters;
    assert_eq!(pc.missed, 0);
    assert_eq!(pc.fault_commands_delayed, pc.ticks);
}

#[test]
fn a_burst_of_dropped_commands_holds_the_last_applied_command_and_counts_misses() {
    let fx = Fixture::new("fcdrop");
    let rows = lockstep(&fx, 1.0, &["--command-drop-burst", "0.4,5"]);
    let pc = plant_summary(&fx.out_dir("p")).counters;
    let cc = controller_summary(&fx.out_dir("c")).counters;
    assert_eq!(pc.fault_commands_dropped, 5);
    assert_eq!(pc.missed, 5);
    assert_eq!(pc.answered, 995);
    assert_eq!(pc.max_consecutive_misses, 5);
    // The controller answered every state; the loss is on the plant's side only.
    assert_eq!(cc.state_seq_gaps, 0);
    assert_eq!(cc.states_answered, 1001);
    for row in &rows[400..405] {
        assert_eq!(
            row.u.to_bits(),
            rows[399].u.to_bits(),
            "held at t {}",
            row.t
        );
    }
    assert_ne!(rows[405].u, rows[399].u);
}

#[test]
fn a_kick_at_time_t_is_seen_in_the_trajectory() {
    let kick = Kick {
        t: 2.0,
        rod: 2,
        rate: 1.5,
    };
    let clean = in_process(|c| c.duration_s = 3.0);
    let kicked = in_process(|c| {
        c.duration_s = 3.0;
        c.kick = Some(kick);
    });
    let fx = Fixture::new("fkick");
    let rows = lockstep(&fx, 3.0, &["--kick", "2,2,1.5"]);
    assert_states_bit_identical(&rows, &kicked.trajectory);
    let at = 2000;
    for (k, (b, c)) in rows.iter().zip(&clean.trajectory).enumerate().take(at) {
        assert_eq!(b.x, c.x, "before the kick, step {k}");
    }
    assert_eq!(
        rows[at].x[5],
        clean.trajectory[at].x[5] + 1.5,
        "rod 2's rate"
    );
    assert_eq!(rows[at].x[3], clean.trajectory[at].x[3], "rod 1 untouched");
    assert_eq!(plant_summary(&fx.out_dir("p")).counters.fault_kicks, 1);
}

#[test]
fn a_stuck_sensor_freezes_one_channel() {
    let fx = Fixture::new("fstuck");
    lockstep(&fx, 1.0, &["--stuck", "theta1,0.5"]);
    let pc = plant_summary(&fx.out_dir("p")).counters;
    // Frozen at state 500's value: states 501..=1000 differ from the truth.
    assert_eq!(pc.fault_states_altered, 500);
    assert_eq!(pc.missed, 0);
}

#[test]
fn positions_only_encoders_publish_counts_without_velocities() {
    use plant::faults::{Encoders, quantize};
    use plant::recording::Recording;
    let encoders = Encoders {
        angle_step_rad: std::f64::consts::TAU / 4096.0,
        cart_step_m: 1e-4,
        positions_only: true,
    };
    let local = in_process(|c| {
        c.duration_s = 3.0;
        c.encoders = encoders;
    });
    let fx = Fixture::new("fenc");
    let rec_path = fx.dir.join("run.diprec");
    let quantize_flag = format!("{},{}", encoders.angle_step_rad, encoders.cart_step_m);
    let rows = lockstep(
        &fx,
        3.0,
        &[
            "--quantize",
            &quantize_flag,
            "--positions-only",
            "--record",
            rec_path.to_str().unwrap(),
        ],
    );
    // The in-process loop reads the same encoders: the same commands, the same states.
    assert_states_bit_identical(&rows, &local.trajectory);
    let rec = Recording::read(&rec_path).expect("recording");
    let states: Vec<&State> = rec.states().collect();
    assert_eq!(states.len(), rows.len(), "every state published");
    let steps = [
        encoders.cart_step_m,
        0.0,
        encoders.angle_step_rad,
        0.0,
        encoders.angle_step_rad,
        0.0,
    ];
    for (s, truth) in states.iter().zip(&rows) {
        let k = s.seq;
        assert_eq!(s.flags & StateFlags::VELOCITIES_VALID, 0, "state {k}");
        assert_ne!(
            s.flags & StateFlags::SIMULATED,
            0,
            "state {k}: other flags kept"
        );
        for i in [1, 3, 5] {
            assert_eq!(s.x[i].to_bits(), 0.0f64.to_bits(), "state {k}: rate {i}");
        }
        for i in [0, 2, 4] {
            // A whole count (reading it again changes nothing), the nearest one to the truth.
            assert_eq!(quantize(s.x[i], steps[i]), s.x[i], "state {k}[{i}]");
            assert!(
                (s.x[i] - truth.x[i]).abs() <= 0.5 * steps[i] * (1.0 + 1e-9),
                "state {k}[{i}]: {} read as {}",
                truth.x[i],
                s.x[i]
            );
        }
    }
    // The controller saw no measured rates and estimated them for every answer.
    assert!(
        rec.commands()
            .all(|c| c.flags & CommandFlags::VELOCITIES_ESTIMATED != 0),
        "a command without estimated velocities"
    );
    let pc = plant_summary(&fx.out_dir("p")).counters;
    assert_eq!(pc.missed, 0);
    // All but state 0: hanging at rest is a whole count (pi is 2048 counts of 2 pi / 4096).
    assert_eq!(pc.fault_states_altered, pc.states_published - 1);
    // The trajectory keeps the truth: the rods' rates are measured there.
    assert!(rows.iter().any(|r| r.x[3] != 0.0));
}

#[test]
fn a_fault_file_is_read_and_combined_with_the_flags() {
    let fx = Fixture::new("ffile");
    let file = fx.dir.join("f.toml");
    std::fs::write(
        &file,
        "seed = 2\nstate_drops = { burst_at_s = 0.2, burst_periods = 3 }\n[[kicks]]\nt_s = 0.5\nrod = 1\nrate = 0.5\n",
    )
    .unwrap();
    let path = file.to_str().unwrap();
    lockstep(
        &fx,
        1.0,
        &["--faults", path, "--command-drop-burst", "0.7,2"],
    );
    let pc = plant_summary(&fx.out_dir("p")).counters;
    assert_eq!(pc.fault_states_dropped, 3);
    assert_eq!(pc.fault_commands_dropped, 2);
    assert_eq!(pc.fault_kicks, 1);
    assert_eq!(pc.missed, 5);
}

#[test]
fn bad_fault_files_and_flags_are_refused_in_one_line_with_exit_code_2() {
    let fx = Fixture::new("fbad");
    let write = |name: &str, text: &str| {
        let path = fx.dir.join(name);
        std::fs::write(&path, text).unwrap();
        path.to_str().unwrap().to_owned()
    };
    let unknown = write("unknown.toml", "nosie = { theta1 = 0.1 }\n");
    let negative = write("negative.toml", "noise = { theta1 = -0.1 }\n");
    let syntax = write("syntax.toml", "noise = {\n");
    let kill = write("kill.toml", "kill = { target = \"plant\", at_s = 1 }\n");
    let missing = fx.dir.join("missing.toml").to_str().unwrap().to_owned();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--faults", &unknown], "unknown field `nosie`"),
        (vec!["--faults", &negative], "noise.theta1"),
        (vec!["--faults", &syntax], "syntax.toml"),
        (vec!["--faults", &kill], "kill"),
        (vec!["--faults", &missing], "cannot read fault file"),
        (vec!["--kick", "1,3,1"], "ROD must be 1 or 2"),
        (vec!["--kick", "1,2"], "--kick"),
        (vec!["--command-drop-rate", "2"], "command_drops.rate"),
        (vec!["--noise-rad=-0.1"], "noise.theta1"),
        (vec!["--state-delay", "5000"], "state_delay_periods"),
        (vec!["--state-drop-burst", "1,0"], "PERIODS"),
        (vec!["--stuck", "phi,1"], "stuck.channel"),
        (vec!["--quantize", "0.001"], "--quantize"),
        (vec!["--quantize=-0.001,0"], "encoders.angle_step_rad"),
        (vec!["--quantize", "0,inf"], "encoders.cart_step_m"),
    ];
    let name = fx.loop_name("a");
    for (flags, needle) in cases {
        let out = fx.plant(&name, "p", &flags).output().expect("run plant");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flags:?}: {err}");
        assert!(err.contains(needle), "{flags:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{flags:?}: {err}");
    }
    // A value clap cannot parse is refused by clap, also with exit code 2.
    let out = fx
        .plant(&name, "p", &["--state-delay", "abc"])
        .output()
        .expect("run plant");
    assert_eq!(out.status.code(), Some(2));
}

/// A test-only plant: publishes hand-made states and reads the controller's answers.
struct FakePlant {
    bus: PlantEndpoint,
}

impl FakePlant {
    fn new(fx: &Fixture, name: &str) -> Self {
        let bus = PlantEndpoint::plant(
            &LoopName::new(name).unwrap(),
            &fx.bus_args(),
            WaitMode::Spin,
        )
        .expect("fake plant endpoint");
        bus.wait_for_peer(
            Duration::from_secs(60),
            &std::sync::atomic::AtomicBool::new(false),
        )
        .expect("controller appears");
        Self { bus }
    }

    fn state(seq: u64) -> State {
        let mut s = State::zeroed();
        s.contract_version = CONTRACT_VERSION;
        s.seq = seq;
        s.plant_time_s = seq as f64 * 1e-3;
        s.flags = StateFlags::VELOCITIES_VALID | StateFlags::LOCKSTEP;
        s.x = plant::model::HANGING;
        s
    }

    /// Sends `state` and returns the controller's answer to it.
    fn exchange(&self, state: State) -> bus_types::Command {
        self.bus.send(state).expect("send");
        let started = Instant::now();
        loop {
            if let Some(c) = self.bus.try_receive().expect("receive")
                && c.seq == state.seq
            {
                return c;
            }
            assert!(
                started.elapsed() < TIMEOUT,
                "no answer to state {}",
                state.seq
            );
            std::thread::yield_now();
        }
    }
}

#[test]
fn the_controller_holds_on_bad_states_and_counts_each_cause() {
    let fx = Fixture::new("fbadst");
    let name = fx.loop_name("a");
    let mut ctl = fx.spawn_controller(&name, "controller", fx.controller_opts("c").spin());
    let plant = FakePlant::new(&fx, &name);
    let good = |c: &bus_types::Command| c.flags & CommandFlags::HOLD == 0 && c.u.is_finite();
    let hold_for = |c: &bus_types::Command, reason: HoldReason| {
        c.flags & CommandFlags::HOLD != 0 && c.u == 0.0 && c.hold_reason == reason as u32
    };
    let hold = |c: &bus_types::Command| hold_for(c, HoldReason::NonFinite);

    let first = plant.exchange(FakePlant::state(0));
    assert!(good(&first) && first.hold_reason == HoldReason::None as u32);
    let mut nan = FakePlant::state(1);
    nan.x[2] = f64::NAN;
    assert!(hold(&plant.exchange(nan)), "NaN angle");
    let mut inf = FakePlant::state(2);
    inf.x[0] = f64::INFINITY;
    assert!(hold(&plant.exchange(inf)), "infinite cart position");
    let mut bad_time = FakePlant::state(3);
    bad_time.plant_time_s = f64::NAN;
    assert!(hold(&plant.exchange(bad_time)), "NaN plant time");
    // Another contract's state is refused whole: its END_OF_RUN does not end the run.
    let mut version = FakePlant::state(4);
    version.contract_version = CONTRACT_VERSION + 1;
    version.flags |= StateFlags::END_OF_RUN;
    version.seq = 1_000_000;
    let answer = plant.exchange(version);
    assert!(
        hold_for(&answer, HoldReason::ContractVersion),
        "wrong contract version"
    );
    assert!(good(&plant.exchange(FakePlant::state(5))), "good again");
    // A jump in seq: counted as a gap, the state itself is good.
    assert!(good(&plant.exchange(FakePlant::state(12))));
    // Finite but beyond the preset's [state_check] bounds: a cart 3 m out, a rod at 500 rad/s.
    let mut far = FakePlant::state(13);
    far.x[0] = 3.0;
    assert!(
        hold_for(&plant.exchange(far), HoldReason::OutOfRange),
        "cart beyond the rail"
    );
    let mut spinning = FakePlant::state(14);
    spinning.x[5] = 500.0;
    assert!(
        hold_for(&plant.exchange(spinning), HoldReason::OutOfRange),
        "rod 2 at 500 rad/s"
    );
    // A real-time state (no LOCKSTEP flag) sampled a second before it was sent is stale.
    let mut stale = FakePlant::state(15);
    stale.flags &= !StateFlags::LOCKSTEP;
    stale.t_sampled_ns = plant::runtime::timing::monotonic_ns() - 1_000_000_000;
    assert!(
        hold_for(&plant.exchange(stale), HoldReason::Stale),
        "a state sampled 1 s ago"
    );
    // A state refused for its values is refused whole too: its END_OF_RUN does not end the
    // run (the controller answers the next state).
    let mut broken_last = FakePlant::state(16);
    broken_last.flags |= StateFlags::END_OF_RUN;
    broken_last.x[4] = f64::NAN;
    assert!(
        hold(&plant.exchange(broken_last)),
        "NaN in an END_OF_RUN state"
    );
    let mut last = FakePlant::state(17);
    last.flags |= StateFlags::END_OF_RUN;
    assert!(good(&plant.exchange(last)), "good again at the end");
    ctl.wait_success(TIMEOUT).unwrap();

    let cc = controller_summary(&fx.out_dir("c")).counters;
    assert_eq!(cc.states_received, 12);
    assert_eq!(cc.non_finite_states, 4);
    assert_eq!(cc.bad_version_states, 1);
    assert_eq!(cc.out_of_range_states, 2);
    assert_eq!(cc.stale_states, 1);
    assert_eq!(cc.hold_commands, 8);
    assert_eq!(cc.states_answered, 4);
    assert_eq!(cc.commands_published, 12);
    // 5 to 12 skips 6; the foreign state is not ours, so its seq (4, sent as 1e6) is a gap and
    // no restart.
    assert_eq!(cc.state_seq_gaps, 7);
    assert_eq!(cc.state_seq_regressions, 0);
    assert!(cc.end_of_run);
    let err = ctl.stderr_text();
    assert!(
        err.contains("1 states carried another contract version"),
        "{err}"
    );
}

#[test]
fn a_pause_in_real_time_states_is_an_outage_and_a_live_plant_is_not_lost() {
    let fx = Fixture::new("fpause");
    let name = fx.loop_name("a");
    let mut ctl = fx.spawn_controller(
        &name,
        "controller",
        fx.controller_opts("c")
            .event()
            .args(["--state-timeout", "0.2"]),
    );
    let plant = FakePlant::new(&fx, &name);
    // Real-time states (no LOCKSTEP flag), stamped as they are sent.
    let realtime = |seq: u64| {
        let mut s = FakePlant::state(seq);
        s.flags &= !StateFlags::LOCKSTEP;
        s.t_sampled_ns = plant::runtime::timing::monotonic_ns();
        s
    };
    for seq in 0..10 {
        plant.exchange(realtime(seq));
    }
    // No state until the controller has counted the pause as an outage (its periodic summary
    // says so), the plant's node alive all along.
    let summary = plant::runtime::timing::summary_path(
        &fx.out_dir("c"),
        plant::runtime::timing::Role::Controller,
    );
    tests::wait_until("an outage in the controller's periodic summary", || {
        plant::runtime::timing::read_json::<plant::runtime::timing::ControllerSummary>(&summary)
            .is_ok_and(|s| s.counters.state_outages >= 1)
    });
    for seq in 10..20 {
        plant.exchange(realtime(seq));
    }
    let mut last = realtime(20);
    last.flags |= StateFlags::END_OF_RUN;
    plant.exchange(last);
    ctl.wait_success(TIMEOUT).unwrap();

    let cc = controller_summary(&fx.out_dir("c")).counters;
    assert!(cc.state_outages >= 1, "{cc:?}");
    assert_eq!(cc.plant_losses, 0, "{cc:?}");
    assert_eq!(cc.states_received, 21);
    assert_eq!(cc.states_answered + cc.stale_states, cc.states_received);
    assert_eq!(cc.commands_published, 21);
}

#[test]
fn the_plant_leaves_the_safe_state_through_scattered_drops() {
    use plant::runtime::timing::PlantEventKind;
    let fx = Fixture::new("fleave");
    // An outage of 50 periods at 1 s trips the watchdog; 30 % of the commands are lost all along.
    lockstep(
        &fx,
        3.0,
        &[
            "--command-drop-burst",
            "1.0,50",
            "--command-drop-rate",
            "0.3",
            "--fault-seed",
            "5",
        ],
    );
    let p = plant_summary(&fx.out_dir("p"));
    let kinds: Vec<_> = p.events.iter().map(|e| e.kind).collect();
    assert_eq!(
        kinds,
        [
            PlantEventKind::SafeStateEntered,
            PlantEventKind::SafeStateLeft
        ],
        "{:?}",
        p.events
    );
    // Back after 20 answers with no 20-miss run between them: about 29 ticks past the outage
    // with 30 % lost. Needing 20 answers in a row would take thousands (0.7^20 = 8e-4).
    let burst_end = 1050;
    let left = p.events[1].seq;
    assert!(
        left >= burst_end + p.watchdog_periods - 1 && left < burst_end + 100,
        "left the safe state at seq {left}"
    );
    assert_eq!(p.counters.safe_state_entries, 1);
}
