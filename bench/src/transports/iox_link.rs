//! iceoryx2 zero-copy publish-subscribe for `bench transports`: one frame service whose sample
//! is the payload as a `[u8]` slice with the [`State`] as its user header (the plant loans a
//! sample, writes the payload in place in shared memory, sets the header and sends; the
//! controller reads the same memory), and one [`Command`] service back. The QoS is the loop's
//! own (subscriber buffer 1, history 0, safe overflow: the newest value), and each send
//! notifies the peer's event service for blocking wake-up, as `plant::runtime::bus` does.

use std::time::Duration;

use anyhow::anyhow;
use bus_types::{Command, LoopName, State};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use plant::runtime::bus::{BusArgs, Ipc, WaitMode, iox_config};
use plant::runtime::timing::monotonic_ns;

use super::link::{ControllerLink, PlantLink, poll_readable};

/// The State as the user header of a frame sample (iceoryx2 wants a header with a default).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dip::StateHeader")]
#[repr(C)]
pub struct StateHeader {
    pub state: State,
}

impl Default for StateHeader {
    fn default() -> Self {
        Self {
            state: State::zeroed(),
        }
    }
}

type FrameService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u8], StateHeader>;
type CommandService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, Command, ()>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<Ipc>;

/// The services of one loop; field order is drop order (ports before services and node).
struct Services {
    frame: FrameService,
    command: CommandService,
    frame_ready: EventService,
    command_ready: EventService,
    /// Held only to keep the services' node alive as long as they are.
    _node: Node<Ipc>,
}

fn service_name(loop_name: &LoopName, what: &str) -> anyhow::Result<ServiceName> {
    let name = format!("dip-transports/{}/{what}", loop_name.as_str());
    ServiceName::new(&name).map_err(|e| anyhow!("{name:?} is not a service name: {e:?}"))
}

impl Services {
    fn open(role: &str, loop_name: &LoopName, bus: &BusArgs) -> anyhow::Result<Self> {
        let config = iox_config(bus)?;
        let node_name = format!("{role}/{}", loop_name.as_str());
        let node = NodeBuilder::new()
            .name(&NodeName::new(&node_name).map_err(|e| anyhow!("{node_name:?}: {e:?}"))?)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| anyhow!("cannot create the iceoryx2 node: {e:?}"))?;
        let frame = node
            .service_builder(&service_name(loop_name, "frame")?)
            .publish_subscribe::<[u8]>()
            .user_header::<StateHeader>()
            .subscriber_max_buffer_size(1)
            .history_size(0)
            .enable_safe_overflow(true)
            .max_publishers(1)
            .max_subscribers(1)
            .open_or_create()
            .map_err(|e| anyhow!("cannot open the frame service: {e:?}"))?;
        let command = node
            .service_builder(&service_name(loop_name, "command")?)
            .publish_subscribe::<Command>()
            .subscriber_max_buffer_size(1)
            .history_size(0)
            .enable_safe_overflow(true)
            .max_publishers(1)
            .max_subscribers(1)
            .open_or_create()
            .map_err(|e| anyhow!("cannot open the command service: {e:?}"))?;
        let event = |what: &str| -> anyhow::Result<EventService> {
            node.service_builder(&service_name(loop_name, what)?)
                .event()
                .max_notifiers(1)
                .max_listeners(1)
                .open_or_create()
                .map_err(|e| anyhow!("cannot open the event service {what}: {e:?}"))
        };
        Ok(Self {
            frame_ready: event("frame-ready")?,
            command_ready: event("command-ready")?,
            frame,
            command,
            _node: node,
        })
    }
}

/// A listener (blocking wake-up only) and its descriptor.
struct Wake {
    listener: Option<Listener<Ipc>>,
    fd: i32,
}

impl Wake {
    fn new(service: &EventService, wait: WaitMode) -> anyhow::Result<Self> {
        let listener = match wait {
            WaitMode::Spin => None,
            WaitMode::Event => Some(
                service
                    .listener_builder()
                    .create()
                    .map_err(|e| anyhow!("cannot create a listener: {e:?}"))?,
            ),
        };
        // SAFETY: the descriptor belongs to the listener, which lives as long as `self`; it is
        // only polled here, never read or closed.
        let fd = listener
            .as_ref()
            .map_or(-1, |l| unsafe { l.file_descriptor().native_handle() });
        Ok(Self { listener, fd })
    }

    fn wait(&self, timeout: Duration) -> anyhow::Result<()> {
        let Some(listener) = &self.listener else {
            core::hint::spin_loop();
            return Ok(());
        };
        poll_readable(self.fd, timeout)?;
        listener
            .try_wait(|_| {})
            .map_err(|e| anyhow!("cannot take the peer's event: {e:?}"))?;
        Ok(())
    }
}

/// The plant's side.
pub struct IoxPlant {
    publisher: Publisher<Ipc, [u8], StateHeader>,
    subscriber: Subscriber<Ipc, Command, ()>,
    notifier: Notifier<Ipc>,
    wake: Wake,
    payload: usize,
    services: Services,
}

/// The controller's side.
pub struct IoxController {
    publisher: Publisher<Ipc, Command, ()>,
    subscriber: Subscriber<Ipc, [u8], StateHeader>,
    notifier: Notifier<Ipc>,
    wake: Wake,
    /// Held only to keep the ports' services alive as long as they are.
    _services: Services,
}

fn port_err<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow!("cannot create the {what}: {e:?}")
}

impl IoxPlant {
    pub fn open(
        loop_name: &LoopName,
        bus: &BusArgs,
        wait: WaitMode,
        payload: usize,
    ) -> anyhow::Result<Self> {
        let services = Services::open("plant", loop_name, bus)?;
        let subscriber = services
            .command
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(port_err("command subscriber"))?;
        let wake = Wake::new(&services.command_ready, wait)?;
        let publisher = services
            .frame
            .publisher_builder()
            .initial_max_slice_len(payload.max(1))
            .create()
            .map_err(port_err("frame publisher"))?;
        let notifier = services
            .frame_ready
            .notifier_builder()
            .create()
            .map_err(port_err("frame notifier"))?;
        Ok(Self {
            publisher,
            subscriber,
            notifier,
            wake,
            payload,
            services,
        })
    }

    /// The controller has its ports up.
    pub fn peer_present(&self) -> bool {
        self.services.frame.dynamic_config().number_of_subscribers() > 0
            && self
                .services
                .command
                .dynamic_config()
                .number_of_publishers()
                > 0
    }
}

impl PlantLink for IoxPlant {
    fn send_frame(&mut self, state: &mut State, fill: u8) -> anyhow::Result<()> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(self.payload)
            .map_err(|e| anyhow!("cannot loan a frame: {e:?}"))?;
        let bytes = sample.payload_mut();
        // SAFETY: `bytes` is the loaned sample's payload, `bytes.len()` bytes of shared memory
        // this process owns until the send; writing every byte initialises it.
        unsafe { std::ptr::write_bytes(bytes.as_mut_ptr().cast::<u8>(), fill, bytes.len()) };
        // SAFETY: every byte of the payload was written just above.
        let mut sample = unsafe { sample.assume_init() };
        state.t_published_ns = monotonic_ns();
        sample.user_header_mut().state = *state;
        sample
            .send()
            .map_err(|e| anyhow!("cannot send a frame: {e:?}"))?;
        self.notifier
            .notify()
            .map_err(|e| anyhow!("cannot notify the controller: {e:?}"))?;
        Ok(())
    }

    fn try_recv_command(&mut self) -> anyhow::Result<Option<Command>> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| anyhow!("cannot receive a command: {e:?}"))?;
        Ok(sample.map(|s| *s.payload()))
    }

    fn wait(&mut self, timeout: Duration) -> anyhow::Result<()> {
        self.wake.wait(timeout)
    }
}

impl IoxController {
    pub fn open(loop_name: &LoopName, bus: &BusArgs, wait: WaitMode) -> anyhow::Result<Self> {
        let services = Services::open("controller", loop_name, bus)?;
        let subscriber = services
            .frame
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(port_err("frame subscriber"))?;
        let wake = Wake::new(&services.frame_ready, wait)?;
        let publisher = services
            .command
            .publisher_builder()
            .create()
            .map_err(port_err("command publisher"))?;
        let notifier = services
            .command_ready
            .notifier_builder()
            .create()
            .map_err(port_err("command notifier"))?;
        Ok(Self {
            publisher,
            subscriber,
            notifier,
            wake,
            _services: services,
        })
    }
}

impl ControllerLink for IoxController {
    fn try_recv_state(&mut self, read: &mut dyn FnMut(&State, &[u8])) -> anyhow::Result<bool> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| anyhow!("cannot receive a frame: {e:?}"))?;
        match sample {
            Some(s) => {
                read(&s.user_header().state, s.payload());
                Ok(true)
            }
            None => Ok(false),
        }
    }

    fn send_command(&mut self, command: &Command) -> anyhow::Result<()> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow!("cannot loan a command: {e:?}"))?;
        sample
            .write_payload(*command)
            .send()
            .map_err(|e| anyhow!("cannot send a command: {e:?}"))?;
        self.notifier
            .notify()
            .map_err(|e| anyhow!("cannot notify the plant: {e:?}"))?;
        Ok(())
    }

    fn wait(&mut self, timeout: Duration) -> anyhow::Result<()> {
        self.wake.wait(timeout)
    }
}
