//! A network between the two "hosts" that delays or goes silent: a TCP relay
//! on 127.0.0.1 between attach and expose. This kernel has no `sch_netem`
//! (`tc qdisc … netem` is refused), so delay and silence are made here, in
//! user space, on the same byte stream zenoh's TCP link carries.

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, unbounded};

/// A relay from its own port to `127.0.0.1:<to>`: every chunk is forwarded
/// `delay` plus up to `jitter` (pseudo-random, in order) after it arrived; while
/// [`DelayLink::silence`] is on nothing is forwarded (the connection stays up,
/// as on a stalled network: what arrives meanwhile is forwarded afterwards).
pub struct DelayLink {
    /// Where attach connects.
    pub port: u16,
    silent: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    acceptor: Option<JoinHandle<()>>,
}

impl DelayLink {
    pub fn start(to: u16, delay: Duration, jitter: Duration) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind the relay");
        listener
            .set_nonblocking(true)
            .expect("nonblocking listener");
        let port = listener.local_addr().expect("relay address").port();
        let silent = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let acceptor = {
            let (silent, stop) = (silent.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
                while !stop.load(Ordering::Relaxed) {
                    match listener.accept() {
                        Ok((inbound, _)) => {
                            let outbound = TcpStream::connect(("127.0.0.1", to))
                                .expect("the relay reaches expose");
                            for (from, into) in [
                                (inbound.try_clone().unwrap(), outbound.try_clone().unwrap()),
                                (outbound, inbound),
                            ] {
                                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
                                let shape = Shape {
                                    delay,
                                    jitter,
                                    seed,
                                };
                                relay(from, into, shape, silent.clone(), stop.clone());
                            }
                        }
                        Err(_) => std::thread::sleep(Duration::from_millis(5)),
                    }
                }
            })
        };
        Self {
            port,
            silent,
            stop,
            acceptor: Some(acceptor),
        }
    }

    /// While `on`, nothing crosses the link in either direction.
    pub fn silence(&self, on: bool) {
        self.silent.store(on, Ordering::Relaxed);
    }
}

impl Drop for DelayLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(acceptor) = self.acceptor.take() {
            let _ = acceptor.join();
        }
    }
}

#[derive(Clone, Copy)]
struct Shape {
    delay: Duration,
    jitter: Duration,
    seed: u64,
}

/// One direction: a reader stamping each chunk with when it is due, a writer
/// forwarding it then (and not while the link is silent).
fn relay(
    mut from: TcpStream,
    mut into: TcpStream,
    shape: Shape,
    silent: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
) {
    let (tx, rx) = unbounded::<(Instant, Vec<u8>)>();
    std::thread::spawn(move || {
        let mut buf = vec![0_u8; 64 * 1024];
        let mut state = shape.seed | 1;
        let mut last_due = Instant::now();
        loop {
            match from.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    // xorshift64: a jitter in [0, jitter), in order (due never goes back).
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    let jitter_ns = shape.jitter.as_nanos() as u64;
                    let extra =
                        Duration::from_nanos(if jitter_ns == 0 { 0 } else { state % jitter_ns });
                    let due = (Instant::now() + shape.delay + extra).max(last_due);
                    last_due = due;
                    if tx.send((due, buf[..n].to_vec())).is_err() {
                        break;
                    }
                }
            }
        }
        let _ = from.shutdown(Shutdown::Both);
    });
    std::thread::spawn(move || forward(&rx, &mut into, &silent, &stop));
}

fn forward(
    rx: &Receiver<(Instant, Vec<u8>)>,
    into: &mut TcpStream,
    silent: &AtomicBool,
    stop: &AtomicBool,
) {
    loop {
        let (due, chunk) = match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(item) => item,
            Err(RecvTimeoutError::Timeout) if !stop.load(Ordering::Relaxed) => continue,
            Err(_) => break,
        };
        while silent.load(Ordering::Relaxed) || Instant::now() < due {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            let left = due.saturating_duration_since(Instant::now());
            std::thread::sleep(left.clamp(Duration::from_micros(50), Duration::from_millis(5)));
        }
        if into.write_all(&chunk).is_err() {
            break;
        }
    }
    let _ = into.shutdown(Shutdown::Both);
}
