//! `CLOCK_MONOTONIC` in ns: the clock of every `*_at_ns` field.
//!
//! It lives here, beside the fields it stamps, so the server, the client and
//! every tool read one clock the same way.

/// Now on `CLOCK_MONOTONIC`, ns: the clock of `ForceCommand::sent_at_ns`,
/// `PlantState::published_at_ns` and friends, comparable across processes
/// of one host. Never allocates, so it may run inside the 10 kHz loop.
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux,
    // so the call cannot fail.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) failed");
    // The monotonic clock never goes negative, so the casts are lossless.
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_ns_never_goes_back() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0);
        assert!(b >= a);
    }
}
