//! SIGINT and SIGTERM: ask the server to stop at the next tick boundary.
//!
//! The handler only stores to an atomic flag (async-signal-safe); the loop polls it
//! once per tick and every waiting thread polls it at least every few ms. It is
//! installed with `SA_RESETHAND`, so a second Ctrl-C kills a server that hangs.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(signal: libc::c_int) {
    SIGNAL.store(signal, Ordering::Relaxed);
    STOP.store(true, Ordering::Release);
}

/// Installs the handler for SIGINT and SIGTERM (once per process; later calls reinstall it).
pub(crate) fn install() -> std::io::Result<()> {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction is a valid "no flags, empty mask" value; the handler
        // is an `extern "C" fn(c_int)` that only touches atomics (async-signal-safe).
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            action.sa_flags = libc::SA_RESETHAND | libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            if libc::sigaction(signal, &action, std::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
    }
    Ok(())
}

/// Clears an earlier stop request, for a new run in the same process.
pub(crate) fn reset() {
    STOP.store(false, Ordering::Release);
    SIGNAL.store(0, Ordering::Relaxed);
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
