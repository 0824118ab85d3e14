//! `PlantClient` against a hand-built stand-in for the server (real `ipc`
//! services on unique prefixes): connection errors, schema checks, both wait
//! modes, round-trip timing, server death and reconnection, no residue.

use std::time::{Duration, Instant};

use vibroplant_testkit::assert_gone;

use crate::common::{FakeServer, TestResult, fake_server_child_entry, spawn_fake_server_child};
use vibroplant_client::testing::{
    Resources, nodes_of_process, remove_stale_resources_of, unique_prefix,
};
use vibroplant_client::{
    ClientError, GoneReason, PlantClient, PlantState, RoundTrip, SCHEMA_VERSION, WaitMode,
};

/// Not a test: the body of the fake server child process (see `common`).
#[test]
fn fake_server_child() {
    fake_server_child_entry();
}

/// Nothing of the prefix is left: its services, and the files of every node
/// and port captured in `resources` while they ran.
fn assert_no_residue(resources: &Resources) {
    let left = resources.left();
    assert!(left.is_empty(), "iceoryx2 residue: {left:#?}");
}

/// A stand-in server on `prefix` and a client of it with `server_timeout`, once the
/// first state has arrived.
fn connected(
    prefix: &str,
    server_timeout: Duration,
) -> Result<(FakeServer, PlantClient), Box<dyn core::error::Error>> {
    let mut server = FakeServer::new(prefix)?;
    let mut client = PlantClient::builder()
        .prefix(prefix)
        .server_timeout(server_timeout)
        .create()?;
    server.publish(None)?;
    client.wait_state(Duration::from_secs(5))?;
    Ok((server, client))
}

#[test]
fn server_not_running_names_the_service_and_the_command() {
    let prefix = unique_prefix("nobody");
    let resources = Resources::capture(&prefix);
    let err = PlantClient::builder().prefix(&prefix).create().unwrap_err();
    let ClientError::ServerNotRunning { service, .. } = &err else {
        panic!("expected ServerNotRunning, got {err:?}");
    };
    assert_eq!(&**service, format!("{prefix}/state"));
    let message = err.to_string();
    assert!(message.contains(&format!("`{prefix}/state`")), "{message}");
    assert!(
        message.contains(&format!("vibroplant serve --prefix {prefix}")),
        "{message}"
    );
    assert_no_residue(&resources);
}

#[test]
fn captured_resources_include_shared_memory_and_are_gone_after_drop() -> TestResult {
    let prefix = unique_prefix("capture");
    let resources;
    {
        let mut server = FakeServer::new(&prefix)?;
        let mut client = PlantClient::builder().prefix(&prefix).create()?;
        server.publish(None)?;
        client.wait_state(Duration::from_secs(5))?;
        resources = Resources::capture(&prefix);
        let live = resources.left();
        assert!(live.services.len() >= 5, "{live:#?}");
        for dir in vibroplant_client::testing::iceoryx2_dirs() {
            assert!(
                live.files.iter().any(|f| f.starts_with(&dir)),
                "nothing found in {}: {live:#?}",
                dir.display()
            );
        }
        assert!(
            live.files
                .iter()
                .any(|f| f.to_string_lossy().ends_with(".data")),
            "no data segment found: {live:#?}"
        );
    }
    assert_no_residue(&resources);
    Ok(())
}

#[test]
fn invalid_prefix_is_refused() {
    let err = PlantClient::builder()
        .prefix("bad\0prefix")
        .create()
        .unwrap_err();
    assert!(matches!(err, ClientError::InvalidPrefix { .. }), "{err:?}");
}

#[test]
fn schema_mismatch_names_both_versions() -> TestResult {
    let prefix = unique_prefix("schema");
    let mut resources = Resources::capture(&prefix);
    {
        let mut server = FakeServer::new(&prefix)?;
        let mut client = PlantClient::builder().prefix(&prefix).create()?;
        server.publish_raw(PlantState {
            schema_version: SCHEMA_VERSION + 1,
            tick: 1,
            ..PlantState::default()
        })?;
        let err = client.wait_state(Duration::from_secs(5)).unwrap_err();
        let ClientError::SchemaMismatch {
            server: theirs,
            client: ours,
        } = err
        else {
            panic!("expected SchemaMismatch, got {err:?}");
        };
        assert_eq!((theirs, ours), (SCHEMA_VERSION + 1, SCHEMA_VERSION));
        let message = err.to_string();
        assert!(
            message.contains(&format!("SCHEMA_VERSION {}", SCHEMA_VERSION + 1)),
            "{message}"
        );
        assert!(
            message.contains(&format!("built with {SCHEMA_VERSION}")),
            "{message}"
        );

        // The bad sample is dropped; a good one afterwards is delivered.
        let good = server.publish(None)?;
        assert_eq!(client.wait_state(Duration::from_secs(5))?.tick, good.tick);
        resources.add_now();
    }
    assert_no_residue(&resources);
    Ok(())
}

fn forces_and_states_flow(mode: WaitMode) -> TestResult {
    let prefix = unique_prefix("flow");
    let mut resources = Resources::capture(&prefix);
    {
        let mut server = FakeServer::new(&prefix)?;
        let mut client = PlantClient::builder().prefix(&prefix).wait(mode).create()?;
        assert!(client.latest_state()?.is_none());
        let err = client.wait_state(Duration::from_millis(20)).unwrap_err();
        assert!(matches!(err, ClientError::Timeout(_)), "{err:?}");

        let mut latency = RoundTrip::new();
        for i in 1..=100u64 {
            let seq = client.send_force(i as f64)?;
            assert_eq!(seq, i, "seq starts at 1 and counts commands");
            let cmd = server.latest_force()?.ok_or("force not received")?;
            assert_eq!((cmd.seq, cmd.force_n), (i, i as f64));
            assert!(!cmd.is_lockstep());
            server.publish(Some(cmd))?;
            let state = client.wait_state(Duration::from_secs(5))?;
            assert_eq!(state.applied_seq, i);
            assert!(latency.record(&state).is_some());
        }
        assert_eq!(latency.summary().count, 100);
        assert!(latency.summary().max_ns > 0);

        // Lockstep commands carry their tick.
        client.send_force_for_tick(42, -1.5)?;
        let cmd = server.latest_force()?.ok_or("force not received")?;
        assert_eq!((cmd.target_tick, cmd.force_n), (42, -1.5));

        // wait_state returns the newest, next_state every queued state in order.
        for _ in 0..5 {
            server.publish(None)?;
        }
        let newest = client.wait_state(Duration::from_secs(5))?;
        assert_eq!(newest.tick, server.tick);
        for _ in 0..5 {
            server.publish(None)?;
        }
        let first = server.tick - 4;
        for tick in first..=server.tick {
            assert_eq!(client.next_state(Duration::from_secs(5))?.tick, tick);
        }
        assert!(client.latest_state()?.is_none());

        // Status: the newest one received, kept until a newer one arrives.
        let status = vibroplant_client::ServerStatus {
            ticks: 7,
            ..Default::default()
        };
        server.status.send_copy(status)?;
        assert_eq!(client.status()?.map(|s| s.ticks), Some(7));
        assert_eq!(client.status()?.map(|s| s.ticks), Some(7));
        resources.add_now();
    }
    assert_no_residue(&resources);
    Ok(())
}

#[test]
fn forces_and_states_flow_in_both_wait_modes() -> TestResult {
    for wait in [WaitMode::Event, WaitMode::Spin] {
        forces_and_states_flow(wait).map_err(|e| format!("{wait:?}: {e}"))?;
    }
    Ok(())
}

#[test]
fn stopped_server_is_gone_and_a_new_one_is_picked_up() -> TestResult {
    let prefix = unique_prefix("stopped");
    let mut resources = Resources::capture(&prefix);
    {
        let (server, mut client) = connected(&prefix, Duration::from_millis(200))?;
        resources.add_now();
        drop(server);

        let err = client.wait_state(Duration::from_secs(10)).unwrap_err();
        assert_gone(&err, &[GoneReason::Stopped]);
        // ServerGone, not Timeout: reported before the 10 s wait ran out.
        assert!(
            err.to_string()
                .contains(&format!("vibroplant serve --prefix {prefix}"))
        );
        assert!(!client.is_connected());
        assert!(matches!(
            client.send_force(1.0),
            Err(ClientError::ServerGone { .. })
        ));

        // A new server, publishing until the client has reconnected.
        let mut server = FakeServer::new(&prefix)?;
        let deadline = Instant::now() + Duration::from_secs(10);
        let state = loop {
            server.publish(None)?;
            match client.wait_state(Duration::from_millis(20)) {
                Ok(state) => break state,
                Err(ClientError::ServerGone { .. } | ClientError::Timeout(_))
                    if Instant::now() < deadline => {}
                Err(e) => return Err(e.into()),
            }
        };
        assert!(state.tick >= 1, "the same client reads the new server");
        client.send_force(2.0)?;
        assert_eq!(server.latest_force()?.map(|c| c.force_n), Some(2.0));
        resources.add_now();
    }
    assert_no_residue(&resources);
    Ok(())
}

#[test]
fn killed_server_is_reported_gone_and_the_client_continues_after_a_restart() -> TestResult {
    let prefix = unique_prefix("killed");
    let mut resources = Resources::capture(&prefix);
    let mut child = spawn_fake_server_child(&prefix, "client::fake_server_child");
    let first_pid = child.0.id();
    {
        let mut client = PlantClient::builder()
            .prefix(&prefix)
            .server_timeout(Duration::from_millis(500))
            .create()?;
        client.wait_state(Duration::from_secs(5))?;
        client.send_force(3.0)?;
        let deadline = Instant::now() + Duration::from_secs(5);
        while client.wait_state(Duration::from_secs(5))?.applied_seq != 1 {
            assert!(Instant::now() < deadline, "force not echoed");
        }
        resources.add_now();

        child.kill(); // SIGKILL
        let err = loop {
            match client.wait_state(Duration::from_secs(10)) {
                Ok(_) => continue, // states still queued before the kill
                Err(e) => break e,
            }
        };
        // NodeDead, or Stopped when another process's node creation (iceoryx2
        // cleans dead nodes then) removed the dead node before we looked.
        assert_gone(&err, &[GoneReason::NodeDead, GoneReason::Stopped]);
        // ServerGone, not Timeout: reported before the 10 s wait ran out.
        // The client removed the dead server's node (or another process
        // did, and may still be at it).
        let deadline = Instant::now() + Duration::from_secs(5);
        while !nodes_of_process(first_pid).is_empty() {
            assert!(
                Instant::now() < deadline,
                "dead server's node left: {:?}",
                nodes_of_process(first_pid)
            );
            std::thread::sleep(Duration::from_millis(10));
        }

        child = spawn_fake_server_child(&prefix, "client::fake_server_child");
        let state = client.wait_state(Duration::from_secs(10))?;
        assert!(state.tick >= 1);
        let seq = client.send_force(4.0)?;
        let deadline = Instant::now() + Duration::from_secs(5);
        while client.wait_state(Duration::from_secs(5))?.applied_seq != seq {
            assert!(
                Instant::now() < deadline,
                "force not echoed by the new server"
            );
        }
        resources.add_now();
    }
    let second_pid = child.kill();
    // Another test's node creation may be cleaning the dead node right now.
    let deadline = Instant::now() + Duration::from_secs(5);
    while !nodes_of_process(second_pid).is_empty() {
        remove_stale_resources_of(second_pid);
        assert!(
            Instant::now() < deadline,
            "{:?}",
            nodes_of_process(second_pid)
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_no_residue(&resources);
    Ok(())
}

#[test]
fn silent_server_is_reported_gone_but_the_connection_is_kept() -> TestResult {
    let prefix = unique_prefix("silent");
    let mut resources = Resources::capture(&prefix);
    {
        let (mut server, mut client) = connected(&prefix, Duration::from_millis(100))?;
        let err = client.wait_state(Duration::from_secs(5)).unwrap_err();
        assert_gone(&err, &[GoneReason::Silent]);
        assert!(client.is_connected());
        server.publish(None)?;
        assert_eq!(client.wait_state(Duration::from_secs(5))?.tick, 2);
        resources.add_now();
    }
    assert_no_residue(&resources);
    Ok(())
}
