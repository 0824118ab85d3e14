//! Two-process tests: the controllers' run loop against a real `vibroplant
//! serve` on a fresh prefix ([`TestServer`]). They need the server binary:
//! `cargo build -p vibroplant-server` (or `VIBROPLANT_BIN`).

use std::process::Command;
use std::time::Duration;

use vibroplant_client::WaitMode;
use vibroplant_client::testing::TestServer;

use crate::amplitude::{AmplitudeConfig, AmplitudeController};
use crate::resonance::{ResonanceConfig, ResonanceTracker};
use crate::run::{self, RunOptions};
use crate::sim;
use crate::sine::SineDrive;

fn options(prefix: &str, lockstep: bool, duration_s: f64) -> RunOptions {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    RunOptions {
        prefix: prefix.to_owned(),
        domain: vibroplant_client::Domain::from_env().unwrap(),
        reconnect: false,
        duration_s: Some(duration_s),
        lockstep,
        wait: WaitMode::Event,
        timeout: Duration::from_secs(5),
        dt_s: sim::DT_S,
        quiet: true,
    }
}

/// The damped acceptance plant, driven from outside only.
fn damped_external() -> vibroplant_client::testing::TestServerBuilder {
    TestServer::builder()
        .set("excitation.source", "external")
        .set("plant.mu1", 290)
}

fn read_csv(path: &std::path::Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

#[test]
fn external_sine_in_lockstep_equals_the_offline_simulation_bit_for_bit() {
    let server = damped_external()
        .record()
        .spawn()
        .expect("vibroplant serve");
    let summary = run::run("sine", &options(server.prefix(), true, 0.5), &|dt| {
        Box::new(SineDrive::new(480.0, 314.0, dt))
    })
    .map_err(|(_, e)| e)
    .expect("sine run");
    assert_eq!(
        (summary.first_tick, summary.last_tick),
        (Some(0), Some(5000))
    );
    let binary = server.binary().to_owned();
    let exit = server.terminate().expect("server exit");
    assert!(exit.status.success(), "{}", exit.stderr);
    let recording = exit.record_path.clone().expect("recording");
    let replay = exit.work_dir().join("replay.csv");
    let out = Command::new(&binary)
        .arg("simulate")
        .arg("--force-from")
        .arg(&recording)
        .arg("--csv")
        .arg(&replay)
        .output()
        .expect("vibroplant simulate");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (served, simulated) = (read_csv(&recording), read_csv(&replay));
    assert!(served.len() >= 5001, "{} rows", served.len());
    assert_eq!(served.len(), simulated.len());
    let drive = SineDrive::new(480.0, 314.0, sim::DT_S);
    for (row, (a, b)) in served.iter().zip(&simulated).enumerate() {
        // tick, t, x1..x3, v1..v3: printed shortest-round-trip, so equal text
        // is equal bits.
        assert_eq!(a[..8], b[..8], "row {row}");
        let force: f64 = a[8].parse().expect("force");
        if row as u64 <= summary.last_tick.unwrap() {
            assert_eq!(
                force.to_bits(),
                drive.force_at(row as u64).to_bits(),
                "row {row}"
            );
        }
    }
}

#[test]
fn amplitude_in_lockstep_settles_within_2_percent() {
    // Lockstep: the same physics as real time, deterministic on a loaded machine.
    let server = damped_external().spawn().expect("vibroplant serve");
    let config = AmplitudeConfig::new(0.7e-3, 314.0);
    let summary = run::run("amplitude", &options(server.prefix(), true, 2.5), &|dt| {
        Box::new(AmplitudeController::new(AmplitudeConfig {
            dt_s: dt,
            ..config
        }))
    })
    .map_err(|(_, e)| e)
    .expect("amplitude run");
    let amplitude = summary.tray_amplitude_m.expect("an estimate");
    assert!(
        (amplitude / 0.7e-3 - 1.0).abs() < 0.02,
        "tray {amplitude} m after 2.5 s: {summary:?}"
    );
    assert!(summary.latency.count > 1000, "{summary:?}");
}

#[test]
fn resonance_in_lockstep_ends_within_1_percent_of_z_times_the_working_mode() {
    let server = damped_external().spawn().expect("vibroplant serve");
    let config = ResonanceConfig::new(0.97, 480.0, 314.0);
    let summary = run::run("resonance", &options(server.prefix(), true, 2.5), &|dt| {
        Box::new(ResonanceTracker::new(ResonanceConfig {
            dt_s: dt,
            ..config
        }))
    })
    .map_err(|(_, e)| e)
    .expect("resonance run");
    let want = 0.97 * sim::working_mode_rad_s(&sim::damped(56.742));
    assert!(
        (summary.omega_rad_s / want - 1.0).abs() < 0.01,
        "omega {} vs {want}: {summary:?}",
        summary.omega_rad_s
    );
}

#[test]
fn no_server_on_the_prefix_is_a_clear_error() {
    let prefix = vibroplant_client::testing::unique_prefix("drive-nobody");
    let (summary, error) = run::run("sine", &options(&prefix, false, 1.0), &|dt| {
        Box::new(SineDrive::new(480.0, 314.0, dt))
    })
    .expect_err("no server");
    assert_eq!(summary.states, 0);
    let message = error.to_string();
    assert!(
        message.contains(&format!("vibroplant serve --prefix {prefix}")),
        "{message}"
    );
}
