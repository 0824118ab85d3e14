//! SIGINT and SIGTERM → a stop flag, for every vibroplant process (the server,
//! the drives, the monitor, the bridge): each polls [`stop_requested`] in its loop
//! and ends at its next boundary (a tick, a state, a poll).
//!
//! The handler only touches atomics and the monotonic clock (async-signal-safe).
//! A second signal within [`GRACE_NS`] of the first is the same request — GNU
//! `timeout -s INT` and any tool that signals a process group deliver two at once —
//! and is ignored. A later one is ignored too ([`Repeat::Ignore`]) or ends the process
//! at once with `_exit(128 + signal)` ([`Repeat::Exit`]: the server, so a server that
//! hangs can still be stopped).
//!
//! ```
//! use vibroplant_ipc::signals::{self, Repeat};
//!
//! signals::install(Repeat::Ignore).unwrap();
//! assert!(!signals::stop_requested());
//! signals::request_stop();
//! assert!(signals::stop_requested());
//! assert_eq!(signals::received(), None);
//! signals::reset();
//! ```

use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};

/// Signals within this long after the first one repeat it, ns.
pub const GRACE_NS: u64 = 1_000_000_000;

/// What a signal more than [`GRACE_NS`] after the first one does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Repeat {
    /// Nothing: the first request stands.
    Ignore,
    /// Ends the process at once (`_exit(128 + signal)`: nothing is unwound or flushed).
    Exit,
}

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);
/// When the first signal arrived (`CLOCK_MONOTONIC`, ns); 0: none yet.
static FIRST_NS: AtomicU64 = AtomicU64::new(0);
/// [`Repeat::Exit`] was installed.
static REPEAT_EXITS: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(signal: libc::c_int) {
    let now = vibroplant_schemas::monotonic_ns().max(1);
    match FIRST_NS.compare_exchange(0, now, Ordering::AcqRel, Ordering::Acquire) {
        Ok(_) => {
            SIGNAL.store(signal, Ordering::Relaxed);
            STOP.store(true, Ordering::Release);
        }
        Err(first)
            if !REPEAT_EXITS.load(Ordering::Relaxed) || now.saturating_sub(first) < GRACE_NS => {}
        // SAFETY: _exit is async-signal-safe; nothing is unwound or flushed.
        Err(_) => unsafe { libc::_exit(128 + signal) },
    }
}

/// Installs the handler for SIGINT and SIGTERM (`SA_RESTART`: interrupted system
/// calls resume); `repeat` says what a later signal does. Once per process; later
/// calls reinstall it.
pub fn install(repeat: Repeat) -> std::io::Result<()> {
    REPEAT_EXITS.store(repeat == Repeat::Exit, Ordering::Relaxed);
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction is a valid "no flags, empty mask" value; the handler
        // is an `extern "C" fn(c_int)` that only touches atomics, clock_gettime and
        // _exit (all async-signal-safe).
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            action.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            if libc::sigaction(signal, &action, std::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
    }
    Ok(())
}

/// Clears an earlier stop request, for a new run in the same process.
pub fn reset() {
    STOP.store(false, Ordering::Release);
    SIGNAL.store(0, Ordering::Relaxed);
    FIRST_NS.store(0, Ordering::Release);
}

/// Whether a stop was requested (by a signal or [`request_stop`]).
#[inline]
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Acquire)
}

/// Asks every thread to stop, as a signal would (the end of a run, fatal errors).
pub fn request_stop() {
    STOP.store(true, Ordering::Release);
}

/// The name of the signal that asked to stop, if one did.
pub fn received() -> Option<&'static str> {
    match SIGNAL.load(Ordering::Relaxed) {
        libc::SIGINT => Some("SIGINT"),
        libc::SIGTERM => Some("SIGTERM"),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One test, so no other test of this binary races for the process's flag.
    #[test]
    fn a_signal_sets_the_flag_names_itself_and_a_repeat_is_ignored() {
        install(Repeat::Ignore).unwrap();
        reset();
        assert!(!stop_requested());
        // SAFETY: raise(3) delivers to this thread; the handler is installed.
        assert_eq!(unsafe { libc::raise(libc::SIGTERM) }, 0);
        assert!(stop_requested());
        assert_eq!(received(), Some("SIGTERM"));
        // The same request again (within the grace, and after it: Ignore).
        FIRST_NS.store(1, Ordering::Release);
        // SAFETY: as above.
        assert_eq!(unsafe { libc::raise(libc::SIGINT) }, 0);
        assert_eq!(received(), Some("SIGTERM"));
        reset();
        assert!(!stop_requested());
        assert_eq!(received(), None);
        request_stop();
        assert!(stop_requested());
        assert_eq!(received(), None);
        reset();
    }
}
