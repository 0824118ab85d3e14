//! [`Monitor`]: the subscriptions to one server, drained into a [`StateWindow`], and
//! the server's liveness as the view tells it (`stale`, `gone`, then silent).

use std::time::{Duration, Instant};

use vibroplant_client::{Domain, PlantMonitor};
use vibroplant_ipc::signals;

use crate::error::MonitorError;
use crate::snapshot::Snapshot;
use crate::state_window::StateWindow;

/// Drains the monitor's states and status; returns whether anything
/// arrived. A gone server counts as nothing arriving.
fn drain(monitor: &mut PlantMonitor, window: &mut StateWindow) -> Result<bool, MonitorError> {
    let prefix = monitor.prefix().to_owned();
    let fail = |e| MonitorError::from_client(&prefix, e);
    let mut any = false;
    loop {
        match monitor.next_state() {
            Ok(Some(state)) => {
                window.push(state);
                window.liveness = None;
                any = true;
            }
            Ok(None) => break,
            Err(e) => match fail(e) {
                Some(e) => return Err(e),
                None => {
                    // Gone (dead node or stopped): say so now; the timeout still ends it.
                    window.liveness = Some("gone");
                    return Ok(any);
                }
            },
        }
    }
    match monitor.latest_status() {
        Ok(Some(status)) => {
            window.status = Some(status);
            any = true;
        }
        Ok(None) => {}
        Err(e) => {
            if let Some(e) = fail(e) {
                return Err(e);
            }
        }
    }
    Ok(any)
}

/// One monitor: its subscriptions and the current window.
pub struct Monitor {
    plant: PlantMonitor,
    window: StateWindow,
    prefix: String,
    timeout: Duration,
    last_data: Instant,
}

impl Monitor {
    /// Subscribes to the server on `prefix`; fails when it does not exist.
    pub fn open(
        domain: &Domain,
        prefix: &str,
        window_s: f64,
        timeout: Duration,
    ) -> Result<Self, MonitorError> {
        let plant = PlantMonitor::builder()
            .prefix(prefix)
            .domain(domain.clone())
            .server_timeout(timeout)
            .create()
            .map_err(|e| {
                MonitorError::from_client(prefix, e).unwrap_or(MonitorError::Silent {
                    prefix: prefix.to_owned(),
                    timeout,
                })
            })?;
        Ok(Self {
            plant,
            window: StateWindow::new(window_s),
            prefix: prefix.to_owned(),
            timeout,
            last_data: Instant::now(),
        })
    }

    /// Takes everything that arrived; fails when nothing did for the timeout.
    pub fn poll(&mut self) -> Result<(), MonitorError> {
        let now = Instant::now();
        if drain(&mut self.plant, &mut self.window)? {
            self.last_data = now;
        } else if now - self.last_data > self.timeout {
            return Err(MonitorError::Silent {
                prefix: self.prefix.clone(),
                timeout: self.timeout,
            });
        } else if now - self.last_data > STALE_AFTER && self.window.liveness.is_none() {
            // A server publishes a state every tick: a second of silence is news.
            self.window.liveness = Some("stale");
        }
        Ok(())
    }

    pub fn snapshot(&self) -> Snapshot {
        self.window.snapshot(&self.prefix)
    }

    /// Sleeps `d`; `false` on SIGINT/SIGTERM (the [`signals`] flag `main` installs:
    /// Ctrl-C ends the live view at its next poll).
    pub fn sleep(&self, d: Duration) -> bool {
        if signals::stop_requested() {
            return false;
        }
        std::thread::sleep(d);
        !signals::stop_requested()
    }
}

/// Silence after which the view marks the server `stale` (before `--timeout-ms` ends it).
const STALE_AFTER: Duration = Duration::from_secs(1);

/// The state queue holds 0.1 s at 10 kHz: drain well within that.
pub const POLL: Duration = Duration::from_millis(10);

/// One window's snapshot of the server on `prefix`, with a status (waited
/// for up to `timeout` after the window).
pub fn snapshot_once(
    domain: &Domain,
    prefix: &str,
    window_s: f64,
    timeout: Duration,
) -> Result<Snapshot, MonitorError> {
    let mut monitor = Monitor::open(domain, prefix, window_s, timeout)?;
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs_f64(window_s) {
        monitor.poll()?;
        if !monitor.sleep(POLL) {
            break;
        }
    }
    // The server publishes its status once per `server.status_period_ms`
    // (1 s by default): wait for one, up to the timeout.
    let waiting = Instant::now();
    monitor.poll()?;
    while monitor.window.status.is_none() && waiting.elapsed() < monitor.timeout {
        if !monitor.sleep(POLL) {
            break;
        }
        monitor.poll()?;
    }
    Ok(monitor.snapshot())
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibroplant_client::testing::{TestServer, unique_prefix};

    #[test]
    fn no_server_is_a_clear_error() {
        let prefix = unique_prefix("monitor-nobody");
        let err = snapshot_once(&Domain::default(), &prefix, 0.1, Duration::from_millis(200))
            .expect_err("no server");
        let message = err.to_string();
        assert!(
            message.contains(&format!("`{prefix}/state` does not exist")),
            "{message}"
        );
        assert!(
            message.contains(&format!("vibroplant serve --prefix {prefix}")),
            "{message}"
        );
    }

    #[test]
    fn snapshot_of_a_running_server_shows_the_internal_drive() {
        // Realtime, the paper's internal source (480 N at 314 rad/s).
        let server = TestServer::builder()
            .set("server.mode", "realtime")
            .spawn()
            .expect("vibroplant serve");
        let s = snapshot_once(
            server.domain(),
            server.prefix(),
            0.5,
            Duration::from_secs(5),
        )
        .expect("snapshot");
        assert!(s.states > 1000, "{s:?}");
        let force = s.force.expect("force");
        let hz = force.frequency_hz.expect("frequency");
        assert!((hz - 314.0 / std::f64::consts::TAU).abs() < 0.5, "{hz}");
        assert!(
            force.peak_n > 400.0 && force.peak_n <= 480.0 + 1e-9,
            "{force:?}"
        );
        assert!(s.tray.is_some_and(|t| t.half_peak_to_peak_m > 0.0));
        let status = s.status.expect("a status within the timeout");
        assert_eq!(status.run_state, "running");
        assert_eq!(
            status.connected_controllers, 0,
            "the monitor is no controller"
        );
    }

    #[test]
    fn a_killed_server_shows_as_gone_or_stale_within_the_monitors_timeout() {
        let server = TestServer::builder()
            .set("server.mode", "realtime")
            .spawn()
            .expect("vibroplant serve");
        let timeout = Duration::from_secs(30);
        let mut monitor =
            Monitor::open(server.domain(), server.prefix(), 0.2, timeout).expect("monitor");
        let deadline = Instant::now() + Duration::from_secs(20);
        while monitor.snapshot().status.is_none() {
            monitor.poll().expect("poll");
            assert!(Instant::now() < deadline, "no status");
            std::thread::sleep(POLL);
        }
        assert_eq!(monitor.snapshot().status.unwrap().run_state, "running");
        server.kill();
        // Long before the 30 s timeout, the view stops claiming "running".
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            monitor.poll().expect("still within the timeout");
            let state = monitor.snapshot().status.unwrap().run_state;
            if state == "gone" || state == "stale" {
                break;
            }
            assert!(Instant::now() < deadline, "still {state}");
            std::thread::sleep(POLL);
        }
    }
}
