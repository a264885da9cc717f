//! iceoryx2's event can lose a wake-up: its listener marks the notifications taken before it
//! empties its socket, so a notification sent in between is emptied with the old ones while
//! the notifier, seeing the mark it just set, sends no more. The listener's descriptor then
//! stays quiet however often the peer notifies. An endpoint's wait undoes that when it times
//! out, so a lost wake-up costs one timed-out wait, not the rest of the run.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bus_types::{LoopName, State};
use plant::runtime::bus::{ControllerEndpoint, PlantEndpoint, WaitMode, Wake};

/// How long one wait may last: the notifier sends every few microseconds, so a wait this long
/// that times out has lost its wake-up (or its peer stalled for all of it).
const WAIT: Duration = Duration::from_millis(100);

#[test]
fn a_lost_wake_up_costs_one_timed_out_wait_not_the_rest_of_the_run() {
    let fx = tests::Fixture::new("wakeup");
    let bus = fx.bus_args();
    let name = LoopName::new("wakeup").unwrap();
    let controller = ControllerEndpoint::controller(&name, &bus, WaitMode::Event).unwrap();
    let running = Arc::new(AtomicBool::new(true));
    let notifier = {
        let (bus, name, running) = (bus.clone(), name.clone(), running.clone());
        std::thread::spawn(move || {
            let plant = PlantEndpoint::plant(&name, &bus, WaitMode::Event).unwrap();
            let mut state = State::zeroed();
            let until = std::time::Instant::now() + Duration::from_secs(3);
            while std::time::Instant::now() < until {
                state.seq += 1;
                plant.send(state).unwrap();
                std::hint::spin_loop();
            }
            running.store(false, Ordering::SeqCst);
            state.seq
        })
    };
    let (mut woken, mut timed_out, mut in_a_row, mut most_in_a_row) = (0u64, 0u64, 0u64, 0u64);
    while running.load(Ordering::SeqCst) {
        match controller.wait_notification(WAIT).unwrap() {
            Wake::Notified => {
                woken += 1;
                in_a_row = 0;
            }
            _ if running.load(Ordering::SeqCst) => {
                timed_out += 1;
                in_a_row += 1;
                most_in_a_row = most_in_a_row.max(in_a_row);
            }
            _ => {}
        }
        while controller.try_receive().unwrap().is_some() {}
    }
    let sent = notifier.join().unwrap();
    eprintln!("sent {sent}, woken {woken}, timed out {timed_out}, most in a row {most_in_a_row}");
    assert!(woken > 0, "never woken in {sent} notifications");
    assert!(
        most_in_a_row <= 2,
        "{most_in_a_row} waits in a row timed out while the peer notified ({sent} sent, {woken} wake-ups, {timed_out} timeouts)"
    );
}
