//! The bare timer loop: the same wait as the server's loop, with no work in between. Its
//! lateness is the floor that the server's own lateness is compared to.
//!
//! Conventions are cyclictest's: deadlines lie on an absolute grid (`start + k · period`),
//! lateness is `wake − deadline`, and a late tick does not move the grid. After a stall the
//! loop catches up by running the missed ticks back to back (each counted late, the ones at
//! least one period late as overruns) instead of skipping them.

use hdrhistogram::Histogram;

use super::clock::{Timing, now_ns};
use super::knobs::{KnobReport, Knobs};
use crate::histogram::new_histogram;

/// What one bare timer run measured. Histograms hold ns (see
/// [`crate::histogram::new_histogram`]) and cover only the ticks after the grace period.
#[derive(Debug)]
pub struct BareTimerResult {
    /// The tick period, in ns.
    pub period_ns: u64,
    /// Ticks run, grace period included.
    pub ticks: u64,
    /// Leading ticks left out of the statistics.
    pub grace_ticks: u64,
    /// The wait strategy.
    pub timing: Timing,
    /// What each requested knob did.
    pub knobs: Vec<KnobReport>,
    /// `wake − deadline` per tick, in ns; `ticks − grace_ticks` samples.
    pub lateness: Histogram<u64>,
    /// Wake-to-wake interval, in ns; one sample per measured tick that has a previous tick
    /// (`ticks − grace_ticks`, one fewer when `grace_ticks` is 0).
    pub period: Histogram<u64>,
    /// Measured ticks that woke at least one period after their deadline.
    pub overruns: u64,
}

/// Runs `ticks` ticks of `period_ns` with `timing` on a new thread with `knobs` applied,
/// and measures lateness, wake-to-wake period and overruns, leaving the first `grace_ticks`
/// ticks out (page faults, cache and frequency warm-up).
///
/// The thread's knobs (CPU pin, `SCHED_FIFO`, timer slack) end with it; `mlockall` stays
/// for the process. The loop itself does not allocate.
///
/// # Panics
/// If `period_ns` is 0, or the measuring thread cannot be spawned.
pub fn run_bare_timer(
    period_ns: u64,
    ticks: u64,
    grace_ticks: u64,
    timing: Timing,
    knobs: &Knobs,
) -> BareTimerResult {
    assert!(period_ns > 0, "the bare timer needs a period above 0 ns");
    let knobs = knobs.clone();
    std::thread::Builder::new()
        .name("vp-bare-timer".to_owned())
        .spawn(move || {
            let (guard, reports) = knobs.apply();
            let mut stats = TickStats::new(period_ns, grace_ticks);
            let start_ns = now_ns();
            for tick in 1..=ticks {
                let deadline_ns = start_ns + tick * period_ns;
                let wake_ns = timing.wait_until(deadline_ns);
                stats.record(deadline_ns, wake_ns);
            }
            drop(guard);
            BareTimerResult {
                period_ns,
                ticks,
                grace_ticks,
                timing,
                knobs: reports,
                lateness: stats.lateness,
                period: stats.period,
                overruns: stats.overruns,
            }
        })
        .expect("spawn the bare timer thread")
        .join()
        .expect("the bare timer thread panicked")
}

/// Per-tick bookkeeping, apart from the clock so it can be tested with made-up times.
struct TickStats {
    period_ns: u64,
    grace_ticks: u64,
    ticks_seen: u64,
    last_wake_ns: Option<u64>,
    lateness: Histogram<u64>,
    period: Histogram<u64>,
    overruns: u64,
}

impl TickStats {
    fn new(period_ns: u64, grace_ticks: u64) -> Self {
        TickStats {
            period_ns,
            grace_ticks,
            ticks_seen: 0,
            last_wake_ns: None,
            lateness: new_histogram(),
            period: new_histogram(),
            overruns: 0,
        }
    }

    #[inline]
    fn record(&mut self, deadline_ns: u64, wake_ns: u64) {
        self.ticks_seen += 1;
        let last_wake_ns = self.last_wake_ns.replace(wake_ns);
        if self.ticks_seen <= self.grace_ticks {
            return;
        }
        let lateness_ns = wake_ns.saturating_sub(deadline_ns);
        self.lateness.saturating_record(lateness_ns);
        if lateness_ns >= self.period_ns {
            self.overruns += 1;
        }
        if let Some(last_wake_ns) = last_wake_ns {
            self.period
                .saturating_record(wake_ns.saturating_sub(last_wake_ns));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::histogram::{LatencySummary, format_summary_line};

    #[test]
    fn bare_timer_measures_ticks_after_the_grace_period() {
        for timing in [Timing::default(), Timing::Sleep, Timing::Spin] {
            let result = run_bare_timer(100_000, 300, 20, timing, &Knobs::default());
            assert_eq!(result.lateness.len(), 280, "{timing}");
            assert_eq!(result.period.len(), 280, "{timing}");
            assert!(result.overruns <= 280);
            assert_eq!(result.knobs.len(), 1);
            println!(
                "{}",
                format_summary_line(&timing.to_string(), &LatencySummary::from(&result.lateness))
            );
        }
    }

    #[test]
    fn bare_timer_without_grace_has_one_period_sample_fewer() {
        let result = run_bare_timer(100_000, 50, 0, Timing::Sleep, &Knobs::none());
        assert_eq!(result.lateness.len(), 50);
        assert_eq!(result.period.len(), 49);
        assert!(result.knobs.is_empty());
    }

    #[test]
    fn grace_longer_than_the_run_measures_nothing() {
        let result = run_bare_timer(100_000, 10, 20, Timing::Spin, &Knobs::none());
        assert!(result.lateness.is_empty());
        assert!(result.period.is_empty());
        assert_eq!(result.overruns, 0);
    }

    #[test]
    fn overrun_is_a_tick_at_least_one_period_late_and_the_grid_holds() {
        let mut stats = TickStats::new(100, 1);
        // (deadline, wake): a 450 ns stall at tick 2, caught up back to back on the grid.
        let ticks = [
            (100, 100), // grace: not measured
            (200, 650), // 450 late: overrun
            (300, 651), // 351: overrun
            (400, 652), // 252: overrun
            (500, 653), // 153: overrun
            (600, 654), // 54: late, not an overrun
            (700, 799), // 99: not an overrun
            (800, 900), // exactly one period: overrun
        ];
        for (deadline_ns, wake_ns) in ticks {
            stats.record(deadline_ns, wake_ns);
        }
        assert_eq!(stats.lateness.len(), 7);
        assert_eq!(stats.overruns, 5);
        assert_eq!(stats.lateness.max(), 450);
        assert_eq!(stats.lateness.min(), 54);
        assert_eq!(stats.period.len(), 7);
        assert_eq!(stats.period.max(), 550);
        assert_eq!(stats.period.count_at(1), 4);
    }

    /// The measurement behind [`crate::rt::DEFAULT_HYBRID_MARGIN_NS`]: 10 kHz, 50 000
    /// measured ticks per row. Run in release on a quiet machine:
    /// `cargo test --release -p vibroplant-server --lib rt::bare_timer -- --ignored --nocapture`
    #[test]
    #[ignore = "measurement, ~2 min: run with --ignored --nocapture"]
    fn measure_bare_timer_at_10_khz() {
        const PERIOD_NS: u64 = 100_000;
        const GRACE_TICKS: u64 = 1_000;
        const TICKS: u64 = GRACE_TICKS + 50_000;
        let knob_sets = [
            ("os defaults", Knobs::none()),
            ("slack 1 ns", Knobs::default()),
            (
                "dma 0",
                Knobs {
                    cpu_dma_latency: true,
                    ..Knobs::none()
                },
            ),
            (
                "slack+dma",
                Knobs {
                    cpu_dma_latency: true,
                    ..Knobs::default()
                },
            ),
            ("all (cpu1 fifo80)", Knobs::all(1, 80)),
        ];
        let timings = [
            Timing::Hybrid { margin_ns: 20_000 },
            Timing::Hybrid { margin_ns: 50_000 },
            Timing::Hybrid { margin_ns: 100_000 },
            Timing::Sleep,
            Timing::Spin,
        ];
        let us = |ns: u64| ns as f64 / 1_000.0;
        let load = || std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
        println!("load average before: {}", load().trim());
        println!(
            "{:<24} {:<18} {:>8} {:>8} {:>8} {:>9} {:>8}",
            "timing", "knobs", "p50 µs", "p99 µs", "p99.9 µs", "max µs", "overruns"
        );
        for (knobs_name, knobs) in &knob_sets {
            for timing in timings {
                let result = run_bare_timer(PERIOD_NS, TICKS, GRACE_TICKS, timing, knobs);
                let late = LatencySummary::from(&result.lateness);
                println!(
                    "{:<24} {:<18} {:>8.1} {:>8.1} {:>8.1} {:>9.1} {:>8}",
                    timing.to_string(),
                    knobs_name,
                    us(late.p50_ns),
                    us(late.p99_ns),
                    us(late.p999_ns),
                    us(late.max_ns),
                    result.overruns
                );
                for report in result.knobs.iter().filter(|r| !r.applied) {
                    println!("    not applied: {}: {}", report.knob, report.detail);
                }
            }
        }
        println!("load average after: {}", load().trim());
    }
}
