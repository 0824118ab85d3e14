//! `vibroplant-bridge expose`, on the plant's host: the server's iceoryx2
//! services as zenoh keys.
//!
//! | iceoryx2 (opened like a client) | zenoh |
//! |---|---|
//! | `<P>/state` subscriber | publisher `vibroplant/<P>/state`, and a queryable on it answering the newest state |
//! | `<P>/status` subscriber | publisher `vibroplant/<P>/status` |
//! | `<P>/force` publisher + `<P>/force_event` notifier | subscriber `vibroplant/<P>/force` |
//! | `<P>/voltage` publisher + `<P>/force_event` notifier (an electromagnet server) | subscriber `vibroplant/<P>/voltage` |
//! | `<P>/control` client | queryable `vibroplant/<P>/control` |
//! | (the server is alive) | liveliness token `vibroplant/<P>/alive/expose` |
//!
//! The iceoryx2 ports are used by the calling thread; zenoh's callbacks hand
//! commands and queries over bounded channels (a full one is a counted drop)
//! and ring a wake-up channel. States go out from the iceoryx2 thread with
//! the zenoh publisher, which is `Send` and does not wait on the network
//! for longer than zenoh's own bounded queues allow.
//!
//! A lockstep command is the exception: its callback takes the ports (`Link`,
//! one lock), hands the command to the server and forwards the state of its tick
//! itself, waiting up to [`ANSWER_WAIT`] — no thread switch between the network
//! and the server. When the bridge thread holds the lock or commands are queued
//! before it, the command is queued like any other.

use std::collections::BTreeSet;
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, request_response};
use vibroplant_ipc::signals::stop_requested;
use vibroplant_ipc::{LOCKSTEP_WINDOW, Liveness, PlantServices, STATE_MAX_BUFFER, liveness};
use vibroplant_schemas::{
    ControlRequest, ControlResponse, ForceCommand, PlantState, ServerStatus, VoltageCommand,
};
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::Query;
use zenoh::sample::SampleKind;

use crate::keys::BridgeKeys;
use crate::pump::{
    ANSWER_WAIT, CHECK_INTERVAL, CONTROL_QUEUE, CONTROL_TIMEOUT, FORCE_QUEUE, IDLE_SLICE, Notice,
    PollPacer, PumpOptions, Reporter, lock,
};
use crate::session::{SessionOptions, sample_publisher};
use crate::stats::{BridgeCounters, TickGaps};
use crate::wake::{Waker, wait_readable};
use crate::wire::{Command, WireSample, encoding, from_bytes, to_bytes};
use crate::{BridgeError, Ipc, create_node};

/// `vibroplant-bridge expose` options.
#[derive(Debug, Clone)]
pub struct ExposeOptions {
    /// The server's prefix.
    pub prefix: String,
    /// The iceoryx2 domain of this host's server (`--domain`).
    pub domain: vibroplant_ipc::Domain,
    /// Where to listen (default `tcp/127.0.0.1:7447`) and `--zenoh-config`.
    pub session: SessionOptions,
    /// Spin, status line, stats file.
    pub pump: PumpOptions,
}

type PubSub<T> = vibroplant_ipc::PubSub<T, Ipc>;
type ControlService = request_response::PortFactory<Ipc, ControlRequest, (), ControlResponse, ()>;
type ControlPort = Client<Ipc, ControlRequest, (), ControlResponse, ()>;
type Pending = PendingResponse<Ipc, ControlRequest, (), ControlResponse, ()>;

/// The server's services, opened as a client opens them.
#[derive(Debug)]
struct Upstream {
    state: Subscriber<Ipc, PlantState, ()>,
    status: Option<Subscriber<Ipc, ServerStatus, ()>>,
    /// Created at the first command, dropped when the last controller token goes:
    /// the server then sees its controller leave at once.
    force: Option<Publisher<Ipc, ForceCommand, ()>>,
    /// Like `force`, for an electromagnet server's `voltage` service (opened
    /// at the first voltage command: only such a server creates it).
    voltage: Option<Publisher<Ipc, VoltageCommand, ()>>,
    voltage_service: Option<PubSub<VoltageCommand>>,
    force_event: Option<Notifier<Ipc>>,
    /// The server's `state_event`: its fd wakes the bridge's wait for each state.
    state_event: Option<Listener<Ipc>>,
    state_event_service: Option<event::PortFactory<Ipc>>,
    control: Option<ControlPort>,
    state_service: PubSub<PlantState>,
    force_service: PubSub<ForceCommand>,
    status_service: Option<PubSub<ServerStatus>>,
    control_service: Option<ControlService>,
    event_service: Option<event::PortFactory<Ipc>>,
}

impl Upstream {
    /// `None` when the server's `state` or `force` service does not exist.
    fn open(node: &Node<Ipc>, services: &PlantServices) -> Option<Self> {
        let state_service = services.state(node).open().ok()?;
        let force_service = services.force(node).open().ok()?;
        if liveness(&state_service) != Liveness::Alive {
            state_service.try_cleanup_dead_nodes();
            return None;
        }
        let state = state_service
            .subscriber_builder()
            .buffer_size(STATE_MAX_BUFFER)
            .create()
            .ok()?;
        let mut upstream = Self {
            state,
            status: None,
            force: None,
            voltage: None,
            voltage_service: None,
            force_event: None,
            state_event: None,
            state_event_service: None,
            control: None,
            state_service,
            force_service,
            status_service: None,
            control_service: None,
            event_service: None,
        };
        upstream.open_optional(node, services);
        Some(upstream)
    }

    /// Opens what the server creates after `state` (status, control, events).
    fn open_optional(&mut self, node: &Node<Ipc>, services: &PlantServices) {
        if self.status.is_none()
            && let Ok(service) = services.status(node).open()
            && let Ok(port) = service.subscriber_builder().create()
        {
            self.status = Some(port);
            self.status_service = Some(service);
        }
        if self.control.is_none()
            && let Ok(service) = services.control(node).open()
            && let Ok(port) = service.client_builder().create()
        {
            self.control = Some(port);
            self.control_service = Some(service);
        }
        if self.force_event.is_none()
            && let Ok(service) = services.force_event(node).open()
            && let Ok(port) = service.notifier_builder().create()
        {
            self.force_event = Some(port);
            self.event_service = Some(service);
        }
        if self.state_event.is_none()
            && let Ok(service) = services.state_event(node).open()
            && let Ok(port) = service.listener_builder().create()
        {
            self.state_event = Some(port);
            self.state_event_service = Some(service);
        }
    }

    /// The `state_event` listener's descriptor, if it is open.
    fn state_event_fd(&self) -> Option<std::os::fd::RawFd> {
        use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
        // SAFETY: the descriptor is only polled while `self` (the listener) lives.
        self.state_event
            .as_ref()
            .map(|l| unsafe { l.file_descriptor().native_handle() })
    }

    /// The `voltage` publisher, created on first use; `None` when the server has no
    /// `voltage` service (not an electromagnet plant).
    fn voltage_port(
        &mut self,
        node: &Node<Ipc>,
        services: &PlantServices,
    ) -> Option<&Publisher<Ipc, VoltageCommand, ()>> {
        if self.voltage_service.is_none() {
            self.voltage_service = services.voltage(node).open().ok();
        }
        if self.voltage.is_none() {
            self.voltage = self
                .voltage_service
                .as_ref()
                .and_then(|s| s.publisher_builder().create().ok());
        }
        self.voltage.as_ref()
    }

    fn complete(&self) -> bool {
        self.status.is_some()
            && self.control.is_some()
            && self.force_event.is_some()
            && self.state_event.is_some()
    }
}

/// What zenoh's command callbacks and the bridge thread share, under one lock: the
/// server's ports, the queued commands, the tick count of the states forwarded.
struct Link {
    upstream: Option<Upstream>,
    gaps: TickGaps,
    forces: Receiver<ForceCommand>,
    voltages: Receiver<VoltageCommand>,
    /// When zenoh's callback last answered a lockstep command. While that is recent
    /// the bridge thread does not wait on the server's `state_event` (the callback
    /// takes those notifications); a callback that gives up clears it and wakes it.
    answered_at: Option<Instant>,
}

/// The zenoh side of the server's states: their publisher, and the newest one
/// for a `get` on the same key (zenoh keeps no history: an attach bridge that
/// starts while a lockstep server waits would see no state before its
/// controller's command, and that controller needs the server's tick).
struct StateOut {
    publisher: zenoh::pubsub::Publisher<'static>,
    newest: Mutex<Option<PlantState>>,
}

/// Forwards the server's new states to zenoh; the newest tick forwarded.
fn forward_states(
    up: &Upstream,
    gaps: &mut TickGaps,
    out: &StateOut,
    counters: &BridgeCounters,
) -> Option<u64> {
    let mut newest = None;
    while let Ok(Some(sample)) = up.state.receive() {
        let state = *sample.payload();
        drop(sample);
        let missing = gaps.observe(state.tick, state.flags);
        if missing > 0 {
            counters
                .missing_ticks
                .fetch_add(missing, std::sync::atomic::Ordering::Relaxed);
        }
        match out.publisher.put(to_bytes(&state).to_vec()).wait() {
            Ok(()) => BridgeCounters::bump(&counters.states),
            Err(_) => BridgeCounters::bump(&counters.send_failures),
        }
        newest = Some(state);
    }
    if let Some(state) = newest {
        *lock(&out.newest) = Some(state);
    }
    newest.map(|state| state.tick)
}

/// From zenoh's callback thread, for a lockstep command for `tick`: `send` hands
/// it to the server (`None`: its publisher is not open yet), then the state of
/// `tick` is forwarded from here, waiting up to [`ANSWER_WAIT`] for it. `false`
/// when the bridge thread holds the ports, `tick` is not the next one, commands
/// are queued before this one, or no publisher is open: the caller queues it.
fn answer(
    link: &Mutex<Link>,
    waker: &Waker,
    tick: u64,
    send: impl FnOnce(&Upstream) -> Option<bool>,
    sent: &AtomicU64,
    state_out: &StateOut,
    counters: &BridgeCounters,
) -> bool {
    let Ok(mut guard) = link.try_lock() else {
        return false;
    };
    let Link {
        upstream: Some(up),
        gaps,
        forces,
        voltages,
        answered_at,
    } = &mut *guard
    else {
        return false;
    };
    // Only the command for the tick the server runs next: a lockstep server's, or a
    // real-time controller's one tick ahead; not one sent further ahead (its state
    // is milliseconds away) nor after queued commands (order).
    if gaps.last().is_none_or(|last| tick != last + 1) || !forces.is_empty() || !voltages.is_empty()
    {
        return false;
    }
    match send(up) {
        None => return false,
        Some(true) => BridgeCounters::bump(sent),
        Some(false) => BridgeCounters::bump(&counters.send_failures),
    }
    if let Some(notifier) = &up.force_event {
        let _ = notifier.notify();
    }
    let deadline = Instant::now() + ANSWER_WAIT;
    loop {
        if forward_states(up, gaps, state_out, counters).is_some_and(|newest| newest >= tick) {
            *answered_at = Some(Instant::now());
            BridgeCounters::bump(&counters.answered_in_callback);
            // The server's notification of that state need not wake the bridge thread.
            if let Some(listener) = &up.state_event {
                let _ = listener.try_wait(|_| {});
            }
            return true;
        }
        let now = Instant::now();
        if now >= deadline {
            // The bridge thread forwards it.
            *answered_at = None;
            waker.wake();
            return true;
        }
        // Sleep, not spin: on a host with few cores the server needs this one (a
        // 20 µs spin here added ≈ 25 µs to the round trip on 2 cores).
        match &up.state_event {
            Some(listener) => {
                let _ = listener.timed_wait(|_| {}, deadline - now);
            }
            None => std::thread::yield_now(),
        }
    }
}

/// What zenoh's callbacks for the command keys (`force`, `voltage`) share.
#[derive(Clone)]
struct CommandLink {
    link: Arc<Mutex<Link>>,
    wake: Arc<Waker>,
    state_out: Arc<StateOut>,
    counters: Arc<BridgeCounters>,
    callback_answers: bool,
}

impl CommandLink {
    /// The callback of one command key: a lockstep command is answered from zenoh's
    /// thread when [`answer`] can, any other is queued on `queue` for the bridge
    /// thread. `send` hands a command to the server's port, `sent` is its counter.
    fn callback<T: Command>(
        self,
        queue: Sender<T>,
        send: fn(&Upstream, T) -> Option<bool>,
        sent: fn(&BridgeCounters) -> &AtomicU64,
    ) -> impl Fn(zenoh::sample::Sample) + Send + Sync + 'static {
        move |sample| match from_bytes::<T>(&sample.payload().to_bytes()) {
            Ok(command) if self.too_far_ahead(command.lockstep_tick()) => {
                BridgeCounters::bump(&self.counters.rejected_ahead);
            }
            Ok(command)
                if self.callback_answers
                    && command.lockstep_tick().is_some_and(|tick| {
                        answer(
                            &self.link,
                            &self.wake,
                            tick,
                            |up| send(up, command),
                            sent(&self.counters),
                            &self.state_out,
                            &self.counters,
                        )
                    }) => {}
            Ok(command) => {
                push(&queue, command, &self.counters);
                self.wake.wake();
            }
            Err(e) => self.counters.rejected(e),
        }
    }
}

impl CommandLink {
    /// Whether a command for `tick` is further ahead of the newest state forwarded than
    /// the server takes ([`LOCKSTEP_WINDOW`]): dropped here, it cannot take the room of
    /// another controller's command in the server's force buffer (all remote
    /// controllers share this bridge's one publisher). Not before the first state.
    fn too_far_ahead(&self, tick: Option<u64>) -> bool {
        let newest = lock(&self.state_out.newest).map(|state| state.tick);
        matches!((tick, newest), (Some(tick), Some(newest)) if tick > newest + LOCKSTEP_WINDOW as u64)
    }
}

/// A control query waiting for the server's answer.
struct InFlight {
    pending: Pending,
    query: Query,
    deadline: Instant,
}

/// Runs the bridge until SIGINT/SIGTERM.
pub fn run(options: &ExposeOptions) -> Result<(), BridgeError> {
    let prefix = options.prefix.as_str();
    let services = PlantServices::new(prefix).map_err(|e| BridgeError::Usage(e.to_string()))?;
    let keys = BridgeKeys::new(prefix);
    crate::check_keys(&keys)?;
    let authentication = crate::session::authentication(&options.session, "peer")?;
    let node = create_node(&options.domain, "vibroplant-bridge expose")?;
    let upstream = Upstream::open(&node, &services).ok_or_else(|| {
        BridgeError::NoServer(format!(
            "no vibroplant server on prefix `{prefix}` on this host (service `{}` missing or \
             its server dead); start one with `vibroplant serve --prefix {prefix}`",
            services.names().state
        ))
    })?;

    let counters = Arc::new(BridgeCounters::default());
    let mut reporter = Reporter::new("expose", prefix, counters.clone(), &options.pump);
    let session = crate::session::open(&options.session, "peer")?;

    let waker = Arc::new(
        Waker::new().map_err(|e| BridgeError::Runtime(format!("creating an eventfd: {e}")))?,
    );
    let (force_tx, force_rx) = bounded::<ForceCommand>(FORCE_QUEUE);
    let (voltage_tx, voltage_rx) = bounded::<VoltageCommand>(FORCE_QUEUE);
    let (query_tx, query_rx) = bounded::<Query>(CONTROL_QUEUE);
    let (peer_tx, peer_rx) = bounded::<(bool, String)>(64);
    let runtime = |e: zenoh::Error| BridgeError::Runtime(format!("zenoh: {e}"));

    let state_out = Arc::new(StateOut {
        publisher: sample_publisher(&session, keys.state.clone(), encoding::<PlantState>())
            .map_err(runtime)?,
        newest: Mutex::new(None),
    });
    // A `get` on the state key: the newest state forwarded (none while no server).
    let _newest_state = {
        let state_out = state_out.clone();
        let key = keys.state.clone();
        session
            .declare_queryable(keys.state.clone())
            .callback(move |query| {
                let newest = *lock(&state_out.newest);
                if let Some(state) = newest {
                    let _ = query
                        .reply(key.clone(), to_bytes(&state).to_vec())
                        .encoding(encoding::<PlantState>())
                        .wait();
                }
            })
            .wait()
            .map_err(runtime)?
    };
    let link = Arc::new(Mutex::new(Link {
        upstream: Some(upstream),
        gaps: TickGaps::default(),
        forces: force_rx,
        voltages: voltage_rx,
        answered_at: None,
    }));
    let callback_answers = options.pump.callback_answers;
    let status_pub = session
        .declare_publisher(keys.status.clone())
        .encoding(encoding::<ServerStatus>())
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::Data)
        .wait()
        .map_err(runtime)?;
    let command_link = CommandLink {
        link: link.clone(),
        wake: waker.clone(),
        state_out: state_out.clone(),
        counters: counters.clone(),
        callback_answers,
    };
    let _force_sub = session
        .declare_subscriber(keys.force.clone())
        .callback(command_link.clone().callback(
            force_tx,
            |up, command| up.force.as_ref().map(|p| p.send_copy(command).is_ok()),
            |counters| &counters.forces,
        ))
        .wait()
        .map_err(runtime)?;
    let _voltage_sub = session
        .declare_subscriber(keys.voltage.clone())
        .callback(command_link.callback(
            voltage_tx,
            |up, command| up.voltage.as_ref().map(|p| p.send_copy(command).is_ok()),
            |counters| &counters.voltages,
        ))
        .wait()
        .map_err(runtime)?;
    let _queryable = {
        let counters = counters.clone();
        let wake = waker.clone();
        session
            .declare_queryable(keys.control.clone())
            .callback(move |query| {
                // A dropped query gets no reply: the querier's timeout reports it.
                push(&query_tx, query, &counters);
                wake.wake();
            })
            .wait()
            .map_err(runtime)?
    };
    let _controllers = {
        let wake = waker.clone();
        session
            .liveliness()
            .declare_subscriber(keys.controller_tokens())
            .history(true)
            .callback(move |sample| {
                let alive = sample.kind() == SampleKind::Put;
                let _ = peer_tx.try_send((alive, sample.key_expr().to_string()));
                wake.wake();
            })
            .wait()
            .map_err(runtime)?
    };
    let mut token = Some(
        session
            .liveliness()
            .declare_token(keys.expose_alive.clone())
            .wait()
            .map_err(runtime)?,
    );

    reporter.say(format!(
        "prefix `{prefix}`: iceoryx2 {} ⇄ zenoh {} (state, status, force, voltage, control); \
         zenoh id {}; \
         listening on {:?}, {authentication}; Ctrl-C to stop",
        services.names().state.trim_end_matches("/state"),
        keys.state.trim_end_matches("/state"),
        session.zid(),
        options.session.listen,
    ));

    let mut controllers = BTreeSet::new();
    let mut in_flight: Vec<InFlight> = Vec::new();
    let mut pacer = PollPacer::new(options.pump.spin);
    // Whether states come with `state_event` notifications (not with
    // `server.state_notify = "off"`): else 0.5 ms slices until the server notifies.
    let mut notice = Notice::default();
    let mut timed_out = false;
    let mut drain_wakes = true;
    let mut states_now = false;
    let mut last_check = Instant::now();
    let mut reopen_tried = Instant::now();
    let control_key = keys.control.clone();

    while !stop_requested() {
        let mut guard = lock(&link);
        let Link {
            upstream: upstream_slot,
            gaps,
            forces: force_rx,
            voltages: voltage_rx,
            answered_at,
        } = &mut *guard;
        // Forwarded lockstep commands (and control queries): they, not states, keep
        // the pacer spinning; a real-time server's states wake the poll(2) below.
        let mut busy = false;
        // Reset the wake-ups before draining what they stand for (after a blocking
        // wait; anything handed over later makes a descriptor readable again), and
        // the notifications of the states seen last time (spinning), so the
        // server's notifications never pile up.
        if drain_wakes {
            waker.drain();
        }
        let mut notified = false;
        if (drain_wakes || states_now)
            && let Some(listener) = upstream_slot.as_ref().and_then(|u| u.state_event.as_ref())
        {
            notified = listener.try_wait(|_| {}).unwrap_or(0) > 0;
        }
        drain_wakes = false;
        states_now = false;
        while let Ok((alive, key)) = peer_rx.try_recv() {
            if alive {
                controllers.insert(key);
            } else {
                controllers.remove(&key);
            }
            if controllers.is_empty()
                && let Some(up) = upstream_slot.as_mut()
                && (up.force.take().is_some() | up.voltage.take().is_some())
            {
                reporter.say("the last remote controller left: force/voltage publisher released");
            }
        }
        if let Some(up) = upstream_slot.as_mut() {
            // Forces: zenoh → iceoryx2, then one wake-up for a lockstep server.
            let mut sent = false;
            while let Ok(command) = force_rx.try_recv() {
                if up.force.is_none() {
                    up.force = up.force_service.publisher_builder().create().ok();
                }
                match up.force.as_ref().map(|p| p.send_copy(command)) {
                    Some(Ok(_)) => {
                        BridgeCounters::bump(&counters.forces);
                        sent = true;
                        busy |= command.is_lockstep() && !callback_answers;
                    }
                    _ => BridgeCounters::bump(&counters.send_failures),
                }
            }
            // Voltages (an electromagnet server): the same path, the same wake-up.
            while let Ok(command) = voltage_rx.try_recv() {
                match up
                    .voltage_port(&node, &services)
                    .map(|p| p.send_copy(command))
                {
                    Some(Ok(_)) => {
                        BridgeCounters::bump(&counters.voltages);
                        sent = true;
                        busy |= command.is_lockstep() && !callback_answers;
                    }
                    _ => BridgeCounters::bump(&counters.send_failures),
                }
            }
            if sent && let Some(notifier) = &up.force_event {
                let _ = notifier.notify();
            }
            // States and status: iceoryx2 → zenoh.
            states_now = forward_states(up, gaps, &state_out, &counters).is_some();
            if let Some(status) = &up.status {
                while let Ok(Some(sample)) = status.receive() {
                    match status_pub.put(to_bytes(sample.payload()).to_vec()).wait() {
                        Ok(()) => BridgeCounters::bump(&counters.statuses),
                        Err(_) => BridgeCounters::bump(&counters.send_failures),
                    }
                }
            }
        } else {
            // No server: drop what arrives (counted), answer queries with a failure.
            while force_rx.try_recv().is_ok() || voltage_rx.try_recv().is_ok() {
                BridgeCounters::bump(&counters.send_failures);
            }
        }
        // Control: queries → the server's control service → replies.
        while let Ok(query) = query_rx.try_recv() {
            busy = true;
            BridgeCounters::bump(&counters.control_requests);
            let request = match query
                .payload()
                .map(|p| from_bytes::<ControlRequest>(&p.to_bytes()))
            {
                Some(Ok(request)) => request,
                Some(Err(e)) => {
                    counters.rejected(e);
                    BridgeCounters::bump(&counters.control_failures);
                    let _ = query
                        .reply_err(format!("refused by the bridge: {e}"))
                        .wait();
                    continue;
                }
                None => {
                    BridgeCounters::bump(&counters.control_failures);
                    let _ = query
                        .reply_err("a control query carries a ControlRequest")
                        .wait();
                    continue;
                }
            };
            let port = upstream_slot.as_ref().and_then(|up| up.control.as_ref());
            match port.map(|c| c.send_copy(request)) {
                Some(Ok(pending)) => in_flight.push(InFlight {
                    pending,
                    query,
                    deadline: Instant::now() + CONTROL_TIMEOUT,
                }),
                _ => {
                    BridgeCounters::bump(&counters.control_failures);
                    let message =
                        format!("no vibroplant server on prefix `{prefix}` behind the bridge");
                    reply(&query, &control_key, &ControlResponse::failure(&message));
                }
            }
        }
        let now = Instant::now();
        in_flight.retain(|flight| match flight.pending.receive() {
            Ok(Some(response)) => {
                reply(&flight.query, &control_key, response.payload());
                false
            }
            Ok(None) if now < flight.deadline => true,
            _ => {
                BridgeCounters::bump(&counters.control_failures);
                let message =
                    format!("the server on `{prefix}` did not answer within {CONTROL_TIMEOUT:?}");
                reply(
                    &flight.query,
                    &control_key,
                    &ControlResponse::failure(&message),
                );
                false
            }
        });

        // The server's liveness, and reopening after it stopped.
        if now - last_check >= CHECK_INTERVAL {
            last_check = now;
            match upstream_slot.as_mut() {
                Some(up) => {
                    if liveness(&up.state_service) != Liveness::Alive {
                        up.state_service.try_cleanup_dead_nodes();
                        *upstream_slot = None;
                        *lock(&state_out.newest) = None;
                        token = None;
                        gaps.clear();
                        BridgeCounters::bump(&counters.peer_losses);
                        reporter.say(format!("the server on `{prefix}` is gone; waiting for it"));
                    } else if !up.complete() {
                        up.open_optional(&node, &services);
                    }
                }
                None if now - reopen_tried >= CHECK_INTERVAL => {
                    reopen_tried = now;
                    if let Some(mut up) = Upstream::open(&node, &services) {
                        if controllers.is_empty() {
                            up.force = None;
                            up.voltage = None;
                        }
                        *upstream_slot = Some(up);
                        notice = Notice::default();
                        token = session
                            .liveliness()
                            .declare_token(keys.expose_alive.clone())
                            .wait()
                            .ok();
                        reporter.say(format!("the server on `{prefix}` is back"));
                    }
                }
                None => {}
            }
        }
        reporter.tick();
        notice.observe(notified, timed_out && states_now);
        // Only this thread replaces the ports: the descriptor outlives the unlocked wait.
        let state_fd = upstream_slot.as_ref().and_then(Upstream::state_event_fd);
        // Lockstep answered in zenoh's callback: its notifications are the callback's.
        let callback_lockstep = answered_at.is_some_and(|at| now - at < CHECK_INTERVAL);
        drop(guard);
        // Spin (yield) while samples flow, as before; once idle, sleep in the kernel
        // until zenoh hands a command or query over or the server notifies a state,
        // waking for the liveness check, and often while a control answer (not
        // notified) is due.
        let sleep = pacer.after_poll(busy);
        timed_out = false;
        if !sleep.is_zero() {
            drain_wakes = true;
            let timeout = if in_flight.is_empty() {
                CHECK_INTERVAL
            } else {
                IDLE_SLICE
            };
            match state_fd {
                Some(_) if callback_lockstep => {
                    let _ = wait_readable(&[waker.raw_fd()], timeout);
                }
                Some(fd) if !notice.unnotified() => {
                    timed_out = !wait_readable(&[fd, waker.raw_fd()], timeout);
                }
                _ => {
                    let _ = wait_readable(&[waker.raw_fd()], sleep);
                }
            }
        }
    }
    drop(token);
    for flight in in_flight.drain(..) {
        reply(
            &flight.query,
            &control_key,
            &ControlResponse::failure("the bridge is stopping"),
        );
    }
    let _ = session.close().wait();
    lock(&link).upstream = None;
    reporter
        .finish("SIGINT/SIGTERM")
        .map_err(|e| BridgeError::Runtime(format!("writing --stats-json: {e}")))
}

/// Hands `item` to the iceoryx2 thread; a full queue is a counted drop.
pub(crate) fn push<T>(tx: &Sender<T>, item: T, counters: &BridgeCounters) {
    match tx.try_send(item) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
            BridgeCounters::bump(&counters.queue_drops)
        }
    }
}

/// Subscribes to `key`: each sample, decoded as a `T`, is [`push`]ed to `tx`; one that
/// does not decode is counted as rejected.
pub(crate) fn queue_samples<T: WireSample + Send>(
    session: &zenoh::Session,
    key: &str,
    tx: Sender<T>,
    counters: &Arc<BridgeCounters>,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
    let counters = counters.clone();
    session
        .declare_subscriber(key.to_owned())
        .callback(
            move |sample| match from_bytes::<T>(&sample.payload().to_bytes()) {
                Ok(item) => push(&tx, item, &counters),
                Err(e) => counters.rejected(e),
            },
        )
        .wait()
}

fn reply(query: &Query, key: &str, response: &ControlResponse) {
    let _ = query
        .reply(key.to_owned(), to_bytes(response).to_vec())
        .encoding(encoding::<ControlResponse>())
        .wait();
}
