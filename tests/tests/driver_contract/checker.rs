//! The suite's side of the bus and the checks every state must pass.

use bus_types::{CONTRACT_VERSION, State, StateFlags};
use plant::runtime::bus::{ControllerEndpoint, Wake};
use plant::runtime::timing::monotonic_ns;
use tests::TIMEOUT;

use super::good_command;

/// The flags a driver may set (`PROBE` is the simulator's in-loop floor's, never a driver's).
const DEFINED_STATE_FLAGS: u32 = StateFlags::VELOCITIES_VALID
    | StateFlags::RAIL_END_STOP
    | StateFlags::SAFE_STATE
    | StateFlags::ACTUATOR_SATURATED
    | StateFlags::SIMULATED
    | StateFlags::LOCKSTEP
    | StateFlags::COMMAND_MISSED
    | StateFlags::END_OF_RUN;

/// The suite's side of the bus, with the checks every state must pass.
pub(super) struct Checker {
    pub(super) bus: ControllerEndpoint,
    pub(super) first: Option<State>,
    pub(super) last: Option<State>,
    pub(super) period_s: Option<f64>,
    pub(super) states: u64,
    pub(super) gaps: u64,
    /// Waits that the driver's `state-ready` notification ended.
    pub(super) notified: u64,
}

impl Checker {
    pub(super) fn new(bus: ControllerEndpoint) -> Self {
        Self {
            bus,
            first: None,
            last: None,
            period_s: None,
            states: 0,
            gaps: 0,
            notified: 0,
        }
    }

    /// The next state, woken by the driver's state-ready event (so the suite leaves the
    /// driver its CPU); the driver's absence is a failure after `TIMEOUT`.
    pub(super) fn next(&mut self) -> State {
        let started = std::time::Instant::now();
        let s = loop {
            if let Some(s) = self.bus.try_receive().expect("receive") {
                break s;
            }
            assert!(started.elapsed() < TIMEOUT, "no state from the driver");
            let wake = self
                .bus
                .wait_notification(std::time::Duration::from_micros(200))
                .expect("wait for the state-ready event");
            self.notified += u64::from(wake == Wake::Notified);
        };
        self.check(&s);
        s
    }

    pub(super) fn check(&mut self, s: &State) {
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
            "flag bits a driver does not set in {s:?}"
        );
        assert!(
            s.t_sampled_ns > 0 && s.t_published_ns >= s.t_sampled_ns,
            "timestamps of {s:?}"
        );
        assert!(
            s.t_published_ns <= monotonic_ns(),
            "state published in the future: {s:?}"
        );
        if let Some(prev) = self.last {
            assert!(s.seq > prev.seq, "seq {} after {}", s.seq, prev.seq);
            assert!(
                s.t_sampled_ns > prev.t_sampled_ns,
                "sample time went back at seq {}",
                s.seq
            );
            // In lockstep the driver waits for the answer to each state before the next, so
            // the suite sees every state it publishes: a gap is a seq never published.
            assert!(
                s.flags & StateFlags::LOCKSTEP == 0 || s.seq == prev.seq + 1,
                "lockstep: seq {} after {}: {} seqs never published",
                s.seq,
                prev.seq,
                s.seq - prev.seq - 1
            );
            self.gaps += s.seq - prev.seq - 1;
            let dt = (s.plant_time_s - prev.plant_time_s) / (s.seq - prev.seq) as f64;
            match self.period_s {
                None => {
                    assert!(dt > 0.0, "plant time does not advance at seq {}", s.seq);
                    self.period_s = Some(dt);
                }
                // A simulator's time is exact; a hardware driver stamps its own clock, which
                // jitters from tick to tick.
                Some(p) if s.flags & StateFlags::SIMULATED != 0 => assert!(
                    (dt - p).abs() <= 1e-6 * p.max(1e-3),
                    "plant time per seq {dt} s, earlier {p} s (seq {})",
                    s.seq
                ),
                // The period is then the mean over the run so far.
                Some(_) => {
                    assert!(dt > 0.0, "plant time does not advance at seq {}", s.seq);
                    let first = self.first.expect("a first state");
                    self.period_s =
                        Some((s.plant_time_s - first.plant_time_s) / (s.seq - first.seq) as f64);
                }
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
        // COMMAND_MISSED says exactly whether the tick ran on the answer to the state before it
        // (the driver's own echo tells), outside the safe state where commands are ignored.
        if s.seq > 0 && s.flags & StateFlags::SAFE_STATE == 0 {
            let fresh = s.command_seq_applied == s.seq - 1;
            let missed = s.flags & StateFlags::COMMAND_MISSED != 0;
            assert!(
                fresh != missed || s.command_seq_applied == u64::MAX,
                "COMMAND_MISSED is {missed} but the command applied answers seq {} (state {})",
                s.command_seq_applied,
                s.seq
            );
        }
        self.states += 1;
        self.first.get_or_insert(*s);
        self.last = Some(*s);
    }

    pub(super) fn answer(&self, s: &State, u: f64) {
        self.bus.send(good_command(s, u)).expect("send command");
    }
}
