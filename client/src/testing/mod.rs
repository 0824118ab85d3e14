//! Test support: a real `vibroplant serve` process per test, on a fresh
//! prefix, stopped and cleaned up on drop.
//!
//! ```no_run
//! use std::time::Duration;
//! use vibroplant_client::testing::TestServer;
//!
//! let server = TestServer::builder()
//!     .set("excitation.source", "external")
//!     .record()
//!     .spawn()
//!     .unwrap();
//! let mut client = server.client().unwrap();
//! // Lockstep: tick k runs once the command for tick k arrived; the state of
//! // tick k is the state at t_k and the force applied over [t_k, t_k+1).
//! for tick in 0..100 {
//!     client.send_force_for_tick(tick, 10.0).unwrap();
//!     client.next_state(Duration::from_secs(5)).unwrap();
//! }
//! drop(client);
//! let exit = server.terminate().unwrap();
//! assert!(exit.status.success(), "{}", exit.stderr);
//! let recording = std::fs::read_to_string(exit.record_path.as_ref().unwrap()).unwrap();
//! assert_eq!(recording.lines().count(), 1 + 100); // header + ticks 0..=99
//! ```
//!
//! # Finding the binary
//!
//! [`TestServerBuilder::binary`] if given, else `$VIBROPLANT_BIN`, else a
//! `vibroplant` next to the test executable's directory (cargo puts test
//! executables in `target/<profile>/deps/` and binaries in
//! `target/<profile>/`), else `vibroplant` on `PATH`. Build it first:
//! `cargo build -p vibroplant-cli` (cargo does not build the binaries of
//! other packages before running a package's tests).
//!
//! # Failure modes
//!
//! | call | fails when |
//! |---|---|
//! | [`TestServerBuilder::spawn`] | no binary found, the process exits early (the error carries its stderr), or no service appears within the startup timeout |
//! | [`TestServer::client`] | as [`PlantClientBuilder::create`](crate::PlantClientBuilder::create) |
//! | [`TestServer::terminate`], [`TestServer::wait_exit`] | the process does not exit within the timeout (it is then killed) |
//!
//! Dropping a [`TestServer`] never fails: it sends SIGTERM, kills the
//! process after the stop timeout, removes the iceoryx2 resources the
//! process left behind, and deletes its work directory (kept when the
//! thread is panicking, so a failed test's logs survive; the path is
//! printed).
//!
//! The pieces: `builder` ([`TestServerBuilder`]: the command line and the wait for
//! the services), `server` ([`TestServer`]: the running process, its stop and its
//! files), `resources` (what a process or a prefix left in iceoryx2's directories, and
//! its removal), `unique` (prefixes and work directories no other test uses).

mod builder;
mod error;
mod resources;
mod server;
mod unique;

use std::time::Duration;

pub use builder::TestServerBuilder;
pub use error::TestServerError;
pub use resources::{
    Residue, Resources, iceoryx2_dirs, nodes_of_process, nodes_of_process_in,
    remove_stale_resources_in, remove_stale_resources_of, residue,
};
pub use server::{ServerExit, TestServer};
pub use unique::unique_prefix;

/// A node for a test's own peer (a stand-in server, a second or foreign publisher)
/// named `name`, in the domain of `$VIBROPLANT_DOMAIN` (else `vibroplant`), leaving
/// SIGINT/SIGTERM to the test.
pub fn peer_node(
    name: &str,
) -> Result<iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>, Box<dyn core::error::Error>> {
    use iceoryx2::prelude::*;
    Ok(crate::Domain::from_env()?
        .node_builder()
        .name(&NodeName::new(name)?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()?)
}

/// Runs `command` to its end and returns its output; panics, with its stderr, unless
/// it ran and exited 0 (`what` names it in the message).
pub fn run_to_success(command: &mut std::process::Command, what: &str) -> std::process::Output {
    let out = command
        .output()
        .unwrap_or_else(|e| panic!("run {what}: {e}"));
    assert!(
        out.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Env variable naming the `vibroplant` binary for [`TestServer`].
pub const BINARY_ENV: &str = "VIBROPLANT_BIN";

/// Default of [`TestServerBuilder::startup_timeout`].
pub const DEFAULT_STARTUP_TIMEOUT: Duration = Duration::from_secs(30);
/// Default of [`TestServerBuilder::stop_timeout`].
pub const DEFAULT_STOP_TIMEOUT: Duration = Duration::from_secs(10);
