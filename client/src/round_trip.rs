//! [`RoundTrip`]: command → state latency of one controller, from the echo
//! of its command in every [`PlantState`].

use hdrhistogram::Histogram;
use vibroplant_schemas::{PlantState, monotonic_ns};

use vibroplant_ipc::{LatencySummary, new_histogram};

/// Records command → state latency: the time from sending a
/// [`ForceCommand`](vibroplant_schemas::ForceCommand) (its `sent_at_ns`) to
/// receiving the first [`PlantState`] that applied it (the state echoes the
/// command's `seq` as `applied_seq` and `sent_at_ns` as `applied_sent_at_ns`).
///
/// Feed it every state you receive; states that echo an already recorded
/// command (zero-order hold: the server applies a command until a newer one
/// arrives) or no command at all are ignored. Recording never allocates:
/// the histogram is [`new_histogram`](crate::new_histogram)'s (1 ns .. 10 s, 3 significant digits,
/// ~190 KiB allocated once in [`RoundTrip::new`]), the server's own.
///
/// ```
/// use vibroplant_client::RoundTrip;
/// use vibroplant_schemas::PlantState;
///
/// let mut latency = RoundTrip::new();
/// let state = PlantState { applied_seq: 1, applied_sent_at_ns: 1_000, ..PlantState::default() };
/// assert_eq!(latency.record_at(&state, 31_000), Some(30_000));
/// assert_eq!(latency.record_at(&state, 41_000), None); // seq 1 already recorded
/// assert_eq!(latency.summary().count, 1);
/// ```
///
/// # Limitations
///
/// Latencies beyond 10 s are recorded as 10 s. A server restart or a second
/// controller on the same prefix restarts or interleaves `applied_seq`;
/// only states whose `applied_seq` differs from the last recorded one count.
#[derive(Debug, Clone)]
pub struct RoundTrip {
    histogram: Histogram<u64>,
    last_seq: u64,
}

impl Default for RoundTrip {
    fn default() -> Self {
        Self::new()
    }
}

impl RoundTrip {
    /// An empty recorder.
    pub fn new() -> Self {
        Self {
            histogram: new_histogram(),
            last_seq: 0,
        }
    }

    /// Records `state` as received now; see [`RoundTrip::record_at`].
    pub fn record(&mut self, state: &PlantState) -> Option<u64> {
        self.record_at(state, monotonic_ns())
    }

    /// Records `state` as received at `received_at_ns` (`CLOCK_MONOTONIC`).
    /// Returns the recorded latency in ns, or `None` when the state applied
    /// no command or the same command as the last recorded state.
    pub fn record_at(&mut self, state: &PlantState, received_at_ns: u64) -> Option<u64> {
        if state.applied_seq == 0 || state.applied_seq == self.last_seq {
            return None;
        }
        self.last_seq = state.applied_seq;
        let latency_ns = received_at_ns.saturating_sub(state.applied_sent_at_ns);
        self.histogram.saturating_record(latency_ns);
        Some(latency_ns)
    }

    /// The percentiles recorded so far.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary::from(&self.histogram)
    }

    /// The underlying histogram (ns), e.g. to merge or to write a `.hgrm`.
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.histogram
    }

    /// Forgets every recorded latency (for per-second status lines).
    pub fn reset(&mut self) {
        self.histogram.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(seq: u64, sent_at_ns: u64) -> PlantState {
        PlantState {
            applied_seq: seq,
            applied_sent_at_ns: sent_at_ns,
            ..PlantState::default()
        }
    }

    #[test]
    fn records_each_command_once() {
        let mut rt = RoundTrip::new();
        assert_eq!(rt.record_at(&state(0, 0), 10), None, "no command applied");
        assert_eq!(rt.record_at(&state(1, 100), 1_100), Some(1_000));
        assert_eq!(rt.record_at(&state(1, 100), 2_100), None, "held command");
        assert_eq!(rt.record_at(&state(2, 200), 2_200), Some(2_000));
        let s = rt.summary();
        assert_eq!(s.count, 2);
        assert_eq!(s.min_ns, 1_000);
        assert!(s.max_ns >= 2_000 && s.max_ns <= 2_002, "{s:?}");
    }

    #[test]
    fn percentiles_match_exact_reference_within_precision() {
        let mut rt = RoundTrip::new();
        let mut exact = Vec::new();
        for seq in 1..=10_000u64 {
            // A spread of latencies from 1 µs to ~10 ms.
            let latency = 1_000 + (seq * seq * 7919) % 10_000_000;
            exact.push(latency);
            rt.record_at(&state(seq, 5), 5 + latency);
        }
        exact.sort_unstable();
        let s = rt.summary();
        for (q, got) in [(0.5, s.p50_ns), (0.99, s.p99_ns)] {
            let want = exact[((q * exact.len() as f64).ceil() as usize).saturating_sub(1)];
            let err = (got as f64 - want as f64).abs() / want as f64;
            assert!(err < 2e-3, "q {q}: got {got}, exact {want}");
        }
    }

    #[test]
    fn empty_summary_is_zero_and_reset_empties() {
        let mut rt = RoundTrip::new();
        assert_eq!(rt.summary(), LatencySummary::default());
        rt.record_at(&state(1, 0), 50);
        rt.reset();
        assert_eq!(rt.summary().count, 0);
    }

    #[test]
    fn clock_going_backwards_records_zero_not_a_huge_value() {
        let mut rt = RoundTrip::new();
        assert_eq!(rt.record_at(&state(1, 1_000), 10), Some(0));
    }
}
