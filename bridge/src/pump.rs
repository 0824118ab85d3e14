//! What expose and attach share: the wait between two polls,
//! the once-a-second status line, the exit report.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use crate::stats::{BridgeCounters, Snapshot};

/// Bounded queues between zenoh's callbacks and the iceoryx2 thread, samples.
pub const STATE_QUEUE: usize = 1024;
/// Status samples queued (attach).
pub const STATUS_QUEUE: usize = 16;
/// Force commands queued (expose): the server's own buffer is 64.
pub const FORCE_QUEUE: usize = 256;
/// Control requests (expose) or replies (attach) in flight.
pub const CONTROL_QUEUE: usize = 16;
/// How long the bridge waits for the answer to one control request.
pub const CONTROL_TIMEOUT: Duration = Duration::from_secs(3);
/// How often the other side's liveness is checked and missing ports reopened.
pub const CHECK_INTERVAL: Duration = Duration::from_millis(20);
/// Lockstep, on zenoh's callback thread: how long the callback that forwarded a
/// lockstep sample waits for its answer — expose: the server's state of the command's
/// tick; attach: the controller's next command after the state of its last one — to
/// forward it from the same thread, as zenoh's ping-pong answers from its callback.
/// Handing it to the bridge thread instead costs two thread switches per hop (on a
/// busy 2-core host ≈ 100 µs each way: `cargo bench -p vibroplant-bridge`). What comes
/// later goes the bridge thread's way; zenoh's receive task for that link waits
/// meanwhile (lockstep only: nothing else is due on it then).
pub const ANSWER_WAIT: Duration = Duration::from_millis(1);

/// The lock of what a bridge's thread and zenoh's callbacks share; a holder that
/// panicked left it consistent (ports, queues, the newest state): go on.
pub(crate) fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Options both directions share.
#[derive(Debug, Clone)]
pub struct PumpOptions {
    /// After the last forwarded sample, poll without sleeping for this long
    /// (`--spin-us`): the latency of a lockstep round trip, one core busy
    /// (yielding) while the plant runs. 0: always sleep between polls.
    pub spin: Duration,
    /// No status line.
    pub quiet: bool,
    /// Answer lockstep samples from zenoh's callback ([`ANSWER_WAIT`]); `false`
    /// (`--no-callback-answers`): every sample through the bridge thread, for comparison.
    pub callback_answers: bool,
    /// `--stats-json FILE`, written at exit.
    pub stats_json: Option<PathBuf>,
}

/// The pacing of the iceoryx2 thread: spin while samples flow, sleep when idle.
#[derive(Debug)]
pub struct PollPacer {
    spin: Duration,
    last_activity: Instant,
}

/// Longest sleep of an idle bridge between two polls.
pub const IDLE_SLICE: Duration = Duration::from_micros(500);

impl PollPacer {
    /// A pacer that spins for `spin` after each activity.
    pub fn new(spin: Duration) -> Self {
        Self {
            spin,
            last_activity: Instant::now(),
        }
    }

    /// Call after each poll: `busy` if it forwarded anything. Returns how
    /// long the caller may sleep on its wake-up source (zero: poll again now).
    pub fn after_poll(&mut self, busy: bool) -> Duration {
        let now = Instant::now();
        if busy {
            self.last_activity = now;
        }
        if now - self.last_activity < self.spin {
            std::thread::yield_now();
            Duration::ZERO
        } else {
            IDLE_SLICE
        }
    }
}

/// Whether the other side notifies its samples (a controller `force_event`, the
/// server `state_event`), so the bridge may sleep in `poll(2)` until one is there.
///
/// A sample found after a wait that timed out, with no notification since, is a
/// hint; [`Notice::SILENT_TIMES`] of them in a row mean it does not notify. A
/// notification means it does again. (One hint is not enough: a sample can
/// arrive between the timeout and the next look, its notification just after.)
#[derive(Debug, Default)]
pub struct Notice {
    silent: u32,
    unnotified: bool,
}

impl Notice {
    /// Hints in a row that switch to polling.
    pub const SILENT_TIMES: u32 = 3;

    /// One iteration: whether a notification was taken, and whether samples came
    /// after a wait that timed out.
    pub fn observe(&mut self, notified: bool, samples_after_timeout: bool) {
        if notified {
            *self = Self::default();
        } else if samples_after_timeout {
            self.silent += 1;
            self.unnotified |= self.silent >= Self::SILENT_TIMES;
        }
    }

    /// Samples come without notifications: poll for them.
    pub fn unnotified(&self) -> bool {
        self.unnotified
    }
}

/// The status line once a second and the exit report.
#[derive(Debug)]
pub struct Reporter {
    name: String,
    mode: &'static str,
    prefix: String,
    counters: Arc<BridgeCounters>,
    quiet: bool,
    stats_json: Option<PathBuf>,
    started: Instant,
    next_line: Instant,
    previous: Snapshot,
    previous_at: Instant,
}

impl Reporter {
    /// A reporter for `vibroplant-bridge <mode>` on `prefix`.
    pub fn new(
        mode: &'static str,
        prefix: &str,
        counters: Arc<BridgeCounters>,
        options: &PumpOptions,
    ) -> Self {
        let now = Instant::now();
        Self {
            name: format!("vibroplant-bridge {mode}"),
            mode,
            prefix: prefix.to_owned(),
            counters,
            quiet: options.quiet,
            stats_json: options.stats_json.clone(),
            started: now,
            next_line: now + Duration::from_secs(1),
            previous: Snapshot::default(),
            previous_at: now,
        }
    }

    /// One line on stderr.
    pub fn say(&self, text: impl AsRef<str>) {
        eprintln!("{}: {}", self.name, text.as_ref());
    }

    /// The status line, if a second passed.
    pub fn tick(&mut self) {
        let now = Instant::now();
        if now < self.next_line {
            return;
        }
        self.next_line = now + Duration::from_secs(1);
        let snapshot = self.counters.snapshot();
        if !self.quiet {
            let elapsed = (now - self.previous_at).as_secs_f64();
            self.say(snapshot.status_line(&self.previous, elapsed));
        }
        self.previous = snapshot;
        self.previous_at = now;
    }

    /// The summary line and `--stats-json`; `why` ended the run.
    pub fn finish(&self, why: &str) -> std::io::Result<()> {
        let snapshot = self.counters.snapshot();
        let wall_s = self.started.elapsed().as_secs_f64();
        self.say(format!(
            "stopped ({why}) after {wall_s:.1} s: {}",
            snapshot.status_line(&Snapshot::default(), wall_s)
        ));
        if let Some(path) = &self.stats_json {
            let json = snapshot.to_json(self.mode, &self.prefix, wall_s);
            std::fs::write(path, format!("{json}\n"))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_sample_after_a_timeout_is_not_a_silent_peer_but_three_are() {
        let mut notice = Notice::default();
        // The race: a sample between the timeout and the next look, then its notification.
        notice.observe(false, true);
        notice.observe(true, false);
        notice.observe(false, true);
        notice.observe(false, true);
        assert!(!notice.unnotified());
        notice.observe(false, true);
        assert!(notice.unnotified());
        // Once it notifies again, the bridge sleeps in poll(2) again.
        notice.observe(true, false);
        assert!(!notice.unnotified());
    }
}
