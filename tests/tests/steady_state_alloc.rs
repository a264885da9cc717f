//! The steady-state loops of both processes allocate nothing of their own.
//!
//! The plant and controller loops (the controller's with the swing-up and with a calibration
//! run's excitation) (the same library code the binaries run) each run in their
//! own thread over a real iceoryx2 bus; a counting global allocator counts the allocations of
//! each thread over a measured window of iterations. Both stream their files as `--out-dir`
//! does (the plant its rows and summary, the controller its periodic summary), through rings
//! to writer threads whose allocations are their own.
//!
//! iceoryx2 0.10 itself allocates once per published sample: `Publisher::loan_uninit` boxes a
//! small shared state (`ChunkMutSharedState`, an `Rc` for `ipc::Service`) that is freed when
//! the sample is sent. So the tests first measure what one `Endpoint::send` costs on its own,
//! then require each loop's count to be exactly one send's worth per iteration: the loops add
//! nothing. (No locks either: `ipc::Service` ports are single-threaded, and the loops hold no
//! mutex; see `plant::runtime::bus`.)
//!
//! The observer (`bench monitor`'s recorder) is measured per sample too: its receive allocates
//! nothing, its MCAP writer a bounded amount.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use bus_types::LoopName;
use controller::Controller;
use controller::bus_law::BusLaw;
use controller::excite_run::ExciteRun;
use controller::runner::{ControllerLoop, Handled, Progress};
use plant::runner::{ClockMode, PlantConfig, PlantLoop, TickStatus};
use plant::runtime::bus::{BusArgs, ControllerEndpoint, PlantEndpoint, WaitMode};
use plant::runtime::output::StreamFile;
use plant::runtime::{intervals, stream, timing};
use plant::{Limits, Params};
use tests::Fixture;

struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: forwards to the system allocator; counting touches only a const thread-local.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const WARMUP: u64 = 200;
const MEASURED: u64 = 1500;

fn bus_args(fx: &Fixture) -> BusArgs {
    fx.bus_args()
}

fn plant_config(
    name: &str,
    clock: ClockMode,
    wait: WaitMode,
    ticks: u64,
    rate: f64,
) -> PlantConfig {
    PlantConfig {
        loop_name: LoopName::new(name).unwrap(),
        clock,
        rate_hz: rate,
        ticks,
        init: plant::model::HANGING,
        params: Params::default(),
        limits: Limits::default(),
        substeps: 4,
        wait,
        watchdog_periods: 20,
        command_max_age: 0,
        peer_timeout: Duration::from_secs(30),
        phase_ns: plant::runner::schedule_phase_ns((1e9 / rate).round() as u64, None).unwrap(),
    }
}

/// Streams `p`'s records to `out` as `plant run --out-dir` does (the writer thread may
/// allocate; the loop's thread, which is the one counted, hands rows over a ring).
fn stream_to(p: &mut PlantLoop<plant::backend::SimBackend>, out: &Path) -> stream::Writer {
    let files = stream::StreamFiles {
        trajectory: StreamFile::create(&timing::trajectory_path(out)).unwrap(),
        ticks: StreamFile::create(&timing::ticks_path(out)).unwrap(),
        histograms: StreamFile::create(&timing::histograms_path(out, timing::Role::Plant)).unwrap(),
        summary: timing::summary_path(out, timing::Role::Plant),
    };
    let info = running_info(p.config().loop_name.as_str(), p.config().wait);
    let template = p.summary(timing::Outcome::Running, info);
    let (tx, writer) = stream::start(files, template, p.config().dt()).unwrap();
    p.attach_stream(tx);
    writer
}

/// Runs the plant to the end, streaming its records to `out` (pinging the in-loop floor with
/// `probe`); returns the allocations of the measured ticks, the counters, and the samples it
/// sent in the measured ticks (states and pings).
fn run_plant(
    cfg: PlantConfig,
    args: BusArgs,
    out: PathBuf,
    probe: bool,
) -> (u64, plant::runtime::timing::PlantCounters, u64) {
    let bus = PlantEndpoint::plant(&cfg.loop_name, &args, cfg.wait).unwrap();
    let backend = cfg.sim_backend();
    let mut p = PlantLoop::new(cfg, backend, bus).unwrap();
    if probe {
        p.attach_probe().unwrap();
    }
    let writer = stream_to(&mut p, &out);
    p.wait_for_peer().unwrap();
    p.start().unwrap();
    let sent = |p: &PlantLoop<_>| p.counters().states_published + p.counters().probes_sent;
    let tick = |p: &mut PlantLoop<_>| match p.tick() {
        Ok(TickStatus::Running) => true,
        Ok(TickStatus::Ended) => false,
        Err(_) => panic!("plant loop stopped"),
    };
    for _ in 0..WARMUP {
        assert!(tick(&mut p));
    }
    let (before, sent_before) = (allocations(), sent(&p));
    for _ in 0..MEASURED {
        assert!(tick(&mut p));
    }
    let measured = allocations() - before;
    let window_sends = sent(&p) - sent_before;
    while tick(&mut p) {}
    // Closes the rings: the writer drains them and ends.
    p.collect_final_answer();
    assert!(writer.finish().is_empty());
    let c = *p.counters();
    // The streamed intervals add up to the whole run's histograms.
    let logged =
        timing::read_interval_log(&timing::histograms_path(&out, timing::Role::Plant)).unwrap();
    for m in timing::Metric::ALL {
        assert_eq!(
            logged[m.name()].len(),
            p.recorder().histogram(m).len(),
            "{m:?}"
        );
    }
    let text = std::fs::read_to_string(timing::trajectory_path(&out)).unwrap();
    assert_eq!(
        text.lines().count() as u64,
        1 + c.ticks + 1 - c.records_lost
    );
    (measured, c, window_sends)
}

/// Streams `c`'s periodic summary to `out` as `controller run --out-dir` does (the writer
/// thread may allocate; the loop's thread, which is the one counted, hands snapshots over a
/// ring).
fn controller_stream_to<L: BusLaw>(c: &mut ControllerLoop<L>, out: &Path) -> stream::Writer {
    let info = running_info("alloc", WaitMode::Spin);
    let template = c.summary("default", info);
    let path = timing::summary_path(out, timing::Role::Controller);
    let hlog = timing::histograms_path(out, timing::Role::Controller);
    let (intervals, log) = intervals::open(&hlog, timing::Role::Controller).unwrap();
    c.attach_intervals(intervals);
    let (tx, writer) = stream::start_summary_writer(
        "controller",
        path,
        template,
        Some(log),
        |s, p: &Progress| p.update(s),
    )
    .unwrap();
    c.attach_progress(tx);
    writer
}

/// Answers states with `law`, streaming the periodic summary to `out`; with `answer_limit`, stops
/// answering after that many states (to starve the plant) and stays connected until the
/// plant says it is done (or its thread is gone).
/// Returns the allocations over the measured states and their number.
fn run_controller<L: BusLaw>(
    name: &str,
    args: BusArgs,
    wait: WaitMode,
    answer_limit: Option<(u64, mpsc::Receiver<()>)>,
    out: PathBuf,
    law: L,
) -> (u64, u64, u64, u64) {
    let loop_name = LoopName::new(name).unwrap();
    let bus = ControllerEndpoint::controller(&loop_name, &args, wait).unwrap();
    let mut c = ControllerLoop::new(bus, law, false, Duration::from_secs(30));
    // In real time the law is rehearsed before each state is due (lockstep never does).
    c.set_rehearsal(Duration::from_micros(100));
    c.wait_for_peer().unwrap();
    let next = |c: &mut ControllerLoop<L>| match c.handle_next().unwrap() {
        Handled::Answered { end_of_run, .. } => !end_of_run,
        Handled::Nothing => panic!("signal"),
    };
    let limit = answer_limit.as_ref().map_or(u64::MAX, |(n, _)| *n);
    let warm = WARMUP.min(limit / 3);
    for _ in 0..warm {
        assert!(next(&mut c));
    }
    // Attached only now: the first snapshot is due at once, so it is sent inside the measured
    // window, however short the window is. The log holds what is recorded from here on.
    let unlogged: Vec<u64> = timing::Metric::ALL
        .iter()
        .map(|&m| c.recorder().histogram(m).len())
        .collect();
    let writer = controller_stream_to(&mut c, &out);
    let rehearsed_before = c.counters().rehearsals;
    let echoed_before = c.counters().probes_echoed;
    let before = allocations();
    let measured_n = MEASURED.min(limit - warm - 1);
    for _ in 0..measured_n {
        assert!(next(&mut c));
    }
    let measured = allocations() - before;
    let rehearsed = c.counters().rehearsals - rehearsed_before;
    let echoed = c.counters().probes_echoed - echoed_before;
    match answer_limit {
        None => while next(&mut c) {},
        // Stay connected but silent until the plant is done: a peer leaving changes the
        // connections, and iceoryx2 allocates when it updates them (not steady state).
        Some((_, plant_done)) => {
            let _ = plant_done.recv_timeout(tests::TIMEOUT);
        }
    }
    c.close_progress();
    assert!(writer.finish().is_empty());
    let logged =
        timing::read_interval_log(&timing::histograms_path(&out, timing::Role::Controller))
            .unwrap();
    for (m, before) in timing::Metric::ALL.into_iter().zip(unlogged) {
        let whole = c.recorder().histogram(m).len();
        assert_eq!(logged[m.name()].len(), whole - before, "{m:?}");
    }
    let s: timing::ControllerSummary =
        timing::read_json(&timing::summary_path(&out, timing::Role::Controller)).unwrap();
    assert_eq!(s.run.outcome, timing::Outcome::Running);
    assert!(s.counters.states_received > warm, "{:?}", s.counters);
    (measured, measured_n, rehearsed, echoed)
}

/// Allocations of one `Endpoint::send` (iceoryx2's per-loan box), measured on a scratch loop.
fn allocations_per_send(fx: &Fixture) -> u64 {
    let name = LoopName::new(&fx.loop_name("scratch")).unwrap();
    let bus = PlantEndpoint::plant(&name, &bus_args(fx), WaitMode::Spin).unwrap();
    let state = bus_types::State::zeroed();
    for _ in 0..10 {
        bus.send(state).unwrap();
    }
    let before = allocations();
    for _ in 0..100 {
        bus.send(state).unwrap();
    }
    let per_100 = allocations() - before;
    assert_eq!(per_100 % 100, 0, "sends do not allocate a constant amount");
    per_100 / 100
}

fn lockstep_case<L: BusLaw + Send + 'static>(tag: &str, wait: WaitMode, law: L) {
    let fx = Fixture::new(tag);
    let name = fx.loop_name("a");
    let per_send = allocations_per_send(&fx);
    let ticks = WARMUP + MEASURED + 100;
    let cfg = plant_config(&name, ClockMode::Lockstep, wait, ticks, 1000.0);
    let (pa, ca) = (bus_args(&fx), bus_args(&fx));
    let out = fx.out_dir("p");
    let plant = std::thread::spawn(move || run_plant(cfg, pa, out, false));
    let ctl_name = name.clone();
    let ctl_out = fx.out_dir("c");
    let ctl = std::thread::spawn(move || run_controller(&ctl_name, ca, wait, None, ctl_out, law));
    let (plant_allocs, counters, _) = plant.join().unwrap();
    let (ctl_allocs, ctl_measured, rehearsed, _) = ctl.join().unwrap();
    assert_eq!(ctl_measured, MEASURED);
    assert_eq!(rehearsed, 0, "a lockstep loop rehearsed");
    assert_eq!(counters.ticks, ticks);
    assert_eq!(counters.answered, ticks);
    // One state published per tick, one command per state; nothing else.
    assert_eq!(
        plant_allocs,
        MEASURED * per_send,
        "plant allocated beyond its sends in {MEASURED} lockstep ticks"
    );
    assert_eq!(
        ctl_allocs,
        MEASURED * per_send,
        "controller allocated beyond its sends in {MEASURED} states"
    );
}

#[test]
fn lockstep_loops_allocate_nothing_spinning() {
    lockstep_case("allocspin", WaitMode::Spin, Controller::default());
}

#[test]
fn lockstep_loops_allocate_nothing_blocking_on_events() {
    lockstep_case("allocevent", WaitMode::Event, Controller::default());
}

#[test]
fn the_excitation_loop_allocates_nothing() {
    // Longer than the run, so every measured state is answered by the excitation itself.
    let law = ExciteRun::new(20.0, plant::Limits::default().u_max);
    lockstep_case("allocexc", WaitMode::Spin, law);
}

#[test]
fn realtime_plant_allocates_nothing_through_misses_and_the_safe_state() {
    let fx = Fixture::new("allocrt");
    let name = fx.loop_name("a");
    // The controller answers 300 states, then goes quiet: the measured window of the plant
    // covers answered ticks, misses, the watchdog and the safe state.
    let per_send = allocations_per_send(&fx);
    let ticks = WARMUP + MEASURED + 50;
    let cfg = plant_config(&name, ClockMode::Realtime, WaitMode::Event, ticks, 2000.0);
    let (pa, ca) = (bus_args(&fx), bus_args(&fx));
    let out = fx.out_dir("p");
    let (done, plant_done) = mpsc::channel();
    let plant = std::thread::spawn(move || {
        let result = run_plant(cfg, pa, out, false);
        let _ = done.send(());
        result
    });
    let ctl_name = name.clone();
    let ctl_out = fx.out_dir("c");
    let ctl = std::thread::spawn(move || {
        run_controller(
            &ctl_name,
            ca,
            WaitMode::Event,
            Some((300, plant_done)),
            ctl_out,
            Controller::default(),
        )
    });
    let (plant_allocs, counters, _) = plant.join().unwrap();
    let (ctl_allocs, ctl_measured, rehearsed, _) = ctl.join().unwrap();
    assert_eq!(counters.ticks, ticks);
    assert_eq!(counters.answered + counters.missed, ticks);
    // Rehearsed between the answered states, inside the measured window.
    assert!(rehearsed > 0, "no rehearsal in real time");
    assert!(counters.safe_state_entries >= 1, "{counters:?}");
    assert_eq!(
        plant_allocs,
        MEASURED * per_send,
        "real-time plant allocated beyond its sends"
    );
    assert_eq!(
        ctl_allocs,
        ctl_measured * per_send,
        "controller allocated beyond its sends"
    );
}

#[test]
fn the_in_loop_floor_allocates_nothing_beyond_its_sends() {
    let fx = Fixture::new("allocprobe");
    let name = fx.loop_name("a");
    let per_send = allocations_per_send(&fx);
    // Room for the states a busy host makes the controller skip (it answers the newest).
    let ticks = WARMUP + MEASURED + 1000;
    let cfg = plant_config(&name, ClockMode::Realtime, WaitMode::Spin, ticks, 1000.0);
    let (pa, ca) = (bus_args(&fx), bus_args(&fx));
    let out = fx.out_dir("p");
    let plant = std::thread::spawn(move || run_plant(cfg, pa, out, true));
    let ctl_name = name.clone();
    let ctl_out = fx.out_dir("c");
    let ctl = std::thread::spawn(move || {
        let law = Controller::default();
        run_controller(&ctl_name, ca, WaitMode::Spin, None, ctl_out, law)
    });
    let (plant_allocs, counters, plant_sends) = plant.join().unwrap();
    let (ctl_allocs, ctl_measured, _, echoed) = ctl.join().unwrap();
    assert_eq!(counters.ticks, ticks);
    // At most a ping a period; an answer counted only once echoed.
    assert!(counters.probes_sent <= ticks, "{counters:?}");
    assert!(counters.probes_answered <= counters.probes_sent);
    assert!(counters.probes_answered > 0, "no ping echoed: {counters:?}");
    // The echoes come on the loop's own command service: none was taken for a command.
    assert_eq!(counters.unexpected_commands, 0, "{counters:?}");
    assert!(counters.commands_received <= counters.states_published);
    // One state and at most one ping per tick; one command per state and one echo per ping:
    // the probe's sends are all it adds.
    assert!((MEASURED..=2 * MEASURED).contains(&plant_sends));
    assert_eq!(
        plant_allocs,
        plant_sends * per_send,
        "plant allocated beyond its states and pings"
    );
    assert_eq!(
        ctl_allocs,
        (ctl_measured + echoed) * per_send,
        "controller allocated beyond its commands and echoes ({ctl_measured} states, {echoed} echoes, {per_send} per send)"
    );
    // Every answered ping left its round trip in the per-tick file (but rows the writer's
    // ring lost), and no other row has one.
    let text = std::fs::read_to_string(timing::ticks_path(&fx.out_dir("p"))).unwrap();
    let rows = text
        .lines()
        .skip(1)
        .filter(|l| l.rsplit(',').next() != Some("0"))
        .count() as u64;
    assert!(
        rows <= counters.probes_answered
            && rows + counters.records_lost >= counters.probes_answered,
        "{rows} rows with a probe, {counters:?}"
    );
}

/// As [`run_plant`], with faults injected; also returns the states published in the window.
fn run_faulted_plant(
    cfg: PlantConfig,
    args: BusArgs,
    faults: &plant::faults::FaultSpec,
) -> (u64, u64, plant::runtime::timing::PlantCounters) {
    let bus = PlantEndpoint::plant(&cfg.loop_name, &args, cfg.wait).unwrap();
    let backend = cfg.sim_backend();
    let mut p = PlantLoop::new(cfg, backend, bus).unwrap();
    p.set_faults(faults).unwrap();
    p.wait_for_peer().unwrap();
    p.start().unwrap();
    let tick = |p: &mut PlantLoop<_>| match p.tick() {
        Ok(TickStatus::Running) => true,
        Ok(TickStatus::Ended) => false,
        Err(_) => panic!("plant loop stopped"),
    };
    for _ in 0..WARMUP {
        assert!(tick(&mut p));
    }
    let published_before = p.counters().states_published;
    let before = allocations();
    for _ in 0..MEASURED {
        assert!(tick(&mut p));
    }
    let measured = allocations() - before;
    let published = p.counters().states_published - published_before;
    while tick(&mut p) {}
    p.collect_final_answer();
    (measured, published, *p.counters())
}

#[test]
fn lockstep_plant_allocates_nothing_while_injecting_faults() {
    let fx = Fixture::new("allocflt");
    let name = fx.loop_name("a");
    let per_send = allocations_per_send(&fx);
    // Drops leave the controller fewer states: enough ticks that it still sees its window.
    let ticks = WARMUP + MEASURED + 400;
    let cfg = plant_config(&name, ClockMode::Lockstep, WaitMode::Spin, ticks, 1000.0);
    // Every path of the injector inside the measured window (ticks 200..1700).
    let faults = plant::faults::FaultSpec::from_toml_str(
        "seed = 4\nnoise = { theta1 = 0.001, theta2 = 0.001 }\nbias = { x = 0.001 }\n\
         stuck = { channel = \"theta2\", from_s = 0.5, until_s = 0.6 }\n\
         state_drops = { rate = 0.02, burst_at_s = 0.8, burst_periods = 5 }\n\
         state_delay_periods = 2\ncommand_delay_periods = 3\n\
         command_drops = { rate = 0.02, burst_at_s = 1.0, burst_periods = 4 }\n\
         [[kicks]]\nt_s = 1.2\nrod = 1\nrate = 0.5\n",
        "alloc test",
    )
    .unwrap();
    let (pa, ca) = (bus_args(&fx), bus_args(&fx));
    let plant = std::thread::spawn(move || run_faulted_plant(cfg, pa, &faults));
    let ctl_name = name.clone();
    let ctl_out = fx.out_dir("c");
    let ctl = std::thread::spawn(move || {
        run_controller(
            &ctl_name,
            ca,
            WaitMode::Spin,
            None,
            ctl_out,
            Controller::default(),
        )
    });
    let (plant_allocs, published, counters) = plant.join().unwrap();
    let (ctl_allocs, ctl_measured, _, _) = ctl.join().unwrap();
    assert_eq!(counters.fault_kicks, 1);
    assert!(counters.fault_states_dropped > 5 && counters.fault_commands_dropped > 4);
    assert_eq!(
        plant_allocs,
        published * per_send,
        "faulted plant allocated beyond its sends"
    );
    assert_eq!(ctl_allocs, ctl_measured * per_send);
}

/// Intervals handed to the log's writer in [`rotating_histogram_intervals_allocates_nothing`].
const ROTATIONS: u64 = 5;

#[test]
fn rotating_histogram_intervals_allocates_nothing() {
    // The loops above may finish within one interval; this drives the hand-over itself, with
    // the writer on its own thread as in the processes.
    let fx = Fixture::new("allocivl");
    let out = fx.out_dir("i");
    let hlog = timing::histograms_path(&out, timing::Role::Plant);
    let (intervals, log) = intervals::open(&hlog, timing::Role::Plant).unwrap();
    let mut rec = timing::Recorder::new();
    rec.attach_intervals(intervals);
    rec.begin_intervals(0);
    let summary = timing::summary_path(&out, timing::Role::Plant);
    let (tx, writer) =
        stream::start_summary_writer("test", summary, 0u64, Some(log), |s, p: &u64| *s = *p)
            .unwrap();
    let (mut measured, mut rotations, mut tries) = (0, 0, 0);
    while rotations < ROTATIONS {
        tries += 1;
        assert!(tries < 10_000, "the writer never handed a set back");
        let now = (rotations + 1) * intervals::INTERVAL_NS;
        let before = allocations();
        for v in 1..=1000 {
            rec.record(timing::Metric::TickLateness, v * 1000);
        }
        let rotated = rec.rotate_due(now);
        measured += allocations() - before;
        if rotated {
            rotations += 1;
        } else {
            // The writer still holds the other set: try again once it is back.
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    assert_eq!(measured, 0, "recording and rotating allocated");
    rec.finish_intervals((ROTATIONS + 1) * intervals::INTERVAL_NS);
    drop(tx);
    assert!(writer.finish().is_empty());
    let logged = timing::read_interval_log(&hlog).unwrap();
    let whole = rec.histogram(timing::Metric::TickLateness);
    assert_eq!(logged["tick_lateness"].len(), whole.len());
    assert_eq!(
        timing::Stats::of(&logged["tick_lateness"]),
        timing::Stats::of(whole)
    );
    let text = std::fs::read_to_string(&hlog).unwrap();
    assert_eq!(
        text.matches("Tag=tick_lateness,").count() as u64,
        ROTATIONS + 1
    );
}

/// The run information a streamed summary starts from in these tests.
fn running_info(loop_name: &str, wait: WaitMode) -> timing::RunInfo {
    timing::RunInfo::running(loop_name, wait, None, timing::RtGrant::default())
}

/// Samples per batch of the observer case: well inside its subscribers' buffer of 4096.
const OBSERVER_BATCH: u64 = 100;
/// The bound on the observer's allocations per recorded sample (state or command).
const OBSERVER_BOUND: f64 = 0.1;

/// A sample of the observer case: a moving state, its command, a stage change now and then.
fn observer_samples(seq: u64) -> (bus_types::State, bus_types::Command) {
    let mut s = bus_types::State::zeroed();
    s.contract_version = bus_types::CONTRACT_VERSION;
    s.seq = seq;
    let t = seq as f64 * 1e-3;
    s.plant_time_s = t;
    s.x = [
        0.1 * t.sin(),
        0.1 * t.cos(),
        t.cos(),
        -t.sin(),
        0.5 * t,
        1.0,
    ];
    let mut c = bus_types::Command::zeroed();
    c.contract_version = bus_types::CONTRACT_VERSION;
    c.seq = seq;
    c.u = 3.0 * t.cos();
    c.stage = ((seq / 2000) % 4) as u32;
    (s, c)
}

/// The observer's path per sample: iceoryx2's receive into the recorder's MCAP file, counted
/// on its thread around the drains alone (this thread also publishes, outside the counted
/// windows). The receive allocates nothing; the recorder formats into buffers it reuses; the
/// MCAP writer allocates when it closes a chunk (compression, the chunk's index) and as its
/// indexes grow, so the count is bounded, not zero (0.039 per sample when measured).
#[test]
fn the_observer_allocates_a_bounded_amount_per_sample() {
    use plant::mcap_record::{Geometry, Recorder};
    use plant::runtime::bus::LoopObserver;
    let fx = Fixture::new("aobs");
    let name = LoopName::new(&fx.loop_name("a")).unwrap();
    let args = bus_args(&fx);
    let observer = LoopObserver::open(&name, &args).unwrap();
    let plant = PlantEndpoint::plant(&name, &args, WaitMode::Spin).unwrap();
    let ctl = ControllerEndpoint::controller(&name, &args, WaitMode::Spin).unwrap();
    // iceoryx2's receive on its own: nothing.
    let mut received = 0;
    for batch in 0..20 {
        for k in 0..OBSERVER_BATCH {
            let (s, c) = observer_samples(batch * OBSERVER_BATCH + k);
            plant.send(s).unwrap();
            ctl.send(c).unwrap();
        }
        let before = allocations();
        received += observer.drain_states(drop).unwrap();
        received += observer.drain_commands(drop).unwrap();
        if batch > 0 {
            assert_eq!(allocations(), before, "the observer's receive allocates");
        }
    }
    assert_eq!(received, 4000);
    let path = fx.dir.join("observer.mcap");
    let mut recorder = Recorder::create(&path, "a", &Geometry::of(&Params::TABLE_1)).unwrap();
    let (warmup, measured) = (5_000, 40_000);
    let (mut spent, mut samples) = (0u64, 0u64);
    for batch in 0..(warmup + measured) / OBSERVER_BATCH {
        for k in 0..OBSERVER_BATCH {
            let (s, c) = observer_samples(batch * OBSERVER_BATCH + k);
            plant.send(s).unwrap();
            ctl.send(c).unwrap();
        }
        let before = allocations();
        let mut n = observer
            .drain_states(|s| recorder.state(&s).unwrap())
            .unwrap();
        n += observer
            .drain_commands(|c| recorder.command(&c).unwrap())
            .unwrap();
        if batch * OBSERVER_BATCH >= warmup {
            spent += allocations() - before;
            samples += n as u64;
        }
    }
    let counts = recorder.finish().unwrap();
    assert_eq!(counts.states, warmup + measured, "every state recorded");
    assert_eq!(counts.commands, warmup + measured);
    assert_eq!(samples, 2 * measured);
    let per_sample = spent as f64 / samples as f64;
    eprintln!("observer: {spent} allocations over {samples} samples ({per_sample:.4} per sample)");
    assert!(
        per_sample <= OBSERVER_BOUND,
        "{spent} allocations over {samples} samples: {per_sample} per sample"
    );
}
