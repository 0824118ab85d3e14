//! `PlantClient::send_voltage` and `send_voltage_for_tick` against a real
//! `vibroplant serve` of the electromagnet plant, and against a force plant (which
//! has no `voltage` service).

use std::time::Duration;

use vibroplant_client::testing::{TestServer, TestServerBuilder};
use vibroplant_client::{ClientError, flags};

type TestResult = Result<(), Box<dyn core::error::Error>>;

/// Generous: only bounds a wait that would otherwise hang a broken test.
const PATIENCE: Duration = Duration::from_secs(30);

/// The damped electromagnet plant, driven from outside.
fn electromagnet() -> TestServerBuilder {
    TestServer::builder().electromagnet_external()
}

/// The voltages of tick k: a half-wave at 50 Hz, 60 V.
fn half_wave(k: u64) -> [f64; 2] {
    let s = (std::f64::consts::TAU * 50.0 * k as f64 * 1e-4).sin();
    [60.0 * s.max(0.0), 60.0 * (-s).max(0.0)]
}

#[test]
fn lockstep_voltages_are_applied_tick_by_tick_and_echoed_in_the_state() -> TestResult {
    let server = electromagnet().set("server.mode", "lockstep").spawn()?;
    let mut client = server.client_builder().server_timeout(PATIENCE).create()?;
    let ticks = 2000;
    let mut currents = 0.0f64;
    for k in 0..ticks {
        let seq = client.send_voltage_for_tick(k, half_wave(k))?;
        let state = loop {
            let state = client.next_state(PATIENCE)?;
            if state.tick >= k {
                break state;
            }
        };
        assert_eq!(state.tick, k);
        assert_eq!(state.applied_seq, seq, "tick {k}");
        assert_eq!(state.coil_voltage_v, half_wave(k), "tick {k}");
        assert_eq!(
            state.flags & (flags::INPUT_STALE | flags::INPUT_REJECTED | flags::FAULTED),
            0,
            "tick {k}"
        );
        currents = currents.max(state.coil_current_a[0].max(state.coil_current_a[1]));
    }
    assert!(currents > 0.5, "the coils carry current: peak {currents} A");
    assert_eq!(client.last_seq(), ticks);
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    Ok(())
}

#[test]
fn realtime_voltages_reach_the_plant() -> TestResult {
    let server = electromagnet().set("server.mode", "realtime").spawn()?;
    let mut client = server.client_builder().server_timeout(PATIENCE).create()?;
    // Hold 30 V on group A until a state shows it applied.
    for _ in 0..100_000 {
        client.send_voltage([30.0, 0.0])?;
        let state = client.wait_state(PATIENCE)?;
        if state.coil_voltage_v == [30.0, 0.0] && state.coil_current_a[0] > 0.0 {
            let exit = server.terminate()?;
            assert!(exit.status.success(), "{}", exit.stderr);
            return Ok(());
        }
    }
    panic!("no state showed the voltages applied");
}

#[test]
fn a_force_plant_has_no_voltage_service_and_says_so() -> TestResult {
    let server = TestServer::builder()
        .set("excitation.source", "external")
        .spawn()?;
    let mut client = server.client_builder().server_timeout(PATIENCE).create()?;
    let err = client.send_voltage([10.0, 0.0]).unwrap_err();
    let ClientError::ServerNotRunning { service, .. } = &err else {
        panic!("expected ServerNotRunning, got {err:?}");
    };
    assert_eq!(&**service, format!("{}/voltage", server.prefix()));
    // Forces still go through on the same client.
    client.send_force(1.0)?;
    Ok(())
}
