//! Opening a server's services from a client: a missing one means no
//! server, one of other types or weaker settings is incompatible. And what the
//! client and the monitor share before that: the node, and their builders' setters.

use std::sync::Arc;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use vibroplant_ipc::{Domain, PlantServices, PubSub, PubSubBuilder};

use crate::error::ClientError;

/// Opens a server's publish–subscribe service for a client: a missing one
/// means no server, one of other types or weaker settings is incompatible.
pub(crate) fn open_pub_sub<T: core::fmt::Debug + ZeroCopySend + 'static>(
    builder: PubSubBuilder<T>,
    service: &Arc<str>,
    prefix: &Arc<str>,
) -> Result<PubSub<T>, ClientError> {
    use PublishSubscribeOpenError as E;
    let incompatible = |detail| ClientError::IncompatibleService {
        service: service.clone(),
        detail,
    };
    builder.open().map_err(|e| match e {
        E::DoesNotExist | E::IsMarkedForDestruction => ClientError::ServerNotRunning {
            prefix: prefix.clone(),
            service: service.clone(),
        },
        E::IncompatibleTypes => incompatible("IncompatibleTypes"),
        E::IncompatibleMessagingPattern => incompatible("IncompatibleMessagingPattern"),
        E::IncompatibleOverflowBehavior => incompatible("IncompatibleOverflowBehavior"),
        E::DoesNotSupportRequestedMinBufferSize => {
            incompatible("DoesNotSupportRequestedMinBufferSize")
        }
        E::DoesNotSupportRequestedMinHistorySize => {
            incompatible("DoesNotSupportRequestedMinHistorySize")
        }
        E::DoesNotSupportRequestedAmountOfPublishers => {
            incompatible("DoesNotSupportRequestedAmountOfPublishers")
        }
        E::DoesNotSupportRequestedAmountOfSubscribers => {
            incompatible("DoesNotSupportRequestedAmountOfSubscribers")
        }
        e => ClientError::ipc("opening a service", e),
    })
}

/// What a [`PlantClient`](crate::PlantClient) or a [`PlantMonitor`](crate::PlantMonitor)
/// opens before its ports: the prefix's services, the domain and a node in it.
pub(crate) struct Opened {
    pub(crate) prefix: Arc<str>,
    pub(crate) services: PlantServices,
    pub(crate) domain: Domain,
    pub(crate) node: Node<ipc::Service>,
}

/// Which end of the connection a node is, as its errors name it.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Side {
    Client,
    Monitor,
}

impl Side {
    fn naming(self) -> &'static str {
        match self {
            Side::Client => "naming the client node",
            Side::Monitor => "naming the monitor node",
        }
    }

    fn creating(self) -> &'static str {
        match self {
            Side::Client => "creating the client node",
            Side::Monitor => "creating the monitor node",
        }
    }
}

/// Checks `prefix`, chooses the domain (`domain`, else `$VIBROPLANT_DOMAIN`) and
/// creates the node `node_name` of `side` there, its registry guarded
/// ([`Domain::create_node`]).
pub(crate) fn open_node(
    prefix: &str,
    domain: Option<Domain>,
    node_name: &str,
    signal_handling: SignalHandlingMode,
    side: Side,
) -> Result<Opened, ClientError> {
    let prefix_name: Arc<str> = prefix.into();
    let services = PlantServices::new(prefix).map_err(|_| ClientError::InvalidPrefix {
        prefix: prefix_name.clone(),
    })?;
    let node_name = NodeName::new(node_name).map_err(|e| ClientError::ipc(side.naming(), e))?;
    let domain = Domain::given_or_env(domain).map_err(|problem| ClientError::Ipc {
        operation: "choosing the iceoryx2 domain",
        detail: problem.to_string().into(),
    })?;
    let builder = domain
        .node_builder()
        .name(&node_name)
        .signal_handling_mode(signal_handling);
    let node = domain
        .create_node::<ipc::Service>(builder)
        .map_err(|e| ClientError::node(&domain, side.creating(), e))?;
    Ok(Opened {
        prefix: prefix_name,
        services,
        domain,
        node,
    })
}

/// The first connection's error: a server that seems not to run may be hidden by
/// another user's files in the domain (then [`ClientError::Permission`]).
pub(crate) fn first_connection(
    connected: Result<(), ClientError>,
    domain: &Domain,
) -> Result<(), ClientError> {
    connected.map_err(|e| match e {
        e @ ClientError::ServerNotRunning { .. } => {
            e.or_permission(domain, "opening the server's services")
        }
        e => e,
    })
}

/// Loans a sample of `publisher`, writes `payload` and sends it; `what` names the
/// two steps in errors ("loaning a force sample", "sending a force sample").
pub(crate) fn publish<T: core::fmt::Debug + ZeroCopySend + 'static>(
    publisher: &Publisher<ipc::Service, T, ()>,
    payload: T,
    what: [&'static str; 2],
) -> Result<(), ClientError> {
    let [loaning, sending] = what;
    let sample = publisher
        .loan_uninit()
        .map_err(|e| ClientError::ipc(loaning, e))?;
    sample
        .write_payload(payload)
        .send()
        .map_err(|e| ClientError::ipc(sending, e))?;
    Ok(())
}

/// The setters every way of reaching a server has: its prefix and its domain (the
/// builder's `prefix: String` and `domain: Option<Domain>`).
macro_rules! server_setters {
    () => {
        /// The server's service prefix (`vibroplant serve --prefix`); default
        /// [`DEFAULT_PREFIX`](vibroplant_schemas::DEFAULT_PREFIX).
        pub fn prefix(mut self, prefix: impl Into<String>) -> Self {
            self.prefix = prefix.into();
            self
        }

        /// The iceoryx2 domain of the server; default
        /// [`Domain::from_env`](vibroplant_ipc::Domain::from_env) (`$VIBROPLANT_DOMAIN`,
        /// else `vibroplant`).
        pub fn domain(mut self, domain: vibroplant_ipc::Domain) -> Self {
            self.domain = Some(domain);
            self
        }
    };
}
pub(crate) use server_setters;

/// `server_timeout`, for the builders that watch the server's states (the
/// builder's `server_timeout: Duration`).
macro_rules! server_timeout_setter {
    () => {
        /// How long the server may stay silent (no state) before calls report
        /// [`ClientError::ServerGone`](crate::ClientError::ServerGone); default 1 s. A
        /// dead server node is reported sooner, within a tenth of this (at least 5 ms,
        /// at most 100 ms).
        pub fn server_timeout(mut self, timeout: std::time::Duration) -> Self {
            self.server_timeout = timeout;
            self
        }
    };
}
pub(crate) use server_timeout_setter;
