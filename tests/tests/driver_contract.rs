//! Conformance suite of the driver contract (`bus-types/README.md`), run against any driver.
//!
//! ```sh
//! DRIVER_CMD="target/debug/plant run --clock realtime --duration 60" cargo test -p tests --test driver_contract
//! ```
//!
//! The suite is the controller: it spawns `DRIVER_CMD` with `--loop NAME --iox-prefix P
//! --iox-root DIR` appended (a driver must accept them), answers its states over the real bus,
//! and checks, by counts and invariants only (never wall time):
//! 1. every state: contract version, finite numbers, only defined flags, seq strictly
//!    increasing, plant time consistent with seq, timestamps ordered;
//! 2. the response to a known open-loop input (sign and units): `u = +2 m/s^2` from hanging at
//!    rest moves the cart right by about `t^2` m and swings rod 1 to angles below pi, as the
//!    model says; the applied command is echoed in `u_applied`;
//! 3. on command loss the driver flags the miss, enters the safe state within the watchdog
//!    limit (`DRIVER_WATCHDOG_PERIODS`, default 20) and brings the cart to rest inside the rail;
//!    it leaves it when commands come back;
//! 4. SIGTERM ends it cleanly (exit code 0).
//!
//! Without `DRIVER_CMD` the built-in simulator (`plant run`) is the driver under test.

use std::f64::consts::PI;
use std::process::Command as Process;

use bus_types::{CONTRACT_VERSION, Command, LoopName, State, StateFlags};
use plant::bus::{BusArgs, ControllerEndpoint, WaitMode};
use plant::model::Model;
use plant::simulator::{DEFAULT_SUBSTEPS, Limits, Simulator};
use plant::timing::monotonic_ns;
use tests::{Fixture, TIMEOUT, bin};

const DEFINED_STATE_FLAGS: u32 = StateFlags::VELOCITIES_VALID
    | StateFlags::RAIL_END_STOP
    | StateFlags::SAFE_STATE
    | StateFlags::ACTUATOR_SATURATED
    | StateFlags::SIMULATED
    | StateFlags::LOCKSTEP
    | StateFlags::COMMAND_MISSED
    | StateFlags::END_OF_RUN;

fn driver_command(fx: &Fixture, loop_name: &str) -> Process {
    let words: Vec<String> = match std::env::var("DRIVER_CMD") {
        Ok(cmd) => cmd.split_whitespace().map(str::to_owned).collect(),
        Err(_) => vec![
            bin("plant").display().to_string(),
            "run".into(),
            "--clock".into(),
            "realtime".into(),
            "--duration".into(),
            "60".into(),
        ],
    };
    let mut cmd = Process::new(&words[0]);
    cmd.args(&words[1..])
        .args(["--loop", loop_name])
        .arg("--iox-prefix")
        .arg(&fx.prefix)
        .arg("--iox-root")
        .arg(&fx.iox_root);
    cmd
}

fn watchdog_periods() -> u64 {
    std::env::var("DRIVER_WATCHDOG_PERIODS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20)
}

/// The suite's side of the bus, with the checks every state must pass.
struct Checker {
    bus: ControllerEndpoint,
    last: Option<State>,
    period_s: Option<f64>,
    states: u64,
    gaps: u64,
}

impl Checker {
    /// The next state (spinning; the driver's absence is a failure after `TIMEOUT`).
    fn next(&mut self) -> State {
        let started = std::time::Instant::now();
        let s = loop {
            if let Some(s) = self.bus.try_receive().expect("receive") {
                break s;
            }
            assert!(started.elapsed() < TIMEOUT, "no state from the driver");
            std::hint::spin_loop();
        };
        self.check(&s);
        s
    }

    fn check(&mut self, s: &State) {
        assert_eq!(
            s.contract_version, CONTRACT_VERSION,
            "contract version of {s:?}"
        );
        assert!(
            s.x.iter().all(|v| v.is_finite())
                && s.plant_time_s.is_finite()
                && s.u_applied.is_finite(),
            "non-finite number in {s:?}"
        );
        assert_eq!(
            s.flags & !DEFINED_STATE_FLAGS,
            0,
            "undefined flag bits in {s:?}"
        );
        assert!(
            s.t_sampled_ns > 0 && s.t_published_ns >= s.t_sampled_ns,
            "timestamps of {s:?}"
        );
        assert!(
            s.t_published_ns <= monotonic_ns(),
            "state published in the future: {s:?}"
        );
        if let Some(prev) = &self.last {
            assert!(s.seq > prev.seq, "seq {} after {}", s.seq, prev.seq);
            assert!(
                s.t_sampled_ns > prev.t_sampled_ns,
                "sample time went back at seq {}",
                s.seq
            );
            self.gaps += s.seq - prev.seq - 1;
            let dt = (s.plant_time_s - prev.plant_time_s) / (s.seq - prev.seq) as f64;
            match self.period_s {
                None => {
                    assert!(dt > 0.0, "plant time does not advance at seq {}", s.seq);
                    self.period_s = Some(dt);
                }
                Some(p) => assert!(
                    (dt - p).abs() <= 1e-6 * p.max(1e-3),
                    "plant time per seq {dt} s, earlier {p} s (seq {})",
                    s.seq
                ),
            }
            if s.flags & StateFlags::SIMULATED != 0 {
                let p = self.period_s.unwrap();
                assert!(
                    (s.plant_time_s - s.seq as f64 * p).abs() < 1e-9,
                    "simulated plant time {} is not seq {} x period {p}",
                    s.plant_time_s,
                    s.seq
                );
            }
        }
        self.states += 1;
        self.last = Some(*s);
    }

    fn answer(&self, s: &State, u: f64) {
        let mut c = Command::zeroed();
        c.seq = s.seq;
        c.u = u;
        c.t_state_sampled_ns = s.t_sampled_ns;
        c.t_state_published_ns = s.t_published_ns;
        c.t_state_received_ns = monotonic_ns();
        c.t_computed_ns = c.t_state_received_ns;
        c.t_published_ns = monotonic_ns();
        self.bus.send(c).expect("send command");
    }
}

#[test]
fn the_driver_keeps_the_contract() {
    let fx = Fixture::new("contract");
    let name = fx.loop_name("d");
    let loop_name = LoopName::new(&name).unwrap();
    let bus_args = BusArgs {
        iox_prefix: Some(fx.prefix.clone()),
        iox_root: Some(fx.iox_root.clone()),
        ..Default::default()
    };
    let bus = ControllerEndpoint::controller(&loop_name, &bus_args, WaitMode::Spin).unwrap();
    let mut driver = fx.spawn("driver", driver_command(&fx, &name));
    let mut ck = Checker {
        bus,
        last: None,
        period_s: None,
        states: 0,
        gaps: 0,
    };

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

    // 2. Known open-loop input: u = +2 m/s^2 for 0.2 s of plant time.
    let (u, push_s) = (2.0, 0.2);
    let start = s;
    let push_states = (push_s / period).round() as u64;
    let mut echoed = 0;
    while s.seq < start.seq + push_states {
        ck.answer(&s, u);
        s = ck.next();
        if s.u_applied == u && s.command_seq_applied != u64::MAX {
            echoed += 1;
        }
    }
    let end = s;
    let elapsed = end.plant_time_s - start.plant_time_s;
    assert!(
        echoed > 0,
        "the applied command is never echoed in u_applied"
    );
    // The cart is a double integrator in the commanded acceleration: x = u t^2 / 2 from rest,
    // give or take the periods the command spent in flight (real time).
    let moved = end.x[0] - start.x[0];
    let expected = 0.5 * u * elapsed * elapsed;
    assert!(
        moved > 0.5 * expected && moved < 1.5 * expected,
        "u = +{u} m/s^2 for {elapsed} s moved the cart {moved} m, expected about {expected} m (sign or units)"
    );
    // From hanging, a push to the right swings rod 1 to angles below pi (the model's sign).
    let mut model_run = Simulator::new(
        Model::default(),
        Limits::default(),
        DEFAULT_SUBSTEPS,
        plant::StateVector::from_row_slice(&start.x),
    );
    let steps = (elapsed / period).round() as u64;
    for _ in 0..steps {
        model_run.step(u, period);
    }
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

    // 3. Command loss: answer nothing. COMMAND_MISSED at once, SAFE_STATE within the limit,
    // then the cart at rest inside the rail.
    let lost_at = s.seq;
    let limit = watchdog_periods();
    let mut missed_seen = false;
    let mut last_not_safe = lost_at;
    while s.seq < lost_at + limit + 1000 {
        s = ck.next();
        missed_seen |= s.flags & StateFlags::COMMAND_MISSED != 0;
        if s.flags & StateFlags::SAFE_STATE == 0 {
            last_not_safe = s.seq;
        }
    }
    assert!(
        missed_seen,
        "no state flagged COMMAND_MISSED after commands stopped"
    );
    // The suite may miss states (seq gaps), so it checks the invariant rather than the first
    // safe state it happens to see: every state past the limit is in the safe state. The slack
    // covers the answer in flight when the suite stopped and the tick that detects the miss.
    assert!(
        last_not_safe <= lost_at + limit + 5,
        "state {last_not_safe} not in the safe state; commands stopped after {lost_at}, limit {limit} periods"
    );
    assert!(
        s.x[1].abs() < 1e-3,
        "cart not at rest in the safe state: x_dot = {}",
        s.x[1]
    );
    assert!(
        s.x[0].abs() <= Limits::default().rail_half_length,
        "cart off the rail: {}",
        s.x[0]
    );

    // Commands come back: the driver leaves the safe state.
    let mut left = false;
    for _ in 0..2000 {
        ck.answer(&s, 0.0);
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

    // 4. Clean shutdown.
    driver.signal(libc::SIGTERM);
    let status = driver.wait(TIMEOUT);
    assert!(
        status.success(),
        "exit after SIGTERM: {status}; stderr:\n{}",
        driver.stderr()
    );
    // Every seq between the first and the last is accounted for: seen, or a gap.
    assert_eq!(ck.states + ck.gaps, s.seq - first.seq + 1);
    eprintln!(
        "driver contract: {} states checked, {} seq gaps seen by the suite (host scheduling), period {period} s",
        ck.states, ck.gaps
    );
}
