//! Blocking wake-ups of the expose bridge's iceoryx2 thread: an `eventfd`
//! zenoh's callbacks write after each hand-over, and `poll(2)` on it together
//! with the server's `state_event` listener, so the thread sleeps in the
//! kernel until a command or a state is there instead of spinning (yielding)
//! on a shared core.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::time::Duration;

/// An `eventfd` (non-blocking, close-on-exec): any thread may [`Waker::wake`],
/// the owner [`Waker::drain`]s it after `poll` reported it readable.
#[derive(Debug)]
pub struct Waker {
    fd: OwnedFd,
}

impl Waker {
    /// A fresh counter at 0.
    pub fn new() -> io::Result<Self> {
        // SAFETY: plain system call; the result is checked before use.
        let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `fd` is a new descriptor owned by nobody else.
        Ok(Self {
            fd: unsafe { OwnedFd::from_raw_fd(fd) },
        })
    }

    /// Makes the descriptor readable (thread-safe, never blocks: a counter at
    /// its maximum is already readable).
    pub fn wake(&self) {
        let one: u64 = 1;
        // SAFETY: writes 8 bytes from a live `u64` to our descriptor.
        let _ = unsafe {
            libc::write(
                self.fd.as_raw_fd(),
                (&one as *const u64).cast::<libc::c_void>(),
                size_of::<u64>(),
            )
        };
    }

    /// Resets the counter (call before draining the queues it stands for).
    pub fn drain(&self) {
        let mut count: u64 = 0;
        // SAFETY: reads at most 8 bytes into a live `u64`; EAGAIN when already 0.
        let _ = unsafe {
            libc::read(
                self.fd.as_raw_fd(),
                (&mut count as *mut u64).cast::<libc::c_void>(),
                size_of::<u64>(),
            )
        };
    }

    /// The descriptor, for [`wait_readable`].
    pub fn raw_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }
}

/// Blocks until one of `fds` is readable or `timeout` passes (`EINTR`, e.g.
/// SIGTERM, ends the wait early). Returns whether any was readable.
pub fn wait_readable(fds: &[RawFd], timeout: Duration) -> bool {
    let mut polled: [libc::pollfd; 4] = [libc::pollfd {
        fd: -1,
        events: 0,
        revents: 0,
    }; 4];
    let n = fds.len().min(polled.len());
    for (slot, &fd) in polled.iter_mut().zip(&fds[..n]) {
        slot.fd = fd;
        slot.events = libc::POLLIN;
    }
    let ms = timeout.as_micros().div_ceil(1000).min(i32::MAX as u128) as libc::c_int;
    // SAFETY: `polled[..n]` are initialized `pollfd`s owned by this frame.
    let ready = unsafe { libc::poll(polled.as_mut_ptr(), n as libc::nfds_t, ms) };
    ready > 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wake_makes_the_fd_readable_until_drained() {
        let waker = Waker::new().unwrap();
        assert!(!wait_readable(&[waker.raw_fd()], Duration::ZERO));
        let remote = std::sync::Arc::new(waker);
        let other = remote.clone();
        std::thread::spawn(move || other.wake()).join().unwrap();
        assert!(wait_readable(&[remote.raw_fd()], Duration::from_secs(5)));
        remote.drain();
        assert!(!wait_readable(&[remote.raw_fd()], Duration::ZERO));
    }
}
