//! Fixtures for the process-separated tests, on the harness the bench commands use
//! (`bench::harness`): each test gets its own directory, loop names and iceoryx2 namespace,
//! starts the real binaries with typed options, waits for events (an exit, a line, a state
//! on the bus) with [`TIMEOUT`], and every spawned process is reaped and every file removed
//! on every path (panics included).

use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use bench::harness::namespace::{base36, nanos_now};
use bench::harness::{Binaries, Build, Launcher, Namespace};
pub use bench::harness::{ControllerOptions, Loop, Options, PlantOptions, Reaped, StateWatch};
use bus_types::LoopName;

pub mod node;
pub mod python;

/// Default timeout of every wait in the tests: generous, since the machine is shared and
/// noisy; reaching it fails the test with what the process wrote.
pub const TIMEOUT: Duration = Duration::from_secs(120);

/// The workspace's binaries, built once per test executable.
///
/// `cargo test --workspace` builds every binary before the tests run; for `cargo test -p tests`
/// this runs `cargo build` for `plant`, `controller` and `bench` into the same target directory
/// and profile (set `DIP_TESTS_NO_BUILD=1` to skip).
pub fn binaries() -> &'static Binaries {
    static BINARIES: OnceLock<Binaries> = OnceLock::new();
    BINARIES.get_or_init(|| Binaries::locate(Build::Always).expect("the workspace's binaries"))
}

/// Path of a workspace binary (`plant`, `controller`, `bench`).
pub fn bin(name: &str) -> PathBuf {
    let path = binaries().path(name);
    assert!(path.exists(), "{} not found", path.display());
    path
}

/// Waits until `done()` holds (polling every 10 ms); fails naming `what` after [`TIMEOUT`].
pub fn wait_until(what: &str, mut done: impl FnMut() -> bool) {
    let started = Instant::now();
    while !done() {
        assert!(
            started.elapsed() < TIMEOUT,
            "{what}: not within {TIMEOUT:?}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// One test's world: a temporary directory (outputs, inputs), an iceoryx2 namespace of its
/// own and loop names. Dropping it removes both. Declare it before the processes of the test,
/// so they are reaped first.
#[derive(Debug)]
pub struct Fixture {
    pub dir: PathBuf,
    pub ns: Namespace,
    tag: String,
}

impl Fixture {
    /// A fresh fixture for the test `tag`.
    pub fn new(tag: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let unique = format!(
            "{}{}{n}",
            base36(u64::from(std::process::id())),
            base36(nanos_now() % 46_656)
        );
        let dir = PathBuf::from("/tmp").join(format!("dipt-{unique}"));
        fs::create_dir_all(&dir).expect("create test dir");
        Self {
            dir,
            ns: Namespace::new("dt").expect("iceoryx2 namespace"),
            tag: tag.to_owned(),
        }
    }

    /// A loop name unique to this fixture.
    pub fn loop_name(&self, which: &str) -> String {
        format!("{}-{which}", self.tag)
    }

    /// The output directory of one process.
    pub fn out_dir(&self, which: &str) -> PathBuf {
        self.dir.join(which)
    }

    /// A plant writing to the output directory `out`.
    pub fn plant_opts(&self, out: &str) -> PlantOptions {
        PlantOptions::new(self.out_dir(out))
    }

    /// A controller writing to the output directory `out`.
    pub fn controller_opts(&self, out: &str) -> ControllerOptions {
        ControllerOptions::new(self.out_dir(out))
    }

    /// The launcher of `loop_name` on this fixture's bus.
    pub fn launcher(&self, loop_name: &str) -> Launcher<'_> {
        Launcher {
            binaries: binaries(),
            ns: &self.ns,
            loop_name: LoopName::new(loop_name).expect("loop name"),
        }
    }

    /// Starts `loop_name`'s controller, then its plant.
    pub fn launch(
        &self,
        loop_name: &str,
        plant: PlantOptions,
        controller: ControllerOptions,
    ) -> Loop {
        self.launcher(loop_name)
            .launch(&plant, &controller)
            .expect("start the loop")
    }

    /// Runs `loop_name` to its end: both processes must succeed within [`TIMEOUT`].
    pub fn run(&self, loop_name: &str, plant: PlantOptions, controller: ControllerOptions) {
        self.launch(loop_name, plant, controller)
            .wait_success(TIMEOUT)
            .expect("the loop runs to its end");
    }

    /// Runs loop `a` in lockstep for `seconds`, both processes spinning, their outputs in `p`
    /// and `c`, with `plant` and `controller` flags added.
    pub fn run_lockstep(&self, seconds: f64, plant: &[&str], controller: &[&str]) {
        self.run(
            &self.loop_name("a"),
            self.plant_opts("p").lockstep(seconds).spin().args(plant),
            self.controller_opts("c").spin().args(controller),
        );
    }

    /// Starts a plant on `loop_name`, called `name`.
    pub fn spawn_plant(&self, loop_name: &str, name: &str, options: PlantOptions) -> Reaped {
        self.launcher(loop_name)
            .spawn_plant(name, &options)
            .expect("start the plant")
    }

    /// Starts a controller on `loop_name`, called `name`.
    pub fn spawn_controller(
        &self,
        loop_name: &str,
        name: &str,
        options: ControllerOptions,
    ) -> Reaped {
        self.launcher(loop_name)
            .spawn_controller(name, &options)
            .expect("start the controller")
    }

    /// `plant run` on this fixture's bus with `--loop`, `--out-dir`, plus `extra` (not started).
    pub fn plant(&self, loop_name: &str, out: &str, extra: &[&str]) -> Command {
        self.launcher(loop_name)
            .plant_command(&self.plant_opts(out).args(extra))
    }

    /// `controller run` on this fixture's bus with `--loop`, `--out-dir`, plus `extra` (not
    /// started).
    pub fn controller(&self, loop_name: &str, out: &str, extra: &[&str]) -> Command {
        self.launcher(loop_name)
            .controller_command(&self.controller_opts(out).args(extra))
    }

    /// Spawns `cmd` (stdin and stdout closed); `name` labels it. Its stderr is collected and
    /// also written to `<name>.stderr` in the fixture's directory (kept with `DIP_TESTS_KEEP`).
    pub fn spawn(&self, name: &str, mut cmd: Command) -> Reaped {
        let mut log = fs::File::create(self.dir.join(format!("{name}.stderr"))).expect("log");
        cmd.stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let child = cmd.spawn().expect("spawn");
        let sink = move |line: &str| {
            let _ = writeln!(log, "{line}");
        };
        Reaped::with_lines(child, name, Some(Box::new(sink)))
    }

    /// Observes `loop_name`'s states on this fixture's bus.
    pub fn watch(&self, loop_name: &str) -> StateWatch {
        StateWatch::open(&self.ns, &LoopName::new(loop_name).expect("loop name"))
            .expect("observe the states")
    }

    /// The bus arguments of this fixture (for endpoints opened by the test itself).
    pub fn bus_args(&self) -> plant::runtime::bus::BusArgs {
        self.ns.bus_args()
    }

    /// /dev/shm files of this fixture.
    pub fn shm_files(&self) -> Vec<PathBuf> {
        self.ns.shm_files()
    }
}

impl Drop for Fixture {
    fn drop(&mut self) {
        if std::env::var_os("DIP_TESTS_KEEP").is_none() {
            let _ = fs::remove_dir_all(&self.dir);
        }
    }
}

/// Reads the plant's summary from an output directory.
pub fn plant_summary(dir: &Path) -> plant::runtime::timing::PlantSummary {
    plant::runtime::timing::read_json(&plant::runtime::timing::summary_path(
        dir,
        plant::runtime::timing::Role::Plant,
    ))
    .expect("plant summary")
}

/// Reads the controller's summary from an output directory.
pub fn controller_summary(dir: &Path) -> plant::runtime::timing::ControllerSummary {
    plant::runtime::timing::read_json(&plant::runtime::timing::summary_path(
        dir,
        plant::runtime::timing::Role::Controller,
    ))
    .expect("controller summary")
}

/// One row of the plant's trajectory CSV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryRow {
    pub t: f64,
    pub x: [f64; 6],
    pub u: f64,
    pub stage: u32,
}

/// Reads the plant's trajectory CSV (floats parse back exactly). The file is streamed, so a
/// plant killed mid-write may leave a cut last line: it is left out.
pub fn trajectory(dir: &Path) -> Vec<TrajectoryRow> {
    let text =
        fs::read_to_string(plant::runtime::timing::trajectory_path(dir)).expect("trajectory");
    let mut lines = plant::runtime::timing::complete_lines(&text);
    assert_eq!(
        lines.next(),
        Some(plant::runtime::timing::TRAJECTORY_HEADER)
    );
    lines
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            assert_eq!(f.len(), 9, "bad row {line:?}");
            let num = |i: usize| f[i].parse::<f64>().expect("float");
            TrajectoryRow {
                t: num(0),
                x: [num(1), num(2), num(3), num(4), num(5), num(6)],
                u: num(7),
                stage: f[8].parse().expect("stage"),
            }
        })
        .collect()
}

/// Runs an outside reader, `program script file`, and parses what it prints (JSON); `missing`
/// says what is needed when `program` cannot be started.
pub fn run_json_reader(
    program: &std::ffi::OsStr,
    script: &Path,
    file: &Path,
    missing: &str,
) -> serde_json::Value {
    let out = Command::new(program)
        .arg(script)
        .arg(file)
        .output()
        .expect(missing);
    assert!(
        out.status.success(),
        "{} {} {} failed:\n{}",
        program.to_string_lossy(),
        script.display(),
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the reader prints JSON")
}
