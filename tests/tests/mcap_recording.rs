//! `bench monitor` records a lockstep loop to MCAP from outside it: every state and every
//! command (as many as the plant's ticks), with their schemas, the 3D frames, and the first
//! and last states exactly the plant's trajectory; read back with the `mcap` crate's reader,
//! with the Python `mcap` package and with Foxglove's TypeScript `@mcap/core` (the Foxglove
//! app's reader). A monitor ended by SIGTERM finishes its file too.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use tests::node::{mcap_reader, read_mcap};
use tests::python::{python, read_with};
use tests::{Fixture, Reaped, TIMEOUT, bin};

/// `bench monitor` on `loop_name` of the fixture's bus, writing `out`, started and up.
fn monitor(fx: &Fixture, loop_name: &str, out: &Path) -> Reaped {
    let mut cmd = Command::new(bin("bench"));
    cmd.args(["monitor", "--loop", loop_name, "--out"])
        .arg(out)
        .args(fx.ns.args());
    let mut m = fx.spawn("monitor", cmd);
    m.wait_for_stderr("recording loop", TIMEOUT)
        .expect("the monitor subscribes");
    m
}

/// Per topic: (schema name, message count); and the states' JSON in file order.
fn read_back(path: &Path) -> (BTreeMap<String, (String, u64)>, Vec<serde_json::Value>, u64) {
    let bytes = std::fs::read(path).expect("the MCAP file");
    let summary = mcap::Summary::read(&bytes)
        .expect("a valid summary")
        .expect("the file has a summary");
    let stats = summary.stats.expect("statistics");
    let mut topics = BTreeMap::<String, (String, u64)>::new();
    let mut states = Vec::new();
    for message in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let message = message.expect("every record parses");
        let ch = &message.channel;
        let schema = ch.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(ch.message_encoding, "json");
        let entry = topics
            .entry(ch.topic.clone())
            .or_insert((schema.name.clone(), 0));
        entry.1 += 1;
        let v: serde_json::Value = serde_json::from_slice(&message.data).expect("JSON");
        if ch.topic == "/state" {
            let t = v["plant_time_s"].as_f64().unwrap();
            assert_eq!(
                message.log_time,
                (t * 1e9).round() as u64,
                "log time is plant time"
            );
            assert_eq!(Some(message.publish_time), v["t_published_ns"].as_u64());
            states.push(v);
        }
    }
    (topics, states, stats.message_count)
}

fn x_of(state: &serde_json::Value) -> [f64; 6] {
    ["x", "x_dot", "theta1", "theta1_dot", "theta2", "theta2_dot"]
        .map(|k| state["x"][k].as_f64().expect("finite"))
}

/// What the `mcap` crate read from a lockstep run's file (per topic: schema, count; all
/// messages; the states), the plant's first and last states, and the loop recorded.
struct Expected<'a> {
    topics: &'a BTreeMap<String, (String, u64)>,
    total: u64,
    states: &'a [serde_json::Value],
    first: [f64; 6],
    last: [f64; 6],
    loop_name: &'a str,
}

/// Reads `path` with Foxglove's TypeScript reader (under `dir`): its indexed reader (the
/// summary's and every chunk's CRC checked) and its stream reader (every record in file order,
/// every chunk's CRC checked) both find what the `mcap` crate read.
fn check_with_foxglove_ts(dir: &Path, path: &Path, want: &Expected) {
    let theirs = read_mcap(&mcap_reader(dir), path);
    let indexed = &theirs["indexed"];
    let stats = &indexed["statistics"];
    assert_eq!(stats["message_count"].as_u64(), Some(want.total), "{stats}");
    assert_eq!(indexed["summary_crc_checked"], true);
    assert_eq!(indexed["data_section_crc_checked"], true);
    let chunks = stats["chunk_count"].as_u64().expect("a chunk count");
    assert!(chunks >= 1);
    assert_eq!(indexed["chunk_indexes"].as_u64(), Some(chunks));
    assert_eq!(theirs["streamed"]["chunk_count"].as_u64(), Some(chunks));
    assert_eq!(indexed["metadata"][0]["name"], "dip");
    assert_eq!(indexed["metadata"][0]["metadata"]["loop"], want.loop_name);
    for (topic, (_, n)) in want.topics {
        assert_eq!(stats["channel_message_counts"][topic].as_u64(), Some(*n));
    }
    for (reader, r) in [("indexed", indexed), ("streamed", &theirs["streamed"])] {
        assert_eq!(r["message_count"].as_u64(), Some(want.total), "{reader}");
        let topics = r["topics"].as_object().expect("topics");
        assert_eq!(topics.len(), want.topics.len(), "{reader}: {topics:?}");
        for (topic, (schema, n)) in want.topics {
            let t = &topics[topic];
            assert_eq!(
                t["schema"].as_str(),
                Some(schema.as_str()),
                "{reader} {topic}"
            );
            assert_eq!(t["schema_encoding"], "jsonschema", "{reader} {topic}");
            assert_eq!(t["message_encoding"], "json", "{reader} {topic}");
            assert_eq!(t["count"].as_u64(), Some(*n), "{reader} {topic}");
        }
        let (first, last) = (&r["first_state"], &r["last_state"]);
        assert_eq!(x_of(first), want.first, "{reader}: the first state");
        assert_eq!(x_of(last), want.last, "{reader}: the last state");
        let ours = [&want.states[0], want.states.last().unwrap()];
        for (s, ours) in [first, last].into_iter().zip(ours) {
            let t = s["plant_time_s"].as_f64().unwrap();
            assert_eq!(s["log_time"].as_u64(), Some((t * 1e9).round() as u64));
            assert_eq!(s["seq"], ours["seq"], "{reader}");
            // Compared with the crate's reading: JavaScript's JSON numbers are doubles, exact
            // for a monotonic clock's ns only up to 2^53 (104 days of uptime).
            assert_eq!(s["publish_time"], ours["t_published_ns"], "{reader}");
        }
        // The drawing is at 0; what the last state shows is stamped with its plant time.
        assert_eq!(r["first_log_time"].as_u64(), Some(0), "{reader}");
        assert_eq!(r["last_log_time"], last["log_time"], "{reader}");
    }
    assert_eq!(stats["message_start_time"], indexed["first_log_time"]);
    assert_eq!(stats["message_end_time"], indexed["last_log_time"]);
}

#[test]
fn the_monitor_records_every_sample_of_a_lockstep_run() {
    let fx = Fixture::new("mcap");
    let name = fx.loop_name("a");
    let path = fx.dir.join("run.mcap");
    let mut m = monitor(&fx, &name, &path);
    fx.run_lockstep(2.0, &[], &[]);
    m.wait_success(TIMEOUT)
        .expect("the monitor ends with the run");

    let plant = tests::plant_summary(&fx.out_dir("p"));
    let ticks = plant.last_seq + 1;
    let (topics, states, total) = read_back(&path);
    let count = |t: &str| topics.get(t).map_or(0, |e| e.1);
    let schema = |t: &str| topics.get(t).map(|e| e.0.as_str());
    assert_eq!(count("/state"), ticks, "one state per tick: {topics:?}");
    assert_eq!(count("/command"), ticks, "lockstep: one answer per state");
    assert_eq!(count("/tf"), ticks);
    assert_eq!(count("/scene"), 1);
    assert!(count("/stage") >= 2, "the swing-up changes stage");
    assert!(count("/events") >= 1, "the end of the run is an event");
    assert_eq!(total, topics.values().map(|e| e.1).sum::<u64>());
    assert_eq!(schema("/state"), Some("dip.State"));
    assert_eq!(schema("/command"), Some("dip.Command"));
    assert_eq!(schema("/tf"), Some("foxglove.FrameTransforms"));
    assert_eq!(schema("/scene"), Some("foxglove.SceneUpdate"));
    assert_eq!(schema("/events"), Some("foxglove.Log"));

    assert!(
        states.iter().zip(0u64..).all(|(s, k)| s["seq"] == k),
        "states in order"
    );
    let trajectory = tests::trajectory(&fx.out_dir("p"));
    assert_eq!(x_of(&states[0]), trajectory[0].x, "the first state");
    let last = states.last().unwrap();
    assert_eq!(x_of(last), trajectory.last().unwrap().x, "the last state");
    assert_eq!(x_of(last), plant.final_state);
    assert_eq!(
        last["flags"].as_u64().unwrap() & u64::from(bus_types::StateFlags::END_OF_RUN),
        128
    );

    // A reader the project did not write.
    let py = python(&fx.dir);
    let theirs = read_with(&py, "read_mcap.py", &path);
    assert_eq!(theirs["message_count"].as_u64(), Some(total));
    assert_eq!(theirs["crc_checked_messages"].as_u64(), Some(total), "CRCs");
    assert!(theirs["chunk_count"].as_u64().unwrap() >= 1);
    for (topic, (schema, n)) in &topics {
        let t = &theirs["topics"][topic];
        assert_eq!(t["schema"].as_str(), Some(schema.as_str()), "{topic}");
        assert_eq!(t["count"].as_u64(), Some(*n), "{topic}");
    }
    assert_eq!(x_of(&theirs["first_state"]), trajectory[0].x);
    assert_eq!(x_of(&theirs["last_state"]), plant.final_state);

    // The reader the Foxglove app opens it with.
    let want = Expected {
        topics: &topics,
        total,
        states: &states,
        first: trajectory[0].x,
        last: plant.final_state,
        loop_name: &name,
    };
    check_with_foxglove_ts(&fx.dir, &path, &want);
}

#[test]
fn a_monitor_stopped_by_sigterm_leaves_a_whole_file() {
    let fx = Fixture::new("mcapterm");
    let path = fx.dir.join("idle.mcap");
    let mut m = monitor(&fx, &fx.loop_name("none"), &path);
    m.terminate();
    let status = m.wait_within(TIMEOUT).expect("the monitor exits");
    assert!(status.success(), "{}", m.stderr_text());
    let (topics, states, total) = read_back(&path);
    assert!(states.is_empty());
    assert_eq!(
        topics.get("/scene").map(|e| e.1),
        Some(1),
        "the drawing only"
    );
    assert_eq!(total, 1);
}

#[test]
fn plant_recording_converts_a_recording_to_the_monitors_mcap() {
    let fx = Fixture::new("mcapconv");
    let rec = fx.dir.join("run.diprec");
    fx.run_lockstep(2.0, &["--record", rec.to_str().unwrap()], &[]);
    let path = fx.dir.join("converted.mcap");
    let out = Command::new(bin("plant"))
        .args(["recording", rec.to_str().unwrap(), "--mcap"])
        .arg(&path)
        .output()
        .expect("plant recording runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let plant = tests::plant_summary(&fx.out_dir("p"));
    let ticks = plant.last_seq + 1;
    let (topics, states, total) = read_back(&path);
    let count = |t: &str| topics.get(t).map_or(0, |e| e.1);
    assert_eq!(count("/state"), ticks, "{topics:?}");
    assert_eq!(count("/command"), ticks);
    assert_eq!(count("/tf"), ticks);
    assert_eq!(count("/scene"), 1);
    assert!(count("/stage") >= 2, "the swing-up changes stage");
    assert_eq!(topics["/state"].0, "dip.State");
    assert_eq!(topics["/events"].0, "foxglove.Log");
    let trajectory = tests::trajectory(&fx.out_dir("p"));
    assert_eq!(x_of(&states[0]), trajectory[0].x, "the first state");
    assert_eq!(x_of(states.last().unwrap()), plant.final_state, "the last");

    let py = python(&fx.dir);
    let theirs = read_with(&py, "read_mcap.py", &path);
    assert_eq!(theirs["message_count"].as_u64(), Some(total));
    assert_eq!(theirs["crc_checked_messages"].as_u64(), Some(total), "CRCs");
    assert_eq!(theirs["topics"]["/state"]["count"].as_u64(), Some(ticks));
    assert_eq!(x_of(&theirs["first_state"]), trajectory[0].x);
    assert_eq!(x_of(&theirs["last_state"]), plant.final_state);
    let want = Expected {
        topics: &topics,
        total,
        states: &states,
        first: trajectory[0].x,
        last: plant.final_state,
        loop_name: &fx.loop_name("a"),
    };
    check_with_foxglove_ts(&fx.dir, &path, &want);

    // A bad output path is refused before the recording is read, in one line.
    let out = Command::new(bin("plant"))
        .args([
            "recording",
            rec.to_str().unwrap(),
            "--mcap",
            "/proc/no/such.mcap",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "bad path: exit 2");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--mcap") && err.lines().count() == 1, "{err}");
}

#[test]
fn the_live_view_serves_the_channels_to_a_foxglove_websocket_client() {
    let fx = Fixture::new("mcaplive");
    let name = fx.loop_name("a");
    let mut cmd = Command::new(bin("bench"));
    cmd.args(["monitor", "--loop", &name, "--live", "--port", "0", "--out"])
        .arg(fx.dir.join("live.mcap"))
        .args(fx.ns.args());
    let mut m = fx.spawn("monitor", cmd);
    m.wait_for_stderr("recording loop", TIMEOUT)
        .expect("the monitor subscribes");
    let text = m.stderr_text();
    let port = text
        .split("ws://127.0.0.1:")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|p| p.parse::<u16>().ok())
        .unwrap_or_else(|| panic!("the monitor names its port: {text}"));

    let py = python(&fx.dir);
    let seen_path = fx.dir.join("live.json");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/live_client.py");
    let mut client = Command::new(&py);
    client.arg(script).arg(port.to_string()).arg(&seen_path);
    let mut c = fx.spawn("client", client);
    c.wait_for_stderr("subscribed", TIMEOUT)
        .expect("the client subscribes");
    fx.run_lockstep(1.0, &[], &[]);
    c.wait_success(TIMEOUT).expect("the client gets a frame");
    m.wait_success(TIMEOUT)
        .expect("the monitor ends with the run");

    let seen: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&seen_path).unwrap()).unwrap();
    assert_eq!(seen["subprotocol"], "foxglove.sdk.v1");
    assert_eq!(seen["server_info"]["name"], "dip bench monitor");
    for (topic, schema) in [
        ("/state", "dip.State"),
        ("/command", "dip.Command"),
        ("/stage", "dip.Stage"),
        ("/events", "foxglove.Log"),
        ("/tf", "foxglove.FrameTransforms"),
        ("/scene", "foxglove.SceneUpdate"),
    ] {
        let ch = &seen["channels"][topic];
        assert_eq!(ch["schema_name"], schema, "{topic}");
        assert_eq!(ch["encoding"], "json", "{topic}");
        assert_eq!(ch["schema_encoding"], "jsonschema", "{topic}");
    }
    let frame = &seen["frame"];
    assert_eq!(frame["opcode"], 1, "a message data frame");
    assert_eq!(frame["subscription"], 7);
    let state = &frame["payload"];
    assert!(state["seq"].is_u64(), "a state: {state}");
    let t = state["plant_time_s"].as_f64().unwrap();
    assert_eq!(frame["log_time"].as_u64(), Some((t * 1e9).round() as u64));
}
