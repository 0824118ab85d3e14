//! The bridge between two "hosts" on one machine: the plant host (the
//! default iceoryx2 domain: the server, `vibroplant-bridge expose`) and a
//! remote host (a second iceoryx2 domain, `VIBROPLANT_DOMAIN`, see `support::RemoteDomain`:
//! `vibroplant-bridge attach` and an unchanged `vibroplant-drive`), zenoh
//! over 127.0.0.1 between them.
//!
//! No test asserts a time: they assert protocol, bits and counts.

mod support;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use support::link::DelayLink;
use support::{
    Bridged, Csv, PATIENCE, Proc, RemoteDomain, STATE_COLUMNS, assert_no_residue, attach, bridge,
    drive_bin, expose, exposed, read_json, serial, server_bin, zenoh_session,
};
use vibroplant_bridge::zenoh_plant::ZenohPlant;
use vibroplant_client::testing::{
    Resources, ServerExit, TestServer, TestServerBuilder, run_to_success, unique_prefix,
};
use vibroplant_client::{ForceCommand, PlantMonitor, flags};
use zenoh::Wait;

type TestResult = Result<(), Box<dyn core::error::Error>>;

fn drive(remote: &RemoteDomain, prefix: &str, args: &[&str]) -> Proc {
    let mut command = remote.command(&drive_bin());
    command
        .args(args)
        .args(["--prefix", prefix, "--quiet", "--json"]);
    Proc::spawn("drive", command)
}

#[test]
fn lockstep_through_expose_and_attach_replays_bit_identically() -> TestResult {
    lockstep_replays_bit_identically(&[])
}

/// The bridges with every sample through their threads (`--no-callback-answers`,
/// the bench's comparison row): the same bytes, the same run.
#[test]
fn lockstep_with_bridge_threads_only_replays_bit_identically() -> TestResult {
    lockstep_replays_bit_identically(&["--no-callback-answers"])
}

/// `vibroplant-drive sine --lockstep` on the remote domain through expose and
/// attach, both started with `bridge_args`.
fn lockstep_replays_bit_identically(bridge_args: &[&str]) -> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("bridge-lockstep");
    let remote = RemoteDomain::new();
    let server = recording_lockstep_server(&prefix)?;
    let mut resources = Resources::capture(&prefix);

    // The remote domain does not see the plant host's services.
    let mut blind = drive(
        &remote,
        &prefix,
        &["sine", "--lockstep", "--duration", "0.01"],
    );
    assert!(
        !blind.wait().success(),
        "a remote drive reached the plant without a bridge"
    );
    assert!(
        blind.stderr().contains("does not exist"),
        "{}",
        blind.stderr()
    );

    let Bridged {
        port,
        mut exposer,
        mut attacher,
        expose_stats,
        attach_stats,
    } = bridge(&remote, &prefix, &mut resources, bridge_args);

    // 2000 ticks = 0.2 s simulated, one command per tick across the bridge.
    let mut controller = drive(
        &remote,
        &prefix,
        &["sine", "--lockstep", "--duration", "0.2"],
    );
    let status = controller.wait();
    assert!(status.success(), "drive: {status}\n{}", controller.stderr());
    let summary: serde_json::Value = serde_json::from_str(controller.stdout().trim())?;
    let first_commands = summary["commands"].as_u64().expect("commands");
    assert!(first_commands >= 2000, "{summary}");
    // A second controller continues the same server through the same bridges: it
    // finds the next tick in attach's state history (no state comes before its command).
    let mut again = drive(
        &remote,
        &prefix,
        &["sine", "--lockstep", "--duration", "0.01"],
    );
    let status = again.wait();
    assert!(
        status.success(),
        "second drive: {status}\n{}",
        again.stderr()
    );
    let summary: serde_json::Value = serde_json::from_str(again.stdout().trim())?;
    assert!(summary["commands"].as_u64() >= Some(100), "{summary}");
    let commands = first_commands + summary["commands"].as_u64().expect("commands");

    // The control plane through the bridge: `vibroplant ctl` on the remote host, unchanged.
    let ctl = remote
        .command(&server_bin())
        .args(["ctl", "--prefix", &prefix, "status"])
        .output()?;
    assert!(
        ctl.status.success(),
        "{}",
        String::from_utf8_lossy(&ctl.stderr)
    );
    let said = String::from_utf8_lossy(&ctl.stdout);
    assert!(said.contains("tick"), "ctl status said: {said}");

    // Payloads of the wrong size or schema_version are refused by expose and counted.
    let keys = vibroplant_bridge::BridgeKeys::new(&prefix);
    let mut wrong = ForceCommand::new(1, 0, 1.0).for_tick(commands);
    wrong.schema_version += 1;
    let wrong = vibroplant_bridge::wire::to_bytes(&wrong).to_vec();
    put_refused(
        &remote,
        port,
        &keys.force,
        [vec![1_u8, 2, 3], wrong],
        &mut exposer,
    )?;
    let (exposed, attached) =
        stop_counting_refusals(&mut exposer, &mut attacher, &expose_stats, &attach_stats);
    assert_eq!(exposed["control_requests"], 1, "{exposed}");
    assert_eq!(attached["control_requests"], 1, "{attached}");
    for stats in [&exposed, &attached] {
        assert_eq!(stats["forces"], commands, "{stats}");
        assert_eq!(stats["control_failures"], 0, "{stats}");
        for key in ["queue_drops", "send_failures", "missing_ticks"] {
            assert_eq!(stats[key], 0, "{key}: {stats}");
        }
    }
    // Every state of the run crossed the bridge (and the attach side saw them all).
    assert!(attached["states"].as_u64() >= Some(commands), "{attached}");
    // Lockstep answers from zenoh's callbacks (a few may go the bridge thread's way:
    // the first command, a held lock, a server slower than ANSWER_WAIT); none with
    // --no-callback-answers.
    for stats in [&exposed, &attached] {
        let answered = stats["answered_in_callback"].as_u64().expect("a counter");
        if bridge_args.is_empty() {
            assert!(answered > 0 && answered <= commands, "{stats}");
        } else {
            assert_eq!(answered, 0, "{stats}");
        }
    }

    assert_run_replays_bit_identically(server, commands, &["force_n"])?;
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// Puts the two `payloads` on `key` through expose on `port` (a zenoh client session
/// of the test's own) and waits until expose says it refused both.
fn put_refused(
    remote: &RemoteDomain,
    port: u16,
    key: &str,
    payloads: [Vec<u8>; 2],
    exposer: &mut Proc,
) -> TestResult {
    let garbage = zenoh_session(remote, port);
    for payload in payloads {
        garbage.put(key, payload).wait().expect("put");
    }
    garbage.close().wait().expect("close");
    let deadline = Instant::now() + PATIENCE;
    while !exposer.stderr().contains("rejected 2") {
        assert!(Instant::now() < deadline, "{}", exposer.stderr());
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// Stops attach, then expose (each must exit 0): their `--stats-json`, expose's
/// counting one refusal of the wrong size and one of the wrong schema version.
fn stop_counting_refusals(
    exposer: &mut Proc,
    attacher: &mut Proc,
    expose_stats: &Path,
    attach_stats: &Path,
) -> (serde_json::Value, serde_json::Value) {
    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    let (exposed, attached) = (read_json(expose_stats), read_json(attach_stats));
    assert_eq!(
        (
            exposed["rejected_size"].as_u64(),
            exposed["rejected_version"].as_u64()
        ),
        (Some(1), Some(1)),
        "{exposed}"
    );
    (exposed, attached)
}

/// A lockstep server waits for its next command and publishes nothing meanwhile;
/// zenoh keeps no history. A restarted attach bridge seeds its local state history
/// with the newest state expose forwarded (a `get` on the state key), so a new
/// controller continues after the server's tick instead of waiting for tick 0.
#[test]
fn a_restarted_attach_bridge_continues_a_lockstep_run_at_the_servers_tick() -> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("bridge-reattach");
    let remote = RemoteDomain::new();
    let server = recording_lockstep_server(&prefix)?;
    let mut resources = Resources::capture(&prefix);
    let (port, mut exposer) = exposed(&remote, &prefix, &mut resources);

    let mut ticks = Vec::new();
    let mut commands = 0;
    for run in 1..=2 {
        let stats = remote.dir.join(format!("attach{run}.json"));
        let mut attacher = attach(&remote, &prefix, port, &stats, &[]);
        let mut controller = drive(
            &remote,
            &prefix,
            &["sine", "--lockstep", "--duration", "0.02"],
        );
        let status = controller.wait();
        assert!(
            status.success(),
            "drive {run}: {status}\n{}",
            controller.stderr()
        );
        let summary: serde_json::Value = serde_json::from_str(controller.stdout().trim())?;
        let tick = |k: &str| summary[k].as_u64().expect("a tick");
        ticks.push((tick("first_tick"), tick("last_tick")));
        commands += summary["commands"].as_u64().expect("commands");
        assert!(attacher.terminate().success(), "{}", attacher.stderr());
    }
    // The second controller's first state is the tick after the first one's last.
    assert_eq!(
        ticks[1].0,
        ticks[0].1 + 1,
        "ticks of the two drives: {ticks:?}"
    );
    // A pure-zenoh controller finds the tick the same way and drives on from it.
    let mut zenoh_only = ZenohPlant::with_session(&prefix, zenoh_session(&remote, port))?;
    let newest = zenoh_only
        .newest_state(PATIENCE)?
        .ok_or("no newest state from expose")?;
    assert_eq!(
        newest.tick, ticks[1].1,
        "the newest state is the last drive's last"
    );
    for tick in newest.tick + 1..=newest.tick + 50 {
        // Until expose has matched this controller's publisher, a command may be lost.
        let state = loop {
            zenoh_only.send_force_for_tick(tick, 0.0)?;
            match zenoh_only.state_of_tick(tick, Duration::from_millis(200)) {
                Ok(state) => break state,
                Err(_) if tick == newest.tick + 1 => continue,
                Err(e) => return Err(e.into()),
            }
        };
        assert_eq!(state.tick, tick);
        commands += 1;
    }
    zenoh_only.close();
    assert!(exposer.terminate().success(), "{}", exposer.stderr());

    assert_run_replays_bit_identically(server, commands, &["force_n"])?;
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// The expose bridge restarted under a running attach: attach recreates its services
/// with no state to give (the new expose has forwarded none), and a lockstep server
/// sends none before the next command. The drive behind attach (`--reconnect`)
/// resumes at the server's tick (its status names it), not at tick 0, and the server
/// rejects nothing.
#[test]
fn a_lockstep_drive_behind_attach_resumes_at_the_servers_tick_after_expose_restarts() -> TestResult
{
    let _serial = serial();
    let prefix = unique_prefix("bridge-reexpose");
    let remote = RemoteDomain::new();
    let server = TestServer::builder()
        .binary(server_bin())
        .prefix(&prefix)
        .set("excitation.source", "external")
        .spawn()?;
    let mut resources = Resources::capture(&prefix);
    let (port, mut exposer) = exposed(&remote, &prefix, &mut resources);
    let mut attacher = attach(&remote, &prefix, port, &remote.dir.join("attach.json"), &[]);
    let mut controller = drive(&remote, &prefix, &["sine", "--lockstep", "--reconnect"]);
    let mut monitor = PlantMonitor::builder()
        .prefix(&prefix)
        .server_timeout(PATIENCE)
        .create()?;
    let mut reach = |tick: u64| -> Result<u64, Box<dyn core::error::Error>> {
        loop {
            let state = monitor.wait_state(PATIENCE)?;
            if state.tick >= tick {
                return Ok(state.tick);
            }
        }
    };
    let before = reach(500)?;
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    let mut exposer = expose(
        &remote,
        &prefix,
        port,
        &remote.dir.join("expose2.json"),
        &[],
    );
    let after = reach(before + 500).map_err(|e| {
        format!(
            "the server stays at tick {before}+ after expose restarted ({e}); drive:\n{}",
            controller.stderr()
        )
    })?;
    controller.signal(libc::SIGINT);
    let status = controller.wait();
    assert!(status.success(), "drive: {status}\n{}", controller.stderr());
    let summary: serde_json::Value = serde_json::from_str(controller.stdout().trim())?;
    assert!(
        summary["reconnects"].as_u64() >= Some(1),
        "{summary}\n{}",
        controller.stderr()
    );
    // The server runs at most the tick of the command sent after the drive's last state.
    let last_tick = summary["last_tick"].as_u64().expect("a tick");
    assert!(last_tick + 1 >= after, "{summary}");
    assert!(
        summary["first_tick"].as_u64() >= Some(before),
        "resumed at: {summary}"
    );
    drop(monitor);
    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert!(exit.stderr.contains(", rejected 0,"), "{}", exit.stderr);
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// Every remote controller's commands reach the server on the expose bridge's one
/// publisher, through one 64-sample force buffer. A flood of 20 000 far-future commands
/// from one remote controller is dropped by expose before it takes that room (counted:
/// `rejected_ahead`), so another remote controller's lockstep run goes on, tick after
/// tick, and nothing of the flood reaches (or is lost at) the server.
#[test]
fn a_remote_flood_of_far_future_commands_is_dropped_by_expose_and_counted() -> TestResult {
    const FLOOD: u64 = 20_000;
    let _serial = serial();
    let prefix = unique_prefix("bridge-flood");
    let remote = RemoteDomain::new();
    let server = TestServer::builder()
        .binary(server_bin())
        .prefix(&prefix)
        .set("excitation.source", "external")
        .spawn()?;
    let mut resources = Resources::capture(&prefix);
    let (port, mut exposer) = exposed(&remote, &prefix, &mut resources);
    let stats = remote.dir.join("expose.json");
    let mut controller = ZenohPlant::with_session(&prefix, zenoh_session(&remote, port))?;
    let mut flood = ZenohPlant::with_session(&prefix, zenoh_session(&remote, port))?;
    let run = |controller: &mut ZenohPlant, ticks: std::ops::Range<u64>| -> TestResult {
        for tick in ticks {
            let state = loop {
                controller.send_force_for_tick(tick, tick as f64)?;
                // Until expose has matched this controller's publisher, a command may be
                // lost; after that each one is answered.
                let patience = if tick == 0 {
                    Duration::from_millis(200)
                } else {
                    PATIENCE
                };
                match controller.state_of_tick(tick, patience) {
                    Ok(state) => break state,
                    Err(_) if tick == 0 => continue,
                    Err(e) => return Err(e.into()),
                }
            };
            assert_eq!((state.tick, state.force_applied_n), (tick, tick as f64));
        }
        Ok(())
    };
    run(&mut controller, 0..10)?;
    for k in 0..FLOOD {
        flood.send_force_for_tick(1_000_000 + k, 999.0)?;
    }
    run(&mut controller, 10..500)?;
    controller.close();
    flood.close();
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    let counted = read_json(&stats);
    let dropped = counted["rejected_ahead"].as_u64().expect("a counter");
    assert!(dropped > 0, "{counted}");
    assert!(dropped <= FLOOD, "{counted}");
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    // At most the first tick's repeats (sent before the controller saw states) are
    // rejected there: nothing of the flood reached the server.
    let rejected: u64 = exit
        .stderr
        .split(", rejected ")
        .nth(1)
        .and_then(|rest| rest.split(',').next())
        .and_then(|n| n.parse().ok())
        .expect("the exit summary counts rejections");
    assert!(rejected < 100, "{}", exit.stderr);
    assert!(!exit.stderr.contains("commands dropped"), "{}", exit.stderr);
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// A lockstep server (the default mode) on `prefix` taking external commands,
/// recording every tick.
fn recording_lockstep_server(prefix: &str) -> Result<TestServer, Box<dyn core::error::Error>> {
    Ok(TestServer::builder()
        .binary(server_bin())
        .prefix(prefix)
        .set("excitation.source", "external")
        .record()
        .spawn()?)
}

/// Stops `server` (it must exit cleanly) and checks its recording: one row per
/// bridged command (`commands`), replayed bit for bit by `simulate --force-from`.
fn assert_run_replays_bit_identically(
    server: TestServer,
    commands: u64,
    extra: &[&str],
) -> TestResult {
    let exit = stop(server)?;
    let rows = assert_replays_bit_identically(
        exit.record_path.as_deref().expect("recorded"),
        &exit.work_dir().join("replay.csv"),
        extra,
    );
    assert_eq!(
        rows as u64, commands,
        "one recorded tick per bridged command"
    );
    Ok(())
}

/// `simulate --force-from` of the recording equals it bit for bit (the state
/// columns and `extra`).
fn assert_replays_bit_identically(record_path: &Path, replay_path: &Path, extra: &[&str]) -> usize {
    run_to_success(
        Command::new(server_bin())
            .args(["simulate", "--force-from"])
            .arg(record_path)
            .arg("--csv")
            .arg(replay_path),
        "simulate",
    );
    let (record, replay) = (Csv::read(record_path), Csv::read(replay_path));
    assert_eq!(record.rows.len(), replay.rows.len());
    for k in 0..record.rows.len() {
        assert_eq!(record.u64(k, "tick"), k as u64, "the recording has no gaps");
        for column in STATE_COLUMNS.iter().chain(extra) {
            assert_eq!(
                record.bits(k, column),
                replay.bits(k, column),
                "tick {k} {column}"
            );
        }
    }
    record.rows.len()
}

/// The voltage a lockstep coil controller sends for tick `k`: a half-wave
/// pair (A pulls on the positive half, B on the negative), volts.
fn coil_voltage(k: u64) -> [f64; 2] {
    let u = 40.0 * (2.0 * std::f64::consts::PI * 50.0 * k as f64 * 1e-4).sin();
    [u.max(0.0), (-u).max(0.0)]
}

#[test]
fn lockstep_coil_voltages_through_expose_and_attach_replay_bit_identically() -> TestResult {
    use iceoryx2::prelude::*;
    use vibroplant_client::{PlantServices, STATE_MAX_BUFFER};
    use vibroplant_schemas::VoltageCommand;

    let _serial = serial();
    let prefix = unique_prefix("bridge-voltage");
    let remote = RemoteDomain::new();
    let server = TestServer::builder()
        .binary(server_bin())
        .prefix(&prefix)
        .set("server.mode", "lockstep")
        .set("exciter.kind", "electromagnet")
        .set("plant.c2", "1e6")
        .set("plant.mu1", 290)
        .set("plant.mu_i3", 500)
        .set("excitation.source", "external")
        .record()
        .spawn()?;
    let mut resources = Resources::capture(&prefix);
    let Bridged {
        port,
        mut exposer,
        mut attacher,
        expose_stats,
        attach_stats,
    } = bridge(&remote, &prefix, &mut resources, &[]);

    // A raw lockstep voltage controller on the remote domain: one VoltageCommand
    // per tick, a force_event wake-up, then the state of that tick.
    const TICKS: u64 = 1000;
    {
        let node = remote
            .domain
            .node_builder()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()?;
        let services = PlantServices::new(&prefix)?;
        let states = services
            .state(&node)
            .open()?
            .subscriber_builder()
            .buffer_size(STATE_MAX_BUFFER)
            .create()?;
        let voltages = services
            .voltage(&node)
            .open()?
            .publisher_builder()
            .create()?;
        let wake = services
            .force_event(&node)
            .open()?
            .notifier_builder()
            .create()?;
        for tick in 0..TICKS {
            let command = VoltageCommand::new(tick + 1, 0, coil_voltage(tick)).for_tick(tick);
            voltages.send_copy(command)?;
            wake.notify()?;
            let deadline = Instant::now() + PATIENCE;
            'tick: loop {
                while let Some(state) = states.receive()? {
                    if state.tick >= tick && state.applied_seq == tick + 1 {
                        assert_eq!(state.coil_voltage_v, coil_voltage(tick), "tick {tick}");
                        break 'tick;
                    }
                }
                assert!(
                    Instant::now() < deadline,
                    "no state for tick {tick}:\n{}\n{}",
                    exposer.stderr(),
                    attacher.stderr()
                );
                std::thread::yield_now();
            }
        }
    }

    // Voltage payloads of the wrong size or schema_version are refused and counted.
    let keys = vibroplant_bridge::BridgeKeys::new(&prefix);
    let force = ForceCommand::new(1, 0, 1.0).for_tick(TICKS);
    let mut wrong = VoltageCommand::new(TICKS + 1, 0, [1.0, 0.0]).for_tick(TICKS);
    wrong.schema_version += 1;
    let payloads = [
        vibroplant_bridge::wire::to_bytes(&force).to_vec(),
        vibroplant_bridge::wire::to_bytes(&wrong).to_vec(),
    ];
    put_refused(&remote, port, &keys.voltage, payloads, &mut exposer)?;
    let (exposed, attached) =
        stop_counting_refusals(&mut exposer, &mut attacher, &expose_stats, &attach_stats);
    for stats in [&exposed, &attached] {
        assert_eq!(stats["voltages"], TICKS, "{stats}");
        assert_eq!(stats["forces"], 0, "{stats}");
        for key in ["queue_drops", "send_failures", "missing_ticks"] {
            assert_eq!(stats[key], 0, "{key}: {stats}");
        }
        // Lockstep voltages are answered from zenoh's callbacks as forces are.
        assert!(stats["answered_in_callback"].as_u64() > Some(0), "{stats}");
    }

    assert_run_replays_bit_identically(
        server,
        TICKS,
        &["force_n", "u_a_v", "u_b_v", "i_a_a", "i_b_a"],
    )?;
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// A real-time server with an external source and a short input timeout.
fn realtime_server(prefix: &str) -> Result<TestServer, Box<dyn core::error::Error>> {
    Ok(realtime_server_builder(prefix).spawn()?)
}

/// [`realtime_server`]'s settings, for a test to add its own.
fn realtime_server_builder(prefix: &str) -> TestServerBuilder {
    TestServer::builder()
        .binary(server_bin())
        .prefix(prefix)
        .set("server.mode", "realtime")
        .set("excitation.source", "external")
        .set("server.input_timeout_ms", 50)
        .set("server.status_period_ms", 100)
}

/// Waits for a state of the server (seen on the plant host) that satisfies `done`.
fn state_where(monitor: &mut PlantMonitor, what: &str, mut done: impl FnMut(u32) -> bool) {
    let deadline = Instant::now() + PATIENCE;
    loop {
        let state = monitor
            .wait_state(PATIENCE)
            .expect("the server keeps publishing");
        if done(state.flags) {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "no state with {what} within {PATIENCE:?}: {state:?}"
        );
    }
}

/// Waits until the server's `input_loss_events` exceed `before`.
fn input_losses_exceed(monitor: &mut PlantMonitor, before: u64) -> TestResult {
    let deadline = Instant::now() + PATIENCE;
    while monitor
        .latest_status()?
        .is_none_or(|s| s.input_loss_events <= before)
    {
        let _ = monitor.wait_state(PATIENCE)?;
        assert!(Instant::now() < deadline, "input_loss_events did not grow");
    }
    Ok(())
}

/// Stops `server`; it must exit cleanly.
fn stop(server: TestServer) -> Result<ServerExit, Box<dyn core::error::Error>> {
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    Ok(exit)
}

fn fresh(flags: u32) -> bool {
    flags & (flags::INPUT_STALE | flags::INPUT_LOST) == 0
}

/// Lockstep over a slow network: attach → a relay holding every chunk 2–3 ms each
/// way → expose. The round trips are that much longer; the recording is bit for bit
/// what `simulate --force-from` computes, as on one host.
#[test]
fn lockstep_over_a_link_of_2_to_3_ms_each_way_replays_bit_identically() -> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("bridge-delay");
    let remote = RemoteDomain::new();
    let server = recording_lockstep_server(&prefix)?;
    let mut resources = Resources::capture(&prefix);
    let (port, mut exposer) = exposed(&remote, &prefix, &mut resources);
    let link = DelayLink::start(port, Duration::from_millis(2), Duration::from_millis(1));
    let mut attacher = attach(
        &remote,
        &prefix,
        link.port,
        &remote.dir.join("attach.json"),
        &[],
    );

    let mut controller = drive(
        &remote,
        &prefix,
        &["sine", "--lockstep", "--duration", "0.03"],
    );
    let status = controller.wait();
    assert!(status.success(), "drive: {status}\n{}", controller.stderr());
    let summary: serde_json::Value = serde_json::from_str(controller.stdout().trim())?;
    let commands = summary["commands"].as_u64().expect("commands");
    assert!(commands >= 300, "{summary}");
    // Each round trip crossed the link twice: at least 4 ms.
    let p50_ns = summary["latency"]["p50_ns"].as_f64().expect("latency");
    assert!(
        p50_ns >= 4e6,
        "round trip p50 {p50_ns} ns through a 2 ms link: {summary}"
    );
    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    drop(link);
    assert!(exposer.terminate().success(), "{}", exposer.stderr());

    assert_run_replays_bit_identically(server, commands, &["force_n"])?;
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// Real time over a link that goes silent (nothing crosses, the connection stays
/// up): the server's watchdog sees the silence as input loss, keeps running, and
/// the remote controller's commands are fresh again once the link carries them.
#[test]
fn a_silent_link_trips_the_watchdog_and_the_drive_resumes_when_it_is_back() -> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("bridge-silence");
    let remote = RemoteDomain::new();
    let mut server = realtime_server(&prefix)?;
    let mut resources = Resources::capture(&prefix);
    let mut monitor = PlantMonitor::builder().prefix(&prefix).create()?;
    let (port, mut exposer) = exposed(&remote, &prefix, &mut resources);
    let link = DelayLink::start(port, Duration::ZERO, Duration::ZERO);
    let mut attacher = attach(
        &remote,
        &prefix,
        link.port,
        &remote.dir.join("attach.json"),
        &[],
    );
    let mut controller = drive(&remote, &prefix, &["sine", "--duration", "60"]);
    state_where(&mut monitor, "a fresh remote command", fresh);
    let losses_before = monitor.latest_status()?.map_or(0, |s| s.input_loss_events);

    // Shorter than the drive's 1 s server timeout: it waits, as a controller would
    // through a stall of its network.
    link.silence(true);
    state_where(&mut monitor, "INPUT_LOST", |f| f & flags::INPUT_LOST != 0);
    link.silence(false);
    assert!(server.is_running(), "{}", server.stderr());
    state_where(&mut monitor, "a fresh command after the silence", fresh);
    input_losses_exceed(&mut monitor, losses_before)?;
    assert!(controller.is_running(), "drive: {}", controller.stderr());

    controller.kill();
    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    drop(link);
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    drop(monitor);
    stop(server)?;
    assert_no_residue(&resources, &[]);
    Ok(())
}

#[test]
fn killing_the_attach_bridge_trips_the_watchdog_and_a_restarted_one_resumes() -> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("bridge-kill-attach");
    let remote = RemoteDomain::new();
    let mut server = realtime_server(&prefix)?;
    let mut resources = Resources::capture(&prefix);
    let mut monitor = PlantMonitor::builder().prefix(&prefix).create()?;
    let (port, mut exposer) = exposed(&remote, &prefix, &mut resources);

    let mut attacher = attach(
        &remote,
        &prefix,
        port,
        &remote.dir.join("attach1.json"),
        &[],
    );
    let mut controller = drive(&remote, &prefix, &["sine", "--duration", "60"]);
    state_where(&mut monitor, "a fresh remote command", fresh);
    let losses_before = monitor.latest_status()?.map_or(0, |s| s.input_loss_events);

    attacher.kill();
    state_where(&mut monitor, "INPUT_LOST", |f| f & flags::INPUT_LOST != 0);
    assert!(server.is_running(), "{}", server.stderr());
    input_losses_exceed(&mut monitor, losses_before)?;
    // The remote controller lost its (local) server with the bridge.
    let status = controller.wait();
    assert!(!status.success(), "{}", controller.stderr());
    drop(controller);

    // A restarted bridge and controller resume driving the same server.
    let mut attacher = attach(
        &remote,
        &prefix,
        port,
        &remote.dir.join("attach2.json"),
        &[],
    );
    let mut controller = drive(&remote, &prefix, &["sine", "--duration", "60"]);
    state_where(&mut monitor, "a fresh command after the restart", fresh);
    assert!(server.is_running(), "{}", server.stderr());

    controller.terminate();
    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    drop(monitor);
    stop(server)?;
    assert_no_residue(&resources, &[]);
    Ok(())
}

#[test]
fn killing_the_expose_bridge_tells_remote_clients_the_server_is_gone() -> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("bridge-kill-expose");
    let remote = RemoteDomain::new();
    let server = realtime_server(&prefix)?;
    let mut resources = Resources::capture(&prefix);
    let (port, mut exposer) = exposed(&remote, &prefix, &mut resources);
    let attach_stats = remote.dir.join("attach.json");
    let mut attacher = attach(&remote, &prefix, port, &attach_stats, &[]);
    let mut controller = drive(
        &remote,
        &prefix,
        &["sine", "--duration", "60", "--timeout-ms", "2000"],
    );
    let mut monitor = PlantMonitor::builder().prefix(&prefix).create()?;
    state_where(&mut monitor, "a fresh remote command", fresh);
    drop(monitor);

    let expose_pid = exposer.pid();
    exposer.kill();
    let status = controller.wait();
    assert!(!status.success());
    let said = format!("{}{}", controller.stderr(), controller.stdout());
    assert!(
        said.contains("is gone"),
        "the controller did not report ServerGone:\n{said}"
    );
    assert!(attacher.is_running(), "attach survives a lost expose side");
    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    assert_eq!(read_json(&attach_stats)["peer_losses"], 1);

    stop(server)?;
    assert_no_residue(&resources, &[expose_pid]);
    Ok(())
}

#[test]
fn a_restarted_server_is_exposed_again_and_remote_controllers_drive_it() -> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("bridge-restart");
    let remote = RemoteDomain::new();
    let first = realtime_server(&prefix)?;
    let mut resources = Resources::capture(&prefix);
    let (port, mut exposer) = exposed(&remote, &prefix, &mut resources);
    let attach_stats = remote.dir.join("attach.json");
    let mut attacher = attach(&remote, &prefix, port, &attach_stats, &[]);
    let mut controller = drive(&remote, &prefix, &["sine", "--duration", "60"]);
    let mut monitor = PlantMonitor::builder().prefix(&prefix).create()?;
    state_where(&mut monitor, "a fresh remote command", fresh);
    drop(monitor);

    stop(first)?;
    // The remote controller learns that its server is gone.
    assert!(!controller.wait().success());
    assert!(
        controller.stderr().contains("is gone"),
        "{}",
        controller.stderr()
    );
    exposer.wait_for_stderr("is gone; waiting for it");

    let second = realtime_server(&prefix)?;
    exposer.wait_for_stderr("is back");
    attacher.wait_for_stderr("local services recreated");
    let mut controller = drive(&remote, &prefix, &["sine", "--duration", "60"]);
    let mut monitor = PlantMonitor::builder().prefix(&prefix).create()?;
    state_where(&mut monitor, "a fresh command on the new server", fresh);
    drop(monitor);

    controller.terminate();
    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    assert_eq!(read_json(&attach_stats)["peer_losses"], 1);
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    stop(second)?;
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// Simulated time the real-time amplitude drive runs across the bridge, s.
const REALTIME_DRIVE_S: f64 = 30.0;

/// Issue #14's coupling, whatever the machine's load: real time across the bridge at
/// 10 kHz for 30 s, `vibroplant-drive amplitude --target-mm 0.7` on the remote domain
/// against the damped plant (`plant.mu1 = 290`, as `tests/controllers.rs`).
///
/// How many states reach the drive and how close the tray comes to 0.7 mm depend on
/// how the machine schedules five processes at 10 kHz (a starved drive misses its
/// amplitude: physics, not a bridge defect); both are printed here and measured by
/// `cargo bench -p vibroplant-bridge`, the regulator's accuracy is proven in lockstep
/// (`tests/controllers.rs`). What the test holds the bridge to: the states reach the
/// remote domain in tick order, no hop invents one (each forwards at most what it was
/// given, the drive gets at most one state per tick), nothing is refused or fails to
/// send, the plant never faults, and the server's recording replays bit for bit.
#[test]
fn realtime_amplitude_drive_across_the_bridge_delivers_states_in_order_counts_drops_and_replays()
-> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("bridge-rt-amplitude");
    let remote = RemoteDomain::new();
    let server = realtime_server_builder(&prefix)
        .set("plant.mu1", 290)
        .record()
        .stats_json()
        .spawn()?;
    let mut resources = Resources::capture(&prefix);
    let Bridged {
        port: _,
        mut exposer,
        mut attacher,
        expose_stats,
        attach_stats,
    } = bridge(&remote, &prefix, &mut resources, &[]);
    let watcher = StateOrder::watch(&remote, &prefix);

    let omega_rad_s = 314.0;
    let mut controller = drive(
        &remote,
        &prefix,
        &[
            "amplitude",
            "--target-mm",
            "0.7",
            "--omega-rad-s",
            &omega_rad_s.to_string(),
            "--duration",
            &REALTIME_DRIVE_S.to_string(),
        ],
    );
    // A hang guard, not a timing assertion: 30 s of simulated time in real time.
    let status = controller.wait_within(PATIENCE + Duration::from_secs_f64(REALTIME_DRIVE_S));
    assert!(status.success(), "drive: {status}\n{}", controller.stderr());
    let summary: serde_json::Value = serde_json::from_str(controller.stdout().trim())?;
    assert_eq!(summary["stop_reason"], "duration", "{summary:#}");

    let watched = watcher.stop();
    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    let (exposed, attached) = (read_json(&expose_stats), read_json(&attach_stats));
    let exit = stop(server)?;
    let served = read_json(exit.stats_json_path.as_deref().expect("stats"));

    // States: every tick the server stepped from the drive's first state to its
    // last (a real-time server numbers ticks by steps: a missed slot is no tick).
    let (first, last) = (
        summary["first_tick"].as_u64().ok_or("first_tick")?,
        summary["last_tick"].as_u64().ok_or("last_tick")?,
    );
    let states = summary["states"].as_u64().ok_or("states")?;
    let stepped = last - first + 1;
    let missing = stepped.saturating_sub(states);
    eprintln!(
        "realtime across the bridge: the drive got {states} of the {stepped} states of ticks \
         {first}..={last} ({:.4} %), {missing} missing; {} commands, latency p50 {:.1} µs p99 \
         {:.1} µs max {:.1} µs, worst impulse error {} N·s, flags {}",
        states as f64 / stepped as f64 * 100.0,
        summary["commands"],
        summary["latency"]["p50_ns"].as_f64().unwrap_or(f64::NAN) / 1e3,
        summary["latency"]["p99_ns"].as_f64().unwrap_or(f64::NAN) / 1e3,
        summary["latency"]["max_ns"].as_f64().unwrap_or(f64::NAN) / 1e3,
        summary["worst_impulse_error_n_s"],
        summary["flags"],
    );
    for (side, stats) in [("expose", &exposed), ("attach", &attached)] {
        eprintln!(
            "  {side}: states {} forces {} queue_drops {} send_failures {} missing_ticks {} \
             rejected {}/{} peer_losses {}",
            stats["states"],
            stats["forces"],
            stats["queue_drops"],
            stats["send_failures"],
            stats["missing_ticks"],
            stats["rejected_size"],
            stats["rejected_version"],
            stats["peer_losses"],
        );
    }
    eprintln!(
        "  server: ticks {} overruns {} missed_ticks {} input_loss_events {} telemetry_drops {}; \
         input age p50 {} p99 {} max {} ns",
        served["ticks"],
        served["overruns"],
        served["missed_ticks"],
        served["input_loss_events"],
        served["telemetry_drops"],
        served["input_age_ns"]["p50"],
        served["input_age_ns"]["p99"],
        served["input_age_ns"]["max"],
    );
    eprintln!(
        "  a second subscriber on the remote domain: {} states in tick order, ticks {:?}..={:?}",
        watched.states, watched.first, watched.last
    );

    // The recording: one row per tick stepped, replayed bit for bit; no tick faulted.
    let rows = assert_replays_bit_identically(
        exit.record_path.as_deref().expect("recorded"),
        &exit.work_dir().join("replay.csv"),
        &["force_n"],
    );
    let record = Csv::read(exit.record_path.as_deref().expect("recorded"));
    let faulted = (0..record.rows.len())
        .filter(|&k| record.u64(k, "flags") as u32 & flags::FAULTED != 0)
        .count();
    assert_eq!(faulted, 0, "FAULTED ticks in the recording");
    assert_eq!(summary["flags"]["faulted"], 0, "{summary:#}");

    // No hop invents a state: the drive gets each tick at most once, each hop forwards
    // at most what the one before gave it, and the server published one per tick.
    let count = |stats: &serde_json::Value, key: &str| stats[key].as_u64().unwrap_or(u64::MAX);
    let ticks = served["ticks"].as_u64().ok_or("ticks")?;
    assert!(states <= stepped, "{states} states of {stepped} ticks");
    assert!(
        last < rows as u64,
        "the drive saw tick {last} of {rows} recorded"
    );
    assert!(
        states <= count(&attached, "states")
            && watched.states <= count(&attached, "states")
            && count(&attached, "states") <= count(&exposed, "states")
            && count(&exposed, "states") <= ticks,
        "drive {states}, watcher {}, attach {}, expose {}, server ticks {ticks}",
        watched.states,
        attached["states"],
        exposed["states"]
    );
    for stats in [&exposed, &attached] {
        for key in ["rejected_size", "rejected_version", "send_failures"] {
            assert_eq!(stats[key], 0, "{key}: {stats}");
        }
        // Real-time commands (no target tick) never hold zenoh's callback.
        assert_eq!(stats["answered_in_callback"], 0, "{stats}");
    }
    // Every command the drive sent went out through attach or was counted dropped.
    assert!(
        count(&attached, "forces") <= summary["commands"].as_u64().ok_or("commands")?,
        "attach {attached}: {summary:#}"
    );
    assert!(
        count(&exposed, "forces") <= count(&attached, "forces"),
        "expose {exposed}\nattach {attached}"
    );
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// A second subscriber to `<P>/state` on the remote domain, on its own thread: every
/// state attach publishes comes after the one before it (a subscriber that falls behind
/// loses the oldest, never reorders).
struct StateOrder {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<Watched>,
}

/// What [`StateOrder`] saw.
#[derive(Debug)]
struct Watched {
    states: u64,
    first: Option<u64>,
    last: Option<u64>,
}

impl StateOrder {
    fn watch(remote: &RemoteDomain, prefix: &str) -> Self {
        use iceoryx2::prelude::*;
        use std::sync::atomic::Ordering;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (domain, prefix, done) = (remote.domain.clone(), prefix.to_owned(), stop.clone());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let node = domain
                .node_builder()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .expect("watcher node");
            let services = vibroplant_client::PlantServices::new(&prefix).expect("services");
            let states = services
                .state(&node)
                .open()
                .expect("attach's <P>/state")
                .subscriber_builder()
                .buffer_size(vibroplant_client::STATE_MAX_BUFFER)
                .create()
                .expect("state subscriber");
            ready_tx.send(()).expect("ready");
            let mut watched = Watched {
                states: 0,
                first: None,
                last: None,
            };
            while !done.load(Ordering::Relaxed) {
                while let Some(sample) = states.receive().expect("receive") {
                    let tick = sample.tick;
                    assert!(
                        watched.last.is_none_or(|last| tick > last),
                        "tick {tick} after tick {:?} on the remote domain",
                        watched.last
                    );
                    watched.states += 1;
                    watched.first.get_or_insert(tick);
                    watched.last = Some(tick);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            watched
        });
        ready_rx
            .recv_timeout(PATIENCE)
            .expect("the watcher subscribed");
        Self { stop, thread }
    }

    /// Stops watching; what was seen (the thread's panic, if it saw a state out of order).
    fn stop(self) -> Watched {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    }
}
