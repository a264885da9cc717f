//! Conformance suite of the driver contract (`bus-types/README.md`), run against any driver.
//!
//! ```sh
//! DRIVER_CMD="target/debug/plant run --clock realtime --duration 60" cargo test -p tests --test driver_contract
//! ```
//!
//! The suite is the controller: it spawns `DRIVER_CMD` with `--loop NAME --iox-prefix P
//! --iox-root DIR` appended (a driver must accept them), answers its states over the real bus
//! (woken by the state-ready event), and checks, by counts and invariants only (never wall
//! time):
//! 1. every state: contract version, finite numbers, only defined flags, seq strictly
//!    increasing (consecutive in lockstep, where every gap is a seq never published), plant
//!    time consistent with seq (exact for a simulator; for a driver's own clock, strictly
//!    increasing, the period its mean), timestamps ordered, and `COMMAND_MISSED` set exactly
//!    when the tick did not run on the answer to the state before it (the driver's own echo);
//! 2. the response to a known open-loop input (sign and units): `u = +2 m/s^2` from hanging at
//!    rest moves the cart, swings rod 1 to angles below pi and moves rod 2 as the model says,
//!    given what the driver reports it applied (and the measured rates too, where the driver
//!    measures them);
//!    the applied command is echoed in `u_applied`; a command beyond the actuator is clamped,
//!    reported as applied clamped, and flagged `ACTUATOR_SATURATED`;
//! 3. a HOLD, a NaN command and another contract's command are misses, never applied; late
//!    answers are misses too (applying one late is allowed);
//! 4. on command loss the driver enters the safe state within the watchdog limit
//!    (`DRIVER_WATCHDOG_PERIODS`, default 20, counted from the last command the driver says it
//!    applied, one period of slack) and brings the cart to rest
//!    (by its position, so positions-only drivers are judged the same) inside the rail, off
//!    the end stops; it leaves it only after as many answers as the limit;
//! 5. SIGTERM ends it cleanly: a last state flagged END_OF_RUN, then exit code 0;
//! 6. every state is announced on `state-ready` (the suite sleeps on that event).
//!
//! A lockstep driver (`DRIVER_LOCKSTEP_CMD`, or the built-in `plant run --clock lockstep`
//! when neither variable is set) is also run through 1, 5 and 6 for 500 states: there the
//! suite sees every state the driver publishes, so a skipped seq is proven by count. In real
//! time the gaps are only reported (a buffer of one cannot tell them from states the suite
//! missed while the host descheduled it).
//!
//! Without `DRIVER_CMD` the built-in simulator (`plant run`) is the driver under test.

use std::f64::consts::PI;
use std::process::Command as Process;

use bus_types::{CONTRACT_VERSION, Command, LoopName, State, StateFlags};
use plant::model::Model;
use plant::runtime::bus::{ControllerEndpoint, WaitMode};
use plant::runtime::timing::monotonic_ns;
use plant::simulator::{DEFAULT_SUBSTEPS, Limits, Simulator};
use tests::{Fixture, Reaped, TIMEOUT, bin};

#[path = "driver_contract/checker.rs"]
mod checker;
use checker::Checker;

/// `DRIVER_CMD`, or the built-in simulator with `default_extra` flags.
fn driver_words(default_extra: &[&str]) -> Vec<String> {
    match std::env::var("DRIVER_CMD") {
        Ok(cmd) => cmd.split_whitespace().map(str::to_owned).collect(),
        Err(_) => [
            bin("plant").display().to_string().as_str(),
            "run",
            "--clock",
            "realtime",
            "--duration",
            "60",
        ]
        .iter()
        .chain(default_extra)
        .map(|w| w.to_string())
        .collect(),
    }
}

fn driver_command(fx: &Fixture, loop_name: &str, words: &[String]) -> Process {
    let mut cmd = Process::new(&words[0]);
    cmd.args(&words[1..])
        .args(["--loop", loop_name])
        .args(fx.ns.args());
    cmd
}

fn watchdog_periods() -> u64 {
    std::env::var("DRIVER_WATCHDOG_PERIODS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20)
}

/// How the suite answers one state.
type MakeCommand = fn(&State) -> Command;

/// A well-formed answer to `s` asking for `u`.
fn good_command(s: &State, u: f64) -> Command {
    let mut c = Command::zeroed();
    c.seq = s.seq;
    c.u = u;
    c.t_state_sampled_ns = s.t_sampled_ns;
    c.t_state_published_ns = s.t_published_ns;
    c.t_state_received_ns = monotonic_ns();
    c.t_computed_ns = c.t_state_received_ns;
    c.t_published_ns = monotonic_ns();
    c
}

#[test]
fn the_driver_keeps_the_contract() {
    run_suite("contract", &driver_words(&[]));
}

/// The simulator as a rig's driver: whole encoder counts, positions only (skipped when
/// `DRIVER_CMD` names another driver).
#[test]
fn a_positions_only_driver_keeps_the_contract() {
    if std::env::var_os("DRIVER_CMD").is_none() {
        run_suite(
            "contractpos",
            &driver_words(&[
                "--positions-only",
                "--quantize",
                "0.0015339807878856412,0.0001",
            ]),
        );
    }
}

/// The suite tested: a small driver written from the contract passes (with its own clock,
/// and positions only, too), and each rule it breaks fails the suite at that rule's check.
#[test]
fn the_suite_passes_a_correct_driver_and_catches_each_broken_rule() {
    let driver = |defect: &str| {
        vec![
            env!("CARGO_BIN_EXE_test_driver").to_owned(),
            "--defect".to_owned(),
            defect.to_owned(),
        ]
    };
    for legal in ["none", "hardware-clock", "positions-only"] {
        run_suite(&format!("ok{}", &legal[..2]), &driver(legal));
    }
    // Each broken driver, and what the suite's failure must say (`a|b`: either): the rule it
    // broke, not whatever else went wrong on the way.
    let broken: [(&str, &str); 19] = [
        (
            "drives-in-safe-state",
            "did not brake the cart inside the rail",
        ),
        ("leaves-safe-state-at-once", "left its safe state after"),
        ("flags-every-tick-missed", "COMMAND_MISSED is true"),
        ("late-watchdog", "not in the safe state"),
        (
            "coasts-positions-only",
            "cart not at rest|did not brake the cart inside the rail",
        ),
        ("applies-hold", "HOLD: the command was applied"),
        (
            "applies-other-version",
            "another contract version: the command was applied",
        ),
        (
            "hides-saturation",
            "not clamped and flagged ACTUATOR_SATURATED",
        ),
        ("sign-flip", "(sign or units)"),
        ("wrong-units", "(sign or units)"),
        ("no-safe-state", "not in the safe state"),
        ("repeats-seq", "seq 50 after 50"),
        ("nan-state", "non-finite number"),
        ("wrong-version", "contract version of"),
        ("no-command-missed", "COMMAND_MISSED is false"),
        ("bad-exit-code", "exit after SIGTERM"),
        ("no-end-of-run", "no state with END_OF_RUN"),
        ("no-state-ready", "state-ready notifications"),
        ("reversed-rod2", "rod 2 moved by"),
    ];
    let mut wrong = Vec::new();
    for (defect, rule) in broken {
        let words = driver(defect);
        let tag = format!("br-{defect}");
        let failure = std::panic::catch_unwind(|| run_suite(&tag, &words));
        let message = match &failure {
            Ok(()) => "passed".to_owned(),
            Err(payload) => panic_message(&**payload),
        };
        if !rule.split('|').any(|r| message.contains(r)) {
            wrong.push(format!("{defect}: expected {rule:?}, got: {message}"));
        }
    }
    // In lockstep: the correct driver passes, the one that skips a seq in 50 fails.
    let lockstep = |defect: &str| {
        let mut words = driver(defect);
        words.push("--lockstep".to_owned());
        words
    };
    run_lockstep_suite("okls", &lockstep("none"));
    let words = lockstep("skips-seq");
    let failure = std::panic::catch_unwind(|| run_lockstep_suite("br-skips", &words));
    match failure {
        Ok(()) => wrong.push("skips-seq: passed the lockstep suite".to_owned()),
        Err(payload) => {
            let message = panic_message(&*payload);
            if !message.contains("seqs never published") {
                wrong.push(format!(
                    "skips-seq: expected \"seqs never published\", got: {message}"
                ));
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

/// The text of a caught panic.
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| payload.downcast_ref::<&str>().map(|s| (*s).to_owned()))
        .unwrap_or_default()
}

/// The lockstep driver of `DRIVER_LOCKSTEP_CMD`, or the built-in simulator in lockstep;
/// `None` when only `DRIVER_CMD` names a driver (a hardware driver has no lockstep).
fn lockstep_driver_words() -> Option<Vec<String>> {
    match (
        std::env::var("DRIVER_LOCKSTEP_CMD"),
        std::env::var_os("DRIVER_CMD"),
    ) {
        (Ok(cmd), _) => Some(cmd.split_whitespace().map(str::to_owned).collect()),
        (Err(_), Some(_)) => None,
        (Err(_), None) => Some(
            [bin("plant").display().to_string().as_str(), "run"]
                .iter()
                .chain(&["--clock", "lockstep", "--duration", "60"])
                .map(|w| w.to_string())
                .collect(),
        ),
    }
}

#[test]
fn the_driver_keeps_the_contract_in_lockstep() {
    if let Some(words) = lockstep_driver_words() {
        run_lockstep_suite("lockstep", &words);
    }
}

/// The rules a lockstep driver must keep besides the real-time ones, judged by count: every
/// state checked as in [`run_suite`], seq consecutive (the check of every state), plant time
/// exactly `seq x period`, and a clean end on SIGTERM.
fn run_lockstep_suite(tag: &str, words: &[String]) {
    let _one = one_at_a_time();
    let (_fx, mut ck, mut driver) = start(tag, words);
    let mut s = ck.next();
    assert!(
        s.flags & StateFlags::LOCKSTEP != 0 && s.flags & StateFlags::SIMULATED != 0,
        "a lockstep driver flags its states SIMULATED | LOCKSTEP: {s:?}"
    );
    let first = s.seq;
    while s.seq < first + 500 {
        ck.answer(&s, 0.0);
        s = ck.next();
    }
    shutdown(&mut ck, &mut driver);
    assert_eq!(ck.gaps, 0, "lockstep: seq gaps");
}

/// Answers states with `command(s)` until `n` states came; returns the states seen after the
/// first answer.
fn answer_with(
    ck: &mut Checker,
    s: &mut State,
    n: u64,
    command: impl Fn(&State) -> Command,
) -> Vec<State> {
    let from = s.seq;
    let mut seen = Vec::new();
    while s.seq < from + n {
        ck.bus.send(command(s)).expect("send command");
        *s = ck.next();
        seen.push(*s);
    }
    seen
}

/// One suite at a time: it runs a real-time loop against the driver, and two at once on a
/// 2-core machine starve each other of answers.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The turn of one suite (a suite that failed before leaves the turn free, not poisoned).
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The suite's side on a loop of its own, up before the driver `words` starts: the fixture
/// (kept until the end: it owns the namespace), the checker on the bus, the driver.
fn start(tag: &str, words: &[String]) -> (Fixture, Checker, Reaped) {
    let fx = Fixture::new(tag);
    let name = fx.loop_name("d");
    let loop_name = LoopName::new(&name).unwrap();
    let bus = ControllerEndpoint::controller(&loop_name, &fx.bus_args(), WaitMode::Event).unwrap();
    let driver = fx.spawn("driver", driver_command(&fx, &name, words));
    (fx, Checker::new(bus), driver)
}

/// The suite against the driver `words` (program and arguments); panics at the first rule broken.
fn run_suite(tag: &str, words: &[String]) {
    let _one = one_at_a_time();
    let (_fx, mut ck, mut driver) = start(tag, words);

    // 1. Hold still (u = 0) for 200 states: every state checked.
    let first = ck.next();
    assert!(
        (first.x[2] - PI).abs() < 0.05 && (first.x[4] - PI).abs() < 0.05 && first.x[1].abs() < 1e-3,
        "the suite expects the rig hanging at rest at the start: {:?}",
        first.x
    );
    ck.answer(&first, 0.0);
    let mut s = first;
    while s.seq < first.seq + 200 {
        s = ck.next();
        ck.answer(&s, 0.0);
    }
    let period = ck.period_s.expect("period seen");

    let s = open_loop_push(&mut ck, s, period);
    let s = refused_commands(&mut ck, s);
    command_loss(&mut ck, s);
    shutdown(&mut ck, &mut driver);

    // Seq gaps are reported, not judged: in real time a buffer of one cannot tell a seq never
    // published from one the next replaced while the host descheduled the suite, so any bound
    // on them fails correct drivers on a loaded machine. The lockstep suite
    // (`run_lockstep_suite`) proves the rule by count.
    // Every state is announced on `state-ready`; a driver that never notifies leaves the
    // suite's every wait to its timeout.
    assert!(
        ck.notified * 10 >= ck.states,
        "only {} state-ready notifications for {} states",
        ck.notified,
        ck.states
    );
    eprintln!(
        "driver contract: {} states checked, {} seq gaps, {} woken by state-ready, period {period} s",
        ck.states, ck.gaps, ck.notified
    );
}

/// 2. The response to a known open-loop input, against the model; returns the last state.
fn open_loop_push(ck: &mut Checker, mut s: State, period: f64) -> State {
    // 2. Known open-loop input: u = +2 m/s^2 for 0.2 s of plant time.
    let (u, push_s) = (2.0, 0.2);
    let start = s;
    let push_states = (push_s / period).round() as u64;
    let mut echoed = 0;
    // What the driver says it applied over the period ending at each state it sent.
    let mut applied: Vec<(u64, f64)> = Vec::new();
    while s.seq < start.seq + push_states {
        ck.answer(&s, u);
        s = ck.next();
        applied.push((s.seq, s.u_applied));
        if s.u_applied == u && s.command_seq_applied != u64::MAX {
            echoed += 1;
        }
    }
    let end = s;
    assert!(
        echoed > 0,
        "the applied command is never echoed in u_applied"
    );
    // The model, driven by what the driver applied (how many periods the push lasted depends
    // on how promptly the host let the suite answer); a period the suite did not see held the
    // command of the next one it saw.
    let mut model_run = Simulator::new(
        Model::default(),
        Limits::default(),
        DEFAULT_SUBSTEPS,
        plant::StateVector::from_row_slice(&start.x),
    );
    let mut next = applied.iter().peekable();
    for k in start.seq..end.seq {
        while next.peek().is_some_and(|(seq, _)| *seq <= k) {
            next.next();
        }
        model_run.step(next.peek().map_or(0.0, |(_, u)| *u), period);
    }
    // The cart is a double integrator in the delivered acceleration (sign and units).
    let moved = end.x[0] - start.x[0];
    let expected = model_run.state()[0] - start.x[0];
    assert!(
        expected > 0.0 && moved > 0.5 * expected && moved < 1.5 * expected,
        "u = +{u} m/s^2 moved the cart {moved} m; the model, given what the driver says it applied, {expected} m (sign or units)"
    );
    // From hanging, a push to the right swings rod 1 to angles below pi (the model's sign).
    let model_dth1 = model_run.state()[2] - start.x[2];
    let driver_dth1 = end.x[2] - start.x[2];
    assert!(
        model_dth1 < 0.0 && driver_dth1 < 0.0,
        "rod 1 moved by {driver_dth1} rad; the model says {model_dth1} rad"
    );
    assert!(
        (driver_dth1 - model_dth1).abs() < 0.5 * model_dth1.abs(),
        "rod 1 moved by {driver_dth1} rad; the model says {model_dth1} rad"
    );
    // Rod 2 follows rod 1 the model's way (a reversed or relative encoder does not).
    let model_dth2 = model_run.state()[4] - start.x[4];
    let driver_dth2 = end.x[4] - start.x[4];
    assert!(
        (driver_dth2 - model_dth2).abs() < 0.5 * model_dth2.abs(),
        "rod 2 moved by {driver_dth2} rad; the model says {model_dth2} rad"
    );
    // Measured rates, where the driver says they are, as the model's.
    if end.flags & StateFlags::VELOCITIES_VALID != 0 {
        for (i, name) in [(1, "x_dot"), (3, "theta1_dot"), (5, "theta2_dot")] {
            let (driver, model) = (end.x[i] - start.x[i], model_run.state()[i] - start.x[i]);
            assert!(
                driver * model > 0.0 && (driver - model).abs() < 0.5 * model.abs(),
                "{name} changed by {driver}; the model says {model}"
            );
        }
    }
    s
}

/// Saturation, then 3. the commands a driver must not apply, and late answers.
fn refused_commands(ck: &mut Checker, mut s: State) -> State {
    // A command beyond the actuator: clamped, finite, and flagged ACTUATOR_SATURATED.
    answer_with(ck, &mut s, 10, |st| good_command(st, 0.0));
    // Only a state that reports an applied answer says anything: on a stalled host every one
    // of a few may report a miss, so try again (a few periods each) until one does.
    let mut checked = 0;
    for _ in 0..5 {
        let seen = answer_with(ck, &mut s, 3, |st| good_command(st, 1000.0));
        for st in seen[1..]
            .iter()
            .filter(|st| st.flags & (StateFlags::COMMAND_MISSED | StateFlags::SAFE_STATE) == 0)
        {
            assert!(
                st.flags & StateFlags::ACTUATOR_SATURATED != 0
                    && st.u_applied > 0.0
                    && st.u_applied < 1000.0,
                "u = 1000 m/s^2 was not clamped and flagged ACTUATOR_SATURATED: {st:?}"
            );
            checked += 1;
        }
        if checked > 0 {
            break;
        }
    }
    assert!(
        checked > 0,
        "no state reported u = 1000 m/s^2 applied in 15 periods (every one a miss): the clamp was not checked"
    );

    // 3. Commands a driver must not apply: HOLD, a NaN, another contract's. Each is a miss:
    // the previous command is held (u = 0 here) and the tick flagged COMMAND_MISSED. Five in
    // a row stay below any watchdog limit.
    answer_with(ck, &mut s, 30, |st| good_command(st, 0.0));
    let bad: [(&str, MakeCommand); 3] = [
        ("HOLD", |st| {
            let mut c = good_command(st, 5.0);
            c.flags = bus_types::CommandFlags::HOLD;
            c.hold_reason = bus_types::HoldReason::OutOfRange as u32;
            c
        }),
        ("u = NaN", |st| good_command(st, f64::NAN)),
        ("another contract version", |st| {
            let mut c = good_command(st, 5.0);
            c.contract_version = CONTRACT_VERSION + 1;
            c
        }),
    ];
    for (what, command) in bad {
        let seen = answer_with(ck, &mut s, 5, command);
        // The first state seen may report the tick before the first bad command arrived.
        for st in seen[1..]
            .iter()
            .filter(|st| st.flags & StateFlags::SAFE_STATE == 0)
        {
            assert!(
                st.flags & StateFlags::COMMAND_MISSED != 0 && st.u_applied == 0.0,
                "{what}: the command was applied, or not flagged as a miss: {st:?}"
            );
        }
        answer_with(ck, &mut s, 30, |st| good_command(st, 0.0));
    }
    // Late answers, each sent only once the next state came: none is fresh, so every tick is
    // a miss (applying a late one is allowed; the echo check on every state holds either way).
    let mut late = 0;
    let mut previous = s;
    for _ in 0..5 {
        s = ck.next();
        ck.answer(&previous, 1.0);
        late += u64::from(s.flags & StateFlags::COMMAND_MISSED != 0);
        previous = s;
    }
    assert!(
        late >= 4,
        "only {late} of 5 ticks without a fresh answer flagged COMMAND_MISSED"
    );
    answer_with(ck, &mut s, 30, |st| good_command(st, 0.0));
    s
}

/// 4. Command loss: the safe state, at rest inside the rail; then leaving it.
fn command_loss(ck: &mut Checker, mut s: State) {
    // 4. Command loss: answer nothing. COMMAND_MISSED at once, SAFE_STATE within the limit,
    // then the cart at rest inside the rail.
    let lost_at = s.seq;
    let limit = watchdog_periods();
    let mut missed_seen = false;
    let mut last_not_safe = lost_at;
    // The last command the driver applied, by its own echo while it holds it: the misses are
    // counted from there, whatever the suite's answers before the loss met on the way.
    let mut held = None;
    while s.seq < lost_at + limit + 1000 {
        s = ck.next();
        let missed = s.flags & StateFlags::COMMAND_MISSED != 0;
        missed_seen |= missed;
        if s.flags & StateFlags::SAFE_STATE == 0 {
            last_not_safe = s.seq;
            if missed && s.command_seq_applied != u64::MAX {
                held = held.max(Some(s.command_seq_applied));
            }
        }
    }
    assert!(
        missed_seen,
        "no state flagged COMMAND_MISSED after commands stopped"
    );
    // The suite may miss states (seq gaps), so it checks the invariant rather than the first
    // safe state it happens to see: every state past the limit is in the safe state. After the
    // answer to state L, ticks L+1 ... L+limit miss and state L+limit+1 is the first safe one;
    // one period of slack for a driver that acts on the miss a tick later.
    let last_applied = held.unwrap_or(lost_at);
    assert!(
        last_not_safe <= last_applied + limit + 1,
        "state {last_not_safe} not in the safe state; the last command applied answered state {last_applied}, limit {limit} periods"
    );
    // At rest by its position (a positions-only driver's velocities are meaningless), and
    // not merely stopped against an end stop.
    let before = s.x[0];
    for _ in 0..100 {
        s = ck.next();
    }
    assert!(
        (s.x[0] - before).abs() < 1e-4,
        "cart not at rest in the safe state: x moved {} m over 100 states",
        s.x[0] - before
    );
    assert!(
        s.x[0].abs() < Limits::default().rail_half_length - 1e-3
            && s.flags & StateFlags::RAIL_END_STOP == 0,
        "the safe state did not brake the cart inside the rail: x = {}, flags {:#x}",
        s.x[0],
        s.flags
    );

    // Commands come back: the driver leaves the safe state, but only after as many answers as
    // its watchdog limit (one fresh command is not yet a controller back).
    let mut answers = 0;
    let mut left = false;
    for _ in 0..2000 {
        ck.answer(&s, 0.0);
        answers += 1;
        s = ck.next();
        if s.flags & StateFlags::SAFE_STATE == 0 {
            left = true;
            break;
        }
    }
    assert!(
        left,
        "the driver stays in its safe state although commands came back"
    );
    assert!(
        answers + 2 >= limit,
        "the driver left its safe state after {answers} answers; its watchdog limit is {limit}"
    );
}

/// 5. SIGTERM: a last state flagged END_OF_RUN, then exit 0.
fn shutdown(ck: &mut Checker, driver: &mut Reaped) {
    // 5. Clean shutdown: the last state carries END_OF_RUN, then exit 0.
    driver.signal(libc::SIGTERM);
    let mut ended = false;
    let mut exited = None;
    let stopping = std::time::Instant::now();
    while !ended {
        assert!(
            stopping.elapsed() < TIMEOUT,
            "the driver neither ended its run nor exited after SIGTERM"
        );
        if let Some(st) = ck.bus.try_receive().expect("receive") {
            ck.check(&st);
            ck.answer(&st, 0.0);
            ended = st.flags & StateFlags::END_OF_RUN != 0;
        } else if exited.is_some() {
            break;
        } else {
            // A state published just before the exit is still read on the next round.
            exited = driver.try_wait().unwrap();
            ck.bus
                .wait_event(std::time::Duration::from_micros(200))
                .expect("wait for the state-ready event");
        }
    }
    assert!(
        ended,
        "no state with END_OF_RUN after SIGTERM (the last seen: {})",
        ck.last.map_or(0, |l| l.seq)
    );
    let status = match exited {
        Some(status) => status,
        None => driver.wait_within(TIMEOUT).unwrap(),
    };
    assert!(
        status.success(),
        "exit after SIGTERM: {status}; stderr:\n{}",
        driver.stderr_text()
    );
}
