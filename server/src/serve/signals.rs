//! SIGINT and SIGTERM: ask the server to stop at the next tick boundary.
//!
//! The handler only touches atomics and the monotonic clock (async-signal-safe); the
//! loop polls the stop flag once per tick and every waiting thread polls it at least
//! every few ms. A second signal within [`GRACE_NS`] of the first is the same request —
//! GNU `timeout -s INT` and any tool that signals a process group deliver two at once —
//! and is ignored. A second signal after that is a hard stop (`_exit(130)`) for a server
//! that hangs: the recording then ends at its last complete row (rows are written
//! whole), and the next server on the prefix removes the shared memory left behind.
//!
//! SIGXFSZ is ignored, so a recording that outgrows `RLIMIT_FSIZE` fails its write
//! (reported, counted) instead of killing the server.

use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};

/// Signals within this long after the first one repeat it, ns.
pub(crate) const GRACE_NS: u64 = 1_000_000_000;

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);
/// When the first signal arrived (`CLOCK_MONOTONIC`, ns); 0: none yet.
static FIRST_NS: AtomicU64 = AtomicU64::new(0);

extern "C" fn on_signal(signal: libc::c_int) {
    let now = vibroplant_schemas::monotonic_ns().max(1);
    match FIRST_NS.compare_exchange(0, now, Ordering::AcqRel, Ordering::Acquire) {
        Ok(_) => {
            SIGNAL.store(signal, Ordering::Relaxed);
            STOP.store(true, Ordering::Release);
        }
        Err(first) if now.saturating_sub(first) < GRACE_NS => {}
        // SAFETY: _exit is async-signal-safe; nothing is unwound or flushed.
        Err(_) => unsafe { libc::_exit(128 + signal) },
    }
}

/// Installs the handler for SIGINT and SIGTERM, and ignores SIGXFSZ (once per process;
/// later calls reinstall them).
pub(crate) fn install() -> std::io::Result<()> {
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
    // SAFETY: setting a signal's disposition to SIG_IGN has no preconditions.
    if unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) } == libc::SIG_ERR {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Clears an earlier stop request, for a new run in the same process.
pub(crate) fn reset() {
    STOP.store(false, Ordering::Release);
    SIGNAL.store(0, Ordering::Relaxed);
    FIRST_NS.store(0, Ordering::Release);
}

/// Whether a stop was requested (by a signal or [`request_stop`]).
#[inline]
pub(crate) fn stop_requested() -> bool {
    STOP.load(Ordering::Acquire)
}

/// Asks every thread to stop, as a signal would (end of `--duration`, fatal errors).
pub(crate) fn request_stop() {
    STOP.store(true, Ordering::Release);
}

/// The name of the signal that stopped the server, if one did.
pub(crate) fn received() -> Option<&'static str> {
    match SIGNAL.load(Ordering::Relaxed) {
        libc::SIGINT => Some("SIGINT"),
        libc::SIGTERM => Some("SIGTERM"),
        _ => None,
    }
}
