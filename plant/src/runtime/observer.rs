//! Extra subscribers of a loop's samples: a harness's watch on the newest state
//! ([`Observer`]) and a recorder that takes every state and command ([`LoopObserver`]).
//!
//! Both open or create the loop's services with the loop's own QoS (see [`super::bus`]), so
//! they may come before or after the loop's processes, and neither publishes: each side of the
//! loop counts the other's publisher too, which an observer has none of, so an observer never
//! makes a peer look present. With safe overflow a full observer buffer drops its oldest
//! sample; the loop's publisher never waits for an observer.

use anyhow::anyhow;
use bus_types::{Command, LoopName, State};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::bus::{BusArgs, Ipc, SUBSCRIBER_MAX_BUFFER, create_node, pubsub};

/// An observer of one of a loop's sample streams (a live view, a test, a harness timing a
/// fault in plant time): a subscriber of its own with a buffer of one, the newest sample.
///
/// Field order is drop order: the port goes before its service and the node.
pub struct Observer<T: ZeroCopySend + std::fmt::Debug + Copy + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
    service: PubSubFactory<Ipc, T, ()>,
    _node: Node<Ipc>,
}

impl<T: ZeroCopySend + std::fmt::Debug + Copy + 'static> std::fmt::Debug for Observer<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Observer").finish_non_exhaustive()
    }
}

impl Observer<State> {
    /// Observes the states of `loop_name`.
    pub fn states(loop_name: &LoopName, args: &BusArgs) -> anyhow::Result<Self> {
        Self::open(loop_name, args, &loop_name.services().state)
    }
}

impl Observer<Command> {
    /// Observes the commands of `loop_name`.
    pub fn commands(loop_name: &LoopName, args: &BusArgs) -> anyhow::Result<Self> {
        Self::open(loop_name, args, &loop_name.services().command)
    }
}

impl<T: ZeroCopySend + std::fmt::Debug + Copy + 'static> Observer<T> {
    fn open(loop_name: &LoopName, args: &BusArgs, service: &str) -> anyhow::Result<Self> {
        let node = create_node("observer", loop_name, args)?;
        let factory = pubsub::<T>(&node, service)?;
        let subscriber = subscribe(&factory, service, 1)?;
        Ok(Self {
            subscriber,
            service: factory,
            _node: node,
        })
    }

    /// How many publishers the service has: 1 once the loop's side that sends it is up.
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The newest sample that arrived since the last call, if any.
    pub fn latest(&self) -> anyhow::Result<Option<T>> {
        let mut newest = None;
        drain(&self.subscriber, |s| newest = Some(s))?;
        Ok(newest)
    }
}

fn subscribe<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    factory: &PubSubFactory<Ipc, T, ()>,
    service: &str,
    buffer: usize,
) -> anyhow::Result<Subscriber<Ipc, T, ()>> {
    factory
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| anyhow!("cannot subscribe to {service:?}: {e:?}"))
}

/// Hands every received sample to `each`, oldest first, releasing each at once; returns how
/// many. Allocation-free.
fn drain<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    subscriber: &Subscriber<Ipc, T, ()>,
    mut each: impl FnMut(T),
) -> anyhow::Result<usize> {
    let mut n = 0;
    while let Some(sample) = subscriber
        .receive()
        .map_err(|e| anyhow!("cannot receive: {e:?}"))?
    {
        each(*sample.payload());
        n += 1;
    }
    Ok(n)
}

/// A recorder's view of one loop: every state and every command, from one node named
/// `monitor/<loop>`, each subscriber with the largest buffer the services admit
/// ([`SUBSCRIBER_MAX_BUFFER`] samples), so a reader that drains it more often than that many
/// periods loses nothing. What it could not keep shows as a `seq` gap.
///
/// Field order is drop order: the ports go before their services and the node.
pub struct LoopObserver {
    states: Subscriber<Ipc, State, ()>,
    commands: Subscriber<Ipc, Command, ()>,
    state_service: PubSubFactory<Ipc, State, ()>,
    command_service: PubSubFactory<Ipc, Command, ()>,
    _node: Node<Ipc>,
}

impl std::fmt::Debug for LoopObserver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoopObserver").finish_non_exhaustive()
    }
}

impl LoopObserver {
    /// Subscribes to the states and commands of `loop_name` (before or after its processes).
    pub fn open(loop_name: &LoopName, args: &BusArgs) -> anyhow::Result<Self> {
        let names = loop_name.services();
        let node = create_node("monitor", loop_name, args)?;
        let state_service = pubsub::<State>(&node, &names.state)?;
        let command_service = pubsub::<Command>(&node, &names.command)?;
        Ok(Self {
            states: subscribe(&state_service, &names.state, SUBSCRIBER_MAX_BUFFER)?,
            commands: subscribe(&command_service, &names.command, SUBSCRIBER_MAX_BUFFER)?,
            state_service,
            command_service,
            _node: node,
        })
    }

    /// Hands every state received since the last call to `each`, oldest first; returns how
    /// many. Allocation-free.
    pub fn drain_states(&self, each: impl FnMut(State)) -> anyhow::Result<usize> {
        drain(&self.states, each)
    }

    /// Hands every command received since the last call to `each`, oldest first; returns how
    /// many. Allocation-free.
    pub fn drain_commands(&self, each: impl FnMut(Command)) -> anyhow::Result<usize> {
        drain(&self.commands, each)
    }

    /// Publishers of the states (1 while a plant is up) and of the commands (1 while a
    /// controller is up).
    pub fn publishers(&self) -> (usize, usize) {
        (
            self.state_service.dynamic_config().number_of_publishers(),
            self.command_service.dynamic_config().number_of_publishers(),
        )
    }

    /// Removes the ports of dead nodes (a killed plant's publisher would look present).
    pub fn cleanup_dead_nodes(&self) {
        let _ = self._node.try_cleanup_dead_nodes();
    }
}
