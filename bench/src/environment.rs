//! What the figures were measured on: CPU, kernel, clock source, governor, pinning, priority
//! and memory locking (asked for and granted), build profile and crate versions.
//!
//! Also the small real-time helpers the harness itself needs around [`plant::runtime::rt`]: a pin
//! that restores the thread's affinity, and holding `/dev/cpu_dma_latency`.

use std::fs;
use std::io::Write;

use serde::{Deserialize, Serialize};

/// The machine and the run's real-time settings, as the report states them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Environment {
    /// `model name` of the first CPU in /proc/cpuinfo.
    pub cpu_model: String,
    /// CPUs this process may run on.
    pub cpus_online: usize,
    /// The CPU flags say this is a virtual machine (`hypervisor`).
    pub hypervisor: bool,
    /// `uname -r` and `uname -v` (the latter says PREEMPT / PREEMPT_RT).
    pub kernel_release: String,
    pub kernel_version: String,
    /// /sys/kernel/realtime is 1 (a PREEMPT_RT kernel).
    pub preempt_rt: bool,
    /// current_clocksource (tsc, kvm-clock, hpet, ...).
    pub clocksource: String,
    /// scaling_governor of each CPU of the pair (`unavailable` inside many VMs).
    pub governor: Vec<String>,
    /// /sys/devices/system/cpu/isolated (empty: no isolated cores).
    pub isolated_cpus: String,
    /// /proc/loadavg at capture time: other work on the machine disturbs every figure.
    pub loadavg: String,
    /// /proc/sys/kernel/sched_rt_runtime_us (-1: RT throttling off).
    pub sched_rt_runtime_us: Option<i64>,
    /// The cores the plant side (plant, periodic floor, ping) and the controller side
    /// (controller, pong) were pinned to.
    pub plant_cpu: Option<usize>,
    pub controller_cpu: Option<usize>,
    /// The real-time settings asked for and granted to the harness itself (the plant's and
    /// controller's own answers are in their sections), as fields of this object.
    #[serde(flatten)]
    pub granted: Granted,
    /// `release` or `debug` (debug assertions on).
    pub build_profile: String,
    /// Versions of the workspace and of the crates that matter to timing (from Cargo.lock).
    pub bench_version: String,
    pub iceoryx2_version: String,
    pub hdrhistogram_version: String,
}

fn read_trimmed(path: &str) -> Option<String> {
    fs::read_to_string(path).ok().map(|s| s.trim().to_owned())
}

fn uname() -> (String, String) {
    // SAFETY: a zeroed utsname is a valid out-buffer; uname NUL-terminates its fields.
    unsafe {
        let mut u: libc::utsname = core::mem::zeroed();
        if libc::uname(&mut u) != 0 {
            return ("unknown".into(), "unknown".into());
        }
        let s = |f: &[libc::c_char]| {
            std::ffi::CStr::from_ptr(f.as_ptr())
                .to_string_lossy()
                .into_owned()
        };
        (s(&u.release), s(&u.version))
    }
}

/// The version of `name` in the workspace's Cargo.lock (compiled in).
pub fn locked_version(name: &str) -> String {
    const LOCK: &str = include_str!("../../Cargo.lock");
    let needle = format!("name = \"{name}\"\nversion = \"");
    LOCK.find(&needle)
        .and_then(|i| {
            let rest = &LOCK[i + needle.len()..];
            rest.find('"').map(|j| rest[..j].to_owned())
        })
        .unwrap_or_else(|| "unknown".to_owned())
}

/// Real-time settings the harness asked for and applied to itself.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Granted {
    /// `--rt-priority` asked for, and whether SCHED_FIFO was granted.
    pub rt_priority: Option<i32>,
    pub rt_priority_granted: bool,
    /// `--mlock` asked for, and whether mlockall was granted.
    pub mlock: bool,
    pub mlock_granted: bool,
    /// `--cpu-dma-latency` asked for (us), and whether /dev/cpu_dma_latency could be held.
    pub cpu_dma_latency_us: Option<i32>,
    pub cpu_dma_latency_held: bool,
}

/// Captures the environment.
pub fn capture(
    plant_cpu: Option<usize>,
    controller_cpu: Option<usize>,
    granted: Granted,
) -> Environment {
    let cpuinfo = fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpu_model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map_or_else(|| "unknown".to_owned(), |(_, v)| v.trim().to_owned());
    let hypervisor = cpuinfo
        .lines()
        .find(|l| l.starts_with("flags"))
        .is_some_and(|l| l.split_whitespace().any(|f| f == "hypervisor"));
    let (kernel_release, kernel_version) = uname();
    let governor = [plant_cpu, controller_cpu]
        .into_iter()
        .flatten()
        .map(|cpu| {
            read_trimmed(&format!(
                "/sys/devices/system/cpu/cpu{cpu}/cpufreq/scaling_governor"
            ))
            .unwrap_or_else(|| "unavailable".to_owned())
        })
        .collect();
    Environment {
        cpu_model,
        cpus_online: std::thread::available_parallelism().map_or(0, |n| n.get()),
        hypervisor,
        kernel_release,
        preempt_rt: read_trimmed("/sys/kernel/realtime").as_deref() == Some("1")
            || kernel_version.contains("PREEMPT_RT"),
        kernel_version,
        clocksource: read_trimmed(
            "/sys/devices/system/clocksource/clocksource0/current_clocksource",
        )
        .unwrap_or_else(|| "unknown".to_owned()),
        governor,
        isolated_cpus: read_trimmed("/sys/devices/system/cpu/isolated").unwrap_or_default(),
        loadavg: read_trimmed("/proc/loadavg").unwrap_or_default(),
        sched_rt_runtime_us: read_trimmed("/proc/sys/kernel/sched_rt_runtime_us")
            .and_then(|s| s.parse().ok()),
        plant_cpu,
        controller_cpu,
        granted,
        build_profile: if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        }
        .to_owned(),
        bench_version: env!("CARGO_PKG_VERSION").to_owned(),
        iceoryx2_version: locked_version("iceoryx2"),
        hdrhistogram_version: locked_version("hdrhistogram"),
    }
}

/// Pins the calling thread to a CPU and restores its previous affinity when dropped.
#[derive(Debug)]
pub struct PinGuard {
    previous: Option<libc::cpu_set_t>,
}

impl PinGuard {
    /// Pins to `cpu` (no-op for `None`).
    pub fn pin(cpu: Option<usize>) -> anyhow::Result<Self> {
        let Some(cpu) = cpu else {
            return Ok(Self { previous: None });
        };
        // SAFETY: `set` is a plain bit set that sched_getaffinity fills.
        let previous = unsafe {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            (libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0)
                .then_some(set)
        };
        crate::rt::pin_to_cpu(cpu)?;
        Ok(Self { previous })
    }
}

impl Drop for PinGuard {
    fn drop(&mut self) {
        if let Some(set) = &self.previous {
            // SAFETY: `set` came from sched_getaffinity.
            unsafe {
                libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), set);
            }
        }
    }
}

/// Holds `/dev/cpu_dma_latency` at a value (us) while alive: the kernel keeps the CPUs out of
/// deep idle states, which shortens wake-ups from blocking waits.
#[derive(Debug)]
pub struct DmaLatencyGuard {
    _file: fs::File,
}

impl DmaLatencyGuard {
    /// Opens and writes the request; `None` when not permitted or not present.
    pub fn hold(us: i32) -> Option<Self> {
        let mut file = fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
            .ok()?;
        file.write_all(&us.to_ne_bytes()).ok()?;
        Some(Self { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crate_versions_come_from_the_lock_file() {
        assert!(locked_version("iceoryx2").starts_with("0.10"));
        assert_eq!(locked_version("no-such-crate"), "unknown");
    }

    #[test]
    fn capture_fills_every_field_it_can() {
        let env = capture(Some(0), None, Granted::default());
        assert!(env.cpus_online >= 1);
        assert_eq!(env.governor.len(), 1);
        assert!(!env.kernel_release.is_empty());
    }
}
