//! Real-time pacing: an absolute grid of `CLOCK_MONOTONIC` deadlines, one per period,
//! and what happens after a late wake-up (the overrun policy).
//!
//! Conventions are the bare timer's (cyclictest's): slot n's deadline is
//! `start + n · period`, lateness is `wake − deadline`, a tick that wakes one period or
//! more after its deadline is an overrun, and a late tick never moves the grid.
//!
//! - `catch_up`: the ticks of the slots that passed meanwhile run back to back (each
//!   counted late, each ≥ one period late an overrun), at most `max_catch_up_ticks` of
//!   them; slots beyond are dropped (`missed_ticks`).
//! - `skip`: every slot that passed is dropped (`missed_ticks`), the next tick waits for
//!   the next deadline on the grid; simulated time slips behind wall time.

use crate::config::OverrunPolicy;
use crate::rt::{Timing, now_ns};

/// One wake-up of the real-time loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Wake {
    /// When the wait returned, ns (`CLOCK_MONOTONIC`).
    pub wake_ns: u64,
    /// `wake − deadline` of the slot waited for, ns.
    pub lateness_ns: u64,
    /// The tick started one period or more after its deadline.
    pub overrun: bool,
    /// Slots dropped by the overrun policy at this wake-up.
    pub missed: u64,
}

/// Test hook: extra ns the clock reports at the wake-up of slot `n` (an injected late
/// tick, without real scheduling). Never in a release build.
#[cfg(test)]
pub(crate) type LateSlots = fn(slot: u64) -> u64;

/// The deadline grid and the overrun policy.
#[derive(Debug, Clone)]
pub(crate) struct TickPacer {
    timing: Timing,
    rate_hz: f64,
    period_ns: u64,
    start_ns: u64,
    slot: u64,
    policy: OverrunPolicy,
    max_catch_up_ticks: u64,
    #[cfg(test)]
    pub(crate) late_slots: Option<LateSlots>,
}

impl TickPacer {
    /// A grid of `rate_hz` whose slot 0 is one period from now.
    pub(crate) fn new(
        timing: Timing,
        rate_hz: f64,
        policy: OverrunPolicy,
        max_catch_up_ticks: u64,
    ) -> Self {
        let period_ns = (1e9 / rate_hz).round() as u64;
        Self {
            timing,
            rate_hz,
            period_ns,
            start_ns: now_ns() + period_ns,
            slot: 0,
            policy,
            max_catch_up_ticks,
            #[cfg(test)]
            late_slots: None,
        }
    }

    /// The deadline of slot `n`: exact on the grid even when the period is not a whole
    /// number of ns.
    fn deadline_ns(&self, slot: u64) -> u64 {
        self.start_ns + (slot as f64 * 1e9 / self.rate_hz).round() as u64
    }

    /// Waits for the next slot's deadline (running `idle` once inside the wait, see
    /// [`Timing::wait_until_with`]) and applies the overrun policy.
    #[inline]
    pub(crate) fn wait(&mut self, idle: impl FnOnce()) -> Wake {
        let deadline_ns = self.deadline_ns(self.slot);
        let wake_ns = self.timing.wait_until_with(deadline_ns, idle);
        #[cfg(test)]
        let wake_ns = wake_ns + self.late_slots.map_or(0, |late| late(self.slot));
        let wake = self.account(deadline_ns, wake_ns);
        self.slot += 1 + wake.missed;
        wake
    }

    /// Lateness, overrun and the slots to drop for a wake-up at `wake_ns`.
    fn account(&self, deadline_ns: u64, wake_ns: u64) -> Wake {
        let lateness_ns = wake_ns.saturating_sub(deadline_ns);
        let overrun = lateness_ns >= self.period_ns;
        // Slots after this one whose deadline has passed too.
        let behind = lateness_ns / self.period_ns;
        let missed = match self.policy {
            OverrunPolicy::Skip => behind,
            OverrunPolicy::CatchUp => behind.saturating_sub(self.max_catch_up_ticks),
        };
        Wake {
            wake_ns,
            lateness_ns,
            overrun,
            missed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pacer(policy: OverrunPolicy, max_catch_up_ticks: u64) -> TickPacer {
        let mut p = TickPacer::new(Timing::Spin, 10_000.0, policy, max_catch_up_ticks);
        p.start_ns = 1_000_000;
        p
    }

    /// Feeds made-up wake times for consecutive waits; returns the wakes.
    fn run(p: &mut TickPacer, wakes: &[u64]) -> Vec<(u64, bool, u64)> {
        wakes
            .iter()
            .map(|&wake_ns| {
                let deadline = p.deadline_ns(p.slot);
                let w = p.account(deadline, wake_ns.max(deadline));
                p.slot += 1 + w.missed;
                (w.lateness_ns, w.overrun, w.missed)
            })
            .collect()
    }

    #[test]
    fn catch_up_runs_missed_slots_back_to_back_up_to_the_bound() {
        let mut p = pacer(OverrunPolicy::CatchUp, 2);
        // Slot 0 on time; slot 1 (deadline 1.1 ms) wakes 450 µs late: slots 2..=5 are
        // due too; two are caught up, two dropped.
        let got = run(
            &mut p,
            &[1_000_000, 1_550_000, 1_550_100, 1_550_200, 1_650_000],
        );
        assert_eq!(
            got,
            [
                (0, false, 0),
                (450_000, true, 2),
                // slot 4 (deadline 1.4 ms) and 5 (1.5 ms) run back to back
                (150_100, true, 0),
                (50_200, false, 0),
                // slot 6, deadline 1.6 ms
                (50_000, false, 0),
            ]
        );
    }

    #[test]
    fn skip_drops_every_passed_slot_and_the_grid_holds() {
        let mut p = pacer(OverrunPolicy::Skip, 100);
        let got = run(&mut p, &[1_000_000, 1_350_000, 1_400_000]);
        // Slot 1 woke 250 µs late: slots 2 and 3 are dropped; the next is slot 4.
        assert_eq!(got, [(0, false, 0), (250_000, true, 2), (0, false, 0)]);
    }

    #[test]
    fn exactly_one_period_late_is_an_overrun() {
        let mut p = pacer(OverrunPolicy::CatchUp, 100);
        assert_eq!(run(&mut p, &[1_100_000]), [(100_000, true, 0)]);
    }

    #[test]
    fn deadlines_stay_on_the_grid_for_periods_of_fractional_ns() {
        let p = TickPacer::new(Timing::Spin, 3_000.0, OverrunPolicy::CatchUp, 1);
        assert_eq!(p.deadline_ns(3_000) - p.deadline_ns(0), 1_000_000_000);
    }
}
