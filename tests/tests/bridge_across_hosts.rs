//! One loop across two "hosts" over `bench bridge`: two private iceoryx2 namespaces (prefix and
//! root each) that share nothing, the plant and a plant-side bridge in one, the controller and
//! a controller-side bridge in the other, the bridges joined over Zenoh on loopback TCP.
#![cfg(feature = "bridge")]

use std::net::TcpListener;
use std::path::Path;
use std::process::Command;

use bench::bridge::summary::{BridgeSide, BridgeSummary, summary_path};
use bench::harness::{Launcher, Namespace};
use bus_types::LoopName;
use controller::closed_loop::{self, RunConfig};
use plant::runtime::bus::Observer;
use tests::{
    Fixture, Options, Reaped, TIMEOUT, bin, binaries, controller_summary, plant_summary, trajectory,
};

/// A TCP port on loopback nobody listens on now (the kernel's pick; released for the bridge).
fn free_port() -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind a free port");
    listener.local_addr().expect("local address").port()
}

/// The two "hosts" of a test: the fixture's iceoryx2 namespace (A: the plant and its bridge)
/// and `host_b` (the controller and its bridge), the loop, and the endpoint A's bridge listens on.
struct Hosts {
    host_b: Namespace,
    loop_name: String,
    listen: String,
}

impl Hosts {
    fn new(fx: &Fixture, host_b_prefix: &str) -> Self {
        Self {
            host_b: Namespace::new(host_b_prefix).expect("second iceoryx2 namespace"),
            loop_name: fx.loop_name("a"),
            listen: format!("tcp/127.0.0.1:{}", free_port()),
        }
    }

    /// `bench bridge` on `ns` for the loop, its summary in `out`.
    fn bridge(&self, ns: &Namespace, side: &str, out: &Path) -> Command {
        let flag = if side == "plant" {
            "--listen"
        } else {
            "--connect"
        };
        let mut cmd = Command::new(bin("bench"));
        cmd.args(["bridge", "--loop", &self.loop_name, "--side", side])
            .args([flag, &self.listen])
            .arg("--out-dir")
            .arg(out)
            .args(ns.args());
        cmd
    }

    /// The plant side's bridge on host A (`extra` added to its flags), its summary in `ba`.
    fn plant_bridge(&self, fx: &Fixture, extra: &[&str]) -> Reaped {
        let mut cmd = self.bridge(&fx.ns, "plant", &fx.out_dir("ba"));
        cmd.args(extra);
        fx.spawn("bridge-plant", cmd)
    }

    /// A controller side's bridge on host B, its summary in `out`.
    fn controller_bridge(&self, fx: &Fixture, name: &str, out: &str) -> Reaped {
        fx.spawn(
            name,
            self.bridge(&self.host_b, "controller", &fx.out_dir(out)),
        )
    }

    /// The controller on host B, its outputs in `c`; it waits for its plant long enough for
    /// both bridges to meet.
    fn controller(&self, fx: &Fixture) -> Reaped {
        let launcher = Launcher {
            binaries: binaries(),
            ns: &self.host_b,
            loop_name: LoopName::new(&self.loop_name).expect("loop name"),
        };
        launcher
            .spawn_controller(
                "controller",
                &fx.controller_opts("c").event().peer_timeout(60.0),
            )
            .expect("start the controller")
    }
}

fn bridge_summary(dir: &Path, side: BridgeSide) -> BridgeSummary {
    plant::runtime::timing::read_json(&summary_path(dir, side)).expect("bridge summary")
}

/// After a real-time plant has ended: the controller ends too (the END_OF_RUN state, or its
/// answer, may be superseded on a busy link, so one still waiting is stopped like any process,
/// exit 0 on SIGTERM), then the bridges on SIGTERM.
fn end_real_time_loop<const N: usize>(ctrl: &mut Reaped, bridges: [&mut Reaped; N]) {
    let status = ctrl
        .wait_or_terminate(std::time::Duration::from_secs(10))
        .unwrap();
    assert!(
        status.is_some_and(|s| s.success()),
        "{}",
        ctrl.stderr_text()
    );
    for b in bridges {
        b.terminate();
        b.wait_success(TIMEOUT).expect("a bridge stops on SIGTERM");
    }
}

#[test]
fn a_state_and_a_command_cross_as_their_bytes_and_a_wrong_length_is_refused() {
    use bench::bridge::wire::{decode, encode};
    use bus_types::{Command, State};
    let mut state = State::zeroed();
    state.seq = 0x0123_4567_89ab_cdef;
    state.t_sampled_ns = u64::MAX - 1;
    state.x = [
        1.0,
        -0.0,
        std::f64::consts::PI,
        f64::MIN_POSITIVE,
        1e300,
        -3.5,
    ];
    state.u_applied = f64::NAN;
    let bytes = encode(&state);
    assert_eq!(bytes.len(), 112);
    let back: State = decode(&bytes).expect("one state's bytes");
    assert_eq!(encode(&back), bytes);
    assert_eq!(back.x[1].to_bits(), (-0.0f64).to_bits());
    assert!(back.u_applied.is_nan());

    let mut command = Command::zeroed();
    command.seq = 42;
    command.u = -12.25;
    command.t_state_published_ns = 7;
    let bytes = encode(&command);
    assert_eq!(bytes.len(), 72);
    assert_eq!(decode::<Command>(&bytes), Some(command));
    assert_eq!(decode::<Command>(&bytes[1..]), None);
    assert_eq!(decode::<State>(&bytes), None);
}

#[test]
fn a_lockstep_swing_up_across_the_bridge_is_bit_identical_to_the_local_loop() {
    // Long enough to swing up and balance (the default preset balances after about 16 s).
    lockstep_across_the_bridge("bridge", 20.0, &[]);
}

#[test]
fn a_delayed_link_slows_a_lockstep_run_but_changes_no_bit() {
    // Each command waits 1 ms at the plant side's bridge: one second of plant time takes at
    // least one of wall time, and every sample still arrives, in order.
    lockstep_across_the_bridge("bridgedly", 1.0, &["--delay-ms", "1"]);
}

/// Runs the default preset in lockstep for `seconds` across two bridges (`plant_bridge` added to
/// the plant side's flags) and checks it against the in-process loop, bit for bit, and the
/// bridges' counts against the plant's.
fn lockstep_across_the_bridge(tag: &str, seconds: f64, plant_bridge: &[&str]) {
    let mut cfg = RunConfig::new(controller::Config::load("default").expect("default preset"));
    cfg.duration_s = seconds;
    cfg.record = true;
    let local = closed_loop::run(&cfg).expect("in-process run");

    let fx = Fixture::new(tag);
    let hosts = Hosts::new(&fx, "db");
    let mut plant_bridge = hosts.plant_bridge(&fx, plant_bridge);
    let mut controller_bridge = hosts.controller_bridge(&fx, "bridge-controller", "bb");
    let mut ctrl = hosts.controller(&fx);
    let mut plant = fx.spawn_plant(
        &hosts.loop_name,
        "plant",
        fx.plant_opts("p")
            .lockstep(seconds)
            .event()
            .peer_timeout(60.0),
    );
    plant
        .wait_success(TIMEOUT)
        .expect("the plant runs to its end");
    ctrl.wait_success(TIMEOUT)
        .expect("the controller answers the last state");
    plant_bridge.terminate();
    controller_bridge.terminate();
    plant_bridge
        .wait_success(TIMEOUT)
        .expect("the plant-side bridge stops on SIGTERM");
    controller_bridge
        .wait_success(TIMEOUT)
        .expect("the controller-side bridge stops on SIGTERM");

    // Every state and every command, bit for bit the in-process loop's.
    let rows = trajectory(&fx.out_dir("p"));
    assert_eq!(rows.len(), local.trajectory.len() + 1, "the states 0..=N");
    for (k, (bridged, here)) in rows.iter().zip(&local.trajectory).enumerate() {
        assert_eq!(bridged.x, here.x, "state at step {k}");
        assert_eq!(bridged.u.to_bits(), here.u.to_bits(), "u at step {k}");
    }
    assert_eq!(rows.last().unwrap().x, local.summary.final_state);
    if seconds >= 20.0 {
        assert!(local.summary.success, "the local run swings up");
    }

    // The bridges carried each state and each answer exactly once, nothing dropped.
    let p = plant_summary(&fx.out_dir("p"));
    let c = controller_summary(&fx.out_dir("c"));
    assert_eq!(p.counters.missed, 0);
    let a = bridge_summary(&fx.out_dir("ba"), BridgeSide::Plant).counters;
    let b = bridge_summary(&fx.out_dir("bb"), BridgeSide::Controller).counters;
    let states = p.counters.states_published;
    assert_eq!(states, p.counters.ticks + 1);
    assert_eq!(
        (a.out_forwarded, b.in_received, b.in_forwarded),
        (states, states, states)
    );
    assert_eq!(c.counters.states_received, states);
    let commands = c.counters.commands_published;
    assert_eq!(commands, states, "every state answered");
    assert_eq!(
        (b.out_forwarded, a.in_received, a.in_forwarded),
        (commands, commands, commands)
    );
    assert_eq!(p.counters.commands_received, commands);
    for counters in [a, b] {
        assert_eq!(counters.in_superseded, 0);
        assert_eq!(counters.out_seq_gaps, 0);
        assert_eq!(counters.in_malformed + counters.out_put_errors, 0);
        assert_eq!(counters.link_up, 1);
    }
    assert_eq!(a.last_out_seq, Some(p.last_seq));
    assert_eq!(a.last_in_seq, Some(p.last_seq));
    eprintln!(
        "lockstep across the bridge: {:.0} steps/s (debug build)",
        p.steps_per_s
    );
}

#[test]
fn over_a_link_slower_than_the_period_the_answers_within_the_command_age_drive_the_plant() {
    // Each command waits 2 ms at the plant side's bridge: it reaches the plant two periods
    // after its state or later, never while that state is the newest (unless the plant itself
    // stalls), so only `--command-max-age` lets it answer a tick.
    let fx = Fixture::new("bridgeage");
    let hosts = Hosts::new(&fx, "dg");
    let mut plant_bridge = hosts.plant_bridge(&fx, &["--delay-ms", "2"]);
    let mut controller_bridge = hosts.controller_bridge(&fx, "bridge-controller", "bb");
    let mut ctrl = hosts.controller(&fx);
    let mut plant = fx.spawn_plant(
        &hosts.loop_name,
        "plant",
        fx.plant_opts("p")
            .realtime(2.0)
            .event()
            .peer_timeout(60.0)
            .args(["--command-max-age", "4"]),
    );
    plant
        .wait_success(TIMEOUT)
        .expect("the plant runs to its end");
    end_real_time_loop(&mut ctrl, [&mut plant_bridge, &mut controller_bridge]);
    let p = plant_summary(&fx.out_dir("p"));
    assert_eq!(p.command_max_age, 4);
    let c = p.counters;
    assert_eq!(c.answered + c.missed, c.ticks, "{c:?}");
    // Aged answers drive the plant, each counted as the answer of one tick.
    assert!(c.aged_answers > 0 && c.aged_answers <= c.answered, "{c:?}");
    // The per-tick record agrees: a tick answered with age has the answer's older seq (a
    // refused one, HOLD or a non-finite u, has it too). The END_OF_RUN state's row is no tick.
    let ticks = std::fs::read_to_string(plant::runtime::timing::ticks_path(&fx.out_dir("p")))
        .expect("the ticks file");
    let aged_rows = ticks
        .lines()
        .skip(1)
        .filter(|line| {
            let f: Vec<&str> = line.split(',').collect();
            let (seq, answer): (i64, i64) = (f[0].parse().unwrap(), f[5].parse().unwrap());
            seq < c.ticks as i64 && (0..seq).contains(&answer)
        })
        .count() as u64;
    assert!(
        aged_rows >= c.aged_answers
            && aged_rows <= c.aged_answers + c.hold_commands + c.non_finite_commands,
        "{aged_rows} ticks record an older answer; {c:?}"
    );
}

#[test]
fn a_cut_link_brakes_the_plant_and_a_new_bridge_resumes_the_loop() {
    let fx = Fixture::new("bridgecut");
    let hosts = Hosts::new(&fx, "dc");
    let mut watch = fx.watch(&hosts.loop_name);
    let mut plant_bridge = hosts.plant_bridge(&fx, &[]);
    let mut first = hosts.controller_bridge(&fx, "bridge-controller-1", "bb1");
    let mut ctrl = hosts.controller(&fx);
    // Real time, ended by a signal once the loop has resumed: nothing depends on speed.
    let mut plant = fx.spawn_plant(
        &hosts.loop_name,
        "plant",
        fx.plant_opts("p")
            .realtime(600.0)
            .event()
            .peer_timeout(60.0),
    );
    let safe = |s: &bus_types::State| s.flags & bus_types::StateFlags::SAFE_STATE != 0;
    let driving = watch
        .expect("the controller driving across the bridge", TIMEOUT, |s| {
            s.seq > 500 && !safe(s)
        })
        .unwrap();
    // The cut: the controller side's bridge goes away.
    first.terminate();
    first
        .wait_success(TIMEOUT)
        .expect("the first bridge stops on SIGTERM");
    let braked = watch
        .expect("the safe state after the cut", TIMEOUT, |s| {
            s.seq > driving.seq && safe(s)
        })
        .unwrap();
    let mut second = hosts.controller_bridge(&fx, "bridge-controller-2", "bb2");
    watch
        .expect("the loop resumed by the new bridge", TIMEOUT, |s| {
            s.seq > braked.seq && !safe(s)
        })
        .unwrap();
    plant.signal(libc::SIGINT);
    plant
        .wait_success(TIMEOUT)
        .expect("the plant ends on SIGINT");
    end_real_time_loop(&mut ctrl, [&mut plant_bridge, &mut second]);

    let p = plant_summary(&fx.out_dir("p"));
    use plant::runtime::summary::PlantEventKind::{SafeStateEntered, SafeStateLeft};
    let after_cut: Vec<_> = p
        .events
        .iter()
        .filter(|e| e.seq >= driving.seq)
        .map(|e| e.kind)
        .collect();
    let entered = after_cut.iter().position(|k| *k == SafeStateEntered);
    let left_after = entered.and_then(|i| after_cut[i..].iter().position(|k| *k == SafeStateLeft));
    assert!(
        left_after.is_some(),
        "no brake then resume after the cut: {:?}",
        p.events
    );
    assert_eq!(p.counters.end_stop_hits, 0);
    let a = bridge_summary(&fx.out_dir("ba"), BridgeSide::Plant).counters;
    assert!(a.link_down >= 1 && a.link_up >= 2, "{a:?}");
    let b2 = bridge_summary(&fx.out_dir("bb2"), BridgeSide::Controller).counters;
    assert!(b2.in_forwarded > 0 && b2.out_forwarded > 0, "{b2:?}");
}

#[test]
fn a_monitor_on_the_far_side_of_the_link_records_the_samples_of_a_lockstep_run_in_order() {
    let fx = Fixture::new("bridgemon");
    let hosts = Hosts::new(&fx, "dm");
    let loop_name = &hosts.loop_name;
    let mut plant_bridge = hosts.plant_bridge(&fx, &[]);
    let mut controller_bridge = hosts.controller_bridge(&fx, "bridge-controller", "bb");
    let mut ctrl = hosts.controller(&fx);
    // The monitor joins once the bridges have met (the plant side's bridge is then the
    // controller of this bus): before that, its subscription to the states would look like
    // the far bridge's to the plant side.
    let name = LoopName::new(loop_name).expect("loop name");
    let commands = Observer::<bus_types::Command>::commands(&name, &fx.bus_args())
        .expect("observe the commands");
    tests::wait_until("the plant-side bridge on the bus", || {
        commands.publishers() > 0
    });
    // On neither bus: it sees the loop through the plant side's bridge only.
    let path = fx.dir.join("remote.mcap");
    let mut cmd = Command::new(bin("bench"));
    cmd.args([
        "monitor",
        "--loop",
        loop_name,
        "--zenoh-connect",
        &hosts.listen,
    ])
    .arg("--out")
    .arg(&path);
    let mut monitor = fx.spawn("monitor", cmd);
    monitor
        .wait_for_stderr("recording loop", TIMEOUT)
        .expect("the monitor reaches the bridge");
    let mut plant = fx.spawn_plant(
        loop_name,
        "plant",
        fx.plant_opts("p").lockstep(2.0).event().peer_timeout(60.0),
    );
    plant
        .wait_success(TIMEOUT)
        .expect("the plant runs to its end");
    ctrl.wait_success(TIMEOUT)
        .expect("the controller answers the last state");
    monitor
        .wait_success(TIMEOUT)
        .expect("the monitor ends with the run");
    for b in [&mut plant_bridge, &mut controller_bridge] {
        b.terminate();
        b.wait_success(TIMEOUT).expect("a bridge stops on SIGTERM");
    }

    let p = plant_summary(&fx.out_dir("p"));
    let ticks = p.last_seq + 1;
    let bytes = std::fs::read(&path).expect("the MCAP file");
    let mut seqs = std::collections::BTreeMap::<String, Vec<u64>>::new();
    for message in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let message = message.expect("every record parses");
        if let "/state" | "/command" = message.channel.topic.as_str() {
            let v: serde_json::Value = serde_json::from_slice(&message.data).expect("JSON");
            let seq = v["seq"].as_u64().expect("a seq");
            seqs.entry(message.channel.topic.clone())
                .or_default()
                .push(seq);
        }
    }
    // The bridges publish latest-value (congestion control Drop): on a busy machine Zenoh may
    // drop a sample on the monitor's way, never reorder or repeat one. The first and the
    // END_OF_RUN state come through (the recording starts on the bridge's answer and ends on
    // END_OF_RUN).
    for topic in ["/state", "/command"] {
        let got = seqs.get(topic).expect("the topic recorded");
        assert!(got.windows(2).all(|w| w[0] < w[1]), "{topic}: in order");
        assert_eq!(got.first(), Some(&0), "{topic}");
        assert_eq!(got.last(), Some(&(ticks - 1)), "{topic}");
        if got.len() as u64 != ticks {
            eprintln!("{topic}: {} of {ticks} (Zenoh dropped the rest)", got.len());
        }
    }
    assert_eq!(p.counters.states_published, ticks);
    let a = bridge_summary(&fx.out_dir("ba"), BridgeSide::Plant).counters;
    assert_eq!(a.link_up, 1, "the monitor is not a far bridge: {a:?}");
}
