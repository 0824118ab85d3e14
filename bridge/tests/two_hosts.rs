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

use support::{
    Csv, PATIENCE, Proc, RemoteDomain, STATE_COLUMNS, attach, drive_bin, expose, free_port,
    read_json, serial, server_bin,
};
use vibroplant_client::testing::{Resources, TestServer, remove_stale_resources_of, unique_prefix};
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

/// Fails unless the plant host's iceoryx2 resources of `prefix` are gone.
fn assert_no_residue(resources: &Resources, pids: &[u32]) {
    for &pid in pids {
        remove_stale_resources_of(pid);
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    while !resources.left().is_empty() {
        assert!(
            Instant::now() < deadline,
            "residue: {:#?}",
            resources.left()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn lockstep_through_expose_and_attach_replays_bit_identically() -> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("bridge-lockstep");
    let remote = RemoteDomain::new();
    let server = TestServer::builder()
        .binary(server_bin())
        .prefix(&prefix)
        .set("excitation.source", "external")
        .record()
        .spawn()?;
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

    let port = free_port();
    let expose_stats = remote.dir.join("expose.json");
    let attach_stats = remote.dir.join("attach.json");
    let mut exposer = expose(&prefix, port, &expose_stats);
    resources.add_now();
    let mut attacher = attach(&remote, &prefix, port, &attach_stats);

    // 2000 ticks = 0.2 s simulated, one command per tick across the bridge.
    let mut controller = drive(
        &remote,
        &prefix,
        &["sine", "--lockstep", "--duration", "0.2"],
    );
    let status = controller.wait();
    assert!(status.success(), "drive: {status}\n{}", controller.stderr());
    let summary: serde_json::Value = serde_json::from_str(controller.stdout().trim())?;
    let commands = summary["commands"].as_u64().expect("commands");
    assert!(commands >= 2000, "{summary}");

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
    let garbage = vibroplant_bridge::session::open(
        &vibroplant_bridge::session::SessionOptions {
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            ..Default::default()
        },
        "client",
    )?;
    let keys = vibroplant_bridge::BridgeKeys::new(&prefix);
    garbage
        .put(&keys.force, vec![1_u8, 2, 3])
        .wait()
        .expect("put");
    let mut wrong = ForceCommand::new(1, 0, 1.0).for_tick(commands);
    wrong.schema_version += 1;
    garbage
        .put(
            &keys.force,
            vibroplant_bridge::wire::to_bytes(&wrong).to_vec(),
        )
        .wait()
        .expect("put");
    garbage.close().wait().expect("close");
    let deadline = Instant::now() + PATIENCE;
    while !exposer.stderr().contains("rejected 2") {
        assert!(Instant::now() < deadline, "{}", exposer.stderr());
        std::thread::sleep(Duration::from_millis(20));
    }

    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    let (exposed, attached) = (read_json(&expose_stats), read_json(&attach_stats));
    assert_eq!(
        (
            exposed["rejected_size"].as_u64(),
            exposed["rejected_version"].as_u64()
        ),
        (Some(1), Some(1)),
        "{exposed}"
    );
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

    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    let record_path = exit.record_path.as_deref().expect("recorded");
    let rows = assert_replays_bit_identically(
        record_path,
        &exit.work_dir().join("replay.csv"),
        &["force_n"],
    );
    assert_eq!(
        rows as u64, commands,
        "one recorded tick per bridged command"
    );
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// `simulate --force-from` of the recording equals it bit for bit (the state
/// columns and `extra`).
fn assert_replays_bit_identically(record_path: &Path, replay_path: &Path, extra: &[&str]) -> usize {
    let out = Command::new(server_bin())
        .args(["simulate", "--force-from"])
        .arg(record_path)
        .arg("--csv")
        .arg(replay_path)
        .output()
        .expect("run simulate");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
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
    let port = free_port();
    let expose_stats = remote.dir.join("expose.json");
    let attach_stats = remote.dir.join("attach.json");
    let mut exposer = expose(&prefix, port, &expose_stats);
    resources.add_now();
    let mut attacher = attach(&remote, &prefix, port, &attach_stats);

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
    let garbage = vibroplant_bridge::session::open(
        &vibroplant_bridge::session::SessionOptions {
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            ..Default::default()
        },
        "client",
    )?;
    let keys = vibroplant_bridge::BridgeKeys::new(&prefix);
    let force = ForceCommand::new(1, 0, 1.0).for_tick(TICKS);
    garbage
        .put(
            &keys.voltage,
            vibroplant_bridge::wire::to_bytes(&force).to_vec(),
        )
        .wait()
        .expect("put");
    let mut wrong = VoltageCommand::new(TICKS + 1, 0, [1.0, 0.0]).for_tick(TICKS);
    wrong.schema_version += 1;
    garbage
        .put(
            &keys.voltage,
            vibroplant_bridge::wire::to_bytes(&wrong).to_vec(),
        )
        .wait()
        .expect("put");
    garbage.close().wait().expect("close");
    let deadline = Instant::now() + PATIENCE;
    while !exposer.stderr().contains("rejected 2") {
        assert!(Instant::now() < deadline, "{}", exposer.stderr());
        std::thread::sleep(Duration::from_millis(20));
    }

    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    let (exposed, attached) = (read_json(&expose_stats), read_json(&attach_stats));
    assert_eq!(
        (
            exposed["rejected_size"].as_u64(),
            exposed["rejected_version"].as_u64()
        ),
        (Some(1), Some(1)),
        "{exposed}"
    );
    for stats in [&exposed, &attached] {
        assert_eq!(stats["voltages"], TICKS, "{stats}");
        assert_eq!(stats["forces"], 0, "{stats}");
        for key in ["queue_drops", "send_failures", "missing_ticks"] {
            assert_eq!(stats[key], 0, "{key}: {stats}");
        }
    }

    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    let record_path = exit.record_path.as_deref().expect("recorded");
    let rows = assert_replays_bit_identically(
        record_path,
        &exit.work_dir().join("replay.csv"),
        &["force_n", "u_a_v", "u_b_v", "i_a_a", "i_b_a"],
    );
    assert_eq!(rows as u64, TICKS, "one recorded tick per bridged command");
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// A real-time server with an external source and a short input timeout.
fn realtime_server(prefix: &str) -> Result<TestServer, Box<dyn core::error::Error>> {
    Ok(TestServer::builder()
        .binary(server_bin())
        .prefix(prefix)
        .set("server.mode", "realtime")
        .set("excitation.source", "external")
        .set("server.input_timeout_ms", 50)
        .set("server.status_period_ms", 100)
        .spawn()?)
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

fn fresh(flags: u32) -> bool {
    flags & (flags::INPUT_STALE | flags::INPUT_LOST) == 0
}

#[test]
fn killing_the_attach_bridge_trips_the_watchdog_and_a_restarted_one_resumes() -> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("bridge-kill-attach");
    let remote = RemoteDomain::new();
    let mut server = realtime_server(&prefix)?;
    let mut resources = Resources::capture(&prefix);
    let mut monitor = PlantMonitor::builder().prefix(&prefix).create()?;
    let port = free_port();
    let mut exposer = expose(&prefix, port, &remote.dir.join("expose.json"));
    resources.add_now();

    let mut attacher = attach(&remote, &prefix, port, &remote.dir.join("attach1.json"));
    let mut controller = drive(&remote, &prefix, &["sine", "--duration", "60"]);
    state_where(&mut monitor, "a fresh remote command", fresh);
    let losses_before = monitor.latest_status()?.map_or(0, |s| s.input_loss_events);

    attacher.kill();
    state_where(&mut monitor, "INPUT_LOST", |f| f & flags::INPUT_LOST != 0);
    assert!(server.is_running(), "{}", server.stderr());
    let deadline = Instant::now() + PATIENCE;
    loop {
        let _ = monitor.wait_state(PATIENCE)?;
        if let Some(status) = monitor.latest_status()?
            && status.input_loss_events > losses_before
        {
            break;
        }
        assert!(Instant::now() < deadline, "input_loss_events did not grow");
    }
    // The remote controller lost its (local) server with the bridge.
    let status = controller.wait();
    assert!(!status.success(), "{}", controller.stderr());
    drop(controller);

    // A restarted bridge and controller resume driving the same server.
    let mut attacher = attach(&remote, &prefix, port, &remote.dir.join("attach2.json"));
    let mut controller = drive(&remote, &prefix, &["sine", "--duration", "60"]);
    state_where(&mut monitor, "a fresh command after the restart", fresh);
    assert!(server.is_running(), "{}", server.stderr());

    controller.terminate();
    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    drop(monitor);
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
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
    let port = free_port();
    let mut exposer = expose(&prefix, port, &remote.dir.join("expose.json"));
    resources.add_now();
    let attach_stats = remote.dir.join("attach.json");
    let mut attacher = attach(&remote, &prefix, port, &attach_stats);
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

    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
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
    let port = free_port();
    let mut exposer = expose(&prefix, port, &remote.dir.join("expose.json"));
    resources.add_now();
    let attach_stats = remote.dir.join("attach.json");
    let mut attacher = attach(&remote, &prefix, port, &attach_stats);
    let mut controller = drive(&remote, &prefix, &["sine", "--duration", "60"]);
    let mut monitor = PlantMonitor::builder().prefix(&prefix).create()?;
    state_where(&mut monitor, "a fresh remote command", fresh);
    drop(monitor);

    let exit = first.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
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
    let exit = second.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert_no_residue(&resources, &[]);
    Ok(())
}
