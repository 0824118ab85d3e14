//! `vibroplant-bridge attach`, on the controller's host: local iceoryx2
//! services of the same names as the server's, created with
//! [`PlantServices`] exactly as the server creates them, mirrored to the
//! keys of an expose bridge.
//!
//! | zenoh | iceoryx2 (created like the server) |
//! |---|---|
//! | subscriber `vibroplant/<P>/state` | `<P>/state` publisher + `<P>/state_event` notifier |
//! | `get` on `vibroplant/<P>/state` when the services are created | the first sample of `<P>/state`'s history |
//! | subscriber `vibroplant/<P>/status` | `<P>/status` publisher |
//! | publisher `vibroplant/<P>/force` | `<P>/force` subscriber, `<P>/force_event` listener |
//! | publisher `vibroplant/<P>/voltage` | `<P>/voltage` subscriber (an electromagnet plant's controllers) |
//! | `get` on `vibroplant/<P>/control` | `<P>/control` server |
//! | liveliness subscriber `…/alive/expose` | the services exist while the expose bridge holds a live server |
//! | liveliness token `…/alive/controller/<zenoh id>` | (the expose bridge releases its force publisher when the last one goes) |
//!
//! Zenoh's callbacks hand states, status and replies to the bridge thread
//! over bounded channels, except in lockstep: for the state that answers the
//! lockstep command forwarded last, the state callback takes the local ports
//! (`Link`, one lock), publishes it, waits up to [`ANSWER_WAIT`] for the
//! controller's next command and forwards it from zenoh's thread.
//!
//! While the expose side is gone (bridge killed, link cut, server stopped)
//! the local services are removed, so local clients report
//! `ClientError::ServerGone` as for a stopped server, and reconnect by
//! themselves once it is back.

use std::sync::atomic::AtomicU64;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, bounded};
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use vibroplant_ipc::signals::stop_requested;
use vibroplant_ipc::{FORCE_BUFFER, PlantServices, StatePublisherError, state_publisher};
use vibroplant_schemas::{
    ControlRequest, ControlResponse, ForceCommand, PlantState, ServerStatus, VoltageCommand,
};
use zenoh::Wait;
use zenoh::sample::SampleKind;

use crate::expose::{push, queue_samples};
use crate::keys::BridgeKeys;
use crate::pump::{
    ANSWER_WAIT, CONTROL_QUEUE, CONTROL_TIMEOUT, IDLE_SLICE, Notice, PollPacer, PumpOptions,
    Reporter, STATE_QUEUE, STATUS_QUEUE, lock,
};
use crate::session::{SessionOptions, sample_publisher};
use crate::stats::{BridgeCounters, TickGaps};
use crate::wake::{Waker, wait_readable};
use crate::wire::{Command, encoding, from_bytes, to_bytes};
use crate::{BridgeError, Ipc, create_node};

/// `vibroplant-bridge attach` options.
#[derive(Debug, Clone)]
pub struct AttachOptions {
    /// The server's prefix (the same on both hosts).
    pub prefix: String,
    /// The iceoryx2 domain of this host's controllers (`--domain`).
    pub domain: vibroplant_ipc::Domain,
    /// Where the expose bridge listens, and `--zenoh-config`.
    pub session: SessionOptions,
    /// How long to wait at start for an expose bridge with a live server.
    pub connect_timeout: Duration,
    /// Spin, status line, stats file.
    pub pump: PumpOptions,
}

type Active = ActiveRequest<Ipc, ControlRequest, (), ControlResponse, ()>;

/// The local services, as the server would hold them.
#[derive(Debug)]
struct Local {
    state: Publisher<Ipc, PlantState, ()>,
    state_event: Notifier<Ipc>,
    status: Publisher<Ipc, ServerStatus, ()>,
    force: Subscriber<Ipc, ForceCommand, ()>,
    voltage: Subscriber<Ipc, VoltageCommand, ()>,
    force_event: Listener<Ipc>,
    control: Server<Ipc, ControlRequest, (), ControlResponse, ()>,
}

impl Local {
    fn create(node: &Node<Ipc>, services: &PlantServices) -> Result<Self, BridgeError> {
        let names = services.names();
        let fail = |what: &str, name: &str, e: &dyn core::fmt::Debug| {
            BridgeError::Runtime(format!("iceoryx2: {what} `{name}`: {e:?}"))
        };
        let force = services
            .force(node)
            .open_or_create()
            .map_err(|e| fail("creating the service", &names.force, &e))?
            .subscriber_builder()
            .buffer_size(FORCE_BUFFER)
            .create()
            .map_err(|e| fail("creating the subscriber of", &names.force, &e))?;
        // Created whatever the plant: a local voltage controller finds its service,
        // and an expose bridge without an electromagnet server counts its commands
        // as send failures.
        let voltage = services
            .voltage(node)
            .open_or_create()
            .map_err(|e| fail("creating the service", &names.voltage, &e))?
            .subscriber_builder()
            .buffer_size(FORCE_BUFFER)
            .create()
            .map_err(|e| fail("creating the subscriber of", &names.voltage, &e))?;
        let force_event = services
            .force_event(node)
            .open_or_create()
            .map_err(|e| fail("creating the service", &names.force_event, &e))?
            .listener_builder()
            .create()
            .map_err(|e| fail("creating the listener of", &names.force_event, &e))?;
        let state_service = services
            .state(node)
            .open_or_create()
            .map_err(|e| fail("creating the service", &names.state, &e))?;
        let state = state_publisher(&state_service).map_err(|e| match e {
            StatePublisherError::Taken => BridgeError::NoServer(format!(
                "`{}` already has a publisher on this host (a local server or another \
                 attach bridge); attach on a host without one",
                names.state
            )),
            StatePublisherError::Create(e) => fail("creating the publisher of", &names.state, &e),
        })?;
        let state_event = services
            .state_event(node)
            .open_or_create()
            .map_err(|e| fail("creating the service", &names.state_event, &e))?
            .notifier_builder()
            .create()
            .map_err(|e| fail("creating the notifier of", &names.state_event, &e))?;
        let status = services
            .status(node)
            .open_or_create()
            .map_err(|e| fail("creating the service", &names.status, &e))?
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| fail("creating the publisher of", &names.status, &e))?;
        let control = services
            .control(node)
            .open_or_create()
            .map_err(|e| fail("creating the service", &names.control, &e))?
            .server_builder()
            .create()
            .map_err(|e| fail("creating the server of", &names.control, &e))?;
        Ok(Self {
            state,
            state_event,
            status,
            force,
            voltage,
            force_event,
            control,
        })
    }
}

/// What zenoh's state callback and the bridge thread share, under one lock.
struct Link {
    local: Option<Local>,
    gaps: TickGaps,
    /// States zenoh's callback queued (it publishes itself only when this is empty).
    states: Receiver<PlantState>,
    /// The tick whose state answers the lockstep command forwarded last.
    awaiting: Option<u64>,
    /// When zenoh's callback last forwarded a lockstep command. While that is recent
    /// the bridge thread does not wait on `force_event` (the callback takes those
    /// notifications); a callback that gives up clears it and wakes it.
    answered_at: Option<Instant>,
}

/// The zenoh publishers of the local controllers' commands.
struct Outbound {
    force: zenoh::pubsub::Publisher<'static>,
    voltage: zenoh::pubsub::Publisher<'static>,
}

/// What [`forward_commands`] forwarded.
#[derive(Debug, Default, Clone, Copy)]
struct Forwarded {
    any: bool,
    /// The target tick of the last lockstep command among them.
    lockstep: Option<u64>,
}

/// The local controllers' new commands → zenoh, their bytes unchanged.
fn forward_commands(ports: &Local, out: &Outbound, counters: &BridgeCounters) -> Forwarded {
    let mut forwarded = Forwarded::default();
    forward(
        &ports.force,
        &out.force,
        &counters.forces,
        counters,
        &mut forwarded,
    );
    // Voltages: the same, for an electromagnet plant's controllers.
    forward(
        &ports.voltage,
        &out.voltage,
        &counters.voltages,
        counters,
        &mut forwarded,
    );
    forwarded
}

/// One command service's new samples → `publisher`, counted in `sent`.
fn forward<T: Command>(
    subscriber: &Subscriber<Ipc, T, ()>,
    publisher: &zenoh::pubsub::Publisher<'_>,
    sent: &AtomicU64,
    counters: &BridgeCounters,
    forwarded: &mut Forwarded,
) {
    while let Ok(Some(sample)) = subscriber.receive() {
        forwarded.any = true;
        forwarded.lockstep = sample.payload().lockstep_tick().or(forwarded.lockstep);
        match publisher.put(to_bytes(sample.payload()).to_vec()).wait() {
            Ok(()) => BridgeCounters::bump(sent),
            Err(_) => BridgeCounters::bump(&counters.send_failures),
        }
    }
}

/// Publishes `state` to the local controllers (the caller notifies); whether it went out.
fn publish_state(
    ports: &Local,
    gaps: &mut TickGaps,
    state: PlantState,
    counters: &BridgeCounters,
) -> bool {
    let missing = gaps.observe(state.tick, state.flags);
    if missing > 0 {
        counters
            .missing_ticks
            .fetch_add(missing, std::sync::atomic::Ordering::Relaxed);
    }
    match ports.state.send_copy(state) {
        Ok(_) => {
            BridgeCounters::bump(&counters.states);
            true
        }
        Err(_) => {
            BridgeCounters::bump(&counters.send_failures);
            false
        }
    }
}

/// Seeds the state history of freshly created local ports with the newest state
/// the expose bridge forwarded (a `get` on the state key; zenoh keeps no history):
/// a lockstep controller that starts now finds the server's tick there, since no
/// state comes before its command. Not when states are queued already (they are
/// newer: a real-time server).
fn seed_history(
    ports: &Local,
    gaps: &mut TickGaps,
    queued: &Receiver<PlantState>,
    session: &zenoh::Session,
    key: &str,
    counters: &BridgeCounters,
) {
    let Ok(replies) = session.get(key).timeout(CONTROL_TIMEOUT).wait() else {
        return;
    };
    while let Ok(reply) = replies.recv() {
        let Ok(sample) = reply.result() else {
            continue;
        };
        match from_bytes::<PlantState>(&sample.payload().to_bytes()) {
            Ok(state) if queued.is_empty() => {
                publish_state(ports, gaps, state, counters);
            }
            Ok(_) => {}
            Err(e) => counters.rejected(e),
        }
    }
}

/// How long the state callback spins for a lockstep controller's next command before
/// it sleeps on `force_event`: a controller polling on another core answers in
/// ≈ 1–2 µs; a wake-up after its notification costs 15–30 µs on a 2-core VM (the
/// callback's wait, `cargo bench -p vibroplant-bridge`).
const CONTROLLER_SPIN: Duration = Duration::from_micros(20);

/// From zenoh's callback thread, for the state that answers the lockstep command
/// forwarded last: publishes it to the local controllers and forwards the
/// controller's next command from here, waiting up to [`ANSWER_WAIT`] for it.
/// `false` for any other state, or when the bridge thread holds the ports, states
/// are queued before this one, or there are no local ports: the caller queues it.
fn deliver(
    link: &Mutex<Link>,
    waker: &Waker,
    state: PlantState,
    out: &Outbound,
    counters: &BridgeCounters,
) -> bool {
    let Ok(mut guard) = link.try_lock() else {
        return false;
    };
    let Link {
        local: Some(ports),
        gaps,
        states,
        awaiting,
        answered_at,
    } = &mut *guard
    else {
        return false;
    };
    // Only the state that answers the lockstep command forwarded last; a real-time
    // server's states go the bridge thread's way, as before callback answers.
    if *awaiting != Some(state.tick) || !states.is_empty() {
        return false;
    }
    if publish_state(ports, gaps, state, counters) {
        let _ = ports.state_event.notify();
    }
    *awaiting = None;
    let start = Instant::now();
    let (spin_until, deadline) = (start + CONTROLLER_SPIN, start + ANSWER_WAIT);
    loop {
        let forwarded = forward_commands(ports, out, counters);
        if forwarded.any {
            *awaiting = forwarded.lockstep;
            *answered_at = Some(Instant::now());
            BridgeCounters::bump(&counters.answered_in_callback);
            // The controller's notification of that command is taken here.
            let _ = ports.force_event.try_wait(|_| {});
            return true;
        }
        let now = Instant::now();
        if now >= deadline {
            // The bridge thread forwards it.
            *answered_at = None;
            waker.wake();
            return true;
        }
        if now < spin_until {
            std::hint::spin_loop();
            continue;
        }
        // Then sleep: on a host with few cores the controller may need this one.
        let _ = ports.force_event.timed_wait(|_| {}, deadline - now);
    }
}

/// A local control request waiting for its zenoh reply.
struct InFlight {
    id: u64,
    active: Active,
    deadline: Instant,
}

/// What a zenoh control reply carried.
type ReplyResult = Result<ControlResponse, String>;

/// Runs the bridge until SIGINT/SIGTERM.
pub fn run(options: &AttachOptions) -> Result<(), BridgeError> {
    let prefix = options.prefix.as_str();
    let services = PlantServices::new(prefix).map_err(|e| BridgeError::Usage(e.to_string()))?;
    let keys = BridgeKeys::new(prefix);
    crate::check_keys(&keys)?;
    let authentication = crate::session::authentication(&options.session, "client")?;
    let node = create_node(&options.domain, "vibroplant-bridge attach")?;
    let counters = Arc::new(BridgeCounters::default());
    let mut reporter = Reporter::new("attach", prefix, counters.clone(), &options.pump);
    let session = crate::session::open(&options.session, "client").map_err(|e| match e {
        crate::session::SessionError::Open(detail) => BridgeError::NoServer(format!(
            "cannot reach an expose bridge at {:?}: {detail}",
            options.session.connect
        )),
        other => other.into(),
    })?;
    let runtime = |e: zenoh::Error| BridgeError::Runtime(format!("zenoh: {e}"));

    let waker = Arc::new(
        Waker::new().map_err(|e| BridgeError::Runtime(format!("creating an eventfd: {e}")))?,
    );
    let (state_tx, state_rx) = bounded::<PlantState>(STATE_QUEUE);
    let (status_tx, status_rx) = bounded::<ServerStatus>(STATUS_QUEUE);
    let (reply_tx, reply_rx) = bounded::<(u64, ReplyResult)>(CONTROL_QUEUE);
    let (alive_tx, alive_rx) = bounded::<bool>(64);

    let out = Arc::new(Outbound {
        force: sample_publisher(&session, keys.force.clone(), encoding::<ForceCommand>())
            .map_err(runtime)?,
        voltage: sample_publisher(&session, keys.voltage.clone(), encoding::<VoltageCommand>())
            .map_err(runtime)?,
    });
    let link = Arc::new(Mutex::new(Link {
        local: None,
        gaps: TickGaps::default(),
        states: state_rx,
        awaiting: None,
        answered_at: None,
    }));
    let callback_answers = options.pump.callback_answers;
    let _state_sub = {
        let counters = counters.clone();
        let wake = waker.clone();
        let (link, out) = (link.clone(), out.clone());
        session
            .declare_subscriber(keys.state.clone())
            .callback(
                move |sample| match from_bytes::<PlantState>(&sample.payload().to_bytes()) {
                    Ok(state)
                        if callback_answers && deliver(&link, &wake, state, &out, &counters) => {}
                    Ok(state) => {
                        push(&state_tx, state, &counters);
                        wake.wake();
                    }
                    Err(e) => counters.rejected(e),
                },
            )
            .wait()
            .map_err(runtime)?
    };
    let _status_sub =
        queue_samples(&session, &keys.status, status_tx, &counters).map_err(runtime)?;
    let _expose_watch = {
        let wake = waker.clone();
        session
            .liveliness()
            .declare_subscriber(keys.expose_alive.clone())
            .history(true)
            .callback(move |sample| {
                let _ = alive_tx.try_send(sample.kind() == SampleKind::Put);
                wake.wake();
            })
            .wait()
            .map_err(runtime)?
    };
    let _token = session
        .liveliness()
        .declare_token(keys.controller_token(&session.zid().to_string()))
        .wait()
        .map_err(runtime)?;

    // Wait for an expose bridge with a live server.
    let deadline = Instant::now() + options.connect_timeout;
    let mut expose_alive = false;
    while !expose_alive {
        if stop_requested() {
            return reporter
                .finish("SIGINT/SIGTERM")
                .map_err(|e| BridgeError::Runtime(format!("writing --stats-json: {e}")));
        }
        let now = Instant::now();
        if now >= deadline {
            return Err(BridgeError::NoServer(format!(
                "no `vibroplant-bridge expose` with a live server on prefix `{prefix}` reachable \
                 at {:?} within {:?}",
                options.session.connect, options.connect_timeout
            )));
        }
        if let Ok(alive) = alive_rx.recv_timeout((deadline - now).min(Duration::from_millis(50))) {
            expose_alive = alive;
        }
    }
    {
        let mut guard = lock(&link);
        let Link { gaps, states, .. } = &mut *guard;
        let ports = Local::create(&node, &services)?;
        seed_history(&ports, gaps, states, &session, &keys.state, &counters);
        guard.local = Some(ports);
    }
    reporter.say(format!(
        "prefix `{prefix}`: zenoh {} ⇄ local iceoryx2 {} (state, status, force, voltage, \
         control); \
         connected to {:?}, {authentication}; Ctrl-C to stop",
        keys.state.trim_end_matches("/state"),
        services.names().state.trim_end_matches("/state"),
        options.session.connect,
    ));

    let mut in_flight: Vec<InFlight> = Vec::new();
    let mut next_id = 0_u64;
    let mut pacer = PollPacer::new(options.pump.spin);
    let control_key = keys.control.clone();
    // Whether the local controllers notify `force_event` after their forces (a
    // controller that does not is polled, spinning while it runs lockstep).
    let mut notice = Notice::default();
    let mut timed_out = false;

    while !stop_requested() {
        let mut guard = lock(&link);
        let Link {
            local,
            gaps,
            states: state_rx,
            awaiting,
            answered_at,
        } = &mut *guard;
        // Forwarded lockstep commands: they, not states, keep the pacer spinning
        // (unless zenoh's callback answers them).
        let mut lockstep_now = false;
        // Reset the wake-ups before draining what they stand for.
        waker.drain();
        let notified = local
            .as_ref()
            .is_some_and(|ports| ports.force_event.try_wait(|_| {}).unwrap_or(0) > 0);
        while let Ok(alive) = alive_rx.try_recv() {
            if alive && local.is_none() {
                let ports = Local::create(&node, &services)?;
                gaps.clear();
                seed_history(&ports, gaps, state_rx, &session, &keys.state, &counters);
                *local = Some(ports);
                reporter.say("the exposed server is back: local services recreated");
            } else if !alive && local.is_some() {
                *local = None;
                *awaiting = None;
                while state_rx.try_recv().is_ok() {}
                BridgeCounters::bump(&counters.peer_losses);
                reporter.say(
                    "the exposed server is gone (expose bridge, link or server): local services \
                     removed, waiting for it",
                );
            }
        }
        let mut forces_now = false;
        if let Some(ports) = local.as_ref() {
            let forwarded = forward_commands(ports, &out, &counters);
            forces_now = forwarded.any;
            if forwarded.lockstep.is_some() {
                *awaiting = forwarded.lockstep;
                lockstep_now = !callback_answers;
            }
            // States: zenoh → local iceoryx2, then one wake-up.
            let mut published = false;
            while let Ok(state) = state_rx.try_recv() {
                published |= publish_state(ports, gaps, state, &counters);
            }
            if published {
                let _ = ports.state_event.notify();
            }
            // New local subscribers get the newest state now (history), not at the next
            // one: a lockstep controller that joins a server that already ran needs it
            // to find the next tick, and no state comes before its command.
            let _ = ports.state.update_connections();
            let _ = ports.status.update_connections();
            while let Ok(status) = status_rx.try_recv() {
                match ports.status.send_copy(status) {
                    Ok(_) => BridgeCounters::bump(&counters.statuses),
                    Err(_) => BridgeCounters::bump(&counters.send_failures),
                }
            }
            // Control: local requests → zenoh queries.
            while let Ok(Some(active)) = ports.control.receive() {
                BridgeCounters::bump(&counters.control_requests);
                next_id += 1;
                let id = next_id;
                let tx = reply_tx.clone();
                let wake = waker.clone();
                let sent = session
                    .get(control_key.clone())
                    .payload(to_bytes(active.payload()).to_vec())
                    .encoding(encoding::<ControlRequest>())
                    .timeout(CONTROL_TIMEOUT)
                    .callback(move |reply| {
                        let result = match reply.result() {
                            Ok(sample) => {
                                from_bytes::<ControlResponse>(&sample.payload().to_bytes())
                                    .map_err(|e| format!("the bridge refused the reply: {e}"))
                            }
                            Err(e) => Err(format!(
                                "refused by the expose bridge: {}",
                                e.payload().try_to_string().unwrap_or_default()
                            )),
                        };
                        let _ = tx.try_send((id, result));
                        wake.wake();
                    })
                    .wait();
                match sent {
                    Ok(()) => in_flight.push(InFlight {
                        id,
                        active,
                        deadline: Instant::now() + CONTROL_TIMEOUT,
                    }),
                    Err(e) => {
                        BridgeCounters::bump(&counters.control_failures);
                        let _ = active.send_copy(ControlResponse::failure(&format!(
                            "zenoh query failed: {e}"
                        )));
                    }
                }
            }
        }
        while let Ok((id, result)) = reply_rx.try_recv() {
            if let Some(i) = in_flight.iter().position(|f| f.id == id) {
                let flight = in_flight.swap_remove(i);
                let response = result.unwrap_or_else(|message| {
                    BridgeCounters::bump(&counters.control_failures);
                    ControlResponse::failure(&message)
                });
                let _ = flight.active.send_copy(response);
            }
        }
        let now = Instant::now();
        in_flight.retain(|flight| {
            if now < flight.deadline {
                return true;
            }
            BridgeCounters::bump(&counters.control_failures);
            let _ = flight.active.send_copy(ControlResponse::failure(&format!(
                "no answer through the bridge within {CONTROL_TIMEOUT:?}"
            )));
            false
        });
        reporter.tick();
        notice.observe(notified, timed_out && forces_now);
        let force_fd = local.as_ref().map(|ports| {
            use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
            // SAFETY: polled below while `local` (the listener) lives: only this
            // thread replaces it.
            unsafe { ports.force_event.file_descriptor().native_handle() }
        });
        // Lockstep answered in zenoh's callback: its notifications are the callback's.
        let callback_lockstep =
            answered_at.is_some_and(|at| at.elapsed() < crate::pump::CHECK_INTERVAL);
        drop(guard);
        timed_out = match force_fd {
            Some(_) if callback_lockstep => {
                let _ = wait_readable(&[waker.raw_fd()], IDLE_SLICE);
                false
            }
            // Sleep in the kernel until a local controller notifies `force_event` or
            // zenoh hands a state, status or reply over; local control requests (not
            // notified) are picked up within one slice.
            Some(fd) if !notice.unnotified() => !wait_readable(&[fd, waker.raw_fd()], IDLE_SLICE),
            _ => {
                // Real-time commands are picked up at the next state's wake-up (one
                // tick at most); only lockstep ones are worth a core of spinning.
                let sleep = pacer.after_poll(lockstep_now);
                if !sleep.is_zero() {
                    let _ = wait_readable(&[waker.raw_fd()], sleep);
                }
                false
            }
        };
    }
    in_flight.clear();
    lock(&link).local = None;
    let _ = session.close().wait();
    reporter
        .finish("SIGINT/SIGTERM")
        .map_err(|e| BridgeError::Runtime(format!("writing --stats-json: {e}")))
}
