//! What a bridge forwarded, refused and dropped: counters shared by the
//! iceoryx2 thread and zenoh's callbacks, the status line, `--stats-json`.

use std::sync::atomic::{AtomicU64, Ordering};

use crate::wire::WireError;

/// One counter per event; all `Relaxed` (they are only read for reports).
#[derive(Debug, Default)]
pub struct BridgeCounters {
    /// `PlantState`s forwarded (iceoryx2 → zenoh on expose, zenoh → iceoryx2 on attach).
    pub states: AtomicU64,
    /// `ServerStatus` samples forwarded.
    pub statuses: AtomicU64,
    /// `ForceCommand`s forwarded (zenoh → iceoryx2 on expose, iceoryx2 → zenoh on attach).
    pub forces: AtomicU64,
    /// `VoltageCommand`s forwarded (as `forces`, for an electromagnet plant).
    pub voltages: AtomicU64,
    /// Control requests forwarded.
    pub control_requests: AtomicU64,
    /// Control requests answered by the bridge itself with a failure (no
    /// server, no answer in time, invalid request).
    pub control_failures: AtomicU64,
    /// Payloads refused for their size.
    pub rejected_size: AtomicU64,
    /// Payloads refused for their `schema_version`.
    pub rejected_version: AtomicU64,
    /// Samples dropped because a bounded queue was full (the iceoryx2 thread
    /// fell behind zenoh's callbacks).
    pub queue_drops: AtomicU64,
    /// Samples iceoryx2 or zenoh refused to send.
    pub send_failures: AtomicU64,
    /// Ticks missing in the forwarded state stream (a jump of the tick by
    /// more than one, not across a reset): states lost before the bridge saw them.
    pub missing_ticks: AtomicU64,
    /// Times the other side went away (expose: the server; attach: the expose bridge).
    pub peer_losses: AtomicU64,
    /// Lockstep answers forwarded from zenoh's callback thread (expose: the state of
    /// the command's tick; attach: the controller's next command), without the bridge
    /// thread: see [`crate::pump::ANSWER_WAIT`].
    pub answered_in_callback: AtomicU64,
    /// Expose: lockstep commands dropped for a tick more than
    /// [`LOCKSTEP_WINDOW`](vibroplant_ipc::LOCKSTEP_WINDOW) ticks past the newest state
    /// forwarded (the server would reject them): they take no room in the server's
    /// force buffer, which all remote controllers share.
    pub rejected_ahead: AtomicU64,
}

/// A point-in-time copy of [`BridgeCounters`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Snapshot {
    /// See [`BridgeCounters::states`].
    pub states: u64,
    /// See [`BridgeCounters::statuses`].
    pub statuses: u64,
    /// See [`BridgeCounters::forces`].
    pub forces: u64,
    /// See [`BridgeCounters::voltages`].
    pub voltages: u64,
    /// See [`BridgeCounters::control_requests`].
    pub control_requests: u64,
    /// See [`BridgeCounters::control_failures`].
    pub control_failures: u64,
    /// See [`BridgeCounters::rejected_size`].
    pub rejected_size: u64,
    /// See [`BridgeCounters::rejected_version`].
    pub rejected_version: u64,
    /// See [`BridgeCounters::queue_drops`].
    pub queue_drops: u64,
    /// See [`BridgeCounters::send_failures`].
    pub send_failures: u64,
    /// See [`BridgeCounters::missing_ticks`].
    pub missing_ticks: u64,
    /// See [`BridgeCounters::peer_losses`].
    pub peer_losses: u64,
    /// See [`BridgeCounters::answered_in_callback`].
    pub answered_in_callback: u64,
    /// See [`BridgeCounters::rejected_ahead`].
    pub rejected_ahead: u64,
}

impl BridgeCounters {
    /// Adds one to `counter`.
    pub fn bump(counter: &AtomicU64) {
        counter.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a refused payload under its reason.
    pub fn rejected(&self, error: WireError) {
        match error {
            WireError::Size { .. } => Self::bump(&self.rejected_size),
            WireError::Version { .. } => Self::bump(&self.rejected_version),
        }
    }

    /// The counters now.
    pub fn snapshot(&self) -> Snapshot {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        Snapshot {
            states: get(&self.states),
            statuses: get(&self.statuses),
            forces: get(&self.forces),
            voltages: get(&self.voltages),
            control_requests: get(&self.control_requests),
            control_failures: get(&self.control_failures),
            rejected_size: get(&self.rejected_size),
            rejected_version: get(&self.rejected_version),
            queue_drops: get(&self.queue_drops),
            send_failures: get(&self.send_failures),
            missing_ticks: get(&self.missing_ticks),
            peer_losses: get(&self.peer_losses),
            answered_in_callback: get(&self.answered_in_callback),
            rejected_ahead: get(&self.rejected_ahead),
        }
    }
}

impl Snapshot {
    /// Payloads refused, any reason.
    pub fn rejected(&self) -> u64 {
        self.rejected_size + self.rejected_version
    }

    /// The status line: totals, and the states per second since `previous`.
    pub fn status_line(&self, previous: &Snapshot, elapsed_s: f64) -> String {
        let rate = (self.states - previous.states) as f64 / elapsed_s.max(1e-9);
        format!(
            "states {} ({rate:.0}/s), forces {}, status {}, control {} ({} failed) | rejected {}, \
             queue drops {}, send failures {}, missing ticks {}, peer losses {}, voltages {}, \
             answered in callback {}, too far ahead {}",
            self.states,
            self.forces,
            self.statuses,
            self.control_requests,
            self.control_failures,
            self.rejected(),
            self.queue_drops,
            self.send_failures,
            self.missing_ticks,
            self.peer_losses,
            self.voltages,
            self.answered_in_callback,
            self.rejected_ahead,
        )
    }

    /// The `--stats-json` object (keys pinned, see the crate docs).
    pub fn to_json(&self, mode: &str, prefix: &str, wall_s: f64) -> serde_json::Value {
        serde_json::json!({
            "mode": mode,
            "prefix": prefix,
            "wall_s": wall_s,
            "states": self.states,
            "statuses": self.statuses,
            "forces": self.forces,
            "control_requests": self.control_requests,
            "control_failures": self.control_failures,
            "rejected_size": self.rejected_size,
            "rejected_version": self.rejected_version,
            "queue_drops": self.queue_drops,
            "send_failures": self.send_failures,
            "missing_ticks": self.missing_ticks,
            "peer_losses": self.peer_losses,
            "voltages": self.voltages,
            "answered_in_callback": self.answered_in_callback,
            "rejected_ahead": self.rejected_ahead,
        })
    }
}

/// Counts the ticks missing between consecutive states (not across a
/// reset, a pause or a restarted server).
#[derive(Debug, Default)]
pub struct TickGaps {
    last: Option<u64>,
}

impl TickGaps {
    /// Ticks missing before `tick`; resets on [`flags::RESET`](vibroplant_schemas::flags::RESET)
    /// and when the tick goes back.
    pub fn observe(&mut self, tick: u64, flags: u32) -> u64 {
        let missing = match self.last {
            Some(last) if tick > last + 1 && flags & vibroplant_schemas::flags::RESET == 0 => {
                tick - last - 1
            }
            _ => 0,
        };
        self.last = Some(tick);
        missing
    }

    /// The tick of the newest state observed.
    pub fn last(&self) -> Option<u64> {
        self.last
    }

    /// Forgets the last tick (a new connection).
    pub fn clear(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_missing_ticks_but_not_resets_or_repeats() {
        let mut gaps = TickGaps::default();
        assert_eq!(gaps.observe(0, 0), 0);
        assert_eq!(gaps.observe(1, 0), 0);
        assert_eq!(gaps.observe(4, 0), 2);
        assert_eq!(gaps.observe(4, 0), 0); // paused: the same tick again
        assert_eq!(gaps.observe(0, vibroplant_schemas::flags::RESET), 0);
        assert_eq!(gaps.observe(9, vibroplant_schemas::flags::RESET), 0);
    }
}
