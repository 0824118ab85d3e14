//! CPU placement of ping-pong pairs: the measuring thread on [`MEASURER_CPU`], the peer (or
//! the server's loop thread, `server.cpu`) on [`PEER_CPU`].
//!
//! On two cores, an unpinned pair is often placed on one CPU by the scheduler's wake-affine
//! heuristic; a side that spins then keeps the other from running until it sleeps or its
//! time slice ends. Pinning the two sides apart is what a HIL rig does, and it makes the
//! floor and the rows above it comparable. The `lockstep_unpinned_rtt_ns` row keeps the
//! unpinned case in view.

use std::io;

/// The CPU of the measuring (controller) thread.
pub const MEASURER_CPU: usize = 0;
/// The CPU of the peer process or of the server's loop thread.
pub const PEER_CPU: usize = 1;
/// Env variable telling a peer process which CPU to pin itself to.
pub const PEER_CPU_ENV: &str = "VIBROPLANT_BENCH_PEER_CPU";

/// Whether both CPUs are in this process's allowed set.
pub fn can_pin_pairs() -> bool {
    current_mask().is_ok_and(|mask| {
        // SAFETY: CPU_ISSET only reads the set; both indices are below CPU_SETSIZE.
        unsafe { libc::CPU_ISSET(MEASURER_CPU, &mask) && libc::CPU_ISSET(PEER_CPU, &mask) }
    })
}

fn current_mask() -> io::Result<libc::cpu_set_t> {
    // SAFETY: cpu_set_t is plain bits; all-zero is the empty set.
    let mut mask: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: pid 0 is the calling thread; `mask` is valid for its size.
    let rc = unsafe { libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &mut mask) };
    if rc == 0 {
        Ok(mask)
    } else {
        Err(io::Error::last_os_error())
    }
}

fn set_mask(mask: &libc::cpu_set_t) -> io::Result<()> {
    // SAFETY: pid 0 is the calling thread; `mask` is a valid set of its size.
    let rc = unsafe { libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), mask) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Pins the calling thread to `cpu`.
pub fn pin_to(cpu: usize) -> io::Result<()> {
    // SAFETY: as in `current_mask`.
    let mut mask: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `cpu` is 0 or 1, below CPU_SETSIZE.
    unsafe { libc::CPU_SET(cpu, &mut mask) };
    set_mask(&mask)
}

/// The calling thread pinned to [`MEASURER_CPU`] until dropped; then its old mask is back.
#[derive(Debug)]
pub struct Pinned {
    saved: libc::cpu_set_t,
}

impl Pinned {
    /// Pins the calling thread, or `None` when the pair cannot be pinned (fewer than two
    /// allowed CPUs, or the call is refused).
    pub fn measurer() -> Option<Self> {
        if !can_pin_pairs() {
            return None;
        }
        let saved = current_mask().ok()?;
        pin_to(MEASURER_CPU).ok()?;
        Some(Self { saved })
    }
}

impl Drop for Pinned {
    fn drop(&mut self) {
        let _ = set_mask(&self.saved);
    }
}

/// In a peer process: pins it to the CPU named by [`PEER_CPU_ENV`], if any.
pub fn pin_peer_from_env() -> Result<(), String> {
    let Ok(cpu) = std::env::var(PEER_CPU_ENV) else {
        return Ok(());
    };
    let cpu: usize = cpu
        .parse()
        .map_err(|e| format!("{PEER_CPU_ENV}={cpu}: {e}"))?;
    pin_to(cpu).map_err(|e| format!("pinning the peer to CPU {cpu}: {e}"))
}
