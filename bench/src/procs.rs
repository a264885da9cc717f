//! Spawning the plant and controller: finding (or building) their binaries, and children that
//! are always reaped (a zombie keeps its iceoryx2 node looking alive).

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

use crate::WaitMode;
use crate::iox::IoxScope;

/// A child process that is killed and reaped when dropped, with its stderr collected (and,
/// optionally, each line handed to a callback as it arrives).
#[derive(Debug)]
pub struct Reaped {
    child: Option<Child>,
    name: String,
    stderr: Arc<Mutex<String>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

/// A callback for each stderr line of a child.
pub type LineSink = Box<dyn FnMut(&str) + Send>;

impl Reaped {
    /// Takes ownership of `child`; collects its stderr if it was piped.
    pub fn new(child: Child, name: &str) -> Self {
        Self::with_lines(child, name, None)
    }

    /// As [`Reaped::new`], handing each stderr line to `sink` too.
    pub fn with_lines(mut child: Child, name: &str, mut sink: Option<LineSink>) -> Self {
        let stderr = Arc::new(Mutex::new(String::new()));
        let reader = child.stderr.take().map(|pipe| {
            let stderr = Arc::clone(&stderr);
            std::thread::spawn(move || {
                let mut reader = BufReader::new(pipe);
                let mut line = String::new();
                loop {
                    line.clear();
                    match reader.read_line(&mut line) {
                        Ok(0) | Err(_) => break,
                        Ok(_) => {
                            if let Some(sink) = sink.as_mut() {
                                sink(line.trim_end());
                            }
                            let mut all = stderr.lock().unwrap_or_else(|e| e.into_inner());
                            // Keep the tail only: progress lines would grow without bound.
                            if all.len() > 64 * 1024 {
                                let cut = all.len() - 32 * 1024;
                                let cut = (cut..all.len())
                                    .find(|i| all.is_char_boundary(*i))
                                    .unwrap_or(all.len());
                                all.drain(..cut);
                            }
                            all.push_str(&line);
                        }
                    }
                }
                let _ = reader.read_to_end(&mut Vec::new());
            })
        });
        Self {
            child: Some(child),
            name: name.to_owned(),
            stderr,
            reader,
        }
    }

    /// The child's pid.
    pub fn id(&self) -> Option<u32> {
        self.child.as_ref().map(|c| c.id())
    }

    /// Non-blocking: the exit status if it has exited (and is then reaped).
    pub fn try_wait(&mut self) -> anyhow::Result<Option<ExitStatus>> {
        match self.child.as_mut() {
            Some(c) => Ok(c.try_wait()?),
            None => bail!("{} already reaped", self.name),
        }
    }

    /// Waits at most `timeout` for the exit; `None` if it is still running.
    pub fn wait_timeout(&mut self, timeout: Duration) -> anyhow::Result<Option<ExitStatus>> {
        let started = Instant::now();
        loop {
            if let Some(status) = self.try_wait()? {
                self.join_reader();
                return Ok(Some(status));
            }
            if started.elapsed() >= timeout {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Sends SIGTERM (a clean shutdown that writes what was recorded).
    pub fn terminate(&self) {
        if let Some(pid) = self.id() {
            // SAFETY: plain syscall on our own child's pid (not yet reaped, so not reused).
            unsafe {
                libc::kill(pid as libc::pid_t, libc::SIGTERM);
            }
        }
    }

    fn join_reader(&mut self) {
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }

    /// What the child wrote on stderr so far (its tail).
    pub fn stderr_text(&self) -> String {
        self.stderr
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .trim_end()
            .to_owned()
    }

    /// The name given at spawn.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Waits `grace` for the exit; then sends SIGTERM and waits 5 s more. `None` if it is
    /// still running after that (the drop kills it).
    pub fn wait_or_terminate(&mut self, grace: Duration) -> anyhow::Result<Option<ExitStatus>> {
        match self.wait_timeout(grace)? {
            Some(s) => Ok(Some(s)),
            None => {
                self.terminate();
                self.wait_timeout(Duration::from_secs(5))
            }
        }
    }
}

/// The flags every `plant run` and `controller run` of a harness loop gets: loop name, core,
/// wake-up, output directory, peer timeout, the run's iceoryx2 namespace, priority and memory
/// locking; stdin and stdout closed, stderr piped (for [`Reaped`] to collect).
#[derive(Debug, Clone, Copy)]
pub struct LoopFlags<'a> {
    pub loop_name: &'a str,
    pub wait: WaitMode,
    pub out_dir: &'a Path,
    pub scope: &'a IoxScope,
    /// `--peer-timeout`, s.
    pub peer_timeout_s: f64,
    pub rt_priority: Option<i32>,
    pub mlock: bool,
}

impl LoopFlags<'_> {
    /// Adds the flags to `cmd`, pinned to `cpu` if given.
    pub fn apply(&self, cmd: &mut Process, cpu: Option<usize>) {
        cmd.arg("--loop").arg(self.loop_name);
        if let Some(cpu) = cpu {
            cmd.arg("--cpu").arg(cpu.to_string());
        }
        cmd.arg("--wait")
            .arg(self.wait.as_str())
            .arg("--out-dir")
            .arg(self.out_dir)
            .arg("--peer-timeout")
            .arg(self.peer_timeout_s.to_string())
            .args(self.scope.args());
        if let Some(p) = self.rt_priority {
            cmd.arg("--rt-priority").arg(p.to_string());
        }
        if self.mlock {
            cmd.arg("--mlock");
        }
        cmd.stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
    }
}

/// Waits for a harness loop's plant to exit, at most `limit`, calling `each` every `poll`
/// meanwhile (progress, a live view). A controller that fails first ends the wait with its
/// error; at the limit the plant gets SIGTERM and 5 s more. The plant's status, if it exited.
pub fn wait_for_plant(
    plant: &mut Reaped,
    controller: &mut Reaped,
    limit: Duration,
    poll: Duration,
    mut each: impl FnMut(Duration),
) -> anyhow::Result<Option<ExitStatus>> {
    let started = Instant::now();
    loop {
        if let Some(status) = plant.try_wait()? {
            return Ok(Some(status));
        }
        if let Some(status) = controller.try_wait()?
            && !status.success()
        {
            bail!(
                "the controller exited early ({status}):\n{}",
                controller.stderr_text()
            );
        }
        if started.elapsed() > limit {
            plant.terminate();
            return plant.wait_timeout(Duration::from_secs(5));
        }
        each(started.elapsed());
        std::thread::sleep(poll);
    }
}

/// Spawns `cmd` as a [`Reaped`] child called `name`.
pub fn spawn(cmd: &mut Process, name: &str) -> anyhow::Result<Reaped> {
    let child = cmd
        .spawn()
        .with_context(|| format!("cannot start {name} ({})", cmd.get_program().display()))?;
    Ok(Reaped::new(child, name))
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            if let Ok(None) = child.try_wait() {
                let _ = child.kill();
            }
            let _ = child.wait();
        }
        self.join_reader();
    }
}

/// The directory the bench binary lives in (the cargo profile directory).
fn exe_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the bench binary")?;
    let dir = exe.parent().context("the bench binary has no directory")?;
    // `cargo test` runs test binaries from <profile>/deps.
    Ok(if dir.ends_with("deps") {
        dir.parent().unwrap_or(dir).to_path_buf()
    } else {
        dir.to_path_buf()
    })
}

/// The cargo profile the bench binary was built with (`release`, `debug`, ...), from its path.
fn profile_of(dir: &Path) -> Option<String> {
    dir.file_name().map(|s| s.to_string_lossy().into_owned())
}

/// The path to the `plant` and `controller` binaries next to the bench binary, building them
/// with cargo (same profile and target dir) if they are missing or older than the bench binary.
///
/// The build names the bench too: cargo unifies dependency features over the packages it is
/// asked for, so asking for `plant` and `controller` alone would compile the shared
/// dependencies a second time with another feature set. With `bench` in the set the features
/// are those of the build that made this binary, and only the two binaries are left to build.
pub fn locate_binaries() -> anyhow::Result<(PathBuf, PathBuf)> {
    let dir = exe_dir()?;
    let plant = dir.join("plant");
    let controller = dir.join("controller");
    let bench_time = std::env::current_exe()
        .ok()
        .and_then(|p| p.metadata().ok())
        .and_then(|m| m.modified().ok());
    let fresh = |p: &Path| {
        p.metadata()
            .ok()
            .and_then(|m| m.modified().ok())
            .is_some_and(|t| bench_time.is_none_or(|b| t >= b))
    };
    if fresh(&plant) && fresh(&controller) {
        return Ok((plant, controller));
    }
    if std::env::var_os("BENCH_NO_BUILD").is_some() && plant.exists() && controller.exists() {
        return Ok((plant, controller));
    }
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .context("no workspace directory")?
        .to_path_buf();
    let target_dir = dir.parent().context("no target directory")?;
    let profile = profile_of(&dir).unwrap_or_else(|| "release".into());
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    eprintln!("bench: building plant and controller ({profile}) next to the bench binary ...");
    let mut cmd = std::process::Command::new(cargo);
    cmd.current_dir(&workspace)
        .args(["build", "--bins"])
        .args(["-p", "plant", "-p", "controller", "-p", "bench"])
        .env("CARGO_TARGET_DIR", target_dir);
    match profile.as_str() {
        "debug" => {}
        "release" => {
            cmd.arg("--release");
        }
        other => {
            cmd.args(["--profile", other]);
        }
    }
    let status = cmd
        .status()
        .context("cannot run cargo to build plant and controller")?;
    if !status.success() {
        bail!("building plant and controller failed ({status})");
    }
    if !plant.exists() || !controller.exists() {
        bail!(
            "built plant and controller, but they are not in {}",
            dir.display()
        );
    }
    Ok((plant, controller))
}
