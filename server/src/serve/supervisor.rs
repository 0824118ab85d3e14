//! The supervisor, on the thread that called [`super::Server::run`]: it answers the
//! control plane and watches the force publishers while the loop runs.
//!
//! The dead-publisher watch looks at the force service's publisher list every
//! [`WATCH_PERIOD`] (shared memory, plus one `kill(pid, 0)` per publisher) and parses
//! iceoryx2's node files only when a publisher's process is gone, or every
//! [`FULL_SCAN_PERIOD`] as a backstop (a reused pid). It hands each departure to the loop
//! through a bounded channel; one that does not fit is counted (`departure_drops`),
//! never silently lost. The full scan used to run every 20 ms: ≈ 0.44 ms of parsing,
//! which landed on the loop's CPU (docs/realtime.md).

use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::Sender;

use super::channels::LoopCounters;
use super::control_plane::ControlPlane;
use super::input::Origin;
use super::tick_loop::LoopEnd;
use super::transport::{Departure, SupervisorPorts, TransportError};

/// How often the supervisor looks for force publishers that died or left.
const WATCH_PERIOD: Duration = Duration::from_millis(20);
/// How often the watch parses every node file even when every publisher's process lives.
const FULL_SCAN_PERIOD: Duration = Duration::from_secs(5);
/// How often it polls the control service.
const POLL_PERIOD: Duration = Duration::from_millis(2);

/// Serves `control` and watches publishers until `loop_thread` ends; returns the ports
/// (their controller count goes into the exit message).
pub(crate) fn supervise(
    loop_thread: &JoinHandle<LoopEnd>,
    mut watch: Result<SupervisorPorts, TransportError>,
    control: &mut ControlPlane,
    departures: &Sender<(Origin, Departure)>,
    counters: &LoopCounters,
) -> Result<SupervisorPorts, TransportError> {
    if let Err(e) = &watch {
        say!("vibroplant serve: warning: no control plane and no dead-controller detection: {e}");
    }
    let mut next_watch = Instant::now();
    let mut next_full_scan = Instant::now();
    while !loop_thread.is_finished() {
        std::thread::sleep(POLL_PERIOD);
        let Ok(watch) = &mut watch else { continue };
        // Counted only when a request is answered: it walks both publisher lists.
        let ports = &*watch;
        if let Some(detail) = ports.serve_control(|request| {
            control.handle(request, counters, ports.connected_controllers())
        }) {
            say!("vibroplant serve: control: could not answer a request ({detail})");
        }
        if Instant::now() >= next_watch {
            next_watch += WATCH_PERIOD;
            let full = Instant::now() >= next_full_scan;
            let scanned = watch.watch(full, |origin, departure| {
                if departures.try_send((origin, departure)).is_err() {
                    LoopCounters::bump(&counters.departure_drops);
                }
            });
            if scanned {
                next_full_scan = Instant::now() + FULL_SCAN_PERIOD;
            }
        }
    }
    watch
}
