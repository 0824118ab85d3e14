//! The server's signals: SIGINT and SIGTERM ask it to stop at the next tick boundary
//! ([`vibroplant_ipc::signals`]); the loop polls the stop flag once per tick and every
//! waiting thread polls it at least every few ms. A second signal after the grace is a
//! hard stop (`_exit(130)`) for a server that hangs: the recording then ends at its last
//! complete row (rows are written whole), and the next server on the prefix removes the
//! shared memory left behind.
//!
//! SIGXFSZ is ignored, so a recording that outgrows `RLIMIT_FSIZE` fails its write
//! (reported, counted) instead of killing the server.

use vibroplant_ipc::signals::{Repeat, install as install_stop};
pub(crate) use vibroplant_ipc::signals::{received, request_stop, reset, stop_requested};

/// Installs the handler for SIGINT and SIGTERM, and ignores SIGXFSZ (once per process;
/// later calls reinstall them).
pub(crate) fn install() -> std::io::Result<()> {
    install_stop(Repeat::Exit)?;
    // SAFETY: setting a signal's disposition to SIG_IGN has no preconditions.
    if unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) } == libc::SIG_ERR {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}
