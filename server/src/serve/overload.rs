//! The overload check (Simulink Real-Time's "maximum overloads", NASA Trick's
//! `rt_max_overrun_cnt`): more than `server.max_overruns` overruns within
//! `server.overrun_window_s` is an overload, and `server.on_overload` says what follows.
//!
//! The window slides in [`SLICES`] slices of `overrun_window_s / 64`, so it is exact to
//! one slice; the counts are a fixed array, so the check never allocates, and ticks
//! without an overrun cost one branch. After an overload the count starts again from
//! zero: `continue` logs one line per overload, not one per overrun.

use crate::config::OverloadPolicy;

/// Slices of the sliding window.
pub(crate) const SLICES: usize = 64;

/// The overload settings of the loop (from `[server]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct OverloadSetup {
    pub max_overruns: u64,
    pub window_ns: u64,
    pub policy: OverloadPolicy,
}

/// An overload: `overruns` within the window ending at the overrun of `tick`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Overload {
    pub tick: u64,
    pub overruns: u64,
}

/// Overruns per slice over the last window.
#[derive(Debug, Clone)]
pub(crate) struct OverloadWatch {
    max_overruns: u64,
    slice_ns: u64,
    counts: [u64; SLICES],
    /// The absolute slice (`t / slice_ns`) of the newest count.
    newest: u64,
    total: u64,
}

impl OverloadWatch {
    pub(crate) fn new(setup: &OverloadSetup) -> Self {
        Self {
            max_overruns: setup.max_overruns,
            slice_ns: (setup.window_ns / SLICES as u64).max(1),
            counts: [0; SLICES],
            newest: 0,
            total: 0,
        }
    }

    /// Counts an overrun of `tick` at `now_ns`; `Some` when it makes an overload (the
    /// window then starts again empty).
    #[inline]
    pub(crate) fn overrun(&mut self, tick: u64, now_ns: u64) -> Option<Overload> {
        let slice = now_ns / self.slice_ns;
        if slice > self.newest {
            // Slices that slid out of the window since the newest count.
            let stale = (slice - self.newest).min(SLICES as u64);
            for k in 1..=stale {
                let i = ((self.newest + k) % SLICES as u64) as usize;
                self.total -= self.counts[i];
                self.counts[i] = 0;
            }
            self.newest = slice;
        }
        self.counts[(slice % SLICES as u64) as usize] += 1;
        self.total += 1;
        if self.total <= self.max_overruns {
            return None;
        }
        let overruns = self.total;
        self.counts = [0; SLICES];
        self.total = 0;
        Some(Overload { tick, overruns })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn watch(max_overruns: u64) -> OverloadWatch {
        OverloadWatch::new(&OverloadSetup {
            max_overruns,
            window_ns: 64_000,
            policy: OverloadPolicy::Continue,
        })
    }

    #[test]
    fn more_than_max_overruns_within_the_window_is_an_overload_then_it_rearms() {
        let mut w = watch(3);
        assert_eq!(w.overrun(1, 1_000_000), None);
        assert_eq!(w.overrun(2, 1_010_000), None);
        assert_eq!(w.overrun(3, 1_020_000), None);
        assert_eq!(
            w.overrun(4, 1_030_000),
            Some(Overload {
                tick: 4,
                overruns: 4
            })
        );
        // Counting starts again.
        for tick in 5..8 {
            assert_eq!(w.overrun(tick, 1_040_000 + tick), None);
        }
        assert!(w.overrun(8, 1_050_000).is_some());
    }

    #[test]
    fn overruns_further_apart_than_the_window_never_add_up() {
        let mut w = watch(3);
        for k in 0..100 {
            // One overrun every 30 µs: at most three in any 64 µs window.
            assert_eq!(w.overrun(k, 1_000_000 + k * 30_000), None, "{k}");
        }
    }

    #[test]
    fn a_long_quiet_spell_empties_the_window() {
        let mut w = watch(1);
        assert_eq!(w.overrun(1, 5_000), None);
        assert_eq!(w.overrun(2, 10_000_000), None);
        assert!(w.overrun(3, 10_001_000).is_some());
    }

    #[test]
    fn max_overruns_zero_makes_every_overrun_an_overload() {
        let mut w = watch(0);
        assert!(w.overrun(1, 1).is_some());
        assert!(w.overrun(2, 2).is_some());
    }
}
