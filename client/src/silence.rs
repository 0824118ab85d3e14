//! [`SilenceWatch`]: how [`PlantClient`](crate::PlantClient) and
//! [`PlantMonitor`](crate::PlantMonitor) judge a server that sends no state: when
//! to look at its node again, what the look says (dead, stopped, or silent past the
//! server timeout), and which error a call gets while the server is gone.

use std::sync::Arc;
use std::time::{Duration, Instant};

use vibroplant_ipc::Liveness;

use crate::error::{ClientError, GoneReason};

/// Longest pause between two liveness checks of a silent server.
const MAX_CHECK_INTERVAL: Duration = Duration::from_millis(100);
/// Shortest pause between two liveness checks of a silent server.
const MIN_CHECK_INTERVAL: Duration = Duration::from_millis(5);
/// Pause between two attempts to reopen the services of a gone server.
pub(crate) const RECONNECT_INTERVAL: Duration = Duration::from_millis(10);

/// The server's silence as one client side sees it.
#[derive(Debug)]
pub(crate) struct SilenceWatch {
    /// How long the server may send no state before it counts as gone.
    server_timeout: Duration,
    /// Pause between two liveness checks: a tenth of the timeout, within 5–100 ms.
    check_interval: Duration,
    /// When the last state arrived (or the connection opened).
    pub last_state_at: Instant,
    /// When the server's liveness was last checked.
    last_check_at: Instant,
    /// When the services were last (re)opened or tried.
    last_connect_at: Instant,
    /// Why the server is considered gone; `None` while it answers.
    pub gone: Option<GoneReason>,
}

impl SilenceWatch {
    /// A watch with `server_timeout`, its clocks starting at `now`.
    pub fn new(server_timeout: Duration, now: Instant) -> Self {
        Self {
            server_timeout,
            check_interval: (server_timeout / 10).clamp(MIN_CHECK_INTERVAL, MAX_CHECK_INTERVAL),
            last_state_at: now,
            last_check_at: now,
            last_connect_at: now,
            gone: None,
        }
    }

    /// Pause between two liveness checks of a silent server.
    pub fn check_interval(&self) -> Duration {
        self.check_interval
    }

    /// The services are being (re)opened at `now`.
    pub fn connecting(&mut self, now: Instant) {
        self.last_connect_at = now;
    }

    /// Whether the services of a gone server may be tried again at `now`.
    pub fn reconnect_due(&self, now: Instant) -> bool {
        now - self.last_connect_at >= RECONNECT_INTERVAL
    }

    /// A connection opened at `now`: the silence counts from there.
    pub fn connected(&mut self, now: Instant) {
        self.last_state_at = now;
        self.last_check_at = now;
        self.gone = None;
    }

    /// How long the server has been silent, when a liveness check is due at `now`:
    /// after `check_interval` of silence, at most every `check_interval`.
    pub fn check_due(&mut self, now: Instant) -> Option<Duration> {
        let silent_for = now - self.last_state_at;
        if silent_for < self.check_interval || now - self.last_check_at < self.check_interval {
            return None;
        }
        self.last_check_at = now;
        Some(silent_for)
    }

    /// What the server's `liveness` means after `silent_for` without a state: `None`
    /// while it may still answer, else why it is gone (remembered in `gone`). A live
    /// node counts as a seen server; a missing publisher means a stopped server once one
    /// was seen (or the timeout passed), before that a server still starting.
    pub fn verdict(
        &mut self,
        liveness: Liveness,
        silent_for: Duration,
        seen_server: &mut bool,
    ) -> Option<GoneReason> {
        let reason = match liveness {
            Liveness::Alive => {
                *seen_server = true;
                if silent_for < self.server_timeout {
                    return None;
                }
                GoneReason::Silent
            }
            Liveness::Dead => GoneReason::NodeDead,
            Liveness::NoPublisher if *seen_server || silent_for >= self.server_timeout => {
                GoneReason::Stopped
            }
            Liveness::NoPublisher => return None,
        };
        self.gone = Some(reason);
        Some(reason)
    }

    /// The error of a call that finds no connection: the server is gone (and why), or
    /// none ever served `state` on `prefix`.
    pub fn unreachable(&self, prefix: &Arc<str>, state: &Arc<str>) -> ClientError {
        match self.gone {
            Some(reason) => gone_error(prefix, reason),
            None => ClientError::ServerNotRunning {
                prefix: prefix.clone(),
                service: state.clone(),
            },
        }
    }
}

/// Whether a client side drops its ports when the server is gone for `reason`:
/// `Some(clean_dead_nodes)` for a dead or stopped server, `None` for a silent one (its
/// node lives and its states may resume on the same ports).
pub(crate) fn drops_ports(reason: GoneReason) -> Option<bool> {
    (reason != GoneReason::Silent).then_some(reason == GoneReason::NodeDead)
}

/// [`ClientError::ServerGone`] on `prefix` for `reason`.
pub(crate) fn gone_error(prefix: &Arc<str>, reason: GoneReason) -> ClientError {
    ClientError::ServerGone {
        prefix: prefix.clone(),
        reason,
    }
}
