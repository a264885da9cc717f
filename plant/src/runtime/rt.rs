//! Real-time process setup (pinning, priority, memory locking) and the absolute-deadline sleeps,
//! shared by both processes and the bench.

use anyhow::bail;

/// Pins the calling thread (the whole process, when called before other threads start) to `cpu`.
pub fn pin_to_cpu(cpu: usize) -> anyhow::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        bail!("--cpu {cpu}: at most {} CPUs supported", libc::CPU_SETSIZE);
    }
    // SAFETY: `set` is a plain bit set; sched_setaffinity reads it.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        let err = std::io::Error::last_os_error();
        let online = std::thread::available_parallelism().map_or(0, |n| n.get());
        bail!("--cpu {cpu}: cannot pin ({err}); this machine offers {online} CPUs to us");
    }
    Ok(())
}

/// Asks for SCHED_FIFO at `priority`. Returns whether it was granted (it usually is not
/// without CAP_SYS_NICE; the run carries on and the summary says so).
pub fn try_rt_priority(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is valid for the call.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
}

/// Makes the calling thread an ordinary one again: normal scheduling and every CPU. For the
/// writer threads: they inherit the loop's pinning and SCHED_FIFO, and on the loop's own core at
/// the loop's priority a spinning loop would never let them write until the run ended.
pub fn demote_current_thread() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` and `set` are valid for the calls; 0 names the calling thread. Failing
    // leaves the thread as it was, which is no worse than before.
    unsafe {
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        // Every online CPU (available_parallelism would answer the pinned set).
        let cpus = usize::try_from(libc::sysconf(libc::_SC_NPROCESSORS_ONLN)).unwrap_or(1);
        for cpu in 0..cpus.min(libc::CPU_SETSIZE as usize) {
            libc::CPU_SET(cpu, &mut set);
        }
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// Locks current and future memory (no page faults in the loop). Returns whether granted.
pub fn try_mlock_all() -> bool {
    // SAFETY: plain syscall.
    unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 }
}

/// Sleeps until `deadline_ns` of CLOCK_MONOTONIC (TIMER_ABSTIME, so no drift accumulates).
/// Returns false when a signal interrupted the sleep.
#[inline]
pub fn sleep_until(deadline_ns: u64) -> bool {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / bus_types::NANOS_PER_SECOND) as libc::time_t,
        tv_nsec: (deadline_ns % bus_types::NANOS_PER_SECOND) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is valid; the remainder is unused with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        match rc {
            0 => return true,
            libc::EINTR => return false,
            _ => continue,
        }
    }
}

/// Pins, asks for priority and memory locking as the flags say; reports what was granted.
pub fn setup_process(
    cpu: Option<usize>,
    rt_priority: Option<i32>,
    mlock: bool,
) -> anyhow::Result<(bool, bool)> {
    if let Some(cpu) = cpu {
        pin_to_cpu(cpu)?;
    }
    let rt_granted = rt_priority.is_some_and(try_rt_priority);
    if let Some(p) = rt_priority
        && !rt_granted
    {
        eprintln!("note: SCHED_FIFO priority {p} not granted; running at normal priority");
    }
    let mlock_granted = mlock && try_mlock_all();
    if mlock && !mlock_granted {
        eprintln!("note: mlockall not granted; memory is not locked");
    }
    Ok((rt_granted, mlock_granted))
}
