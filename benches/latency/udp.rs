//! Row 3, what users pick otherwise: UDP ping-pong on 127.0.0.1 between two processes,
//! with the payload sizes of the raw iceoryx2 rows.
//!
//! `blocking`: both sides sleep in `recv` (the kernel wakes them); `poll`: both sockets are
//! non-blocking and spin on `recv` until a datagram is there. Loopback only. Bytes 0..8 are
//! the sequence number, 8..16 the ping's send time, 16..24 the peer's receive time.

use std::io::ErrorKind;
use std::net::UdpSocket;
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use vibroplant::server::histogram::new_histogram;
use vibroplant::server::rt::now_ns;

use crate::affinity::{self, Pinned};
use crate::args::Plan;
use crate::iox_raw::STATE_WORDS;
use crate::peer::Peer;
use crate::report::{Row, key};

/// Peer role name after [`crate::args::PEER_ARG`].
pub const PEER_ROLE: &str = "udp";

const STOP: u64 = u64::MAX;
const TIMEOUT: Duration = Duration::from_secs(10);
/// The peer's blocking `recv` timeout, after which it looks for a dead owner.
const PEER_SLICE: Duration = Duration::from_millis(100);
const HELLO: &[u8] = b"vibroplant-bench hello";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Wait {
    Blocking,
    Poll,
}

impl Wait {
    fn name(self) -> &'static str {
        match self {
            Wait::Blocking => "blocking",
            Wait::Poll => "poll",
        }
    }

    fn parse(name: &str) -> Result<Self, String> {
        crate::args::parse_named(name, &[Wait::Blocking, Wait::Poll], Wait::name, "UDP wait")
    }
}

/// The UDP rows: PlantState-size payload under the pinned keys, 64 B under `_64b`.
pub fn rows(plan: &Plan) -> Result<Vec<Row>, String> {
    let mut rows = Vec::new();
    for (bytes, suffix) in [(STATE_WORDS * 8, ""), (64, "_64b")] {
        // Each against raw iceoryx2 of the same waiting: blocking ~ event, poll ~ poll.
        let (vs_event, vs_poll) = if suffix.is_empty() {
            (key::IOX_RAW_EVENT, key::IOX_RAW)
        } else {
            (key::IOX_RAW_EVENT_64B, key::IOX_RAW_64B)
        };
        let rtt_row = |wait: Wait, round_trips: u64, vs: &str| -> Result<Row, String> {
            let name = wait.name();
            Ok(Row::latency(
                &format!("udp_{name}{suffix}_rtt_ns"),
                &format!("UDP 127.0.0.1 RTT, {name}, {bytes} B"),
                &measure(bytes, wait, round_trips, plan.warmup_round_trips)?,
                Some(vs),
            ))
        };
        rows.push(rtt_row(Wait::Blocking, plan.sleep_round_trips, vs_event)?);
        rows.push(rtt_row(Wait::Poll, plan.poll_round_trips, vs_poll)?);
    }
    Ok(rows)
}

fn io(what: &'static str) -> impl Fn(std::io::Error) -> String {
    move |e| format!("UDP {what}: {e}")
}

/// Receives one datagram into `buf`: blocking with the socket's timeout, or spinning on a
/// non-blocking socket until `timeout`. `None` on timeout.
#[inline]
fn receive(
    socket: &UdpSocket,
    buf: &mut [u8],
    wait: Wait,
    timeout: Duration,
) -> Result<Option<usize>, String> {
    let mut spins: u32 = 0;
    let mut started: Option<Instant> = None;
    loop {
        match socket.recv(buf) {
            Ok(n) => return Ok(Some(n)),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(e) => return Err(format!("UDP recv: {e}")),
        }
        if wait == Wait::Poll {
            spins = spins.wrapping_add(1);
            std::hint::spin_loop();
            if !spins.is_multiple_of(65_536) {
                continue;
            }
        }
        if started.get_or_insert_with(Instant::now).elapsed() >= timeout {
            return Ok(None);
        }
    }
}

fn word(buf: &[u8], i: usize) -> u64 {
    u64::from_le_bytes(buf[8 * i..8 * i + 8].try_into().expect("8 bytes"))
}

fn set_word(buf: &mut [u8], i: usize, value: u64) {
    buf[8 * i..8 * i + 8].copy_from_slice(&value.to_le_bytes());
}

fn measure(
    bytes: usize,
    wait: Wait,
    round_trips: u64,
    warmup: u64,
) -> Result<Histogram<u64>, String> {
    eprintln!(
        "latency: UDP {bytes} B {}: {round_trips} round trips",
        wait.name()
    );
    let socket = UdpSocket::bind("127.0.0.1:0").map_err(io("bind"))?;
    let port = socket.local_addr().map_err(io("local_addr"))?.port();
    let pin = affinity::can_pin_pairs();
    let mut peer = Peer::spawn(
        &[
            PEER_ROLE,
            &std::process::id().to_string(),
            &port.to_string(),
            &bytes.to_string(),
            wait.name(),
        ],
        pin,
    )?;
    let _pinned = pin.then(Pinned::measurer).flatten();
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .map_err(io("set_read_timeout"))?;
    let mut buf = vec![0u8; bytes.max(HELLO.len())];
    let started = Instant::now();
    let peer_addr = loop {
        match socket.recv_from(&mut buf) {
            Ok((n, addr)) if &buf[..n] == HELLO => break addr,
            Ok(_) => {}
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) => return Err(format!("UDP hello: {e}")),
        }
        peer.check_alive()?;
        if started.elapsed() > TIMEOUT {
            return Err("the UDP peer did not say hello within 10 s".into());
        }
    };
    socket.connect(peer_addr).map_err(io("connect"))?;
    match wait {
        Wait::Blocking => socket.set_read_timeout(Some(TIMEOUT)),
        Wait::Poll => socket.set_nonblocking(true),
    }
    .map_err(io("socket mode"))?;

    let mut rtt = new_histogram();
    let mut ping = vec![0u8; bytes];
    let mut pong = vec![0u8; bytes];
    for seq in 0..warmup + round_trips {
        set_word(&mut ping, 0, seq);
        let sent_at_ns = now_ns();
        set_word(&mut ping, 1, sent_at_ns);
        socket.send(&ping).map_err(io("send"))?;
        let Some(n) = receive(&socket, &mut pong, wait, TIMEOUT)? else {
            peer.check_alive()?;
            return Err(format!("no UDP pong for ping {seq} within {TIMEOUT:?}"));
        };
        let received_at_ns = now_ns();
        if n != bytes || word(&pong, 0) != seq {
            return Err(format!(
                "UDP pong {} ({n} B) answers ping {seq}",
                word(&pong, 0)
            ));
        }
        if seq >= warmup {
            rtt.saturating_record(received_at_ns - sent_at_ns);
        }
    }
    set_word(&mut ping, 0, STOP);
    socket.send(&ping).map_err(io("send"))?;
    peer.wait()?;
    Ok(rtt)
}

/// The peer process: `<owner pid> <owner port> <bytes> <wait>`.
pub fn peer(args: &[String]) -> Result<(), String> {
    let [owner, port, bytes, wait] = args else {
        return Err(format!("udp peer: expected 4 arguments, got {args:?}"));
    };
    let owner: libc::pid_t = owner.parse().map_err(|e| format!("owner pid: {e}"))?;
    let port: u16 = port.parse().map_err(|e| format!("port: {e}"))?;
    let bytes: usize = bytes.parse().map_err(|e| format!("bytes: {e}"))?;
    let wait = Wait::parse(wait)?;
    let socket = UdpSocket::bind("127.0.0.1:0").map_err(io("bind"))?;
    socket.connect(("127.0.0.1", port)).map_err(io("connect"))?;
    socket.send(HELLO).map_err(io("hello"))?;
    match wait {
        Wait::Blocking => socket.set_read_timeout(Some(PEER_SLICE)),
        Wait::Poll => socket.set_nonblocking(true),
    }
    .map_err(io("socket mode"))?;
    // SAFETY: kill with signal 0 only checks that the process exists.
    let owner_alive = || unsafe { libc::kill(owner, 0) == 0 };
    let mut buf = vec![0u8; bytes];
    loop {
        let Some(n) = receive(&socket, &mut buf, wait, PEER_SLICE)? else {
            if !owner_alive() {
                return Err("the measuring process is gone".into());
            }
            continue;
        };
        set_word(&mut buf, 2, now_ns());
        if word(&buf, 0) == STOP {
            return Ok(());
        }
        socket.send(&buf[..n]).map_err(io("send"))?;
    }
}
