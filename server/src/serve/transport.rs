//! iceoryx2: the server's nodes, services and ports, stale-resource cleanup,
//! duplicate-server detection and dead-publisher detection.
//!
//! The server creates every service (`open_or_create`) with the settings of
//! [`PlantServices`], the client library's one definition of them; controllers and monitors
//! `open()` the same definitions, so a missing service means "no server" and a client
//! connects only to a service with the server's settings. `ipc` ports are single-threaded,
//! so each thread has its own node and ports:
//!
//! | node name | thread | ports |
//! |-----------|--------|-------|
//! | `vibroplant serve <prefix>` | loop | `state` publisher, `state_event` notifier, `force` subscriber, `force_event` listener |
//! | `vibroplant serve <prefix> (telemetry)` | telemetry | `status` publisher |
//! | `vibroplant serve <prefix> (supervisor)` | main | `control` server (and a watch on the `force` publishers) |
//!
//! The loop's node name marks the live server of a prefix: a second server finds it
//! with [`live_server`] and refuses to start.

use std::time::Duration;

use iceoryx2::node::{DeadNodeView, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::dynamic_config::publish_subscribe::PublisherDetails;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubService;
use vibroplant_ipc::{
    Domain, DomainError, FORCE_BUFFER, InvalidServiceName, NodeError, PlantServices,
    StatePublisherError, state_publisher,
};
use vibroplant_schemas::{
    ControlRequest, ControlResponse, ForceCommand, PlantState, ServerStatus, ServiceNames,
    VoltageCommand,
};

use super::input::{Origin, Received};

/// Longest prefix whose node name fits iceoryx2's 128 bytes.
const NODE_NAME_HEAD: &str = "vibroplant serve ";

/// An iceoryx2 setup failure. One line each.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    #[error(
        "another vibroplant server (pid {pid}) is serving prefix \"{prefix}\": stop it or choose another --prefix"
    )]
    AlreadyServing { prefix: String, pid: i32 },
    #[error("--prefix {prefix:?}: {reason}")]
    BadPrefix { prefix: String, reason: String },
    /// The iceoryx2 domain cannot be used safely (another user's files, open modes) or
    /// at all (an invalid name or root).
    #[error("{0}")]
    Domain(#[from] DomainError),
    #[error("iceoryx2: cannot create the node {name:?}: {detail}")]
    Node { name: String, detail: String },
    #[error(
        "iceoryx2: cannot {what} for service \"{service}\": {detail}{hint}",
        hint = service_hint(detail)
    )]
    Service {
        what: &'static str,
        service: String,
        detail: String,
    },
}

fn service_hint(detail: &str) -> &'static str {
    if detail.contains("Incompatible") {
        " (the service exists with other settings: was it created by a client or another \
         version? stop every process of this prefix)"
    } else {
        ""
    }
}

fn service_error(what: &'static str, service: &str, e: impl core::fmt::Debug) -> TransportError {
    TransportError::Service {
        what,
        service: service.to_owned(),
        detail: format!("{e:?}"),
    }
}

/// The name of the loop's node: it marks the server of `prefix`.
fn server_node_name(prefix: &str) -> String {
    format!("{NODE_NAME_HEAD}{prefix}")
}

/// Checks that the prefix gives valid service and node names.
pub fn check_prefix(prefix: &str) -> Result<(), TransportError> {
    let bad = |reason: String| TransportError::BadPrefix {
        prefix: prefix.to_owned(),
        reason,
    };
    const ALLOWED: &str = "letters, digits, '_', '-', '.' and '/' between names (e.g. lab/rig2)";
    let names_ok = !prefix.is_empty()
        && prefix.split('/').all(|part| {
            !part.is_empty()
                && part
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
        });
    if !names_ok {
        return Err(bad(format!(
            "must be one or more names of {ALLOWED}; no empty name, no leading or trailing '/'"
        )));
    }
    let longest = format!("{} (supervisor)", server_node_name(prefix));
    if NodeName::new(&longest).is_err() {
        let max = NodeName::max_len() - NODE_NAME_HEAD.len() - " (supervisor)".len();
        return Err(bad(format!("at most {max} bytes")));
    }
    let names = ServiceNames::new(prefix);
    ServiceName::new(&names.force_event)
        .map_err(|e| bad(format!("not a valid iceoryx2 service name ({e:?})")))?;
    Ok(())
}

/// What the start-up cleanup did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cleanup {
    /// Dead nodes whose stale resources were removed.
    pub cleaned: u64,
    /// Dead nodes that could not be cleaned (permissions, or another process at it).
    pub failed: u64,
}

/// Removes the stale iceoryx2 resources of every dead node (processes that died
/// without cleaning up: `kill -9`, crashes).
pub fn cleanup_dead_nodes(domain: &Domain) -> Cleanup {
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(domain.config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    let mut cleanup = Cleanup::default();
    for view in dead {
        let (id, details_gone) = (view.id().value(), view.details().is_none());
        match view.try_remove_stale_resources() {
            Ok(()) => cleanup.cleaned += 1,
            // What iceoryx2 cannot remove of a node without details (see the method).
            Err(_) if details_gone && domain.remove_dead_node_leftovers(id) => cleanup.cleaned += 1,
            Err(_) => cleanup.failed += 1,
        }
    }
    cleanup
}

/// The pid of a live server of `prefix`, if there is one.
pub fn live_server(domain: &Domain, prefix: &str) -> Option<i32> {
    let name = server_node_name(prefix);
    let mut pid = None;
    let _ = Node::<ipc::Service>::list(domain.config(), |state| {
        if let NodeState::Alive(view) = &state
            && let Some(details) = view.details()
            && details.name().as_str() == name
        {
            pid = Some(details.process_id().value());
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    pid
}

fn create_node(domain: &Domain, name: &str) -> Result<Node<ipc::Service>, TransportError> {
    let err = |detail: String| TransportError::Node {
        name: name.to_owned(),
        detail,
    };
    let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
    let builder = domain
        .node_builder()
        .name(&node_name)
        // SIGINT/SIGTERM belong to the server (see `signals`).
        .signal_handling_mode(SignalHandlingMode::Disabled);
    domain
        .create_node::<ipc::Service>(builder)
        .map_err(|e| match e {
            NodeError::Domain(problem) => TransportError::Domain(problem),
            // iceoryx2 says `InternalError`: name the real cause.
            NodeError::Create(e) => match domain.permission_problem() {
                Some(problem) => TransportError::Domain(problem),
                None => err(format!("{e:?}")),
            },
        })
}

/// The server's services on `prefix` (names already checked by [`check_prefix`]).
fn services(prefix: &str) -> Result<PlantServices, TransportError> {
    PlantServices::new(prefix)
        .map_err(|InvalidServiceName { name, detail }| service_error("use the name", &name, detail))
}

fn open_force(
    node: &Node<ipc::Service>,
    services: &PlantServices,
) -> Result<PubSubService<ipc::Service, ForceCommand, ()>, TransportError> {
    services
        .force(node)
        .open_or_create()
        .map_err(|e| service_error("open or create the service", &services.names().force, e))
}

/// The ports of the loop thread. Created on that thread (`ipc` ports are not `Send`).
#[derive(Debug)]
pub struct LoopPorts {
    state: Publisher<ipc::Service, PlantState, ()>,
    state_event: Notifier<ipc::Service>,
    force: Subscriber<ipc::Service, ForceCommand, ()>,
    /// An electromagnet plant's `voltage` subscriber.
    voltage: Option<Subscriber<ipc::Service, VoltageCommand, ()>>,
    force_event: Listener<ipc::Service>,
    _node: Node<ipc::Service>,
}

/// Why one tick's sample could not be published (counted and logged, never fatal).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PublishFault {
    Loan,
    Send,
    Notify,
}

impl LoopPorts {
    /// Creates the loop's node (the server marker of `prefix`), the services and ports;
    /// with `voltage`, also the `voltage` subscriber (an electromagnet plant).
    pub fn open(domain: &Domain, prefix: &str, voltage: bool) -> Result<Self, TransportError> {
        let services = services(prefix)?;
        let names = services.names();
        let node = create_node(domain, &server_node_name(prefix))?;
        let force_service = open_force(&node, &services)?;
        let force = force_service
            .subscriber_builder()
            .buffer_size(FORCE_BUFFER)
            .create()
            .map_err(|e| service_error("create the subscriber", &names.force, e))?;
        let voltage = if voltage {
            let sub = services
                .voltage(&node)
                .open_or_create()
                .map_err(|e| service_error("open or create the service", &names.voltage, e))?
                .subscriber_builder()
                .buffer_size(FORCE_BUFFER)
                .create()
                .map_err(|e| service_error("create the subscriber", &names.voltage, e))?;
            Some(sub)
        } else {
            None
        };
        let force_event = services
            .force_event(&node)
            .open_or_create()
            .map_err(|e| service_error("open or create the service", &names.force_event, e))?
            .listener_builder()
            .create()
            .map_err(|e| service_error("create the listener", &names.force_event, e))?;
        let state_service = services
            .state(&node)
            .open_or_create()
            .map_err(|e| service_error("open or create the service", &names.state, e))?;
        let state = state_publisher(&state_service).map_err(|e| match e {
            StatePublisherError::Taken => TransportError::AlreadyServing {
                prefix: prefix.to_owned(),
                pid: live_server(domain, prefix).unwrap_or(0),
            },
            StatePublisherError::Create(e) => {
                service_error("create the publisher", &names.state, e)
            }
        })?;
        let state_event = services
            .state_event(&node)
            .open_or_create()
            .map_err(|e| service_error("open or create the service", &names.state_event, e))?
            .notifier_builder()
            .create()
            .map_err(|e| service_error("create the notifier", &names.state_event, e))?;
        Ok(Self {
            state,
            state_event,
            force,
            voltage,
            force_event,
            _node: node,
        })
    }

    /// Loan, write, send one state sample (zero-copy) and wake the `state_event`
    /// listeners.
    #[cfg(test)]
    pub fn publish(&self, sample: PlantState) -> Result<(), PublishFault> {
        self.send(sample)?;
        self.notify()
    }

    /// Loan, write, send one state sample (zero-copy), without the notification.
    #[inline]
    pub fn send(&self, sample: PlantState) -> Result<(), PublishFault> {
        let uninit = self.state.loan_uninit().map_err(|_| PublishFault::Loan)?;
        uninit
            .write_payload(sample)
            .send()
            .map(|_| ())
            .map_err(|_| PublishFault::Send)
    }

    /// Wakes the `state_event` listeners (one system call per listener when any waits).
    #[inline]
    pub fn notify(&self) -> Result<(), PublishFault> {
        self.state_event
            .notify()
            .map(|_| ())
            .map_err(|_| PublishFault::Notify)
    }

    /// The oldest unread command — voltages first (an electromagnet plant), then
    /// forces — and its publisher.
    #[inline]
    pub fn receive(&self) -> Option<(Received, Origin)> {
        // A receive error (a connection to a new publisher could not be set up) only
        // delays that publisher's samples; it is retried on the next call.
        if let Some(voltage) = &self.voltage
            && let Ok(Some(sample)) = voltage.receive()
        {
            return Some((Received::from(sample.payload()), sample.origin().value()));
        }
        let sample = self.force.receive().ok()??;
        Some((Received::from(sample.payload()), sample.origin().value()))
    }

    /// Connects the ports to peers that appeared since the last call (a new `state`
    /// subscriber, `force` publisher or `state_event` listener). iceoryx2 0.10 does this
    /// inside every `send`, `receive` and `notify` too: calling it first, where the loop
    /// idles, leaves those calls only the cheap check "nothing changed" (one compare of
    /// a shared change counter per port). Building a new connection maps the peer's
    /// shared memory and allocates (a `format!` of its name).
    #[inline]
    pub fn update_connections(&self) {
        // A failed connection is retried by the next call (and by `send`/`receive`).
        let _ = self.state.update_connections();
        let _ = self.force.update_connections();
        let _ = self.state_event.update_connections();
    }

    /// Blocks until a controller notifies `force_event` or `timeout` passes; consumes
    /// the pending notifications.
    pub fn wait_for_force(&self, timeout: Duration) {
        let _ = self.force_event.timed_wait(|_| {}, timeout);
    }
}

/// Views of the services controllers publish on: `force`, and `voltage` on an
/// electromagnet plant. The telemetry and supervisor threads count and watch their
/// publishers through it.
#[derive(Debug)]
struct CommandServices {
    force: PubSubService<ipc::Service, ForceCommand, ()>,
    voltage: Option<PubSubService<ipc::Service, VoltageCommand, ()>>,
}

impl CommandServices {
    fn open(
        node: &Node<ipc::Service>,
        services: &PlantServices,
        voltage: bool,
    ) -> Result<Self, TransportError> {
        let force = open_force(node, services)?;
        let voltage = if voltage {
            let service = services.voltage(node).open_or_create().map_err(|e| {
                service_error("open or create the service", &services.names().voltage, e)
            })?;
            Some(service)
        } else {
            None
        };
        Ok(Self { force, voltage })
    }

    /// Controllers connected now: the nodes with a force or voltage publisher (a
    /// client may have one of each).
    fn controllers(&self) -> u32 {
        let mut nodes: Vec<u128> = Vec::with_capacity(4);
        self.list_publishers(|details| {
            let node = details.node_id.value();
            if !nodes.contains(&node) {
                nodes.push(node);
            }
        });
        nodes.len() as u32
    }

    /// Calls `f` with every connected publisher's id and node id.
    fn list_publishers(&self, mut f: impl FnMut(&PublisherDetails)) {
        let mut each = |details: &PublisherDetails| {
            f(details);
            CallbackProgression::Continue
        };
        self.force.dynamic_config().list_publishers(&mut each);
        if let Some(voltage) = &self.voltage {
            voltage.dynamic_config().list_publishers(&mut each);
        }
    }

    /// The dead nodes among the services' users, each once.
    fn dead_nodes(&self) -> Vec<DeadNodeView<ipc::Service>> {
        let mut dead: Vec<DeadNodeView<ipc::Service>> = Vec::new();
        let mut each = |state: NodeState<ipc::Service>| {
            if let NodeState::Dead(view) = state
                && !dead.iter().any(|d| d.id().value() == view.id().value())
            {
                dead.push(view);
            }
            CallbackProgression::Continue
        };
        let _ = self.force.nodes(&mut each);
        if let Some(voltage) = &self.voltage {
            let _ = voltage.nodes(&mut each);
        }
        dead
    }
}

/// The telemetry thread's ports: `status` publisher and a view of the command services
/// (connected controllers).
#[derive(Debug)]
pub struct StatusPorts {
    status: Publisher<ipc::Service, ServerStatus, ()>,
    commands: CommandServices,
    _node: Node<ipc::Service>,
}

impl StatusPorts {
    /// With `voltage`, the `voltage` publishers count as controllers too (an
    /// electromagnet plant).
    pub fn open(domain: &Domain, prefix: &str, voltage: bool) -> Result<Self, TransportError> {
        let services = services(prefix)?;
        let names = services.names();
        let node = create_node(domain, &format!("{} (telemetry)", server_node_name(prefix)))?;
        let commands = CommandServices::open(&node, &services, voltage)?;
        let status = services
            .status(&node)
            .open_or_create()
            .map_err(|e| service_error("open or create the service", &names.status, e))?
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| service_error("create the publisher", &names.status, e))?;
        Ok(Self {
            status,
            commands,
            _node: node,
        })
    }

    pub fn publish(&self, status: ServerStatus) -> bool {
        self.status.send_copy(status).is_ok()
    }

    /// Controllers (nodes with a force or voltage publisher) connected now.
    pub fn connected_controllers(&self) -> u32 {
        self.commands.controllers()
    }
}

/// Whether a process with this pid exists (`kill(pid, 0)`; EPERM: it exists, owned by
/// another user).
fn process_exists(pid: i32) -> bool {
    // SAFETY: signal 0 only checks for existence and permission; nothing is sent.
    let rc = unsafe { libc::kill(pid, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Why a publisher's commands no longer count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Departure {
    /// Its node died (`kill -9`, crash); its resources were cleaned up.
    Dead,
    /// It disconnected (dropped its publisher or was cleaned up by another process).
    Gone,
}

/// The supervisor's ports: the `control` server, and a watch on the `force` (and
/// `voltage`) services that finds publishers that died or left.
#[derive(Debug)]
pub struct SupervisorPorts {
    control: Server<ipc::Service, ControlRequest, (), ControlResponse, ()>,
    commands: CommandServices,
    known: Vec<Origin>,
    _node: Node<ipc::Service>,
}

impl SupervisorPorts {
    /// With `voltage`, the `voltage` publishers are watched too (an electromagnet plant).
    pub fn open(domain: &Domain, prefix: &str, voltage: bool) -> Result<Self, TransportError> {
        let services = services(prefix)?;
        let names = services.names();
        let node = create_node(
            domain,
            &format!("{} (supervisor)", server_node_name(prefix)),
        )?;
        let commands = CommandServices::open(&node, &services, voltage)?;
        let control = services
            .control(&node)
            .open_or_create()
            .map_err(|e| service_error("open or create the service", &names.control, e))?
            .server_builder()
            .create()
            .map_err(|e| service_error("create the server", &names.control, e))?;
        Ok(Self {
            control,
            commands,
            known: Vec::new(),
            _node: node,
        })
    }

    /// Answers every pending control request with `answer`. Returns what could not be
    /// answered (a client that left before its answer, or an iceoryx2 error), so the
    /// caller reports every drop.
    pub fn serve_control(
        &self,
        mut answer: impl FnMut(&ControlRequest) -> ControlResponse,
    ) -> Option<String> {
        let mut dropped = None;
        loop {
            match self.control.receive() {
                Ok(Some(request)) => {
                    let response = answer(request.payload());
                    if let Err(e) = request.send_copy(response) {
                        dropped = Some(format!("sending the answer: {e:?}"));
                    }
                }
                Ok(None) => return dropped,
                Err(e) => return Some(format!("receiving a request: {e:?}")),
            }
        }
    }

    /// Controllers (nodes with a force or voltage publisher) connected now.
    pub fn connected_controllers(&self) -> u32 {
        self.commands.controllers()
    }

    /// The cheap watch: reports the force and voltage publishers that left since the last call
    /// (the service's publisher list, in shared memory) and, only when a publisher's
    /// process is gone (`kill(pid, 0)`: one system call per publisher) or `full`, runs
    /// [`scan`](Self::scan) (which parses every node file of the service, ≈ 0.4 ms).
    /// Returns whether the full scan ran.
    pub fn watch(&mut self, full: bool, mut report: impl FnMut(Origin, Departure)) -> bool {
        let mut suspect = false;
        let mut now = Vec::with_capacity(self.known.len() + 1);
        self.commands.list_publishers(|details| {
            now.push(details.publisher_id.value());
            suspect |= details
                .node_id
                .pid::<ipc::Service>()
                .is_ok_and(|pid| !process_exists(pid.value()));
        });
        if suspect || full {
            self.scan(report);
            return true;
        }
        for origin in &self.known {
            if !now.contains(origin) {
                report(*origin, Departure::Gone);
            }
        }
        self.known = now;
        false
    }

    /// Reports every force or voltage publisher that left or whose node died since the
    /// last scan, and removes the stale resources of dead nodes.
    pub fn scan(&mut self, mut report: impl FnMut(Origin, Departure)) {
        let dead_nodes = self.commands.dead_nodes();
        let dead_ids: Vec<u128> = dead_nodes.iter().map(|v| v.id().value()).collect();
        let mut now = Vec::with_capacity(self.known.len() + 1);
        let mut dead = Vec::new();
        self.commands.list_publishers(|details| {
            let origin = details.publisher_id.value();
            if dead_ids.contains(&details.node_id.value()) {
                dead.push(origin);
            } else {
                now.push(origin);
            }
        });
        for origin in &dead {
            report(*origin, Departure::Dead);
        }
        for origin in &self.known {
            if !now.contains(origin) && !dead.contains(origin) {
                report(*origin, Departure::Gone);
            }
        }
        self.known = now;
        for view in dead_nodes {
            let _ = view.try_remove_stale_resources();
        }
    }
}
