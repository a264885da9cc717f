//! iceoryx2's event can lose a wake-up: its listener marks the notifications taken before it
//! empties its socket, so a notification sent in between is emptied with the old ones while
//! the notifier, seeing the mark it just set, sends no more. The listener's descriptor then
//! stays quiet however often the peer notifies. An endpoint's wait undoes that when it times
//! out, so a lost wake-up costs one timed-out wait, not the rest of the run.
//!
//! The test makes the lost state on purpose: it empties the listener's socket behind
//! iceoryx2's back after a notification, which is what the race leaves.

use std::time::Duration;

use bus_types::{LoopName, State};
use plant::runtime::bus::{ControllerEndpoint, PlantEndpoint, WaitMode, Wake};

/// Reads every datagram waiting on `fd` without iceoryx2; returns how many.
fn empty_behind_iceoryx2(fd: i32) -> usize {
    let mut taken = 0;
    let mut byte = [0u8; 64];
    loop {
        // SAFETY: a valid buffer of `byte.len()` bytes for a non-blocking read of `fd`, which the
        // listener keeps open for the test's length.
        let n = unsafe { libc::recv(fd, byte.as_mut_ptr().cast(), byte.len(), libc::MSG_DONTWAIT) };
        if n <= 0 {
            return taken;
        }
        taken += 1;
    }
}

#[test]
fn a_lost_wake_up_costs_one_timed_out_wait_not_the_rest_of_the_run() {
    let fx = tests::Fixture::new("wakeup");
    let bus = fx.bus_args();
    let name = LoopName::new("wakeup").unwrap();
    let controller = ControllerEndpoint::controller(&name, &bus, WaitMode::Event).unwrap();
    let plant = PlantEndpoint::plant(&name, &bus, WaitMode::Event).unwrap();
    let fd = controller.listener_fd().unwrap();
    let state = State::zeroed();

    // A notification whose datagram is emptied unseen: the mark stays set.
    plant.send(state).unwrap();
    assert_eq!(
        empty_behind_iceoryx2(fd),
        1,
        "one notification, one datagram"
    );
    // So the next notifications send nothing, and the wait times out.
    plant.send(state).unwrap();
    let wait = Duration::from_millis(50);
    assert_eq!(controller.wait_notification(wait).unwrap(), Wake::TimedOut);
    // That wait cleared the mark: the peer's next notification wakes it again.
    plant.send(state).unwrap();
    assert_eq!(
        controller
            .wait_notification(Duration::from_secs(5))
            .unwrap(),
        Wake::Notified,
        "the listener stayed deaf after a timed-out wait"
    );
    // And so on, each notification a wake-up.
    for _ in 0..3 {
        plant.send(state).unwrap();
        assert_eq!(
            controller
                .wait_notification(Duration::from_secs(5))
                .unwrap(),
            Wake::Notified
        );
    }
}
