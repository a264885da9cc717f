//! Real-time helpers of the harness's own threads and its pong process. Pinning, SCHED_FIFO,
//! mlockall and the absolute-deadline sleep are the plant's own (`plant::runtime::rt`), so the
//! periodic floor sleeps exactly as the plant does.

pub use plant::runtime::rt::{pin_to_cpu, sleep_until, try_mlock_all, try_rt_priority};
pub use plant::runtime::timing::monotonic_ns;

/// Back to SCHED_OTHER for the calling thread (after a floor ran at RT priority).
pub fn reset_scheduler() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is valid for the call.
    unsafe {
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
    }
}
