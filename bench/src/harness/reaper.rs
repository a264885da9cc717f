//! Spawned processes that are always reaped (a zombie keeps its iceoryx2 node looking alive),
//! with their stderr collected as it arrives.

use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

/// A child process that is killed (SIGKILL) and reaped when dropped, with its stderr collected
/// (and, optionally, each line handed to a callback as it arrives).
#[derive(Debug)]
pub struct Reaped {
    child: Option<Child>,
    name: String,
    stderr: Arc<Mutex<String>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

/// A callback for each stderr line of a child.
pub type LineSink = Box<dyn FnMut(&str) + Send>;

/// How much of a child's stderr is kept: its tail (progress lines would grow without bound).
const STDERR_KEEP: usize = 64 * 1024;

/// Spawns `cmd` as a [`Reaped`] child called `name`: stdin and stdout closed, stderr collected.
pub fn spawn(cmd: &mut Command, name: &str) -> anyhow::Result<Reaped> {
    cmd.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let child = cmd
        .spawn()
        .with_context(|| format!("cannot start {name} ({})", cmd.get_program().display()))?;
    Ok(Reaped::new(child, name))
}

impl Reaped {
    /// Takes ownership of `child`; collects its stderr if it was piped.
    pub fn new(child: Child, name: &str) -> Self {
        Self::with_lines(child, name, None)
    }

    /// As [`Reaped::new`], handing each stderr line to `sink` too.
    pub fn with_lines(mut child: Child, name: &str, sink: Option<LineSink>) -> Self {
        let stderr = Arc::new(Mutex::new(String::new()));
        let reader = child.stderr.take().map(|pipe| {
            let stderr = Arc::clone(&stderr);
            std::thread::spawn(move || collect(pipe, &stderr, sink))
        });
        Self {
            child: Some(child),
            name: name.to_owned(),
            stderr,
            reader,
        }
    }

    /// The child's pid (until it is dropped).
    pub fn id(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// The name given at spawn.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Non-blocking: the exit status if it has exited (reaped then, its stderr read to the
    /// end).
    pub fn try_wait(&mut self) -> anyhow::Result<Option<ExitStatus>> {
        let Some(child) = self.child.as_mut() else {
            bail!("{} already reaped", self.name);
        };
        let status = child.try_wait()?;
        if status.is_some() {
            self.join_reader();
        }
        Ok(status)
    }

    /// The process has not exited yet.
    pub fn running(&mut self) -> bool {
        matches!(self.try_wait(), Ok(None))
    }

    /// Waits at most `timeout` for the exit; `None` if it is still running.
    pub fn wait_timeout(&mut self, timeout: Duration) -> anyhow::Result<Option<ExitStatus>> {
        let started = Instant::now();
        loop {
            if let Some(status) = self.try_wait()? {
                return Ok(Some(status));
            }
            if started.elapsed() >= timeout {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Waits at most `timeout` for the exit; past it, kills the process and fails with its
    /// stderr.
    pub fn wait_within(&mut self, timeout: Duration) -> anyhow::Result<ExitStatus> {
        if let Some(status) = self.wait_timeout(timeout)? {
            return Ok(status);
        }
        self.signal(libc::SIGKILL);
        let _ = self.wait_timeout(Duration::from_secs(5));
        bail!(
            "{} did not exit within {timeout:?}; stderr:\n{}",
            self.name,
            self.stderr_text()
        )
    }

    /// Waits at most `timeout` for the exit and fails, with the stderr, unless it succeeded.
    pub fn wait_success(&mut self, timeout: Duration) -> anyhow::Result<()> {
        let status = self.wait_within(timeout)?;
        if !status.success() {
            bail!(
                "{} exited with {status}; stderr:\n{}",
                self.name,
                self.stderr_text()
            );
        }
        Ok(())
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

    /// Waits until the stderr holds `needle` (e.g. "running": the peer was found); fails with
    /// the stderr when the process exits first or at `timeout`.
    pub fn wait_for_stderr(&mut self, needle: &str, timeout: Duration) -> anyhow::Result<()> {
        let started = Instant::now();
        loop {
            if self.stderr_text().contains(needle) {
                return Ok(());
            }
            if !self.running() {
                bail!(
                    "{} exited before printing {needle:?}:\n{}",
                    self.name,
                    self.stderr_text()
                );
            }
            if started.elapsed() >= timeout {
                bail!(
                    "{} did not print {needle:?} within {timeout:?}:\n{}",
                    self.name,
                    self.stderr_text()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Sends `signal` (a libc number) unless the process is already reaped.
    pub fn signal(&self, signal: i32) {
        if let Some(pid) = self.id() {
            // SAFETY: a plain syscall on our own child's pid: it is not reaped before the drop
            // (`try_wait` keeps the `Child`), so the pid is not reused meanwhile.
            unsafe {
                libc::kill(pid as libc::pid_t, signal);
            }
        }
    }

    /// Sends SIGTERM (a clean shutdown that writes what was recorded).
    pub fn terminate(&self) {
        self.signal(libc::SIGTERM);
    }

    /// What the child wrote on stderr so far (its tail).
    pub fn stderr_text(&self) -> String {
        self.stderr
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .trim_end()
            .to_owned()
    }

    fn join_reader(&mut self) {
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
}

/// Reads `pipe` line by line into `stderr` (its tail), handing each line to `sink` too.
fn collect(pipe: std::process::ChildStderr, stderr: &Mutex<String>, mut sink: Option<LineSink>) {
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
                if all.len() > STDERR_KEEP {
                    let cut = all.len() - STDERR_KEEP / 2;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str) -> Command {
        let mut cmd = Command::new("sh");
        cmd.args(["-c", script]);
        cmd
    }

    #[test]
    fn stderr_is_collected_and_the_exit_seen() {
        let mut p = spawn(&mut sh("echo one >&2; echo two >&2; exit 3"), "sh").unwrap();
        let status = p.wait_within(Duration::from_secs(60)).unwrap();
        assert_eq!(status.code(), Some(3));
        assert_eq!(p.stderr_text(), "one\ntwo");
        let err = p.wait_success(Duration::from_secs(1)).unwrap_err();
        assert!(format!("{err}").contains("exited with"), "{err}");
    }

    #[test]
    fn a_process_past_its_timeout_is_killed_and_reaped() {
        let mut p = spawn(&mut sh("echo started >&2; exec sleep 600"), "sleeper").unwrap();
        p.wait_for_stderr("started", Duration::from_secs(60))
            .unwrap();
        let err = p.wait_within(Duration::from_millis(50)).unwrap_err();
        assert!(format!("{err}").contains("did not exit"), "{err}");
        assert!(!p.running());
    }

    #[test]
    fn a_dropped_process_leaves_no_zombie() {
        let p = spawn(&mut sh("exec sleep 600"), "sleeper").unwrap();
        let pid = p.id().unwrap();
        drop(p);
        // Reaped: the pid no longer names a process of ours, not even a zombie.
        assert!(!std::path::Path::new(&format!("/proc/{pid}")).exists());
    }
}
