//! Real-time helpers of the harness's own threads and its pong process. Pinning, SCHED_FIFO,
//! mlockall and the absolute-deadline sleep are the plant's own (`plant::runtime::rt`), so the
//! periodic floor sleeps exactly as the plant does.

pub use plant::runtime::rt::{pin_to_cpu, sleep_until, try_mlock_all, try_rt_priority};
pub use plant::runtime::timing::monotonic_ns;

/// Waits until `deadline_ns` on the monotonic clock the way a loop of `wait` mode waits:
/// spinning on the clock, or asleep on it (an absolute-deadline sleep).
pub fn wait_for_deadline(wait: crate::WaitMode, deadline_ns: u64) {
    match wait {
        crate::WaitMode::Spin => {
            while monotonic_ns() < deadline_ns {
                core::hint::spin_loop();
            }
        }
        crate::WaitMode::Event => {
            sleep_until(deadline_ns);
        }
    }
}

/// Back to SCHED_OTHER for the calling thread (after a floor ran at RT priority).
pub fn reset_scheduler() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is valid for the call.
    unsafe {
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
    }
}
