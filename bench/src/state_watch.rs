//! A harness's eye on a loop: an extra subscriber to its states, so that a fault (a kill) can be
//! timed in plant time rather than wall time. A subscriber is invisible to the loop: peers count
//! each other by their publishers.

use std::time::{Duration, Instant};

use anyhow::{anyhow, bail};
use bus_types::{LoopName, State};
use iceoryx2::prelude::*;

use crate::iox::IoxScope;

/// The newest states of one loop.
pub struct StateWatch {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, State, ()>,
    last_seq: Option<u64>,
    _node: Node<ipc::Service>,
}

impl std::fmt::Debug for StateWatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StateWatch")
            .field("last_seq", &self.last_seq)
            .finish_non_exhaustive()
    }
}

impl StateWatch {
    /// Subscribes to `loop_name`'s states, waiting at most `timeout` for the service to exist.
    pub fn open(scope: &IoxScope, loop_name: &LoopName, timeout: Duration) -> anyhow::Result<Self> {
        let node = NodeBuilder::new()
            .config(&scope.config()?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("state watch node: {e:?}"))?;
        let names = loop_name.services();
        let name = ServiceName::new(&names.state).map_err(|e| anyhow!("{}: {e:?}", names.state))?;
        let started = Instant::now();
        let service = loop {
            match node
                .service_builder(&name)
                .publish_subscribe::<State>()
                .open()
            {
                Ok(s) => break s,
                Err(_) if started.elapsed() < timeout => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => bail!(
                    "the states of loop {} never appeared within {timeout:?}: {e:?}",
                    loop_name.as_str()
                ),
            }
        };
        let subscriber = service
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(|e| anyhow!("cannot subscribe to {}: {e:?}", names.state))?;
        Ok(Self {
            subscriber,
            last_seq: None,
            _node: node,
        })
    }

    /// The seq of the newest state seen so far.
    pub fn poll(&mut self) -> Option<u64> {
        while let Ok(Some(sample)) = self.subscriber.receive() {
            self.last_seq = Some(sample.payload().seq);
        }
        self.last_seq
    }

    /// Waits until a state with seq `>= seq` is seen (polling every 100 us), at most `timeout`,
    /// or until `gone()` says the publisher has ended. Returns the seq seen, if it got there.
    pub fn wait_for_seq(
        &mut self,
        seq: u64,
        timeout: Duration,
        mut gone: impl FnMut() -> bool,
    ) -> Option<u64> {
        let started = Instant::now();
        loop {
            if let Some(k) = self.poll().filter(|&k| k >= seq) {
                return Some(k);
            }
            if started.elapsed() >= timeout || gone() {
                return None;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }
}
