//! [`PlantServices`]: the one definition of every iceoryx2 service of a
//! plant server: payload types and the settings the server creates them with.
//!
//! The server calls `open_or_create()` on these builders; controllers,
//! monitors and tools call `open()` on the same builders, so they connect
//! only to services that have at least the server's settings, and a missing
//! service means "no server". Port settings (buffer sizes of one subscriber,
//! backpressure of one publisher) stay with the port's owner.

use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use iceoryx2::service::builder::{event, publish_subscribe, request_response};
use iceoryx2::service::port_factory;
use iceoryx2::service::service_name::ServiceNameError;
use vibroplant_schemas::{
    ControlRequest, ControlResponse, ForceCommand, PlantState, ServerStatus, ServiceNames,
    VoltageCommand,
};

/// Controllers that may publish forces at once.
pub const FORCE_MAX_PUBLISHERS: usize = 8;
/// Subscribers of `force`: the server's three threads and one spare.
pub const FORCE_MAX_SUBSCRIBERS: usize = 4;
/// The server's `force` subscriber buffer, samples: how far ahead a lockstep controller
/// may send (older samples are overwritten when it runs further ahead).
pub const FORCE_BUFFER: usize = 64;
/// Lockstep: how many ticks ahead of the tick it runs next (that one included) the
/// server takes a command; one further ahead is rejected by the server, and dropped
/// by an expose bridge before it takes room in the server's force buffer.
pub const LOCKSTEP_WINDOW: usize = 64;
/// Control-plane clients connected at once (`vibroplant ctl`, `ControlClient`s, the
/// Python control helper).
pub const CONTROL_MAX_CLIENTS: usize = 64;
/// Subscribers of `state` (controllers, monitors, recorders).
pub const STATE_MAX_SUBSCRIBERS: usize = 16;
/// The largest `state` subscriber buffer, samples (0.1 s at 10 kHz): a subscriber that
/// reads less often loses the oldest samples.
pub const STATE_MAX_BUFFER: usize = 1024;
/// Subscribers of `status`.
pub const STATUS_MAX_SUBSCRIBERS: usize = 16;
/// The largest `status` subscriber buffer, samples.
pub const STATUS_MAX_BUFFER: usize = 16;
/// Listeners of `state_event`, notifiers of `force_event`.
pub const EVENT_MAX_PORTS: usize = 16;

/// A configured publish–subscribe builder: call `open()` or `open_or_create()`.
/// `S`: the iceoryx2 service type of the node (`ipc_threadsafe::Service` for
/// ports shared between threads, as the zenoh bridge's are).
pub type PubSubBuilder<T, S = ipc::Service> = publish_subscribe::Builder<T, (), S>;
/// A publish–subscribe service as every vibroplant process opens it.
pub type PubSub<T, S = ipc::Service> = port_factory::publish_subscribe::PortFactory<S, T, ()>;
/// A configured request–response builder of the `control` service.
pub type ControlBuilder<S = ipc::Service> =
    request_response::Builder<ControlRequest, (), ControlResponse, (), S>;

/// A command service (`force`, `voltage`), controllers → server: the properties
/// [`PlantServices::force`] tells.
fn command_service<T: core::fmt::Debug + IceoryxSend, S: Service>(
    node: &Node<S>,
    name: &ServiceName,
) -> PubSubBuilder<T, S> {
    node.service_builder(name)
        .publish_subscribe::<T>()
        .max_publishers(FORCE_MAX_PUBLISHERS)
        .max_subscribers(FORCE_MAX_SUBSCRIBERS)
        .subscriber_max_buffer_size(FORCE_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
}

/// A service the server alone publishes (`state`, `status`): one publisher, history 1
/// (a late subscriber gets the newest sample at once), safe overflow.
fn newest_service<T: core::fmt::Debug + IceoryxSend, S: Service>(
    node: &Node<S>,
    name: &ServiceName,
    max_subscribers: usize,
    max_buffer: usize,
) -> PubSubBuilder<T, S> {
    node.service_builder(name)
        .publish_subscribe::<T>()
        .max_publishers(1)
        .max_subscribers(max_subscribers)
        .subscriber_max_buffer_size(max_buffer)
        .history_size(1)
        .enable_safe_overflow(true)
}

/// A prefix whose service names iceoryx2 refuses.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{name}` is not a valid iceoryx2 service name ({detail:?})")]
pub struct InvalidServiceName {
    /// The refused name, e.g. `<prefix>/force`.
    pub name: String,
    /// Why iceoryx2 refused it.
    pub detail: ServiceNameError,
}

/// The services of the plant server on one prefix, with their names checked.
///
/// ```
/// use iceoryx2::prelude::*;
/// use vibroplant_ipc::{Domain, PlantServices};
///
/// # fn main() -> Result<(), Box<dyn core::error::Error>> {
/// let services = PlantServices::new("doc/services")?;
/// let node = Domain::from_env()?.node_builder().create::<ipc::Service>()?;
/// // Nobody serves this prefix: opening fails, nothing is created.
/// assert!(services.state(&node).open().is_err());
/// assert_eq!(services.names().state, "doc/services/state");
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone)]
pub struct PlantServices {
    names: ServiceNames,
    force: ServiceName,
    voltage: ServiceName,
    state: ServiceName,
    status: ServiceName,
    control: ServiceName,
    state_event: ServiceName,
    force_event: ServiceName,
}

impl PlantServices {
    /// The services under `prefix` (`<prefix>/force`, …); fails when a name
    /// is not a valid iceoryx2 service name.
    pub fn new(prefix: &str) -> Result<Self, InvalidServiceName> {
        let names = ServiceNames::new(prefix);
        let check = |name: &String| {
            ServiceName::new(name).map_err(|detail| InvalidServiceName {
                name: name.clone(),
                detail,
            })
        };
        Ok(Self {
            force: check(&names.force)?,
            voltage: check(&names.voltage)?,
            state: check(&names.state)?,
            status: check(&names.status)?,
            control: check(&names.control)?,
            state_event: check(&names.state_event)?,
            force_event: check(&names.force_event)?,
            names,
        })
    }

    /// The names as text (for messages).
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// `<prefix>/voltage`: [`VoltageCommand`]s of an electromagnet plant,
    /// controllers → server; the same properties as [`PlantServices::force`].
    pub fn voltage<S: Service>(&self, node: &Node<S>) -> PubSubBuilder<VoltageCommand, S> {
        command_service(node, &self.voltage)
    }

    /// `<prefix>/force`: [`ForceCommand`]s, controllers → server. No history
    /// (a command is for now or for one tick), safe overflow (a lockstep
    /// controller running ahead overwrites its oldest commands).
    pub fn force<S: Service>(&self, node: &Node<S>) -> PubSubBuilder<ForceCommand, S> {
        command_service(node, &self.force)
    }

    /// `<prefix>/state`: one [`PlantState`] per tick, server → everyone. One
    /// publisher (the server: a second one marks a duplicate server), history
    /// 1 so a late subscriber gets the newest state at once.
    pub fn state<S: Service>(&self, node: &Node<S>) -> PubSubBuilder<PlantState, S> {
        newest_service(node, &self.state, STATE_MAX_SUBSCRIBERS, STATE_MAX_BUFFER)
    }

    /// `<prefix>/status`: one [`ServerStatus`] per status period, server →
    /// monitors; history 1 like `state`.
    pub fn status<S: Service>(&self, node: &Node<S>) -> PubSubBuilder<ServerStatus, S> {
        newest_service(
            node,
            &self.status,
            STATUS_MAX_SUBSCRIBERS,
            STATUS_MAX_BUFFER,
        )
    }

    /// `<prefix>/control`: [`ControlRequest`] → [`ControlResponse`], served
    /// by the server's supervisor alone, with room for [`CONTROL_MAX_CLIENTS`]
    /// clients at once (iceoryx2's default of 8 let one busy process lock
    /// `vibroplant ctl` out).
    pub fn control<S: Service>(&self, node: &Node<S>) -> ControlBuilder<S> {
        node.service_builder(&self.control)
            .request_response::<ControlRequest, ControlResponse>()
            .max_servers(1)
            .max_clients(CONTROL_MAX_CLIENTS)
            // Room for the server's node and a few nodes without a client yet.
            .max_nodes(CONTROL_MAX_CLIENTS + 8)
    }

    /// `<prefix>/state_event`: the server notifies after each state, so
    /// controllers can sleep instead of polling.
    pub fn state_event<S: Service>(&self, node: &Node<S>) -> event::Builder<S> {
        node.service_builder(&self.state_event)
            .event()
            .max_notifiers(2)
            .max_listeners(EVENT_MAX_PORTS)
    }

    /// `<prefix>/force_event`: controllers notify after each command, so a
    /// lockstep server wakes on input.
    pub fn force_event<S: Service>(&self, node: &Node<S>) -> event::Builder<S> {
        node.service_builder(&self.force_event)
            .event()
            .max_notifiers(EVENT_MAX_PORTS)
            .max_listeners(2)
    }
}

/// Why [`state_publisher`] failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum StatePublisherError {
    /// `<prefix>/state` has its one publisher already: a server (or an attach
    /// bridge standing in for one) serves the prefix on this host.
    #[error("the state service has its one publisher already")]
    Taken,
    /// iceoryx2 refused the publisher for another reason.
    #[error("{0}")]
    Create(PublisherCreateError),
}

/// The one publisher of `<prefix>/state`, as the server creates it (and an attach
/// bridge standing in for a remote server): one sample loaned at a time, and a
/// subscriber that falls behind loses the oldest states instead of holding the
/// publisher back.
pub fn state_publisher<S: Service>(
    state_service: &PubSub<PlantState, S>,
) -> Result<Publisher<S, PlantState, ()>, StatePublisherError> {
    state_service
        .publisher_builder()
        .max_loaned_samples(1)
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| match e {
            PublisherCreateError::ExceedsMaxSupportedPublishers => StatePublisherError::Taken,
            e => StatePublisherError::Create(e),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_prefix_with_invalid_characters_names_the_refused_service() {
        let err = PlantServices::new("bad\0prefix").unwrap_err();
        assert_eq!(err.name, "bad\0prefix/force");
    }
}
