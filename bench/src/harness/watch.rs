//! A harness's eye on a loop: the states it publishes, seen through a bus observer, so a
//! harness or a test waits for what happened in plant time (a seq reached, a state seen)
//! rather than for wall time.

use std::time::{Duration, Instant};

use anyhow::bail;
use bus_types::{LoopName, State};
use plant::runtime::bus::Observer;

use super::namespace::Namespace;

/// The newest states of one loop.
#[derive(Debug)]
pub struct StateWatch {
    states: Observer<State>,
    latest: Option<State>,
}

impl StateWatch {
    /// Observes `loop_name`'s states in `ns` (before or after its processes start).
    pub fn open(ns: &Namespace, loop_name: &LoopName) -> anyhow::Result<Self> {
        Ok(Self {
            states: Observer::states(loop_name, &ns.bus_args())?,
            latest: None,
        })
    }

    /// The newest state seen so far.
    pub fn poll(&mut self) -> anyhow::Result<Option<State>> {
        if let Some(state) = self.states.latest()? {
            self.latest = Some(state);
        }
        Ok(self.latest)
    }

    /// Waits for a state that satisfies `pred` (polling every 100 us), at most `timeout`, or
    /// until `gone()` says the publisher has ended: `None` then. Only the newest state of
    /// each poll is judged (the loop's QoS keeps one), so `pred` should hold from some point
    /// on (a seq reached) or for a while (a cart at rest).
    pub fn wait_until(
        &mut self,
        timeout: Duration,
        mut gone: impl FnMut() -> bool,
        mut pred: impl FnMut(&State) -> bool,
    ) -> anyhow::Result<Option<State>> {
        let started = Instant::now();
        loop {
            if let Some(state) = self.states.latest()? {
                self.latest = Some(state);
                if pred(&state) {
                    return Ok(Some(state));
                }
            }
            if started.elapsed() >= timeout || gone() {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }

    /// Waits at most `timeout` for the plant's ports to be up (its state publisher exists);
    /// fails at the timeout.
    pub fn wait_for_publisher(&self, timeout: Duration) -> anyhow::Result<()> {
        let started = Instant::now();
        while self.states.publishers() == 0 {
            if started.elapsed() >= timeout {
                bail!("no plant published states within {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }

    /// Waits at most `timeout` for a state that satisfies `pred`; fails naming `what`.
    pub fn expect(
        &mut self,
        what: &str,
        timeout: Duration,
        pred: impl FnMut(&State) -> bool,
    ) -> anyhow::Result<State> {
        match self.wait_until(timeout, || false, pred)? {
            Some(state) => Ok(state),
            None => bail!(
                "no state with {what} within {timeout:?} (the last: {:?})",
                self.latest
            ),
        }
    }
}
