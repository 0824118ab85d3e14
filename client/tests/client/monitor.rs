//! [`PlantMonitor`] against a real `vibroplant serve`: it receives every
//! state and the status without counting as a controller, and reports a
//! server that stopped or died.

use std::time::{Duration, Instant};

use vibroplant_client::testing::{TestServer, unique_prefix};
use vibroplant_client::{ClientError, GoneReason, PlantMonitor};

type TestResult = Result<(), Box<dyn core::error::Error>>;

/// Generous: only bounds a wait that would otherwise hang a broken test.
const PATIENCE: Duration = Duration::from_secs(30);

fn realtime_server() -> TestServer {
    TestServer::builder()
        .set("server.mode", "realtime")
        .spawn()
        .expect("vibroplant serve")
}

/// A real-time server and a monitor of it that has received a state.
fn monitored_realtime_server() -> Result<(TestServer, PlantMonitor), ClientError> {
    let server = realtime_server();
    let mut monitor = PlantMonitor::builder()
        .prefix(server.prefix())
        .server_timeout(PATIENCE)
        .create()?;
    monitor.wait_state(PATIENCE)?;
    Ok((server, monitor))
}

/// Polls `monitor` until the server is reported gone; returns why.
fn gone_reason(monitor: &mut PlantMonitor) -> GoneReason {
    let deadline = Instant::now() + PATIENCE;
    while Instant::now() < deadline {
        match monitor.next_state() {
            Ok(_) => std::thread::sleep(Duration::from_millis(1)),
            Err(ClientError::ServerGone { reason, .. }) => return reason,
            Err(e) => panic!("{e}"),
        }
    }
    panic!("the server was never reported gone");
}

#[test]
fn no_server_is_server_not_running() {
    let prefix = unique_prefix("monitor-lib-nobody");
    let err = PlantMonitor::builder()
        .prefix(&prefix)
        .create()
        .unwrap_err();
    let ClientError::ServerNotRunning { service, .. } = &err else {
        panic!("expected ServerNotRunning, got {err:?}");
    };
    assert_eq!(&**service, format!("{prefix}/state"));
    assert!(
        err.to_string().contains(&format!("`{prefix}/state`")),
        "{err}"
    );
}

#[test]
fn receives_consecutive_states_and_the_status_without_being_a_controller() -> TestResult {
    let server = realtime_server();
    let mut monitor = PlantMonitor::builder()
        .prefix(server.prefix())
        .server_timeout(PATIENCE)
        .create()?;
    let first = monitor.wait_state(PATIENCE)?;
    let mut last = first.tick;
    for _ in 0..500 {
        let state = monitor.wait_state(PATIENCE)?;
        // The monitor queues 0.1 s of states and reads far more often here,
        // but a loaded machine may still make it skip: ticks only rise.
        assert!(state.tick > last, "{} after {last}", state.tick);
        last = state.tick;
    }
    let deadline = Instant::now() + PATIENCE;
    let status = loop {
        if let Some(status) = monitor.latest_status()? {
            break status;
        }
        assert!(Instant::now() < deadline, "no status");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert_eq!(
        status.connected_controllers, 0,
        "a monitor is no controller"
    );
    // The next state (waited for: under load none may have come since the status).
    let next = monitor.wait_state(PATIENCE)?;
    assert!(next.tick > last, "{} after {last}", next.tick);
    Ok(())
}

#[test]
fn a_stopped_server_is_reported_gone() -> TestResult {
    let (server, mut monitor) = monitored_realtime_server()?;
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert_eq!(gone_reason(&mut monitor), GoneReason::Stopped);
    assert!(!monitor.is_connected());
    Ok(())
}

#[test]
fn a_killed_server_is_reported_gone() -> TestResult {
    let (server, mut monitor) = monitored_realtime_server()?;
    server.kill();
    // NodeDead, or Stopped when another process's node creation (iceoryx2
    // cleans dead nodes then) removed the dead node before we looked.
    let reason = gone_reason(&mut monitor);
    assert!(
        matches!(reason, GoneReason::NodeDead | GoneReason::Stopped),
        "{reason:?}"
    );
    assert!(!monitor.is_connected());
    Ok(())
}
