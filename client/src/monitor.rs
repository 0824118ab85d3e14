//! [`PlantMonitor`]: a listen-only view of one plant server.

use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use vibroplant_schemas::{DEFAULT_PREFIX, PlantState, SCHEMA_VERSION, ServerStatus};

use crate::client::DEFAULT_SERVER_TIMEOUT;
use crate::error::ClientError;
use crate::open::{
    Side, first_connection, open_node, open_pub_sub, server_setters, server_timeout_setter,
};
use crate::silence::{SilenceWatch, Watched};
use vibroplant_ipc::Domain;
use vibroplant_ipc::PlantServices;
use vibroplant_ipc::{Liveness, PubSub, liveness};

/// Name of the monitor's iceoryx2 node unless [`PlantMonitorBuilder::node_name`] is set.
pub const DEFAULT_MONITOR_NODE_NAME: &str = "vibroplant-monitor";

/// Pause between two polls of [`PlantMonitor::wait_state`].
const POLL_INTERVAL: Duration = Duration::from_millis(1);

/// Builds a [`PlantMonitor`]: `PlantMonitor::builder().prefix("lab/rig2").create()?`.
#[derive(Debug, Clone)]
pub struct PlantMonitorBuilder {
    prefix: String,
    server_timeout: Duration,
    node_name: String,
    signal_handling: SignalHandlingMode,
    domain: Option<Domain>,
}

impl Default for PlantMonitorBuilder {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.to_owned(),
            server_timeout: DEFAULT_SERVER_TIMEOUT,
            node_name: DEFAULT_MONITOR_NODE_NAME.to_owned(),
            signal_handling: SignalHandlingMode::Disabled,
            domain: None,
        }
    }
}

impl PlantMonitorBuilder {
    server_setters!();
    server_timeout_setter!();

    /// The name of the monitor's iceoryx2 node; default [`DEFAULT_MONITOR_NODE_NAME`].
    pub fn node_name(mut self, name: impl Into<String>) -> Self {
        self.node_name = name.into();
        self
    }

    /// Whether the node takes SIGINT/SIGTERM (then
    /// `monitor.node().wait(..)` fails once one arrived); default
    /// [`SignalHandlingMode::Disabled`]: a library leaves signals to the application.
    pub fn signal_handling_mode(mut self, mode: SignalHandlingMode) -> Self {
        self.signal_handling = mode;
        self
    }

    /// Subscribes to the server's `state` and (once it exists) `status`.
    ///
    /// Fails with [`ClientError::ServerNotRunning`] when `<prefix>/state`
    /// does not exist or its server is dead, [`ClientError::InvalidPrefix`]
    /// and [`ClientError::IncompatibleService`] as [`PlantClient`](crate::PlantClient) does.
    pub fn create(self) -> Result<PlantMonitor, ClientError> {
        let opened = open_node(
            &self.prefix,
            self.domain,
            &self.node_name,
            self.signal_handling,
            Side::Monitor,
        )?;
        let mut monitor = PlantMonitor {
            ports: None,
            node: opened.node,
            state_name: opened.services.names().state.as_str().into(),
            services: opened.services,
            prefix: opened.prefix,
            silence: SilenceWatch::new(self.server_timeout, Instant::now()),
        };
        first_connection(monitor.connect(), &opened.domain)?;
        Ok(monitor)
    }
}

/// The subscriptions of one connection; dropped as a whole when the server is gone.
#[derive(Debug)]
struct Ports {
    state: Subscriber<ipc::Service, PlantState, ()>,
    status: Option<Subscriber<ipc::Service, ServerStatus, ()>>,
    state_service: PubSub<PlantState>,
    status_service: Option<PubSub<ServerStatus>>,
    seen_server: bool,
}

impl Ports {
    /// The state service and whether a server was seen on it, for the [`Watched`] judgement.
    fn watched(&mut self) -> (&PubSub<PlantState>, &mut bool) {
        (&self.state_service, &mut self.seen_server)
    }
}

/// A listen-only view of one vibroplant server: receives every
/// [`PlantState`] and the newest [`ServerStatus`], never publishes anything,
/// so the server does not count it as a controller and cannot be disturbed
/// by it.
///
/// Like [`PlantClient`](crate::PlantClient) it notices a server that died
/// (dead iceoryx2 node), stopped (no state publisher) or fell silent (no
/// state for the server timeout), reports [`ClientError::ServerGone`] once
/// and resubscribes by itself when a server serves the prefix again. Its
/// state subscription queues up to 0.1 s of states (1024 at 10 kHz): poll at
/// least that often to see every tick. Bound to its thread (`!Send`).
#[derive(Debug)]
pub struct PlantMonitor {
    // Ports first: they are dropped before the node.
    ports: Option<Ports>,
    node: Node<ipc::Service>,
    services: PlantServices,
    state_name: Arc<str>,
    prefix: Arc<str>,
    /// The server's silence, and why it is gone, if it is.
    silence: SilenceWatch,
}

impl PlantMonitor {
    /// A builder with the defaults: prefix [`DEFAULT_PREFIX`], server timeout 1 s.
    pub fn builder() -> PlantMonitorBuilder {
        PlantMonitorBuilder::default()
    }

    /// The prefix this monitor watches.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Whether the monitor currently holds subscriptions to a server.
    pub fn is_connected(&self) -> bool {
        self.ports.is_some()
    }

    /// The monitor's iceoryx2 node (e.g. `node().wait(d)` to sleep).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The oldest queued state, `None` if none is queued. Never blocks;
    /// checks the server's liveness while it is silent.
    pub fn next_state(&mut self) -> Result<Option<PlantState>, ClientError> {
        self.ensure_connected()?;
        let ports = self.ports.as_mut().expect("connected");
        match ports.state.receive() {
            Ok(Some(sample)) => {
                let state = *sample;
                drop(sample);
                self.silence.last_state_at = Instant::now();
                self.silence.gone = None;
                ports.seen_server = true;
                check_schema(state.schema_version)?;
                Ok(Some(state))
            }
            Ok(None) => {
                self.check_silence()?;
                Ok(None)
            }
            Err(e) => Err(ClientError::ipc("receiving a state sample", e)),
        }
    }

    /// The newest state that arrived since the last one returned, `None` if
    /// none did. Never blocks.
    pub fn latest_state(&mut self) -> Result<Option<PlantState>, ClientError> {
        let mut newest = None;
        while let Some(state) = self.next_state()? {
            newest = Some(state);
        }
        Ok(newest)
    }

    /// Waits up to `timeout` for the next state (polling every millisecond).
    ///
    /// Fails with [`ClientError::Timeout`] when none arrives, and with
    /// [`ClientError::ServerGone`] as soon as the server is found gone.
    pub fn wait_state(&mut self, timeout: Duration) -> Result<PlantState, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(state) = self.next_state()? {
                return Ok(state);
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(ClientError::Timeout(timeout));
            }
            std::thread::sleep((deadline - now).min(POLL_INTERVAL));
        }
    }

    /// The newest [`ServerStatus`] that arrived since the last call, `None`
    /// if none did (the server publishes one per status period). Never blocks.
    pub fn latest_status(&mut self) -> Result<Option<ServerStatus>, ClientError> {
        self.ensure_connected()?;
        let ports = self.ports.as_mut().expect("connected");
        if ports.status.is_none()
            && let Ok(service) = self.services.status(&self.node).open()
            && let Ok(subscriber) = service.subscriber_builder().create()
        {
            ports.status = Some(subscriber);
            ports.status_service = Some(service);
        }
        let Some(subscriber) = &ports.status else {
            return Ok(None);
        };
        let mut newest = None;
        loop {
            match subscriber.receive() {
                Ok(Some(sample)) => {
                    check_schema(sample.schema_version)?;
                    newest = Some(*sample);
                }
                Ok(None) => return Ok(newest),
                Err(e) => return Err(ClientError::ipc("receiving a status sample", e)),
            }
        }
    }

    /// Every `check_interval` of silence: is the server still there?
    fn check_silence(&mut self) -> Result<(), ClientError> {
        let Some(silent_for) = self.silence.check_due(Instant::now()) else {
            return Ok(());
        };
        self.judge_silence(silent_for)
    }

    fn not_running(&self) -> ClientError {
        ClientError::ServerNotRunning {
            prefix: self.prefix.clone(),
            service: self.state_name.clone(),
        }
    }
}

impl Watched for PlantMonitor {
    fn watch(&mut self) -> (&mut SilenceWatch, Option<(&PubSub<PlantState>, &mut bool)>) {
        (&mut self.silence, self.ports.as_mut().map(Ports::watched))
    }

    fn connect(&mut self) -> Result<(), ClientError> {
        let now = self.silence.connecting();
        let state_service = open_pub_sub(
            self.services.state(&self.node),
            &self.state_name,
            &self.prefix,
        )?;
        if liveness(&state_service) == Liveness::Dead {
            state_service.try_cleanup_dead_nodes();
            return Err(self.not_running());
        }
        let max_buffer = state_service.static_config().subscriber_max_buffer_size();
        let state = state_service
            .subscriber_builder()
            .buffer_size(max_buffer)
            .create()
            .map_err(|e| ClientError::ipc("creating the state subscriber", e))?;
        let status_service = self.services.status(&self.node).open().ok();
        let status = status_service
            .as_ref()
            .and_then(|s| s.subscriber_builder().create().ok());
        self.ports = Some(Ports {
            state,
            status,
            state_service,
            status_service,
            seen_server: false,
        });
        self.silence.connected(now);
        Ok(())
    }

    fn disconnect(&mut self, clean_dead_nodes: bool) {
        if let Some(ports) = self.ports.take()
            && clean_dead_nodes
        {
            ports.state_service.try_cleanup_dead_nodes();
            if let Some(status) = &ports.status_service {
                status.try_cleanup_dead_nodes();
            }
        }
        self.silence.connecting();
    }

    fn prefix_name(&self) -> &Arc<str> {
        &self.prefix
    }

    fn state_name(&self) -> &Arc<str> {
        &self.state_name
    }
}

fn check_schema(server: u32) -> Result<(), ClientError> {
    if server == SCHEMA_VERSION {
        Ok(())
    } else {
        Err(ClientError::SchemaMismatch {
            server,
            client: SCHEMA_VERSION,
        })
    }
}
