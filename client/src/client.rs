//! [`PlantClient`]: one controller's connection to a plant server.

use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event;
use vibroplant_schemas::{
    DEFAULT_PREFIX, ForceCommand, PlantState, SCHEMA_VERSION, ServerStatus, ServiceNames,
    VoltageCommand, monotonic_ns,
};

use crate::error::ClientError;
use crate::open::{
    Opened, Side, first_connection, open_node, open_pub_sub, publish, server_setters,
    server_timeout_setter,
};
use crate::silence::{RECONNECT_INTERVAL, SilenceWatch, Watched};
use vibroplant_ipc::Domain;
use vibroplant_ipc::PlantServices;
use vibroplant_ipc::{Liveness, PubSub, liveness};

/// How [`PlantClient::wait_state`] waits for the next state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WaitMode {
    /// Sleep on the server's `<prefix>/state_event` notification (an iceoryx2
    /// listener): no CPU while waiting, a few µs of wake-up latency.
    #[default]
    Event,
    /// Poll the state subscriber in a busy loop: the lowest latency, one
    /// CPU core at 100 % while waiting. The clock (timeout, liveness) is read
    /// once per 1024 empty polls, and no `state_event` listener is opened, so
    /// the server's notification has no listener of this client to wake.
    Spin,
}

/// Default of [`PlantClientBuilder::server_timeout`].
pub const DEFAULT_SERVER_TIMEOUT: Duration = Duration::from_secs(1);

/// Name of the client's iceoryx2 node unless [`PlantClientBuilder::node_name`] is set.
pub const DEFAULT_NODE_NAME: &str = "vibroplant-client";

/// Pause between two attempts to open an optional service (status, events).
const OPTIONAL_RETRY_INTERVAL: Duration = Duration::from_millis(100);
/// [`WaitMode::Spin`]: empty polls of the state subscriber between two clock reads (the
/// timeout and the liveness check). One poll is ≈ 30–60 ns, so the clock is read about
/// every 50 µs instead of twice per poll.
const SPINS_PER_CLOCK_READ: u32 = 1024;

/// Builds a [`PlantClient`]:
/// `PlantClient::builder().prefix("lab/rig2").wait(WaitMode::Spin).create()?`.
#[derive(Debug, Clone)]
pub struct PlantClientBuilder {
    prefix: String,
    wait: WaitMode,
    server_timeout: Duration,
    node_name: String,
    state_buffer: Option<usize>,
    domain: Option<Domain>,
}

impl Default for PlantClientBuilder {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.to_owned(),
            wait: WaitMode::default(),
            server_timeout: DEFAULT_SERVER_TIMEOUT,
            node_name: DEFAULT_NODE_NAME.to_owned(),
            state_buffer: None,
            domain: None,
        }
    }
}

impl PlantClientBuilder {
    server_setters!();
    server_timeout_setter!();

    /// How [`PlantClient::wait_state`] waits; default [`WaitMode::Event`].
    pub fn wait(mut self, mode: WaitMode) -> Self {
        self.wait = mode;
        self
    }

    /// The name of the client's iceoryx2 node, as `iox2 node list` shows it;
    /// default [`DEFAULT_NODE_NAME`].
    pub fn node_name(mut self, name: impl Into<String>) -> Self {
        self.node_name = name.into();
        self
    }

    /// How many states the client queues between two receive calls before
    /// the oldest are overwritten; default: the most the server's state
    /// service allows. Only [`PlantClient::next_state`] sees queued states
    /// one by one; the other calls return the newest.
    pub fn state_buffer(mut self, samples: usize) -> Self {
        self.state_buffer = Some(samples.max(1));
        self
    }

    /// Connects to the server.
    ///
    /// Fails with [`ClientError::ServerNotRunning`] when the server's
    /// `force` or `state` service does not exist, and with
    /// [`ClientError::IncompatibleService`] when iceoryx2 refuses to connect
    /// the types (another schema).
    pub fn create(self) -> Result<PlantClient, ClientError> {
        let opened = open_node(
            &self.prefix,
            self.domain,
            &self.node_name,
            // A library must not take over the application's SIGINT/SIGTERM.
            SignalHandlingMode::Disabled,
            Side::Client,
        )?;
        let Opened {
            prefix,
            services,
            domain,
            node,
        } = opened;
        let names = services.names().clone();
        let service_names = Names {
            force: names.force.as_str().into(),
            voltage: names.voltage.as_str().into(),
            state: names.state.as_str().into(),
            services,
        };
        let now = Instant::now();
        let mut client = PlantClient {
            ports: None,
            node,
            prefix,
            names,
            service_names,
            wait: self.wait,
            silence: SilenceWatch::new(self.server_timeout, now),
            state_buffer: self.state_buffer,
            seq: 0,
            lockstep_tick: None,
            state_arrived: false,
            status: None,
        };
        first_connection(client.connect(), &domain)?;
        Ok(client)
    }
}

/// The services, and the names that errors carry (shared, so returning an
/// error does not allocate).
#[derive(Debug)]
struct Names {
    services: PlantServices,
    force: Arc<str>,
    voltage: Arc<str>,
    state: Arc<str>,
}

/// The open services and ports of one connection. Dropped as a whole when
/// the server is gone, reopened when it is back.
#[derive(Debug)]
struct Ports {
    state: Subscriber<ipc::Service, PlantState, ()>,
    force: Publisher<ipc::Service, ForceCommand, ()>,
    /// Opened by the first voltage command (only an electromagnet server has the service).
    voltage: Option<Publisher<ipc::Service, VoltageCommand, ()>>,
    status: Option<Subscriber<ipc::Service, ServerStatus, ()>>,
    state_event: Option<Listener<ipc::Service>>,
    force_event: Option<Notifier<ipc::Service>>,
    state_service: PubSub<PlantState>,
    force_service: PubSub<ForceCommand>,
    voltage_service: Option<PubSub<VoltageCommand>>,
    status_service: Option<PubSub<ServerStatus>>,
    event_services: Vec<event::PortFactory<ipc::Service>>,
    /// A publisher was seen on `<prefix>/state` since the connection opened.
    seen_server: bool,
    /// Last attempt to open a missing optional port.
    optional_retry_at: Instant,
    /// [`WaitMode::Event`]: a `state_event` listener is opened. A spinning client has
    /// none, so the server's notification finds no listener of it to wake.
    wants_state_event: bool,
}

/// One controller's connection to a vibroplant server: sends
/// [`ForceCommand`]s, receives [`PlantState`]s and [`ServerStatus`].
///
/// Built with [`PlantClient::builder`]. While connected, receiving never
/// allocates and sending makes only iceoryx2's own allocation per loaned
/// sample (see the crate's Limitations). When the server goes away, calls report
/// [`ClientError::ServerGone`] once and the client drops its ports; later
/// calls reopen them as soon as a server serves the prefix again, so the
/// same client survives a server restart.
///
/// A `PlantClient` holds iceoryx2 `ipc` ports, which are bound to the
/// thread that created them (`!Send`): create it on the thread that uses it.
#[derive(Debug)]
pub struct PlantClient {
    // Ports first: they are dropped before the node.
    ports: Option<Ports>,
    node: Node<ipc::Service>,
    prefix: Arc<str>,
    names: ServiceNames,
    service_names: Names,
    wait: WaitMode,
    /// The server's silence: when the last state arrived (or the connection opened), to
    /// the next clock read after it (receiving a state reads no clock, it only sets
    /// `state_arrived`), and why the server is gone, if it is.
    silence: SilenceWatch,
    state_buffer: Option<usize>,
    seq: u64,
    /// `target_tick` of the last command sent, if it was a lockstep one.
    lockstep_tick: Option<u64>,
    /// A state arrived since `silence.last_state_at` was last set.
    state_arrived: bool,
    /// The newest status received on this connection.
    status: Option<ServerStatus>,
}

impl PlantClient {
    /// A builder with the defaults: prefix [`DEFAULT_PREFIX`],
    /// [`WaitMode::Event`], server timeout 1 s.
    pub fn builder() -> PlantClientBuilder {
        PlantClientBuilder::default()
    }

    /// The prefix this client serves.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The service names under [`PlantClient::prefix`].
    pub fn service_names(&self) -> &ServiceNames {
        &self.names
    }

    /// Whether the client currently holds ports to a server.
    pub fn is_connected(&self) -> bool {
        self.ports.is_some()
    }

    /// `seq` of the last command sent; 0 before the first.
    pub fn last_seq(&self) -> u64 {
        self.seq
    }

    /// The client's iceoryx2 node.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Sends `force_n` (N), applied by the server as soon as it arrives
    /// (realtime and fast modes). Returns the command's `seq` (from 1).
    pub fn send_force(&mut self, force_n: f64) -> Result<u64, ClientError> {
        self.send(force_n, ForceCommand::NOT_LOCKSTEP)
    }

    /// Sends `force_n` (N) for tick `tick` (lockstep: the server runs that
    /// tick once this command has arrived). Returns the command's `seq`.
    pub fn send_force_for_tick(&mut self, tick: u64, force_n: f64) -> Result<u64, ClientError> {
        self.send(force_n, tick)
    }

    /// Sends the coil voltages `voltage_v` (V, magnet groups A and B) to an
    /// electromagnet plant (`exciter.kind = "electromagnet"`,
    /// `excitation.source = external`), applied as soon as they arrive. Returns the
    /// command's `seq`; force and voltage commands share one sequence.
    ///
    /// The `voltage` service is opened by the first call: a server of a force plant
    /// has none, and the call fails with [`ClientError::ServerNotRunning`] naming
    /// `<prefix>/voltage`.
    pub fn send_voltage(&mut self, voltage_v: [f64; 2]) -> Result<u64, ClientError> {
        self.send_voltage_command(voltage_v, ForceCommand::NOT_LOCKSTEP)
    }

    /// Sends the coil voltages `voltage_v` (V, groups A, B) for tick `tick`
    /// (lockstep: the server runs that tick once this command has arrived).
    /// Returns the command's `seq`. See [`PlantClient::send_voltage`].
    pub fn send_voltage_for_tick(
        &mut self,
        tick: u64,
        voltage_v: [f64; 2],
    ) -> Result<u64, ClientError> {
        self.send_voltage_command(voltage_v, tick)
    }

    fn send_voltage_command(
        &mut self,
        voltage_v: [f64; 2],
        target_tick: u64,
    ) -> Result<u64, ClientError> {
        self.ensure_connected()?;
        let ports = self.ports.as_mut().expect("connected");
        if ports.voltage.is_none() {
            let service = open_pub_sub(
                self.service_names.services.voltage(&self.node),
                &self.service_names.voltage,
                &self.prefix,
            )?;
            let publisher = service.publisher_builder().create().map_err(|e| {
                ClientError::publisher(
                    &self.prefix,
                    &self.service_names.voltage,
                    "creating the voltage publisher",
                    e,
                )
            })?;
            ports.voltage = Some(publisher);
            ports.voltage_service = Some(service);
        }
        let seq = self.seq + 1;
        let command = VoltageCommand::new(seq, monotonic_ns(), voltage_v).for_tick(target_tick);
        publish(
            ports.voltage.as_ref().expect("opened above"),
            command,
            ["loaning a voltage sample", "sending a voltage sample"],
        )?;
        self.sent(seq, target_tick);
        Ok(seq)
    }

    fn send(&mut self, force_n: f64, target_tick: u64) -> Result<u64, ClientError> {
        self.ensure_connected()?;
        let seq = self.seq + 1;
        let command = ForceCommand::new(seq, monotonic_ns(), force_n).for_tick(target_tick);
        let ports = self.ports.as_mut().expect("connected");
        publish(
            &ports.force,
            command,
            ["loaning a force sample", "sending a force sample"],
        )?;
        self.sent(seq, target_tick);
        Ok(seq)
    }

    /// After a force or voltage command went out: its `seq`, the lockstep tick it
    /// binds, a retry of the optional ports, and the lockstep server's wake-up.
    fn sent(&mut self, seq: u64, target_tick: u64) {
        self.seq = seq;
        self.lockstep_tick = (target_tick != ForceCommand::NOT_LOCKSTEP).then_some(target_tick);
        let ports = self.ports.as_mut().expect("connected");
        ports.retry_optional(&self.node, &self.service_names, false);
        if let Some(notifier) = &ports.force_event {
            // A wake-up for a lockstep server; a failure only costs latency.
            let _ = notifier.notify();
        }
    }

    /// The newest state that arrived since the last state this client
    /// returned, or `None` if none did. Never blocks.
    pub fn latest_state(&mut self) -> Result<Option<PlantState>, ClientError> {
        let mut newest = None;
        while let Some(state) = self.poll_state()? {
            newest = Some(state);
        }
        Ok(newest)
    }

    /// The newest of the states queued now, after `state` (which is returned when none
    /// is newer). No clock read, no liveness check: a state just arrived.
    #[inline]
    fn newest_after(&mut self, mut state: PlantState) -> Result<PlantState, ClientError> {
        while let Some(newer) = self.receive_state()? {
            state = newer;
        }
        Ok(state)
    }

    /// Waits up to `timeout` for a state newer than the last one returned
    /// and returns the newest available (older queued states are skipped).
    ///
    /// Fails with [`ClientError::Timeout`] when none arrives, and with
    /// [`ClientError::ServerGone`] as soon as the server is found gone
    /// during the call. A call that starts while the server is gone waits
    /// for it to come back, up to `timeout`.
    pub fn wait_state(&mut self, timeout: Duration) -> Result<PlantState, ClientError> {
        let state = self.wait_for_state(timeout)?;
        if self.answers_last_command(&state) {
            return Ok(state);
        }
        self.newest_after(state)
    }

    /// Lockstep: `state` is the tick of the last command sent and applied it, so no
    /// newer state can exist yet (the server runs the next tick only on the next
    /// command; a frozen state has `applied_seq` 0). Saves an empty receive per tick,
    /// the largest part of the client's own cost in lockstep (≈ 1100 instructions of
    /// iceoryx2's ≈ 1900 per wait: `cargo bench --bench lockstep_cost` under callgrind).
    #[inline]
    fn answers_last_command(&self, state: &PlantState) -> bool {
        self.lockstep_tick == Some(state.tick) && state.applied_seq == self.seq && self.seq != 0
    }

    /// Like [`PlantClient::wait_state`], but returns queued states one by
    /// one, oldest first, so a recorder sees every tick (as long as it keeps
    /// up with the queue of [`PlantClientBuilder::state_buffer`] samples).
    pub fn next_state(&mut self, timeout: Duration) -> Result<PlantState, ClientError> {
        self.wait_for_state(timeout)
    }

    /// The newest [`ServerStatus`] received on this connection (the server
    /// publishes one per status period), `None` before the first.
    pub fn status(&mut self) -> Result<Option<ServerStatus>, ClientError> {
        self.ensure_connected()?;
        let ports = self.ports.as_mut().expect("connected");
        ports.retry_optional(&self.node, &self.service_names, false);
        if let Some(subscriber) = &ports.status {
            loop {
                match subscriber.receive() {
                    Ok(Some(sample)) => {
                        let status = *sample;
                        if status.schema_version != SCHEMA_VERSION {
                            return Err(ClientError::SchemaMismatch {
                                server: status.schema_version,
                                client: SCHEMA_VERSION,
                            });
                        }
                        self.status = Some(status);
                    }
                    Ok(None) => break,
                    Err(e) => return Err(ClientError::ipc("receiving a status sample", e)),
                }
            }
        }
        Ok(self.status)
    }

    fn wait_for_state(&mut self, timeout: Duration) -> Result<PlantState, ClientError> {
        // A state already queued: no clock read (the lockstep hot path).
        if self.ports.is_some()
            && let Some(state) = self.receive_state()?
        {
            return Ok(state);
        }
        let start = Instant::now();
        self.stamp_arrival(start);
        let deadline = start + timeout;
        let was_gone = self.silence.gone.is_some();
        loop {
            let error = match self.poll_state() {
                Ok(Some(state)) => return Ok(state),
                Ok(None) => None,
                Err(
                    e @ (ClientError::ServerGone { .. } | ClientError::ServerNotRunning { .. }),
                ) => {
                    if !was_gone {
                        return Err(e);
                    }
                    Some(e)
                }
                Err(e) => return Err(e),
            };
            let now = Instant::now();
            if now >= deadline {
                return Err(error.unwrap_or(ClientError::Timeout(timeout)));
            }
            let remaining = deadline - now;
            match &self.ports {
                None => std::thread::sleep(remaining.min(RECONNECT_INTERVAL)),
                Some(ports) => match (self.wait, &ports.state_event) {
                    (WaitMode::Event, Some(listener)) => {
                        let slice = remaining.min(self.silence.check_interval());
                        listener
                            .timed_wait(|_| {}, slice)
                            .map_err(|e| ClientError::ipc("waiting on the state event", e))?;
                    }
                    _ => {
                        // Spin on the subscriber alone; the clock (timeout, liveness)
                        // is read again after the burst.
                        for _ in 0..SPINS_PER_CLOCK_READ {
                            if let Some(state) = self.receive_state()? {
                                return Ok(state);
                            }
                            core::hint::spin_loop();
                        }
                    }
                },
            }
        }
    }

    /// Sets `silence.last_state_at` to `now` if a state arrived since it was last set.
    #[inline]
    fn stamp_arrival(&mut self, now: Instant) {
        if self.state_arrived {
            self.state_arrived = false;
            self.silence.last_state_at = now;
        }
    }

    /// One state in arrival order from the open ports, `None` if none is queued (or
    /// not connected). No clock read and no liveness check.
    #[inline]
    fn receive_state(&mut self) -> Result<Option<PlantState>, ClientError> {
        let Some(ports) = self.ports.as_mut() else {
            return Ok(None);
        };
        match ports.state.receive() {
            Ok(Some(sample)) => {
                let state = *sample;
                drop(sample);
                self.state_arrived = true;
                self.silence.gone = None;
                ports.seen_server = true;
                if state.schema_version != SCHEMA_VERSION {
                    return Err(ClientError::SchemaMismatch {
                        server: state.schema_version,
                        client: SCHEMA_VERSION,
                    });
                }
                Ok(Some(state))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(ClientError::ipc("receiving a state sample", e)),
        }
    }

    /// One state in arrival order, `None` if none is queued; checks the
    /// server's liveness while it is silent.
    fn poll_state(&mut self) -> Result<Option<PlantState>, ClientError> {
        self.ensure_connected()?;
        match self.receive_state()? {
            Some(state) => Ok(Some(state)),
            None => {
                self.check_silence()?;
                Ok(None)
            }
        }
    }

    /// While no state arrives: every `check_interval`, is the server's node
    /// still alive? Drops the ports when it is dead or gone.
    fn check_silence(&mut self) -> Result<(), ClientError> {
        let now = Instant::now();
        self.stamp_arrival(now);
        let Some(silent_for) = self.silence.check_due(now) else {
            return Ok(());
        };
        let ports = self.ports.as_mut().expect("connected");
        ports.retry_optional(&self.node, &self.service_names, true);
        self.judge_silence(silent_for)
    }
}

impl Watched for PlantClient {
    fn watch(&mut self) -> (&mut SilenceWatch, Option<(&PubSub<PlantState>, &mut bool)>) {
        (&mut self.silence, self.ports.as_mut().map(Ports::watched))
    }

    /// Opens every service and port; on success the client is connected.
    fn connect(&mut self) -> Result<(), ClientError> {
        let now = self.silence.connecting();
        let ports = Ports::open(
            &self.node,
            &self.service_names,
            &self.prefix,
            self.state_buffer,
            self.wait,
        )?;
        // A dead server's services still exist: clean them and report it as
        // not running instead of waiting for states that never come.
        if liveness(&ports.state_service) == Liveness::Dead {
            ports.clean_dead_nodes();
            return Err(ClientError::ServerNotRunning {
                prefix: self.prefix.clone(),
                service: self.service_names.state.clone(),
            });
        }
        self.ports = Some(ports);
        self.state_arrived = false;
        self.silence.connected(now);
        Ok(())
    }

    /// Drops every port; first removes the stale resources of a dead server
    /// so that the services vanish with our ports and a restarted server
    /// finds a clean prefix.
    fn disconnect(&mut self, clean_dead_nodes: bool) {
        if let Some(ports) = self.ports.take() {
            if clean_dead_nodes {
                ports.clean_dead_nodes();
            }
            drop(ports);
        }
        self.status = None;
        self.silence.connecting();
    }

    fn prefix_name(&self) -> &Arc<str> {
        &self.prefix
    }

    fn state_name(&self) -> &Arc<str> {
        &self.service_names.state
    }
}

impl Ports {
    /// The state service and whether a server was seen on it, for the [`Watched`] judgement.
    fn watched(&mut self) -> (&PubSub<PlantState>, &mut bool) {
        (&self.state_service, &mut self.seen_server)
    }

    fn open(
        node: &Node<ipc::Service>,
        names: &Names,
        prefix: &Arc<str>,
        state_buffer: Option<usize>,
        wait: WaitMode,
    ) -> Result<Self, ClientError> {
        let state_service = open_pub_sub(names.services.state(node), &names.state, prefix)?;
        let force_service = open_pub_sub(names.services.force(node), &names.force, prefix)?;
        let max_buffer = state_service.static_config().subscriber_max_buffer_size();
        let state = state_service
            .subscriber_builder()
            .buffer_size(state_buffer.unwrap_or(max_buffer).min(max_buffer))
            .create()
            .map_err(|e| ClientError::ipc("creating the state subscriber", e))?;
        let force = force_service.publisher_builder().create().map_err(|e| {
            ClientError::publisher(prefix, &names.force, "creating the force publisher", e)
        })?;
        let mut ports = Self {
            state,
            force,
            voltage: None,
            status: None,
            state_event: None,
            force_event: None,
            state_service,
            force_service,
            voltage_service: None,
            status_service: None,
            event_services: Vec::new(),
            seen_server: false,
            optional_retry_at: Instant::now(),
            wants_state_event: wait == WaitMode::Event,
        };
        ports.retry_optional(node, names, true);
        Ok(ports)
    }

    /// Removes the stale resources of the dead nodes on every open service
    /// (a killed server leaves one node per thread).
    fn clean_dead_nodes(&self) {
        self.state_service.try_cleanup_dead_nodes();
        self.force_service.try_cleanup_dead_nodes();
        if let Some(voltage) = &self.voltage_service {
            voltage.try_cleanup_dead_nodes();
        }
        if let Some(status) = &self.status_service {
            status.try_cleanup_dead_nodes();
        }
        for service in &self.event_services {
            service.try_cleanup_dead_nodes();
        }
    }

    /// Opens the optional ports that are still missing (status, events);
    /// unless `now`, at most every [`OPTIONAL_RETRY_INTERVAL`].
    fn retry_optional(&mut self, node: &Node<ipc::Service>, names: &Names, now: bool) {
        if self.status.is_some()
            && (self.state_event.is_some() || !self.wants_state_event)
            && self.force_event.is_some()
        {
            return;
        }
        let t = Instant::now();
        if !now && t - self.optional_retry_at < OPTIONAL_RETRY_INTERVAL {
            return;
        }
        self.optional_retry_at = t;
        if self.status.is_none()
            && let Ok(service) = names.services.status(node).open()
            && let Ok(subscriber) = service.subscriber_builder().create()
        {
            self.status = Some(subscriber);
            self.status_service = Some(service);
        }
        if self.state_event.is_none()
            && self.wants_state_event
            && let Ok(service) = names.services.state_event(node).open()
            && let Ok(listener) = service.listener_builder().create()
        {
            self.state_event = Some(listener);
            self.event_services.push(service);
        }
        if self.force_event.is_none()
            && let Ok(service) = names.services.force_event(node).open()
            && let Ok(notifier) = service.notifier_builder().create()
        {
            self.force_event = Some(notifier);
            self.event_services.push(service);
        }
    }
}
