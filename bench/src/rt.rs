//! Real-time helpers of the harness's own threads and its pong process: pinning, SCHED_FIFO,
//! mlockall and the absolute-deadline sleep. The same calls as the plant's (`plant::rt`), kept
//! here so the floors measure exactly what this file says, whatever the runners do.

use anyhow::bail;

/// Pins the calling thread to `cpu`.
pub fn pin_to_cpu(cpu: usize) -> anyhow::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        bail!("cpu {cpu}: at most {} CPUs supported", libc::CPU_SETSIZE);
    }
    // SAFETY: `set` is a plain bit set; sched_setaffinity reads it.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        let err = std::io::Error::last_os_error();
        bail!("cannot pin to cpu {cpu} ({err})");
    }
    Ok(())
}

/// Asks for SCHED_FIFO at `priority` for the calling thread; whether it was granted.
pub fn try_rt_priority(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is valid for the call.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
}

/// Back to SCHED_OTHER for the calling thread (after a floor ran at RT priority).
pub fn reset_scheduler() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is valid for the call.
    unsafe {
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
    }
}

/// Locks current and future memory; whether it was granted.
pub fn try_mlock_all() -> bool {
    // SAFETY: plain syscall.
    unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 }
}

/// Now on CLOCK_MONOTONIC, ns.
#[inline]
pub fn monotonic_ns() -> u64 {
    plant::timing::monotonic_ns()
}

/// Sleeps until `deadline_ns` of CLOCK_MONOTONIC with TIMER_ABSTIME; false if a signal cut it.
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
