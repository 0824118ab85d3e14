//! Row 1, the floor: raw iceoryx2 ping-pong between two processes.
//!
//! The measuring process publishes a ping on `…/ping`, a re-executed copy of the bench
//! binary answers on `…/pong` with the same payload type, and the round trip is timed on
//! `CLOCK_MONOTONIC` around loan–write–send and receive. Both sides busy-poll their
//! subscriber (`poll`) or sleep on an event service listener and notify after each send
//! (`event`), the two ways a controller can wait for a `PlantState`. The payload is
//! `[u64; N]` (64 B or 128 B = `size_of::<PlantState>()`): word 0 the sequence number, word 1
//! the ping's send time, word 2 the peer's receive time, so the same run also gives the
//! one-way latency ping send → peer receipt (one clock, two processes).
//!
//! Services live under a private iceoryx2 config ([`crate::cleanup`]).

use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use vibroplant::schemas::PlantState;
use vibroplant::server::histogram::new_histogram;
use vibroplant::server::rt::now_ns;

use crate::affinity::{self, Pinned};
use crate::args::Plan;
use crate::cleanup;
use crate::peer::Peer;
use crate::rate::{Rate, RateMeter};
use crate::report::{Row, key};

/// Peer role name after [`PEER_ARG`].
pub const PEER_ROLE: &str = "iox";

const SEQ: usize = 0;
const SENT_AT_NS: usize = 1;
const PEER_RECEIVED_AT_NS: usize = 2;
/// The sequence number that tells the peer to leave.
const STOP: u64 = u64::MAX;
/// The longest wait for one answer or for the peer to start.
const TIMEOUT: Duration = Duration::from_secs(10);
/// How long the peer sleeps on its listener before it looks for a dead owner.
const PEER_SLICE: Duration = Duration::from_millis(100);

/// Words of the `PlantState`-size payload.
pub const STATE_WORDS: usize = size_of::<PlantState>() / 8;
const _: () = assert!(STATE_WORDS * 8 == size_of::<PlantState>());

/// How both sides wait for the other's sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// Spin on `Subscriber::receive`.
    Poll,
    /// Sleep in `Listener::timed_wait` until the other side's `Notifier::notify`.
    Event,
}

impl Wake {
    pub fn name(self) -> &'static str {
        match self {
            Wake::Poll => "poll",
            Wake::Event => "event",
        }
    }

    fn parse(name: &str) -> Result<Self, String> {
        crate::args::parse_named(name, &[Wake::Poll, Wake::Event], Wake::name, "wake mode")
    }
}

/// What one ping-pong run measured (ns).
#[derive(Debug)]
pub struct PingPong {
    pub rtt: Histogram<u64>,
    pub one_way: Histogram<u64>,
    pub rate: Rate,
}

/// The raw iceoryx2 rows: PlantState-size payload under the pinned keys, 64 B under `_64b`.
pub fn rows(plan: &Plan) -> Result<Vec<Row>, String> {
    let mut rows = Vec::new();
    for (words, bytes_key) in [(STATE_WORDS, ""), (8, "_64b")] {
        let bytes = words * 8;
        for (wake, round_trips, infix, one_way_key) in [
            (Wake::Poll, plan.poll_round_trips, "", key::IOX_RAW_ONE_WAY),
            (
                Wake::Event,
                plan.sleep_round_trips,
                "_event",
                key::IOX_RAW_EVENT_ONE_WAY,
            ),
        ] {
            let name = wake.name();
            let run = measure(words, wake, round_trips, plan.warmup_round_trips)?;
            rows.push(Row::latency(
                &format!("iox_raw{infix}{bytes_key}_rtt_ns"),
                &format!("raw iceoryx2 RTT, {name}, {bytes} B"),
                &run.rtt,
                None,
            ));
            if !bytes_key.is_empty() {
                continue;
            }
            rows.push(Row::latency(
                one_way_key,
                &format!("raw iceoryx2 one-way, {name}, {bytes} B"),
                &run.one_way,
                None,
            ));
            if wake == Wake::Poll {
                rows.push(Row::scalar(
                    key::IOX_RAW_ROUND_TRIPS_PER_S,
                    &format!("raw iceoryx2 round trips/s, poll, {bytes} B (median of 20 windows)"),
                    run.rate.median_per_s,
                    "1/s",
                    run.rate.count,
                    None,
                ));
                rows.push(Row::scalar(
                    "iox_raw_round_trips_per_s_overall",
                    &format!("raw iceoryx2 round trips/s, poll, {bytes} B (whole run)"),
                    run.rate.overall_per_s,
                    "1/s",
                    run.rate.count,
                    None,
                ));
            }
        }
    }
    Ok(rows)
}

/// One ping-pong run with a `words`-word payload.
pub fn measure(
    words: usize,
    wake: Wake,
    round_trips: u64,
    warmup: u64,
) -> Result<PingPong, String> {
    eprintln!(
        "latency: raw iceoryx2 {} B {}: {round_trips} round trips",
        words * 8,
        wake.name()
    );
    match words {
        8 => measure_n::<8>(wake, round_trips, warmup),
        STATE_WORDS => measure_n::<STATE_WORDS>(wake, round_trips, warmup),
        other => Err(format!("no ping-pong for {other} words")),
    }
}

/// The four services of one run, under `vibroplant-bench/<pid>/<run>/`.
struct Names {
    ping: ServiceName,
    pong: ServiceName,
    ping_event: ServiceName,
    pong_event: ServiceName,
}

impl Names {
    fn new(owner_pid: u32, run: &str) -> Result<Self, String> {
        let name = |leaf: &str| {
            let text = format!("vibroplant-bench/{owner_pid}/{run}/{leaf}");
            ServiceName::new(&text).map_err(|e| format!("service name {text}: {e:?}"))
        };
        Ok(Self {
            ping: name("ping")?,
            pong: name("pong")?,
            ping_event: name("ping_event")?,
            pong_event: name("pong_event")?,
        })
    }
}

/// One side's ports: publish on `out`, receive on `inp`.
struct Ports<const N: usize> {
    publisher: Publisher<ipc::Service, [u64; N], ()>,
    subscriber: Subscriber<ipc::Service, [u64; N], ()>,
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
}

impl<const N: usize> Ports<N> {
    #[inline]
    fn send(&self, payload: [u64; N], wake: Wake) -> Result<(), String> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| format!("loan: {e:?}"))?;
        sample
            .write_payload(payload)
            .send()
            .map_err(|e| format!("send: {e:?}"))?;
        if wake == Wake::Event {
            self.notifier
                .notify()
                .map_err(|e| format!("notify: {e:?}"))?;
        }
        Ok(())
    }

    /// Waits for the next sample (spinning or on the listener) until `timeout`, or until
    /// `give_up` says so (checked between waits).
    #[inline]
    fn receive(
        &self,
        wake: Wake,
        timeout: Duration,
        mut give_up: impl FnMut() -> bool,
    ) -> Result<Option<[u64; N]>, String> {
        let mut spins: u32 = 0;
        let mut started: Option<Instant> = None;
        loop {
            if let Some(sample) = self
                .subscriber
                .receive()
                .map_err(|e| format!("receive: {e:?}"))?
            {
                return Ok(Some(*sample.payload()));
            }
            match wake {
                Wake::Poll => {
                    spins = spins.wrapping_add(1);
                    std::hint::spin_loop();
                    if !spins.is_multiple_of(65_536) {
                        continue;
                    }
                }
                Wake::Event => {
                    self.listener
                        .timed_wait(|_| {}, PEER_SLICE.min(timeout))
                        .map_err(|e| format!("wait: {e:?}"))?;
                }
            }
            let started = *started.get_or_insert_with(Instant::now);
            if started.elapsed() > timeout || give_up() {
                return Ok(None);
            }
        }
    }
}

fn fail(what: &str, e: impl core::fmt::Debug) -> String {
    format!("{what}: {e:?}")
}

fn node(owner_pid: u32) -> Result<Node<ipc::Service>, String> {
    NodeBuilder::new()
        .config(&cleanup::config_of(owner_pid))
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| format!("iceoryx2 node: {e:?}"))
}

fn measure_n<const N: usize>(
    wake: Wake,
    round_trips: u64,
    warmup: u64,
) -> Result<PingPong, String> {
    let owner = std::process::id();
    let run = format!("{}-{}-{}", wake.name(), N * 8, now_ns());
    let names = Names::new(owner, &run)?;
    let node = node(owner)?;
    let pub_sub = |name: &ServiceName| {
        node.service_builder(name)
            .publish_subscribe::<[u64; N]>()
            .max_publishers(1)
            .max_subscribers(1)
            .history_size(0)
            .subscriber_max_buffer_size(2)
            .create()
            .map_err(|e| fail("create service", e))
    };
    let event = |name: &ServiceName| {
        node.service_builder(name)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .create()
            .map_err(|e| fail("create event service", e))
    };
    let ping = pub_sub(&names.ping)?;
    let pong = pub_sub(&names.pong)?;
    let ping_event = event(&names.ping_event)?;
    let pong_event = event(&names.pong_event)?;
    let ports = Ports::<N> {
        publisher: ping
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| fail("publisher", e))?,
        subscriber: pong
            .subscriber_builder()
            .buffer_size(2)
            .create()
            .map_err(|e| fail("subscriber", e))?,
        notifier: ping_event
            .notifier_builder()
            .create()
            .map_err(|e| fail("notifier", e))?,
        listener: pong_event
            .listener_builder()
            .create()
            .map_err(|e| fail("listener", e))?,
    };

    let pin = affinity::can_pin_pairs();
    let mut peer = Peer::spawn(
        &[
            PEER_ROLE,
            &owner.to_string(),
            &run,
            &N.to_string(),
            wake.name(),
        ],
        pin,
    )?;
    let _pinned = pin.then(Pinned::measurer).flatten();
    let started = Instant::now();
    while !(ping.dynamic_config().number_of_subscribers() == 1
        && pong.dynamic_config().number_of_publishers() == 1
        && ping_event.dynamic_config().number_of_listeners() == 1
        && pong_event.dynamic_config().number_of_notifiers() == 1)
    {
        peer.check_alive()?;
        if started.elapsed() > TIMEOUT {
            return Err("the iceoryx2 peer did not open its ports within 10 s".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }

    let mut rtt = new_histogram();
    let mut one_way = new_histogram();
    let mut payload = [0u64; N];
    let mut rate = None;
    for seq in 0..warmup + round_trips {
        if seq == warmup {
            rate = Some(RateMeter::start(round_trips));
        }
        payload[SEQ] = seq;
        let sent_at_ns = now_ns();
        payload[SENT_AT_NS] = sent_at_ns;
        ports.send(payload, wake)?;
        let Some(pong) = ports.receive(wake, TIMEOUT, || !peer.is_alive())? else {
            peer.check_alive()?;
            return Err(format!("no pong for ping {seq} within {TIMEOUT:?}"));
        };
        let received_at_ns = now_ns();
        if pong[SEQ] != seq {
            return Err(format!("pong {} answers ping {seq}", pong[SEQ]));
        }
        if let Some(rate) = &mut rate {
            rtt.saturating_record(received_at_ns - sent_at_ns);
            one_way.saturating_record(pong[PEER_RECEIVED_AT_NS].saturating_sub(sent_at_ns));
            rate.count();
        }
    }
    let rate = rate.unwrap_or_else(|| RateMeter::start(0)).finish();
    payload[SEQ] = STOP;
    ports.send(payload, wake)?;
    peer.wait()?;
    Ok(PingPong { rtt, one_way, rate })
}

/// The peer process: `<owner pid> <run> <words> <wake>`.
pub fn peer(args: &[String]) -> Result<(), String> {
    let [owner, run, words, wake] = args else {
        return Err(format!("iox peer: expected 4 arguments, got {args:?}"));
    };
    let owner: u32 = owner.parse().map_err(|e| format!("owner pid: {e}"))?;
    let wake = Wake::parse(wake)?;
    match words.as_str() {
        "8" => peer_n::<8>(owner, run, wake),
        w if w == STATE_WORDS.to_string() => peer_n::<STATE_WORDS>(owner, run, wake),
        other => Err(format!("no ping-pong for {other} words")),
    }
}

fn peer_n<const N: usize>(owner: u32, run: &str, wake: Wake) -> Result<(), String> {
    let names = Names::new(owner, run)?;
    let node = node(owner)?;
    let pub_sub = |name: &ServiceName| {
        node.service_builder(name)
            .publish_subscribe::<[u64; N]>()
            .open()
            .map_err(|e| format!("open {name}: {e:?}"))
    };
    let event = |name: &ServiceName| {
        node.service_builder(name)
            .event()
            .open()
            .map_err(|e| format!("open {name}: {e:?}"))
    };
    let ping = pub_sub(&names.ping)?;
    let pong = pub_sub(&names.pong)?;
    let ports = Ports::<N> {
        publisher: pong
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| format!("publisher: {e:?}"))?,
        subscriber: ping
            .subscriber_builder()
            .buffer_size(2)
            .create()
            .map_err(|e| format!("subscriber: {e:?}"))?,
        notifier: event(&names.pong_event)?
            .notifier_builder()
            .create()
            .map_err(|e| format!("notifier: {e:?}"))?,
        listener: event(&names.ping_event)?
            .listener_builder()
            .create()
            .map_err(|e| format!("listener: {e:?}"))?,
    };
    let owner_alive = || {
        // SAFETY: kill with signal 0 only checks that the process exists.
        unsafe { libc::kill(owner as libc::pid_t, 0) == 0 }
    };
    loop {
        let Some(mut payload) = ports.receive(wake, Duration::MAX, || !owner_alive())? else {
            return Err("the measuring process is gone".into());
        };
        payload[PEER_RECEIVED_AT_NS] = now_ns();
        if payload[SEQ] == STOP {
            return Ok(());
        }
        ports.send(payload, wake)?;
    }
}
