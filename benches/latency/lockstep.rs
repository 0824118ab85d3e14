//! Row 2: lockstep round trips through the real server.
//!
//! `vibroplant serve --set server.mode=lockstep --set excitation.source=external` on a fresh
//! prefix; a [`PlantClient`] in this process sends the `ForceCommand` for tick k
//! (`target_tick = k`), waits for `PlantState` k and times the pair on `CLOCK_MONOTONIC`. The
//! client busy-polls its subscriber ([`WaitMode::Spin`]) or sleeps on the server's
//! `state_event` ([`WaitMode::Event`]); the server spins 50 µs on its force subscriber before
//! it sleeps on `force_event`. The throughput is the closed loop (one command in flight)
//! with the spinning client, untimed per tick. The client runs on CPU 0 and the server's
//! loop thread on CPU 1 (`server.cpu`), like the raw pair ([`crate::affinity`]); a second,
//! unpinned server gives `lockstep_unpinned_rtt_ns`. The first server's `--stats-json`
//! gives its own work per tick (`step_ns`: command taken → state published).

use std::ffi::OsStr;
use std::path::Path;
use std::time::Duration;

use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use vibroplant::client::testing::{TestServer, unique_prefix};
use vibroplant::client::{PlantClient, PlantServices, WaitMode};
use vibroplant::schemas::ForceCommand;
use vibroplant::server::histogram::{LatencySummary, new_histogram};
use vibroplant::server::rt::now_ns;

use crate::affinity::{self, Pinned};
use crate::args::Plan;
use crate::rate::{Rate, RateMeter};
use crate::realtime::WorkDir;
use crate::report::{Row, key};

/// The longest wait for one state.
const TIMEOUT: Duration = Duration::from_secs(5);

pub fn rows(binary: &Path, plan: &Plan) -> Result<Vec<Row>, String> {
    let pin = affinity::can_pin_pairs();
    let work = WorkDir::new("lockstep")?;
    let stats_json = work.path().join("stats.json");
    let hgrm_dir = work.path().join("hgrm");
    let server = spawn(
        binary,
        pin,
        &[
            "--stats-json".as_ref(),
            stats_json.as_os_str(),
            "--hgrm-dir".as_ref(),
            hgrm_dir.as_os_str(),
        ],
    )?;
    let pinned = pin.then(Pinned::measurer).flatten();
    let mut tick = 0;

    eprintln!(
        "latency: lockstep poll: {} round trips, then {} ticks for the throughput",
        plan.poll_round_trips, plan.throughput_ticks
    );
    let mut client = connect(&server, WaitMode::Spin)?;
    let poll = round_trips(
        &mut client,
        &mut tick,
        plan.warmup_round_trips,
        plan.poll_round_trips,
    )?;
    let ticks_per_s = throughput(&mut client, &mut tick, plan.throughput_ticks)?;
    drop(client);

    eprintln!(
        "latency: lockstep event: {} round trips",
        plan.sleep_round_trips
    );
    let mut client = connect(&server, WaitMode::Event)?;
    let event = round_trips(
        &mut client,
        &mut tick,
        plan.warmup_round_trips,
        plan.sleep_round_trips,
    )?;
    drop(client);

    eprintln!(
        "latency: lockstep poll, bare iceoryx2 ports: {} round trips",
        plan.poll_round_trips
    );
    let bare = bare_ports_round_trips(
        &server,
        &mut tick,
        plan.warmup_round_trips,
        plan.poll_round_trips,
    )?;
    drop(pinned);
    stop(server)?;
    let step = server_step(&stats_json, &hgrm_dir)?;

    let mut rows = vec![
        Row::latency(
            key::LOCKSTEP,
            "lockstep RTT, poll (ForceCommand k → PlantState k)",
            &poll,
            Some(key::IOX_RAW),
        ),
        Row::latency(
            key::LOCKSTEP_EVENT,
            "lockstep RTT, event",
            &event,
            Some(key::IOX_RAW_EVENT),
        ),
        Row::latency(
            "lockstep_bare_ports_rtt_ns",
            "lockstep RTT, poll, controller on bare iceoryx2 ports (no PlantClient)",
            &bare,
            Some(key::IOX_RAW),
        ),
        Row::server_latency(
            "lockstep_server_step_ns",
            "lockstep server work per tick (command taken → state published), both phases",
            step.0,
            step.1,
            None,
        ),
        Row::scalar(
            key::LOCKSTEP_TICKS_PER_S,
            "lockstep throughput, closed loop, poll (median of 20 windows)",
            ticks_per_s.median_per_s,
            "ticks/s",
            ticks_per_s.count,
            Some(key::IOX_RAW_ROUND_TRIPS_PER_S),
        ),
        Row::scalar(
            "lockstep_ticks_per_s_overall",
            "lockstep throughput, closed loop, poll (whole run)",
            ticks_per_s.overall_per_s,
            "ticks/s",
            ticks_per_s.count,
            Some("iox_raw_round_trips_per_s_overall"),
        ),
    ];

    if pin {
        eprintln!(
            "latency: lockstep poll, unpinned: {} round trips",
            plan.poll_round_trips
        );
        let server = spawn(binary, false, &[])?;
        let mut client = connect(&server, WaitMode::Spin)?;
        let mut tick = 0;
        let unpinned = round_trips(
            &mut client,
            &mut tick,
            plan.warmup_round_trips,
            plan.poll_round_trips,
        )?;
        drop(client);
        stop(server)?;
        rows.push(Row::latency(
            "lockstep_unpinned_rtt_ns",
            "lockstep RTT, poll, neither side pinned",
            &unpinned,
            Some(key::IOX_RAW),
        ));
    }
    Ok(rows)
}

/// A lockstep server with the built-in source off; with `pin` its loop thread runs on
/// [`affinity::PEER_CPU`].
fn spawn(binary: &Path, pin: bool, args: &[&OsStr]) -> Result<TestServer, String> {
    let mut builder = TestServer::builder()
        .binary(binary)
        .prefix(unique_prefix("bench-lockstep"))
        .set("server.mode", "lockstep")
        .set("excitation.source", "external");
    if pin {
        builder = builder.set("server.cpu", affinity::PEER_CPU);
    }
    for arg in args {
        builder = builder.arg(*arg);
    }
    builder
        .spawn()
        .map_err(|e| format!("starting the lockstep server: {e}"))
}

/// SIGTERM, and a clean exit expected.
fn stop(server: TestServer) -> Result<(), String> {
    let exit = server
        .terminate()
        .map_err(|e| format!("stopping the lockstep server: {e}"))?;
    if exit.status.success() {
        Ok(())
    } else {
        Err(format!(
            "the lockstep server exited with {} after SIGTERM:\n{}",
            exit.status, exit.stderr
        ))
    }
}

/// `step_ns` of the server's `--stats-json` and its `.hgrm`.
fn server_step(stats_json: &Path, hgrm_dir: &Path) -> Result<(LatencySummary, String), String> {
    let text = std::fs::read_to_string(stats_json)
        .map_err(|e| format!("{}: {e}", stats_json.display()))?;
    let stats: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", stats_json.display()))?;
    let step: LatencySummary = serde_json::from_value(stats["step_ns"].clone())
        .map_err(|e| format!("--stats-json step_ns: {e}"))?;
    let path = hgrm_dir.join("step.hgrm");
    let hgrm = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok((step, hgrm))
}

fn connect(server: &TestServer, wait: WaitMode) -> Result<PlantClient, String> {
    server
        .client_builder()
        .wait(wait)
        .create()
        .map_err(|e| format!("connecting to the lockstep server: {e}"))
}

/// One lockstep tick: command for `tick`, then its state. The force is a velocity feedback
/// on the tray plus a constant, so the plant moves.
#[inline]
fn step(client: &mut PlantClient, tick: u64, force_n: f64) -> Result<f64, String> {
    client
        .send_force_for_tick(tick, force_n)
        .map_err(|e| format!("lockstep tick {tick}: send: {e}"))?;
    let mut state = client
        .wait_state(TIMEOUT)
        .map_err(|e| format!("lockstep tick {tick}: {e}"))?;
    // A client that connects to a running server gets the state service's history
    // sample (the previous client's last tick) first.
    while state.tick < tick {
        state = client
            .wait_state(TIMEOUT)
            .map_err(|e| format!("lockstep tick {tick}: {e}"))?;
    }
    if state.tick != tick {
        return Err(format!(
            "lockstep: asked for tick {tick}, got the state of tick {}",
            state.tick
        ));
    }
    Ok(100.0 - 2_000.0 * state.v_m_s[0])
}

fn round_trips(
    client: &mut PlantClient,
    tick: &mut u64,
    warmup: u64,
    round_trips: u64,
) -> Result<Histogram<u64>, String> {
    let mut rtt = new_histogram();
    let mut force_n = 0.0;
    for i in 0..warmup + round_trips {
        let sent_at_ns = now_ns();
        force_n = step(client, *tick, force_n)?;
        let received_at_ns = now_ns();
        *tick += 1;
        if i >= warmup {
            rtt.saturating_record(received_at_ns - sent_at_ns);
        }
    }
    Ok(rtt)
}

fn fail(what: &str, e: impl core::fmt::Debug) -> String {
    format!("bare ports: {what}: {e:?}")
}

/// Lockstep round trips with the controller on bare iceoryx2 ports: loan–write–send the
/// command, notify `force_event` (the protocol), spin on the state subscriber. The same
/// server and protocol as [`round_trips`] without [`PlantClient`]'s bookkeeping, so the
/// difference between the two rows is the client library's cost.
fn bare_ports_round_trips(
    server: &TestServer,
    tick: &mut u64,
    warmup: u64,
    round_trips: u64,
) -> Result<Histogram<u64>, String> {
    let services = PlantServices::new(server.prefix()).map_err(|e| fail("service names", e))?;
    let node = vibroplant::client::Domain::from_env()
        .unwrap()
        .node_builder()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| fail("node", e))?;
    let force = services
        .force(&node)
        .open()
        .map_err(|e| fail("open force", e))?;
    let state = services
        .state(&node)
        .open()
        .map_err(|e| fail("open state", e))?;
    let force_event = services
        .force_event(&node)
        .open()
        .map_err(|e| fail("open force_event", e))?;
    let publisher = force
        .publisher_builder()
        .create()
        .map_err(|e| fail("publisher", e))?;
    let subscriber = state
        .subscriber_builder()
        .buffer_size(2)
        .create()
        .map_err(|e| fail("subscriber", e))?;
    let notifier = force_event
        .notifier_builder()
        .create()
        .map_err(|e| fail("notifier", e))?;

    let mut rtt = new_histogram();
    let mut force_n = 0.0;
    for i in 0..warmup + round_trips {
        let sent_at_ns = now_ns();
        let command = ForceCommand::new(i + 1, sent_at_ns, force_n).for_tick(*tick);
        publisher
            .loan_uninit()
            .map_err(|e| fail("loan", e))?
            .write_payload(command)
            .send()
            .map_err(|e| fail("send", e))?;
        notifier.notify().map_err(|e| fail("notify", e))?;
        let mut spins: u32 = 0;
        let state = loop {
            if let Some(sample) = subscriber.receive().map_err(|e| fail("receive", e))? {
                // The history sample of an earlier tick comes first after connecting.
                if sample.tick == *tick {
                    break *sample;
                }
                continue;
            }
            spins = spins.wrapping_add(1);
            std::hint::spin_loop();
            if spins.is_multiple_of(65_536) && now_ns() - sent_at_ns > TIMEOUT.as_nanos() as u64 {
                return Err(format!(
                    "bare ports: no state for tick {} within {TIMEOUT:?}",
                    *tick
                ));
            }
        };
        let received_at_ns = now_ns();
        force_n = 100.0 - 2_000.0 * state.v_m_s[0];
        *tick += 1;
        if i >= warmup {
            rtt.saturating_record(received_at_ns - sent_at_ns);
        }
    }
    Ok(rtt)
}

fn throughput(client: &mut PlantClient, tick: &mut u64, ticks: u64) -> Result<Rate, String> {
    let mut force_n = 0.0;
    let mut rate = RateMeter::start(ticks);
    for _ in 0..ticks {
        force_n = step(client, *tick, force_n)?;
        *tick += 1;
        rate.count();
    }
    Ok(rate.finish())
}
