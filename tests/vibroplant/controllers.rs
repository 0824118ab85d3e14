//! The example controllers end to end: a real `vibroplant serve`, a real
//! `vibroplant-drive` process on the same unique prefix, a scripted load change
//! (`serve --schedule`), and no iceoryx2 residue after each test.
//!
//! The acceptance numbers (amplitude within 2 %, resonance within 1 %) are
//! physics: they run in lockstep, deterministic whatever the machine's load. Real
//! time is checked for coupling (states flow, the controller acts, the run ends
//! cleanly), with no accuracy or timing margin that a loaded CI machine could break.
//!
//! Both tests run a damped plant: `plant.mu1 = 290` N·s/m, about 2 % damping
//! of the working (tray–frame) mode. The paper's μ = 0 plant never settles,
//! and at 70 kg its working mode sits right on the drive's 314 rad/s, so no
//! amplitude could be held there without damping.
//!
//! No test asserts a maximum runtime: durations are simulated time (a
//! real-time run takes about as long in wall time).

use crate::support;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use crate::support::{assert_no_residue, run_ok, serial, server};
use vibroplant_client::testing::{Resources, unique_prefix};

type TestResult = Result<(), Box<dyn core::error::Error>>;

/// The server's tick: 10 kHz.
const DT_S: f64 = 1e-4;

/// The scripted load change: the tray mass 56.742 kg → 70 kg at t = 2 s.
const CHANGE_AT_S: f64 = 2.0;
const SCHEDULE: &str = "[[change]]\nat_s = 2.0\nset = [\"plant.m_a=70\"]\n";

/// Simulated time each controller drives, s.
const DRIVE_S: f64 = 6.0;

/// Simulated time the controller must have driven after the load change for
/// its final value to count as settled, s.
const SETTLE_AFTER_CHANGE_S: f64 = 3.0;

/// A file removed on drop.
struct TempFile(PathBuf);

impl TempFile {
    fn new(name: &str, text: &str) -> Self {
        let path = std::env::temp_dir().join(name);
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Self(path)
    }

    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Kills the child on drop, so a failing test leaves no controller behind.
struct ChildGuard(Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// What one controller run printed, and its JSON summary.
struct DriveRun {
    pid: u32,
    summary: serde_json::Value,
    stderr: String,
}

impl DriveRun {
    /// The summary's `what` ended within `tolerance` (relative) of `want`.
    #[track_caller]
    fn assert_ended_near(&self, what: &str, value: f64, want: f64, tolerance: f64) {
        assert!(
            (value / want - 1.0).abs() < tolerance,
            "{what} {value} at the end, want {want}: {:#}\n{}",
            self.summary,
            self.stderr
        );
    }
}

/// Runs the damped external plant in `mode` with the load change scheduled, and
/// `vibroplant-drive <args> --prefix … --duration DRIVE_S --json` against it; checks
/// that the server made the change while the controller drove, that a lockstep
/// controller drove through it long enough to settle, and that no resource is left.
/// (A real-time server ticks from its start: a drive that a loaded machine starts late
/// may begin after the change, so there where it began is printed, not asserted.)
fn drive_through_load_change(
    tag: &str,
    mode: &str,
    args: &[&str],
) -> Result<DriveRun, Box<dyn core::error::Error>> {
    let drive = support::drive_bin();
    let prefix = unique_prefix(tag);
    let schedule = TempFile::new(
        &format!("{}-schedule.toml", prefix.replace('/', "-")),
        SCHEDULE,
    );
    let server = server()
        .prefix(&prefix)
        .set("server.mode", mode)
        .set("excitation.source", "external")
        .set("plant.mu1", 290)
        .arg("--schedule")
        .arg(schedule.path())
        .spawn()?;
    let server_pid = server.pid();
    let mut resources = Resources::capture(&prefix);
    let mut child = ChildGuard(
        Command::new(&drive)
            .args(args)
            .args(if mode == "lockstep" {
                &["--lockstep"][..]
            } else {
                &[]
            })
            .args([
                "--prefix",
                &prefix,
                "--duration",
                &DRIVE_S.to_string(),
                "--json",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()?,
    );
    let pid = child.0.id();
    // Capture the controller's node and ports while it runs.
    let status = loop {
        resources.add_now();
        if let Some(status) = child.0.try_wait()? {
            break status;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let (mut stdout, mut stderr) = (String::new(), String::new());
    child
        .0
        .stdout
        .take()
        .ok_or("stdout")?
        .read_to_string(&mut stdout)?;
    child
        .0
        .stderr
        .take()
        .ok_or("stderr")?
        .read_to_string(&mut stderr)?;
    assert!(
        status.success(),
        "vibroplant-drive {args:?} failed ({status}):\n{stderr}"
    );
    // The server logged the load change.
    support::assert_exit_logs(&server.terminate()?, "plant.m_a=70");
    assert_no_residue(&resources, &[server_pid, pid]);

    let summary: serde_json::Value = serde_json::from_str(&stdout)
        .map_err(|e| format!("summary JSON: {e}\n{stdout}\n{stderr}"))?;
    assert_eq!(summary["stop_reason"], "duration", "{summary:#}\n{stderr}");
    let change_tick = (CHANGE_AT_S / DT_S).round() as u64;
    let first = summary["first_tick"].as_u64().ok_or("first_tick")?;
    let last = summary["last_tick"].as_u64().ok_or("last_tick")?;
    if mode == "lockstep" {
        assert!(
            first < change_tick,
            "the controller started at tick {first}, after the load change at tick {change_tick}"
        );
    }
    assert!(
        last >= change_tick + (SETTLE_AFTER_CHANGE_S / DT_S) as u64,
        "the controller stopped at tick {last}, too soon after the load change: {summary:#}"
    );
    eprintln!(
        "{tag}: drove ticks {first}..={last}, load change at tick {change_tick}, wall {} s",
        summary["wall_s"]
    );
    Ok(DriveRun {
        pid,
        summary,
        stderr,
    })
}

/// The working (tray–frame) mode's natural frequency, Hz: the third of
/// `vibroplant modes --json`.
fn working_mode_hz(modes_json: &[u8]) -> Result<f64, Box<dyn core::error::Error>> {
    let modes: serde_json::Value = serde_json::from_slice(modes_json)?;
    Ok(modes["natural_frequencies_hz"][2]
        .as_f64()
        .ok_or("natural_frequencies_hz[2]")?)
}

#[test]
fn amplitude_holds_the_tray_within_2_percent_through_the_load_change() -> TestResult {
    let _serial = serial();
    let target_m = 0.7e-3;
    let run = drive_through_load_change(
        "ctl-amplitude",
        "lockstep",
        &["amplitude", "--target-mm", "0.7"],
    )?;
    let amplitude = run.summary["tray_amplitude_m"]
        .as_f64()
        .ok_or("no tray amplitude estimate")?;
    eprintln!(
        "amplitude (pid {}): final tray amplitude {:.4} mm (target 0.7 mm), drive {:.1} N",
        run.pid,
        amplitude * 1e3,
        run.summary["drive_amplitude_n"]
            .as_f64()
            .unwrap_or(f64::NAN)
    );
    run.assert_ended_near("tray amplitude, m,", amplitude, target_m, 0.02);
    Ok(())
}

#[test]
fn resonance_follows_the_load_change_to_within_1_percent_of_z_times_the_new_working_mode()
-> TestResult {
    let _serial = serial();
    let z = 0.97;
    let modes = run_ok(&[
        "modes",
        "--set",
        "plant.m_a=70",
        "--set",
        "plant.mu1=290",
        "--json",
    ]);
    let working_hz = working_mode_hz(&modes.stdout)?;
    let want = z * working_hz * 2.0 * std::f64::consts::PI;
    // Before the change (56.742 kg) the target is about 3.5 % higher: ending
    // near `want` means the tracker followed the load change.
    let before_hz =
        working_mode_hz(&run_ok(&["modes", "--set", "plant.mu1=290", "--json"]).stdout)?;
    let before = z * before_hz * 2.0 * std::f64::consts::PI;
    assert!((before / want - 1.0).abs() > 0.02, "{before} vs {want}");
    let run =
        drive_through_load_change("ctl-resonance", "lockstep", &["resonance", "--z", "0.97"])?;
    let omega = run.summary["omega_rad_s"].as_f64().ok_or("omega_rad_s")?;
    eprintln!(
        "resonance (pid {}): final ω {omega:.2} rad/s, want {want:.2} rad/s ({z} × {:.2}), estimated ω_n {}",
        run.pid,
        working_hz * 2.0 * std::f64::consts::PI,
        run.summary["natural_omega_rad_s"]
    );
    run.assert_ended_near("omega, rad/s,", omega, want, 0.01);
    Ok(())
}

#[test]
fn the_amplitude_controller_couples_in_real_time_with_a_scheduled_load_change() -> TestResult {
    let _serial = serial();
    let run = drive_through_load_change(
        "ctl-amplitude-rt",
        "realtime",
        &["amplitude", "--target-mm", "0.7"],
    )?;
    // Coupling, not accuracy: states reached the controller, its commands reached
    // the plant (the estimate exists), and the run ended by its duration. However
    // late the drive is, it reads its whole queue (`STATE_MAX_BUFFER`, 1 024 states)
    // each time it runs and answers it with a command: 6 s of ticks bring it more than
    // 1 000 states.
    let states = run.summary["states"].as_u64().ok_or("states")?;
    let commands = run.summary["commands"].as_u64().ok_or("commands")?;
    assert!(states > 1000 && commands > 0, "{:#}", run.summary);
    let amplitude = run.summary["tray_amplitude_m"]
        .as_f64()
        .ok_or("no tray amplitude estimate")?;
    assert!(
        amplitude.is_finite() && amplitude > 0.0,
        "{:#}",
        run.summary
    );
    Ok(())
}

/// Waits (up to `support::PATIENCE`) until `file` contains `text`; panics with the
/// file's content otherwise, or when `child` exits first.
fn wait_for_text(child: &mut Child, file: &Path, text: &str) -> String {
    let deadline = std::time::Instant::now() + support::PATIENCE;
    loop {
        let content = std::fs::read_to_string(file).unwrap_or_default();
        if content.contains(text) {
            return content;
        }
        if let Ok(Some(status)) = child.try_wait() {
            panic!("the drive exited ({status}) before printing {text:?}:\n{content}");
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no {text:?} within {:?}:\n{content}",
            support::PATIENCE
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits until a state of the server on `prefix` carries a command of the drive
/// (`applied_seq` > 0): the drive is coupled and acting. A fresh monitor each time,
/// so no state of an earlier server counts.
fn wait_for_driven_state(prefix: &str) -> Result<(), vibroplant_client::ClientError> {
    let mut monitor = vibroplant_client::PlantMonitor::builder()
        .prefix(prefix)
        .create()?;
    let deadline = std::time::Instant::now() + support::PATIENCE;
    loop {
        match monitor.wait_state(support::PATIENCE) {
            Ok(state) if state.applied_seq > 0 => return Ok(()),
            Ok(_) => {}
            Err(e) => panic!("monitor: {e}"),
        }
        assert!(std::time::Instant::now() < deadline, "no driven state");
    }
}

/// Waits until the server on `prefix` counts `n` connected controllers (its status).
fn wait_for_controllers(prefix: &str, n: u32) -> Result<(), vibroplant_client::ClientError> {
    let mut monitor = vibroplant_client::PlantMonitor::builder()
        .prefix(prefix)
        .create()?;
    let deadline = std::time::Instant::now() + support::PATIENCE;
    loop {
        if monitor
            .latest_status()?
            .is_some_and(|s| s.connected_controllers >= n)
        {
            return Ok(());
        }
        assert!(
            std::time::Instant::now() < deadline,
            "fewer than {n} controllers"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `vibroplant-drive --reconnect`: the server is killed (kill -9) while a real-time
/// drive runs; the drive says it waits, a new server on the same prefix starts, the
/// drive resumes (its commands reach the new server's states), and Ctrl-C ends it
/// with exit 0 and a summary that counts one reconnect. Without `--reconnect` the
/// same loss stops the drive with exit 1 ("stopping").
#[test]
fn drive_with_reconnect_resumes_on_a_restarted_server_and_ctrl_c_exits_0() -> TestResult {
    let _serial = serial();
    let prefix = unique_prefix("reconnect");
    let start = || {
        server()
            .prefix(&prefix)
            .set("server.mode", "realtime")
            .set("excitation.source", "external")
            .set("plant.mu1", 290)
            .spawn()
    };
    let first = start()?;
    let first_pid = first.pid();
    let mut resources = Resources::capture(&prefix);
    let log = TempFile::new(&format!("{}-drive.stderr", prefix.replace('/', "-")), "");
    let plain_log = TempFile::new(&format!("{}-plain.stderr", prefix.replace('/', "-")), "");
    let spawn_drive = |reconnect: bool, log: &Path| -> std::io::Result<Child> {
        Command::new(support::drive_bin())
            .args(["sine", "--prefix", &prefix, "--quiet", "--json"])
            .args(if reconnect { &["--reconnect"][..] } else { &[] })
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(log)?)
            .spawn()
    };
    let mut drive = ChildGuard(spawn_drive(true, log.path())?);
    let mut plain = ChildGuard(spawn_drive(false, plain_log.path())?);
    let drive_pid = drive.0.id();
    let plain_pid = plain.0.id();
    wait_for_driven_state(&prefix)?;
    // Both drives are connected before the server goes (under load the second may
    // start late; then it would find no server at all, a different exit).
    wait_for_controllers(&prefix, 2)?;
    resources.add_now();

    first.kill();
    wait_for_text(
        &mut drive.0,
        log.path(),
        "--reconnect: waiting for a server on prefix",
    );
    // Without --reconnect: stopping, exit 1.
    let status = plain.0.wait()?;
    let plain_err = std::fs::read_to_string(plain_log.path())?;
    assert_eq!(status.code(), Some(1), "{plain_err}");
    assert!(plain_err.contains("stopping:"), "{plain_err}");
    assert!(plain_err.contains("--reconnect"), "{plain_err}");

    let second = start()?;
    let second_pid = second.pid();
    wait_for_text(&mut drive.0, log.path(), "again: resuming (reconnect 1)");
    wait_for_driven_state(&prefix)?;
    resources.add_now();

    // SAFETY: kill(2) on our own child, which has not been reaped.
    unsafe { libc::kill(drive_pid as libc::pid_t, libc::SIGINT) };
    let status = drive.0.wait()?;
    let mut stdout = String::new();
    drive
        .0
        .stdout
        .take()
        .ok_or("stdout")?
        .read_to_string(&mut stdout)?;
    let stderr = std::fs::read_to_string(log.path())?;
    assert_eq!(status.code(), Some(0), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&stdout)
        .map_err(|e| format!("summary JSON: {e}\n{stdout}\n{stderr}"))?;
    assert_eq!(summary["stop_reason"], "signal", "{summary:#}");
    assert_eq!(summary["reconnects"], 1, "{summary:#}");
    assert!(summary["commands"].as_u64().ok_or("commands")? > 0);
    let exit = second.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert_no_residue(&resources, &[first_pid, second_pid, drive_pid, plain_pid]);
    Ok(())
}
