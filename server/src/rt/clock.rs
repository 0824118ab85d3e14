//! The monotonic clock and the strategies for waiting until an absolute deadline.
//!
//! Every time here is nanoseconds on `CLOCK_MONOTONIC`, as a `u64` since an arbitrary
//! origin (boot on Linux). Nothing in this file allocates, so all of it may run inside the
//! 10 kHz loop.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize};

const NS_PER_S: u64 = 1_000_000_000;

/// How far ahead of the deadline [`Timing::Hybrid`] stops sleeping and starts to spin, in ns.
///
/// The margin has to cover the sleep's own lateness (kernel wake-up latency plus the
/// thread's timer slack), or the sleep overshoots the deadline and the spin never runs.
/// Measured on the 2-core development VM (bare timer at 10 kHz, 50 000 ticks, see the
/// ignored test `measure_bare_timer_at_10_khz`): with timer slack 1 ns a plain sleep wakes
/// p50 ≈ 5–7 µs and p99 ≈ 12–30 µs late when the machine is quiet, so 50 µs catches nearly
/// every wake-up and still leaves the core idle half of each 100 µs period. With the OS
/// default slack of 50 µs the sleep alone is ≈ 55 µs late (p50), so hybrid(50 µs) lands
/// ≈ 5 µs late and hybrid(20 µs) ≈ 35 µs late: keep the slack at 1 ns (the
/// [`crate::rt::Knobs`] default; `SCHED_FIFO` threads have no slack).
///
/// The margin must stay below the period: at or above it the loop never sleeps and is a
/// 100 % spin, which RT throttling stalls for ~50 ms a second under `SCHED_FIFO`.
pub const DEFAULT_HYBRID_MARGIN_NS: u64 = 50_000;

/// Now, in ns on `CLOCK_MONOTONIC`: the wire's clock, the one every `*_at_ns` field is
/// stamped with, so the loop's times and the samples' times compare directly.
pub use vibroplant_schemas::monotonic_ns as now_ns;

/// Sleeps until `deadline_ns` (absolute, `CLOCK_MONOTONIC`) with
/// `clock_nanosleep(TIMER_ABSTIME)`, retrying when a signal interrupts the sleep.
///
/// Returns at once if the deadline has passed. The kernel adds the thread's timer slack
/// and its wake-up latency on top; use [`Timing::wait_until`] to get the wake time.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        // u64 ns / 1e9 < 2^35, so both fields fit in any libc time_t / c_long.
        tv_sec: (deadline_ns / NS_PER_S) as libc::time_t,
        tv_nsec: (deadline_ns % NS_PER_S) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid, normalized timespec; with TIMER_ABSTIME the remainder
        // pointer is unused and may be null.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        // clock_nanosleep returns the error number itself instead of setting errno.
        if rc != libc::EINTR {
            debug_assert_eq!(rc, 0, "clock_nanosleep failed with error {rc}");
            return;
        }
    }
}

/// How the loop waits for the next tick's deadline.
///
/// Serialized in lower case: `"sleep"`, `"spin"`, and either the string `"hybrid"`
/// (margin [`DEFAULT_HYBRID_MARGIN_NS`]) or `{ "hybrid": { "margin_ns": 20000 } }`.
///
/// | strategy | lateness | CPU use |
/// |----------|----------|---------|
/// | `Sleep`  | kernel wake-up latency + timer slack | ~0 % |
/// | `Spin`   | clock read granularity (tens of ns) | 100 % of one core |
/// | `Hybrid` | like `Spin` while the wake-up latency stays below the margin | margin / period |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Timing {
    /// Sleep until `deadline − margin_ns`, then spin on the clock until the deadline. A
    /// margin of a whole period or more never sleeps (see [`DEFAULT_HYBRID_MARGIN_NS`]).
    Hybrid {
        /// Lead time of the spin phase, in ns.
        margin_ns: u64,
    },
    /// Sleep until the deadline with `clock_nanosleep(TIMER_ABSTIME)`.
    Sleep,
    /// Busy-wait on `clock_gettime` until the deadline.
    Spin,
}

impl Timing {
    /// The names accepted by [`FromStr`] and serde.
    pub const NAMES: [&'static str; 3] = ["hybrid", "sleep", "spin"];

    /// Waits until `deadline_ns` (absolute, `CLOCK_MONOTONIC`) and returns the wake time.
    ///
    /// The wake time is never before the deadline. A deadline in the past returns at once.
    #[inline]
    pub fn wait_until(&self, deadline_ns: u64) -> u64 {
        self.wait_until_with(deadline_ns, || {})
    }

    /// [`wait_until`](Self::wait_until), with `idle` run once inside the wait, as late
    /// as the wait can afford it: `Hybrid` after the sleep, before the spin phase
    /// (so work that appeared while sleeping is done in the margin, not in the tick);
    /// `Sleep` and `Spin` at the start of the wait. The loop connects new iceoryx2 peers
    /// there ([`crate::serve`]'s `LoopPorts::update_connections`).
    #[inline]
    pub fn wait_until_with(&self, deadline_ns: u64, idle: impl FnOnce()) -> u64 {
        match *self {
            Timing::Hybrid { margin_ns } => {
                let sleep_until = deadline_ns.saturating_sub(margin_ns);
                if now_ns() < sleep_until {
                    sleep_until_ns(sleep_until);
                }
                idle();
                spin_until(deadline_ns)
            }
            Timing::Sleep => {
                idle();
                loop {
                    sleep_until_ns(deadline_ns);
                    let wake_ns = now_ns();
                    if wake_ns >= deadline_ns {
                        return wake_ns;
                    }
                }
            }
            Timing::Spin => {
                idle();
                spin_until(deadline_ns)
            }
        }
    }

    /// The lower-case name: `"hybrid"`, `"sleep"` or `"spin"`.
    pub fn name(&self) -> &'static str {
        match self {
            Timing::Hybrid { .. } => "hybrid",
            Timing::Sleep => "sleep",
            Timing::Spin => "spin",
        }
    }
}

impl Default for Timing {
    /// `Hybrid` with [`DEFAULT_HYBRID_MARGIN_NS`].
    fn default() -> Self {
        Timing::Hybrid {
            margin_ns: DEFAULT_HYBRID_MARGIN_NS,
        }
    }
}

#[inline]
fn spin_until(deadline_ns: u64) -> u64 {
    loop {
        let now = now_ns();
        if now >= deadline_ns {
            return now;
        }
        std::hint::spin_loop();
    }
}

impl fmt::Display for Timing {
    /// The name, with the margin for `Hybrid`: `hybrid(margin 50000 ns)`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Timing::Hybrid { margin_ns } => write!(f, "hybrid(margin {margin_ns} ns)"),
            other => f.write_str(other.name()),
        }
    }
}

/// A timing strategy name that is not one of [`Timing::NAMES`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown timing strategy {input:?}: expected one of \"hybrid\", \"sleep\", \"spin\"")]
pub struct ParseTimingError {
    /// The rejected input.
    pub input: String,
}

impl FromStr for Timing {
    type Err = ParseTimingError;

    /// Parses `hybrid` (with [`DEFAULT_HYBRID_MARGIN_NS`]), `sleep` or `spin`, ignoring
    /// ASCII case and surrounding whitespace.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let name = s.trim();
        if name.eq_ignore_ascii_case("hybrid") {
            Ok(Timing::default())
        } else if name.eq_ignore_ascii_case("sleep") {
            Ok(Timing::Sleep)
        } else if name.eq_ignore_ascii_case("spin") {
            Ok(Timing::Spin)
        } else {
            Err(ParseTimingError {
                input: s.to_owned(),
            })
        }
    }
}

impl<'de> Deserialize<'de> for Timing {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        /// The externally tagged form that `Serialize` writes.
        #[derive(Deserialize)]
        #[serde(rename_all = "lowercase", deny_unknown_fields)]
        enum Tagged {
            Hybrid { margin_ns: u64 },
            Sleep,
            Spin,
        }

        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Repr {
            Name(String),
            Tagged(Tagged),
        }

        match Repr::deserialize(deserializer)? {
            Repr::Name(name) => name.parse().map_err(serde::de::Error::custom),
            Repr::Tagged(Tagged::Hybrid { margin_ns }) => Ok(Timing::Hybrid { margin_ns }),
            Repr::Tagged(Tagged::Sleep) => Ok(Timing::Sleep),
            Repr::Tagged(Tagged::Spin) => Ok(Timing::Spin),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD_NS: u64 = 100_000;
    const ITERATIONS: u64 = 300;

    /// Waits on an absolute 100 µs grid; only the lower bound is a contract (the machine is
    /// shared, so no upper bound is asserted).
    fn assert_never_early(timing: Timing) {
        let start = now_ns();
        for k in 1..=ITERATIONS {
            let deadline = start + k * PERIOD_NS;
            let wake = timing.wait_until(deadline);
            assert!(
                wake >= deadline,
                "{timing}: woke {} ns early at tick {k}",
                deadline - wake
            );
            assert!(now_ns() >= wake, "{timing}: clock went backwards");
        }
    }

    #[test]
    fn hybrid_never_wakes_before_the_deadline() {
        assert_never_early(Timing::default());
        assert_never_early(Timing::Hybrid { margin_ns: 20_000 });
    }

    #[test]
    fn hybrid_with_margin_larger_than_period_never_wakes_early() {
        assert_never_early(Timing::Hybrid {
            margin_ns: 10 * PERIOD_NS,
        });
    }

    #[test]
    fn sleep_never_wakes_before_the_deadline() {
        assert_never_early(Timing::Sleep);
    }

    #[test]
    fn spin_never_wakes_before_the_deadline() {
        assert_never_early(Timing::Spin);
    }

    #[test]
    fn past_deadline_returns_at_once_with_a_later_wake_time() {
        for timing in [Timing::default(), Timing::Sleep, Timing::Spin] {
            let deadline = now_ns();
            assert!(timing.wait_until(deadline) >= deadline);
            assert!(timing.wait_until(0) > 0);
        }
        sleep_until_ns(0);
    }

    #[test]
    fn now_is_monotonic() {
        let mut last = now_ns();
        for _ in 0..10_000 {
            let now = now_ns();
            assert!(now >= last);
            last = now;
        }
    }

    #[test]
    fn from_str_accepts_the_three_names() {
        assert_eq!("hybrid".parse(), Ok(Timing::default()));
        assert_eq!("sleep".parse(), Ok(Timing::Sleep));
        assert_eq!(" Spin ".parse(), Ok(Timing::Spin));
    }

    #[test]
    fn from_str_error_lists_valid_values() {
        for bad in ["", "busy", "hybrid:20", "sleeps"] {
            let err = bad.parse::<Timing>().unwrap_err();
            assert_eq!(err.input, bad);
            let msg = err.to_string();
            for name in Timing::NAMES {
                assert!(msg.contains(name), "{msg:?} does not list {name:?}");
            }
        }
    }

    #[test]
    fn serde_round_trips_in_lower_case() {
        for (timing, json) in [
            (Timing::Sleep, r#""sleep""#),
            (Timing::Spin, r#""spin""#),
            (
                Timing::Hybrid { margin_ns: 20_000 },
                r#"{"hybrid":{"margin_ns":20000}}"#,
            ),
        ] {
            assert_eq!(serde_json::to_string(&timing).unwrap(), json);
            assert_eq!(serde_json::from_str::<Timing>(json).unwrap(), timing);
        }
    }

    #[test]
    fn serde_accepts_bare_hybrid_with_default_margin() {
        let timing: Timing = serde_json::from_str(r#""hybrid""#).unwrap();
        assert_eq!(timing, Timing::default());
    }

    #[test]
    fn serde_rejects_unknown_names() {
        assert!(serde_json::from_str::<Timing>(r#""busy""#).is_err());
        assert!(serde_json::from_str::<Timing>(r#"{"hybrid":{"margin":1}}"#).is_err());
    }
}
