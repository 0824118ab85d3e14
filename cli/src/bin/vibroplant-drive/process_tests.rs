//! Two-process tests: the controllers' run loop against a real `vibroplant
//! serve` on a fresh prefix ([`TestServer`]). They need the server binary:
//! `cargo build -p vibroplant-cli` (or `VIBROPLANT_BIN`).

use std::process::Command;
use std::time::Duration;

use vibroplant_client::WaitMode;
use vibroplant_client::testing::{TestServer, run_to_success};

use crate::amplitude::{AmplitudeConfig, AmplitudeController};
use crate::coil::{CoilConfig, CoilDrive, CoilPhase};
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

/// Replays the server's recording with `simulate --input-from` (the alias of
/// `--force-from`; voltages for an electromagnet plant) and checks that every
/// replayed row equals the recorded one column for column (shortest-round-trip
/// text: equal text is equal bits). Returns the recorded rows.
fn replays_bit_identically(
    binary: &std::path::Path,
    exit: &vibroplant_client::testing::ServerExit,
) -> Vec<Vec<String>> {
    let recording = exit.record_path.clone().expect("recording");
    let replay = exit.work_dir().join("replay.csv");
    run_to_success(
        Command::new(binary)
            .arg("simulate")
            .arg("--input-from")
            .arg(&recording)
            .arg("--csv")
            .arg(&replay),
        "vibroplant simulate",
    );
    let (served, simulated) = (read_csv(&recording), read_csv(&replay));
    assert_eq!(served.len(), simulated.len());
    for (row, (a, b)) in served.iter().zip(&simulated).enumerate() {
        assert_eq!(a[..b.len()], b[..], "row {row}");
    }
    served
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
    let served = replays_bit_identically(&binary, &exit);
    assert!(served.len() >= 5001, "{} rows", served.len());
    let drive = SineDrive::new(480.0, 314.0, sim::DT_S);
    for (row, a) in served.iter().enumerate() {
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
    let amplitude = summary.report.tray_amplitude_m.expect("an estimate");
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
        (summary.report.omega_rad_s / want - 1.0).abs() < 0.01,
        "omega {} vs {want}: {summary:?}",
        summary.report.omega_rad_s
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

/// The damped electromagnet plant of the README, driven from outside by voltages.
fn electromagnet_external() -> vibroplant_client::testing::TestServerBuilder {
    TestServer::builder()
        .set("exciter.kind", "electromagnet")
        .set("plant.c2", "1e6")
        .set("plant.mu1", 290)
        .set("plant.mu_i3", 500)
        .set("excitation.source", "external")
}

/// Amplitude at `hz` of the recorded tray displacement x1 over the last `periods`
/// whole periods up to tick `last`: the server's own published state, not the drive's
/// accelerometer estimate.
fn recorded_tray_amplitude_m(rows: &[Vec<String>], last: u64, hz: f64, periods: u32) -> f64 {
    let per = 1.0 / (hz * sim::DT_S);
    let n = (f64::from(periods) * per).round() as u64;
    let from = last + 1 - n;
    let x: Vec<f64> = rows[from as usize..=last as usize]
        .iter()
        .map(|r| r[2].parse().expect("x1"))
        .collect();
    sim::lock_in(&x, from as f64 * sim::DT_S, std::f64::consts::TAU * hz)
}

/// The tray amplitude the coil tests hold: the README's 0.4 mm in lockstep; 0.3 mm in
/// real time, where a drive descheduled for longer than its lead leaves the server
/// holding one voltage sample (a DC pulse into one coil) and the gap needs the
/// margin (at 0.4 mm a loaded machine struck the armature: the plant faults, the
/// drive trips).
fn coil_target_m(lockstep: bool) -> f64 {
    if lockstep { 0.4e-3 } else { 0.3e-3 }
}

/// The server's mode for a coupling test: lockstep, or real time at 10 kHz.
fn mode(lockstep: bool) -> &'static str {
    if lockstep { "lockstep" } else { "realtime" }
}

/// Held by a real-time coil test: two 10 kHz servers and drives at once on a
/// two-core machine would starve each other's drive (the test measures the
/// coupling, not how a machine shares its cores).
fn real_time_turn(lockstep: bool) -> Option<std::sync::MutexGuard<'static, ()>> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    (!lockstep).then(|| TURN.lock().unwrap_or_else(|poisoned| poisoned.into_inner()))
}

/// Checks how a coil run ended and returns whether it ran its duration. In lockstep it
/// must: the drive is never late. In real time it may also end faulted: a drive starved
/// for longer than its lead leaves the server holding one half-wave sample (a DC pulse
/// into one magnet) and the armature may strike the core — physics, not a defect (an
/// unloaded `.ci/run` saw it once in each real-time test). What holds whatever the
/// load: the drive stopped at the first `FAULTED` state and exits 1 naming its tick,
/// the recording (`rows`, if the server recorded) holds every tick before that one, and
/// the server's log names the strike at that tick — or, when the telemetry thread fell
/// that far behind, counts the event it dropped (`telemetry_drops`). Or none of them
/// reports a fault. `exit` needs `--stats-json`.
fn ended_by_duration_or_a_reported_strike(
    summary: &run::Summary,
    exit: &vibroplant_client::testing::ServerExit,
    rows: Option<&[Vec<String>]>,
    lockstep: bool,
) -> bool {
    let server_stderr = &exit.stderr;
    let faults: Vec<&str> = server_stderr
        .lines()
        .filter_map(|line| line.split_once("FAULT at tick ").map(|(_, rest)| rest))
        .collect();
    match summary.stop_reason {
        run::StopReason::Duration => {
            // The drive saw no FAULTED state: a strike the server logs can only come
            // after the drive's last state — the plant coasting on with zero voltage
            // once its controller left (physics, not a drive defect).
            let last = summary
                .last_tick
                .expect("a drive that ran has a last state");
            for fault in &faults {
                let tick: u64 = fault
                    .split(|c: char| !c.is_ascii_digit())
                    .next()
                    .and_then(|t| t.parse().ok())
                    .expect("FAULT at tick N");
                assert!(
                    tick > last,
                    "strike at {tick} while the drive ran (last state {last}): {server_stderr}"
                );
            }
            assert_eq!(
                (summary.flags.faulted, summary.faulted_at_tick),
                (0, None),
                "{summary:?}"
            );
            assert_eq!(crate::ended(summary, None), crate::Ended::Done);
            true
        }
        run::StopReason::Faulted if !lockstep => {
            let struck = summary
                .faulted_at_tick
                .expect("the first FAULTED state's tick");
            assert!(summary.flags.faulted >= 1, "{summary:?}");
            let message = format!("faulted at tick {struck} ");
            match crate::ended(summary, None) {
                crate::Ended::Failed {
                    code: 1,
                    message: said,
                } if said.contains(&message) => {}
                other => panic!("exit 1 naming tick {struck} expected: {other:?}"),
            }
            if let Some(rows) = rows {
                // The striking step is none: the plant froze instead.
                let recorded_last: u64 = rows.last().expect("rows")[0].parse().expect("tick");
                assert_eq!(recorded_last + 1, struck, "{summary:?}");
            }
            let said = match faults.as_slice() {
                &[fault] => {
                    let (tick, why) = fault.split_once(':').expect("FAULT at tick N: why");
                    assert_eq!(tick, struck.to_string(), "{fault}: {summary:?}");
                    assert!(
                        why.starts_with(" the armature struck the core of magnet group"),
                        "{fault}"
                    );
                    format!("FAULT at tick {fault}")
                }
                [] => {
                    let path = exit.stats_json_path.as_deref().expect("--stats-json");
                    let text = std::fs::read_to_string(path).expect("stats json");
                    let stats: serde_json::Value = serde_json::from_str(&text).expect("json");
                    let dropped = stats["telemetry_drops"].as_u64().expect("telemetry_drops");
                    assert!(
                        dropped > 0,
                        "no FAULT line and no dropped event:\n{server_stderr}"
                    );
                    format!("no FAULT line: {dropped} telemetry samples and events dropped")
                }
                more => panic!("one FAULT line expected (the plant stays frozen): {more:?}"),
            };
            eprintln!("coil realtime: stopped by the strike at tick {struck}; server: {said}");
            false
        }
        other => panic!(
            "a {} coil run ended by {other:?}:\n{summary:?}\n{server_stderr}",
            mode(lockstep)
        ),
    }
}

#[test]
fn coil_in_lockstep_holds_the_tray_amplitude_within_2_percent() {
    coil_holds_the_tray_amplitude(true);
}

/// Real time: coupling, not accuracy (the lockstep twin above proves the regulator
/// bit for bit; this run prints the amplitude it reached).
#[test]
fn coil_in_real_time_holds_the_tray_or_reports_the_strike_and_replays_bit_for_bit() {
    coil_holds_the_tray_amplitude(false);
}

/// Regulation on the accelerometer at 50 Hz; the figure is the amplitude of the
/// server's recorded x1, never the drive's own estimate. In lockstep it must be within
/// 2 % of the target. In real time a late voltage is held by the server for the ticks
/// it missed, so how close the tray comes depends on how the machine scheduled the
/// drive: the figure is printed, and the run is held to what no load changes — it
/// ended by its duration in `Hold` or by a strike reported alike everywhere, every
/// voltage was accepted, and the recording replays bit for bit.
fn coil_holds_the_tray_amplitude(lockstep: bool) {
    let _turn = real_time_turn(lockstep);
    let target_m = coil_target_m(lockstep);
    let server = electromagnet_external()
        .set("server.mode", mode(lockstep))
        .record()
        .stats_json()
        .spawn()
        .expect("vibroplant serve");
    let config = CoilConfig {
        search: false,
        ..CoilConfig::new(target_m)
    };
    let summary = run::run("coil", &options(server.prefix(), lockstep, 4.0), &|dt| {
        Box::new(CoilDrive::new(CoilConfig { dt_s: dt, ..config }))
    })
    .map_err(|(_, e)| e)
    .expect("coil run");
    let binary = server.binary().to_owned();
    let exit = server.terminate().expect("server exit");
    assert!(exit.status.success(), "{}", exit.stderr);
    // Lockstep and real time, held or struck: the recording replays bit for bit.
    let rows = replays_bit_identically(&binary, &exit);
    let ran = ended_by_duration_or_a_reported_strike(&summary, &exit, Some(&rows), lockstep);
    assert_eq!(summary.flags.input_rejected, 0, "{summary:?}");
    let coil = summary.report.coil.expect("a coil report");
    // The recording names the voltages the drive sent, tick by tick.
    let u_max = rows
        .iter()
        .map(|r| r[9].parse::<f64>().unwrap())
        .fold(0.0, f64::max);
    assert!(u_max > 0.0, "no voltage reached the plant: {summary:?}");
    if !ran {
        return;
    }
    let (first, last) = (summary.first_tick.unwrap(), summary.last_tick.unwrap());
    let served = recorded_tray_amplitude_m(&rows, last, 50.0, 25);
    let sensed = summary.report.tray_amplitude_m.unwrap_or(f64::NAN);
    let missed = (last - first + 1).saturating_sub(summary.states);
    eprintln!(
        "coil {} 50 Hz, target {:.4} mm: recorded x1 amplitude {:.5} mm ({:+.3} %), \
         the drive's accelerometer estimate {:.5} mm, U {:.2} V (peak u_A {u_max:.2} V{}), \
         states {} of {} ticks ({missed} missed), stale {}, lost {}, wall {:.1} s",
        mode(lockstep),
        target_m * 1e3,
        served * 1e3,
        (served / target_m - 1.0) * 100.0,
        sensed * 1e3,
        coil.voltage_amplitude_v,
        if coil.saturated { ", saturated" } else { "" },
        summary.states,
        last - first + 1,
        summary.flags.input_stale,
        summary.flags.input_lost,
        summary.wall_s
    );
    // The soft start and the hold are counted in ticks: a run of its duration holds.
    assert_eq!(coil.phase, CoilPhase::Hold);
    if lockstep {
        assert!(
            (served / target_m - 1.0).abs() < 0.02,
            "recorded tray amplitude {served} m vs {target_m}: {summary:?}"
        );
        assert!(!coil.saturated, "{summary:?}");
    }
}

/// A gap that closes at any swing: `exciter.min_gap_m` a hair below δ0 (1.5 mm). The
/// soft start's first half-waves strike the armature whatever the machine's load, so the
/// fault path of the real-time checks above runs on every run, not by chance.
#[test]
fn coil_in_real_time_stops_at_a_strike_with_exit_1_and_the_recording_replays() {
    let _turn = real_time_turn(false);
    let server = electromagnet_external()
        .set("server.mode", "realtime")
        .set("exciter.min_gap_m", "1.499e-3")
        .record()
        .stats_json()
        .spawn()
        .expect("vibroplant serve");
    let config = CoilConfig {
        search: false,
        ..CoilConfig::new(coil_target_m(false))
    };
    let summary = run::run("coil", &options(server.prefix(), false, 4.0), &|dt| {
        Box::new(CoilDrive::new(CoilConfig { dt_s: dt, ..config }))
    })
    .map_err(|(_, e)| e)
    .expect("coil run");
    let binary = server.binary().to_owned();
    let exit = server.terminate().expect("server exit");
    assert!(exit.status.success(), "{}", exit.stderr);
    let rows = replays_bit_identically(&binary, &exit);
    assert_eq!(summary.stop_reason, run::StopReason::Faulted, "{summary:?}");
    assert!(!ended_by_duration_or_a_reported_strike(
        &summary,
        &exit,
        Some(&rows),
        false
    ));
}

#[test]
fn coil_in_lockstep_finds_the_new_resonance_after_a_load_change_within_1_percent() {
    coil_finds_the_new_resonance_after_a_load_change(true);
}

/// Real time: coupling through a scheduled load change, not accuracy (the lockstep
/// twin above proves the search bit for bit; this run prints the frequency it held).
#[test]
fn coil_in_real_time_searches_through_a_load_change_or_reports_the_strike() {
    coil_finds_the_new_resonance_after_a_load_change(false);
}

/// A search, a scheduled load change (m_a 56.742 → 70 kg), a second search: the
/// frequency held at the end against the offline plant's best at 70 kg, within 1 % in
/// lockstep. In real time windows spoilt by a starved drive can delay a search or start
/// another, so the searches and the frequency are printed; the run is held to what no
/// load changes (as [`coil_holds_the_tray_amplitude`]).
fn coil_finds_the_new_resonance_after_a_load_change(lockstep: bool) {
    let _turn = real_time_turn(lockstep);
    let change_at_s = CHANGE_AT_S;
    let schedule = std::env::temp_dir().join(format!(
        "{}-coil-schedule.toml",
        vibroplant_client::testing::unique_prefix("coil").replace('/', "-")
    ));
    std::fs::write(
        &schedule,
        format!("[[change]]\nat_s = {change_at_s}\nset = [\"plant.m_a=70\"]\n"),
    )
    .unwrap();
    let server = electromagnet_external()
        .set("server.mode", mode(lockstep))
        .arg("--schedule")
        .arg(&schedule)
        .stats_json()
        .spawn()
        .expect("vibroplant serve");
    let config = CoilConfig {
        band_hz: BAND_HZ,
        ..CoilConfig::new(coil_target_m(lockstep))
    };
    // In real time the server ticked before the drive connected: the drive runs
    // until the server's clock has passed the end of the second search.
    let result = run::run(
        "coil",
        &options(server.prefix(), lockstep, RESONANCE_DRIVE_S),
        &|dt| Box::new(CoilDrive::new(CoilConfig { dt_s: dt, ..config })),
    );
    let _ = std::fs::remove_file(&schedule);
    let summary = result.map_err(|(_, e)| e).expect("coil run");
    let exit = server.terminate().expect("server exit");
    assert!(exit.status.success(), "{}", exit.stderr);
    let ran = ended_by_duration_or_a_reported_strike(&summary, &exit, None, lockstep);
    assert_eq!(summary.flags.input_rejected, 0, "{summary:?}");
    assert!(summary.commands > 0, "{summary:?}");
    let coil = summary.report.coil.expect("a coil report");
    // The reference: the offline plant at 70 kg (no drive code), swept at the
    // voltage the drive held during its second search.
    let u = coil.search_voltage_v.unwrap_or(f64::NAN);
    let want = sim::best_frequency_hz(&sim::electromagnet(70.0), u, BAND_HZ);
    let before = sim::best_frequency_hz(
        &sim::electromagnet(56.742),
        CoilConfig::DEFAULT_START_VOLTAGE_V,
        BAND_HZ,
    );
    eprintln!(
        "coil {} resonance search: held {:.4} Hz after the load change vs the offline \
         best {want:.4} Hz at U {u:.2} V ({:+.3} %; before the change: {before:.4} Hz); searches {}, the last ended at {:?} s \
         (server time, change at {change_at_s} s); final U {:.2} V, tray (accelerometer) \
         {:.4} mm; states {} of ticks {:?}..{:?}, stale {}, lost {}, stopped by {:?}, wall {:.1} s",
        mode(lockstep),
        coil.frequency_hz,
        (coil.frequency_hz / want - 1.0) * 100.0,
        coil.searches,
        coil.searched_at_s,
        coil.voltage_amplitude_v,
        summary.report.tray_amplitude_m.unwrap_or(0.0) * 1e3,
        summary.states,
        summary.first_tick,
        summary.last_tick,
        summary.flags.input_stale,
        summary.flags.input_lost,
        summary.stop_reason,
        summary.wall_s
    );
    if !ran {
        return;
    }
    // The server stepped through the change: its clock is ticks (a missed slot is no tick).
    assert!(exit.stderr.contains("plant.m_a=70"), "{}", exit.stderr);
    if !lockstep {
        return;
    }
    assert_eq!(
        coil.searches, 2,
        "one search at the start, one after the load change: {coil:?}"
    );
    assert!(
        coil.searched_at_s.unwrap() > change_at_s,
        "the second search ended after the change: {coil:?}"
    );
    assert_eq!(coil.phase, CoilPhase::Hold, "{coil:?}");
    assert!(
        (before / want - 1.0).abs() > 0.02,
        "the load change moves the best frequency by more than the tolerance"
    );
    assert!(
        (coil.frequency_hz / want - 1.0).abs() < 0.01,
        "held {} Hz vs best {want} Hz: {coil:?}",
        coil.frequency_hz
    );
}

/// The load change of the coil resonance test: after the first search has ended.
const CHANGE_AT_S: f64 = 16.0;
/// Simulated time of the coil resonance test: two searches and a hold (and the
/// second or so a real-time server ticks before the drive connects).
const RESONANCE_DRIVE_S: f64 = 30.0;
/// The search band of the test, Hz.
const BAND_HZ: (f64, f64) = (45.0, 55.0);

#[test]
fn coil_against_a_force_plant_or_no_server_is_a_clear_error() {
    let prefix = vibroplant_client::testing::unique_prefix("coil-nobody");
    let factory = |dt| -> Box<dyn crate::controller::Controller> {
        Box::new(CoilDrive::new(CoilConfig {
            dt_s: dt,
            ..CoilConfig::new(0.4e-3)
        }))
    };
    let (_, error) =
        run::run("coil", &options(&prefix, true, 1.0), &factory).expect_err("no server");
    assert!(
        matches!(
            error,
            vibroplant_client::ClientError::ServerNotRunning { .. }
        ),
        "{error:?}"
    );
    // A force plant has no voltage service: named in the error (exit 2 in main).
    let server = damped_external().spawn().expect("vibroplant serve");
    let (_, error) = run::run("coil", &options(server.prefix(), true, 1.0), &factory)
        .expect_err("a force plant");
    let vibroplant_client::ClientError::ServerNotRunning { service, .. } = &error else {
        panic!("{error:?}");
    };
    assert!(service.ends_with("/voltage"), "{error}");
}

/// A server stopped (SIGSTOP) for ten of the drive's timeouts is a stall, not a gone
/// server: with `--reconnect` the real-time drive waits through it and finishes its
/// run on the same server (no reconnect counted), instead of exiting 1.
#[test]
fn reconnect_waits_through_a_stopped_server_and_finishes_the_run() {
    let mut server = damped_external()
        .set("server.mode", "realtime")
        .spawn()
        .expect("vibroplant serve");
    let mut opts = options(server.prefix(), false, 3.0);
    opts.reconnect = true;
    opts.timeout = Duration::from_millis(200);
    let drive = std::thread::spawn(move || {
        run::run("sine", &opts, &|dt| {
            Box::new(SineDrive::new(100.0, 314.0, dt))
        })
        .map_err(|(summary, e)| format!("{e} (after {} states)", summary.states))
    });
    // Once the drive's commands reach the plant, stop the server for 2 s.
    let mut monitor = vibroplant_client::PlantMonitor::builder()
        .prefix(server.prefix())
        .server_timeout(Duration::from_secs(30))
        .create()
        .expect("monitor");
    loop {
        let state = monitor.wait_state(Duration::from_secs(30)).expect("states");
        if state.applied_seq > 0 {
            break;
        }
    }
    server.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(2));
    server.signal(libc::SIGCONT);
    let summary = drive
        .join()
        .expect("drive thread")
        .expect("the run ends well");
    assert_eq!(summary.stop_reason, run::StopReason::Duration);
    assert_eq!(summary.reconnects, 0, "a stall is not a reconnect");
    drop(monitor);
    let exit = server.terminate().expect("server exit");
    assert!(exit.status.success(), "{}", exit.stderr);
}
