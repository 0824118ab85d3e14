//! [`SilenceWatch`]: how [`PlantClient`](crate::PlantClient) and
//! [`PlantMonitor`](crate::PlantMonitor) judge a server that sends no state: when
//! to look at its node again, what the look says (dead, stopped, or silent past the
//! server timeout), and which error a call gets while the server is gone.

use std::sync::Arc;
use std::time::{Duration, Instant};

use vibroplant_ipc::{Liveness, PubSub, liveness};
use vibroplant_schemas::PlantState;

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

    /// The services are being (re)opened, now: the instant.
    pub fn connecting(&mut self) -> Instant {
        self.last_connect_at = Instant::now();
        self.last_connect_at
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

/// A side of the connection that watches its server's silence ([`PlantClient`] and
/// [`PlantMonitor`]): the judgement of a silent server and the reconnect, written once
/// for both.
///
/// [`PlantClient`]: crate::PlantClient
/// [`PlantMonitor`]: crate::PlantMonitor
pub(crate) trait Watched {
    /// The watch and, while connected, the state service with whether a server was
    /// seen on it.
    fn watch(&mut self) -> (&mut SilenceWatch, Option<(&PubSub<PlantState>, &mut bool)>);

    /// Opens the services and ports.
    fn connect(&mut self) -> Result<(), ClientError>;

    /// Drops the ports, first removing a dead server's nodes if `clean_dead_nodes`.
    fn disconnect(&mut self, clean_dead_nodes: bool);

    /// The prefix, as errors carry it.
    fn prefix_name(&self) -> &Arc<str>;

    /// The state service's name, as errors carry it.
    fn state_name(&self) -> &Arc<str>;

    /// After `silent_for` without a state (a liveness check being due): `Ok` while the
    /// server may still answer, else it is gone; a dead or stopped one takes the ports.
    fn judge_silence(&mut self, silent_for: Duration) -> Result<(), ClientError> {
        let (silence, ports) = self.watch();
        let (state_service, seen_server) = ports.expect("connected");
        let Some(reason) = silence.verdict(liveness(state_service), silent_for, seen_server) else {
            return Ok(());
        };
        if let Some(clean_dead_nodes) = drops_ports(reason) {
            self.disconnect(clean_dead_nodes);
        }
        Err(gone_error(self.prefix_name(), reason))
    }

    /// Connected, or reconnected once a reconnect is due; else why not (the server is
    /// gone, or none ever served the prefix).
    fn ensure_connected(&mut self) -> Result<(), ClientError> {
        let (silence, ports) = self.watch();
        if ports.is_some() {
            return Ok(());
        }
        if silence.reconnect_due(Instant::now()) {
            match self.connect() {
                Ok(()) => return Ok(()),
                Err(ClientError::ServerNotRunning { .. }) if self.watch().0.gone.is_some() => {}
                Err(e) => return Err(e),
            }
        }
        let gone = self.watch().0.gone;
        Err(match gone {
            Some(reason) => gone_error(self.prefix_name(), reason),
            None => ClientError::ServerNotRunning {
                prefix: self.prefix_name().clone(),
                service: self.state_name().clone(),
            },
        })
    }
}
