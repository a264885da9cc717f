//! Helpers for the process-separated tests: locate and build the real binaries, give each test
//! its own loop name and iceoryx2 namespace, and make sure every spawned process is reaped and
//! every file removed on every path (panics included).
//!
//! Where it sits: `bus-types` <- `plant` <- `controller` <- `bench`, and these tests use all of
//! them (the `plant`, `controller` and `bench` binaries, the plant's run record).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Once;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The target directory and profile directory this test executable was built into
/// (`<target>/<profile>/deps/<test>`).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    let deps = exe.parent().expect("test executable has a directory");
    let profile = if deps.file_name().is_some_and(|n| n == "deps") {
        deps.parent().expect("deps has a parent")
    } else {
        deps
    };
    profile.to_path_buf()
}

static BUILD: Once = Once::new();

/// An extra subscriber to a loop's states (what a live view or a harness sees).
pub struct StateMonitor {
    subscriber: iceoryx2::port::subscriber::Subscriber<
        iceoryx2::prelude::ipc::Service,
        bus_types::State,
        (),
    >,
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
}

impl StateMonitor {
    /// Waits for the first state that satisfies `pred` (polling every 100 us); panics after
    /// [`TIMEOUT`].
    pub fn wait_for(
        &self,
        what: &str,
        mut pred: impl FnMut(&bus_types::State) -> bool,
    ) -> bus_types::State {
        let started = Instant::now();
        loop {
            while let Ok(Some(sample)) = self.subscriber.receive() {
                if pred(sample.payload()) {
                    return *sample.payload();
                }
            }
            assert!(
                started.elapsed() < TIMEOUT,
                "no state with {what} within {TIMEOUT:?}"
            );
            std::thread::sleep(Duration::from_micros(100));
        }
    }
}

/// Path of a workspace binary (`plant`, `controller`, `bench`), built first if needed.
///
/// `cargo test --workspace` builds every binary before the tests run; for `cargo test -p tests`
/// this runs `cargo build` for the three binaries into the same target directory and profile
/// once per test executable (set `DIP_TESTS_NO_BUILD=1` to skip).
pub fn bin(name: &str) -> PathBuf {
    let profile = profile_dir();
    BUILD.call_once(|| {
        if std::env::var_os("DIP_TESTS_NO_BUILD").is_some() {
            return;
        }
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let target = profile
            .parent()
            .expect("profile dir has a parent")
            .to_path_buf();
        let mut cmd = Command::new(cargo);
        cmd.args([
            "build",
            "--quiet",
            "-p",
            "plant",
            "-p",
            "controller",
            "-p",
            "bench",
            "--bins",
        ])
        .env("CARGO_TARGET_DIR", &target)
        .current_dir(env!("CARGO_MANIFEST_DIR"));
        match profile.file_name().and_then(|n| n.to_str()) {
            Some("debug") => {}
            Some("release") => {
                cmd.arg("--release");
            }
            Some(other) => {
                cmd.args(["--profile", other]);
            }
            None => {}
        }
        let status = cmd.status().expect("run cargo build");
        assert!(
            status.success(),
            "cargo build of plant/controller/bench failed"
        );
    });
    let path = profile.join(name);
    assert!(
        path.exists(),
        "{} not found; run `cargo build --workspace` (or `cargo test --workspace`)",
        path.display()
    );
    path
}

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// One test's namespace: a temporary directory (outputs, iceoryx2 root, logs), a unique
/// iceoryx2 prefix and loop names. Dropping it removes the directory and every /dev/shm file
/// with its prefix. Declare it before the [`Proc`]s of the test, so they are reaped first.
#[derive(Debug)]
pub struct Fixture {
    pub dir: PathBuf,
    pub prefix: String,
    pub iox_root: PathBuf,
    tag: String,
}

impl Fixture {
    /// A fresh namespace for the test `tag`.
    pub fn new(tag: &str) -> Self {
        // Short paths: iceoryx2 event listeners are unix sockets under the root, and a socket
        // path has at most 107 bytes.
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let unique = format!(
            "{}{}{n}",
            base36(u64::from(std::process::id())),
            base36(nanos_now() % 46_656)
        );
        let dir = PathBuf::from("/tmp").join(format!("dipt-{unique}"));
        fs::create_dir_all(&dir).expect("create test dir");
        let iox_root = dir.join("i");
        fs::create_dir_all(&iox_root).expect("create iox root");
        Self {
            dir,
            prefix: format!("dt{unique}_"),
            iox_root,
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

    /// An observer of `loop_name`'s states on this fixture's bus (waits for the service).
    pub fn state_monitor(&self, loop_name: &str) -> StateMonitor {
        use iceoryx2::prelude::*;
        let config = plant::runtime::bus::iox_config(&plant::runtime::bus::BusArgs {
            iox_prefix: Some(self.prefix.clone()),
            iox_root: Some(self.iox_root.clone()),
            ..Default::default()
        })
        .expect("iceoryx2 config");
        let node = NodeBuilder::new()
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .expect("monitor node");
        let services = bus_types::LoopName::new(loop_name)
            .expect("loop name")
            .services();
        let name = ServiceName::new(&services.state).expect("service name");
        let started = Instant::now();
        let service = loop {
            match node
                .service_builder(&name)
                .publish_subscribe::<bus_types::State>()
                .open()
            {
                Ok(s) => break s,
                Err(_) if started.elapsed() < TIMEOUT => {
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(e) => panic!("state service of {loop_name} never appeared: {e:?}"),
            }
        };
        let subscriber = service
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .expect("monitor subscriber");
        StateMonitor {
            subscriber,
            _node: node,
        }
    }

    /// `plant run` with this fixture's bus flags, `--loop`, `--out-dir`, plus `extra`.
    pub fn plant(&self, loop_name: &str, out: &str, extra: &[&str]) -> Command {
        self.command("plant", loop_name, out, extra)
    }

    /// `controller run` with this fixture's bus flags, `--loop`, `--out-dir`, plus `extra`.
    pub fn controller(&self, loop_name: &str, out: &str, extra: &[&str]) -> Command {
        self.command("controller", loop_name, out, extra)
    }

    fn command(&self, binary: &str, loop_name: &str, out: &str, extra: &[&str]) -> Command {
        let mut cmd = Command::new(bin(binary));
        cmd.arg("run")
            .args(["--loop", loop_name])
            .arg("--iox-prefix")
            .arg(&self.prefix)
            .arg("--iox-root")
            .arg(&self.iox_root)
            .arg("--out-dir")
            .arg(self.out_dir(out))
            .args(extra);
        cmd
    }

    /// Spawns `cmd` with stderr to a log file in the fixture; `name` labels it.
    pub fn spawn(&self, name: &str, mut cmd: Command) -> Proc {
        let log = self.dir.join(format!("{name}.stderr"));
        let file = fs::File::create(&log).expect("create log");
        cmd.stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::from(file));
        let child = cmd.spawn().expect("spawn");
        Proc {
            name: name.to_owned(),
            child: Some(child),
            log,
        }
    }

    /// /dev/shm files of this fixture.
    pub fn shm_files(&self) -> Vec<PathBuf> {
        shm_files_with_prefix(&self.prefix)
    }
}

fn shm_files_with_prefix(prefix: &str) -> Vec<PathBuf> {
    let Ok(entries) = fs::read_dir("/dev/shm") else {
        return Vec::new();
    };
    entries
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect()
}

impl Drop for Fixture {
    fn drop(&mut self) {
        for f in shm_files_with_prefix(&self.prefix) {
            let _ = fs::remove_file(f);
        }
        if std::env::var_os("DIP_TESTS_KEEP").is_none() {
            let _ = fs::remove_dir_all(&self.dir);
        }
    }
}

fn base36(mut v: u64) -> String {
    const DIGITS: &[u8] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(DIGITS[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8(out).expect("ascii")
}

fn nanos_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// A spawned process, killed (SIGKILL) and reaped on drop if still running.
#[derive(Debug)]
pub struct Proc {
    pub name: String,
    child: Option<Child>,
    log: PathBuf,
}

impl Proc {
    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Waits at most `timeout` for the exit; kills and reaps on timeout and panics.
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let started = Instant::now();
        let child = self.child.as_mut().expect("not yet reaped");
        loop {
            if let Some(status) = child.try_wait().expect("try_wait") {
                self.child = None;
                return status;
            }
            if started.elapsed() >= timeout {
                let _ = child.kill();
                let _ = child.wait();
                self.child = None;
                panic!(
                    "{} did not exit within {timeout:?}; stderr:\n{}",
                    self.name,
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Waits for the exit and asserts success.
    pub fn wait_success(&mut self, timeout: Duration) {
        let status = self.wait(timeout);
        assert!(
            status.success(),
            "{} exited with {status}; stderr:\n{}",
            self.name,
            self.stderr()
        );
    }

    /// Sends `signal` (libc number).
    pub fn signal(&self, signal: i32) {
        if let Some(child) = &self.child {
            // SAFETY: plain syscall on our own child, which is not reaped yet.
            unsafe { libc::kill(child.id() as libc::pid_t, signal) };
        }
    }

    /// The process is still running.
    pub fn running(&mut self) -> bool {
        match self.child.as_mut() {
            Some(c) => c.try_wait().ok().flatten().is_none(),
            None => false,
        }
    }

    /// Waits until stderr contains `needle` (e.g. "running": the peer was found); panics
    /// with the log on timeout or when the process exits first.
    pub fn wait_for_stderr(&mut self, needle: &str, timeout: Duration) {
        let started = Instant::now();
        loop {
            if self.stderr().contains(needle) {
                return;
            }
            assert!(
                self.running(),
                "{} exited before printing {needle:?}:\n{}",
                self.name,
                self.stderr()
            );
            assert!(
                started.elapsed() < timeout,
                "{} did not print {needle:?} within {timeout:?}:\n{}",
                self.name,
                self.stderr()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// What the process wrote to stderr so far.
    pub fn stderr(&self) -> String {
        fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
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

/// Default process timeout of the tests: generous, since the machine is shared and noisy.
pub const TIMEOUT: Duration = Duration::from_secs(120);
