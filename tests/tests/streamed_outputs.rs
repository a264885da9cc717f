//! The plant streams its records: a plant killed outright (SIGKILL, no chance to write
//! anything at exit) leaves a parseable summary with the counters of about a second before, CSV
//! files holding at least the rows that summary counts, every complete row parseable, and a
//! histogram log holding the intervals up to about a second before. A controller killed
//! outright leaves its periodic summary and histogram log likewise.
//!
//! The test waits on the files themselves (the periodic summary's plant time), never on
//! sleeps, and asserts counts and invariants only.

use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

use plant::runtime::timing::{self, ControllerSummary, Metric, Outcome, PlantSummary, Role};
use tests::{Fixture, Options, TIMEOUT};

/// Plant time recorded before the kill, s.
const RECORDED_S: f64 = 2.0;

/// The periodic summary once it reports `RECORDED_S` of plant time.
fn wait_for_summary(dir: &Path, plant: &mut tests::Reaped) -> PlantSummary {
    let path = timing::summary_path(dir, Role::Plant);
    let started = Instant::now();
    loop {
        // Replaced by rename: the file is absent or whole, never torn.
        if let Ok(s) = timing::read_json::<PlantSummary>(&path)
            && s.run.outcome == Outcome::Running
            && s.plant_time_s >= RECORDED_S
        {
            return s;
        }
        assert!(
            plant.running(),
            "plant ended early:\n{}",
            plant.stderr_text()
        );
        assert!(
            started.elapsed() < TIMEOUT,
            "no periodic summary with {RECORDED_S} s of plant time:\n{}",
            plant.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// n of every metric in the histogram log at `path`, which must parse.
fn logged_counts(path: &Path) -> Vec<(Metric, u64)> {
    let logged = timing::read_interval_log(path).expect("the histogram log parses");
    Metric::ALL
        .into_iter()
        .map(|m| (m, logged.get(m.name()).map_or(0, |h| h.len())))
        .collect()
}

fn count(counts: &[(Metric, u64)], metric: Metric) -> u64 {
    counts.iter().find(|(m, _)| *m == metric).map_or(0, |c| c.1)
}

/// The complete rows of a streamed CSV after its header, each split into fields.
fn rows(path: &Path, header: &str, fields: usize) -> Vec<Vec<String>> {
    let text = fs::read_to_string(path).expect("streamed csv");
    let mut lines = timing::complete_lines(&text);
    assert_eq!(lines.next(), Some(header), "{}", path.display());
    lines
        .map(|line| {
            let f: Vec<String> = line.split(',').map(str::to_owned).collect();
            assert_eq!(f.len(), fields, "bad row {line:?} in {}", path.display());
            f
        })
        .collect()
}

#[test]
fn a_killed_plant_leaves_its_summary_and_rows_so_far() {
    let fx = Fixture::new("kill9");
    let name = fx.loop_name("a");
    let mut lp = fx.launch(
        &name,
        fx.plant_opts("p").realtime(60.0).rate(1000.0).event(),
        fx.controller_opts("c").event(),
    );
    let (plant, ctl) = (&mut lp.plant, &mut lp.controller);
    let dir = fx.out_dir("p");
    let before = wait_for_summary(&dir, plant);
    plant.signal(libc::SIGKILL);
    let status = plant.wait_within(TIMEOUT).unwrap();
    assert!(!status.success(), "the plant was killed: {status}");

    // The last periodic summary stands: whole, still "running", with counters that add up.
    let s: PlantSummary = timing::read_json(&timing::summary_path(&dir, Role::Plant)).unwrap();
    assert_eq!(s.run.outcome, Outcome::Running);
    assert!(s.last_seq >= before.last_seq);
    let c = &s.counters;
    assert!(c.ticks > 0 && c.states_published > 0 && c.commands_received > 0);
    assert_eq!(c.answered + c.missed, c.ticks);
    assert_eq!(s.last_seq, c.ticks);
    assert!(s.plant_time_s >= RECORDED_S);

    // The histogram log parses and holds the intervals before that summary: it reports 2 s of
    // plant time, so the interval ending 1 s into the run was handed over (and written) first.
    // Each tick records its lateness, interval and step before an interval ends.
    let logged = logged_counts(&timing::histograms_path(&dir, Role::Plant));
    let lateness = count(&logged, Metric::TickLateness);
    assert!(lateness > 0, "{logged:?}");
    assert_eq!(count(&logged, Metric::TickInterval), lateness, "{logged:?}");
    assert_eq!(count(&logged, Metric::PlantStep), lateness, "{logged:?}");

    // At least the rows the summary counts (0..last_seq) are on disk, each one parseable.
    let traj = rows(&timing::trajectory_path(&dir), timing::TRAJECTORY_HEADER, 9);
    let ticks = rows(
        &timing::ticks_path(&dir),
        timing::TICKS_HEADER,
        timing::TICKS_HEADER.split(',').count(),
    );
    assert!(traj.len() as u64 >= s.last_seq, "{} rows", traj.len());
    assert!(ticks.len() as u64 >= s.last_seq, "{} rows", ticks.len());
    let dt = 1.0 / s.rate_hz;
    let lost = c.records_lost;
    let mut previous = None;
    for (i, row) in ticks.iter().enumerate() {
        let v: Vec<i64> = row.iter().map(|f| f.parse().expect("integer")).collect();
        let seq = v[0] as u64;
        // In order; consecutive unless the ring was full (then counted as lost).
        assert!(
            previous.is_none_or(|p| seq > p),
            "seq {seq} after {previous:?}"
        );
        if lost == 0 {
            assert_eq!(seq, i as u64);
        }
        previous = Some(seq);
        let t: Vec<f64> = traj
            .get(i)
            .map(|r| r.iter().map(|f| f.parse().expect("float")).collect())
            .unwrap_or_default();
        if let Some(&time) = t.first() {
            assert_eq!(time, seq as f64 * dt, "trajectory row {i}");
        }
    }

    // The controller outlives its plant and ends cleanly when asked.
    ctl.signal(libc::SIGTERM);
    ctl.wait_success(TIMEOUT).unwrap();
}

/// States the controller has answered in its periodic summary before the kill.
const RECEIVED: u64 = 1000;

#[test]
fn a_killed_controller_leaves_its_summary_so_far() {
    let fx = Fixture::new("kill9c");
    let name = fx.loop_name("a");
    let mut plant = fx.spawn_plant(
        &name,
        "plant",
        fx.plant_opts("p").realtime(600.0).rate(1000.0).event(),
    );
    let mut ctl = fx.spawn_controller(&name, "controller", fx.controller_opts("c").event());
    let dir = fx.out_dir("c");
    let path = timing::summary_path(&dir, Role::Controller);
    let started = Instant::now();
    let hlog = timing::histograms_path(&dir, Role::Controller);
    let before = loop {
        // Replaced by rename: the file is absent or whole, never torn. The log's first interval
        // ends a second after the controller found the plant, which no count of states bounds
        // exactly (the plant may be late and catch up), so the log is waited on too.
        if let Ok(s) = timing::read_json::<ControllerSummary>(&path)
            && s.run.outcome == Outcome::Running
            && s.counters.states_received > RECEIVED
            && count(&logged_counts(&hlog), Metric::ControlLaw) > 0
        {
            break s;
        }
        assert!(
            ctl.running(),
            "controller ended early:\n{}",
            ctl.stderr_text()
        );
        assert!(
            plant.running(),
            "plant ended early:\n{}",
            plant.stderr_text()
        );
        assert!(
            started.elapsed() < TIMEOUT,
            "no periodic summary with {RECEIVED} states:\n{}",
            ctl.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let pid = ctl.id().unwrap();
    ctl.signal(libc::SIGKILL);
    let status = ctl.wait_within(TIMEOUT).unwrap();
    assert!(!status.success(), "the controller was killed: {status}");

    // The last periodic summary stands: whole, still "running", with counters that add up.
    let s: ControllerSummary = timing::read_json(&path).unwrap();
    assert_eq!(s.run.outcome, Outcome::Running);
    assert_eq!(s.run.pid, pid);
    let c = &s.counters;
    assert!(c.states_received >= before.counters.states_received);
    assert!(c.states_received > 0 && c.commands_published > 0 && c.states_answered > 0);
    assert!(c.commands_published <= c.states_received, "{c:?}");
    assert_eq!(c.states_answered + c.hold_commands, c.commands_published);
    assert!(!c.end_of_run);
    assert!(matches!((s.first_seq, s.last_seq), (Some(f), Some(l)) if f <= l));
    assert!(s.metrics.is_empty());
    // The histogram log still parses and keeps its intervals. Every state handled before an
    // interval ends is in it: each is received and answered once, the law runs at most once.
    let logged = logged_counts(&hlog);
    let received = count(&logged, Metric::StateToController);
    let law = count(&logged, Metric::ControlLaw);
    assert!(law > 0, "{logged:?}");
    assert!(law <= received, "{logged:?}");
    assert_eq!(
        count(&logged, Metric::ControllerCycle),
        received,
        "{logged:?}"
    );

    // The plant outlives its controller (braking in its safe state) and ends cleanly when asked.
    plant.signal(libc::SIGTERM);
    plant.wait_success(TIMEOUT).unwrap();
}
