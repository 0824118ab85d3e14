//! Client library for controllers coupled to a vibroplant plant server over
//! zero-copy iceoryx2 publish–subscribe.
//!
//! ```
//! use std::time::Duration;
//! use vibroplant_client::{ClientError, PlantClient};
//!
//! // No server serves this prefix, so the error says how to start one.
//! let err = PlantClient::builder().prefix("doc/nobody-here").create().unwrap_err();
//! assert!(matches!(err, ClientError::ServerNotRunning { .. }));
//! assert!(err.to_string().contains("vibroplant serve --prefix doc/nobody-here"));
//! # let _ = Duration::ZERO;
//! ```
//!
//! A controller, with a server running (`vibroplant serve --set excitation.source=external`):
//!
//! ```no_run
//! use std::time::Duration;
//! use vibroplant_client::{PlantClient, RoundTrip, WaitMode};
//!
//! # fn main() -> Result<(), vibroplant_client::ClientError> {
//! let mut client = PlantClient::builder().wait(WaitMode::Spin).create()?;
//! let mut latency = RoundTrip::new();
//! for _ in 0..10_000 {
//!     let state = client.wait_state(Duration::from_millis(100))?;
//!     latency.record(&state);
//!     // p acts −p on the frame: p = +c·v_frame damps the frame.
//!     client.send_force(2000.0 * state.v_m_s[1])?;
//! }
//! println!("command → state p99 {} ns", latency.summary().p99_ns);
//! # Ok(())
//! # }
//! ```
//!
//! A plant-in-the-loop test in a downstream project (needs the `vibroplant`
//! binary: on `PATH`, in `VIBROPLANT_BIN`, or given to `binary`):
//!
//! ```no_run
//! use std::time::Duration;
//! use vibroplant_client::testing::TestServer;
//!
//! let server = TestServer::builder().set("excitation.source", "external").spawn().unwrap();
//! let mut client = server.client().unwrap(); // lockstep by default: ticks from 0
//! for tick in 0..1000 {
//!     client.send_force_for_tick(tick, 100.0).unwrap();
//!     let state = client.next_state(Duration::from_secs(5)).unwrap();
//!     assert_eq!((state.tick, state.force_applied_n), (tick, 100.0));
//! }
//! // Dropping `server` stops it and removes its iceoryx2 resources.
//! ```
//!
//! Pausing, resetting and retuning a running server (what `vibroplant ctl`
//! does), with a typed error for each way it can fail:
//!
//! ```
//! use vibroplant_client::{ControlClient, ControlError};
//!
//! let err = ControlClient::builder().prefix("doc/nobody-here").create().unwrap_err();
//! assert!(matches!(err, ControlError::ServerNotRunning { .. }));
//! assert!(err.to_string().contains("service `doc/nobody-here/control` does not exist"));
//! ```
//!
//! ```no_run
//! use std::time::Duration;
//! use vibroplant_client::{ControlClient, ControlError};
//!
//! # fn main() -> Result<(), ControlError> {
//! let control = ControlClient::builder().prefix("lab/rig2").timeout(Duration::from_secs(1)).create()?;
//! println!("{}", control.pause()?.message().unwrap_or("?")); // "paused at tick 41237"
//! match control.set("plant.m_a", "-5") {
//!     Err(ControlError::Refused { message }) => eprintln!("nothing changed: {message}"),
//!     other => println!("{other:?}"),
//! }
//! control.resume()?;
//! # Ok(())
//! # }
//! ```
//!
//! Watching a server without touching it (what `vibroplant-monitor` does):
//! a [`PlantMonitor`] only subscribes, so the server counts no controller
//! for it and runs exactly as without it.
//!
//! ```no_run
//! use std::time::Duration;
//! use vibroplant_client::{ClientError, PlantMonitor};
//!
//! # fn main() -> Result<(), ClientError> {
//! let mut monitor = PlantMonitor::builder().prefix("lab/rig2").create()?;
//! loop {
//!     // `ClientError::ServerGone` once the server stopped, died or fell silent.
//!     let state = monitor.wait_state(Duration::from_secs(1))?;
//!     println!("tick {} tray {:.3} mm", state.tick, state.x_m[0] * 1e3);
//!     if let Some(status) = monitor.latest_status()? {
//!         println!("{} controller(s)", status.connected_controllers);
//!     }
//! }
//! # }
//! ```
//!
//! # Wire-side helpers
//!
//! Every process of a rig reads the same definitions from `vibroplant-ipc`,
//! re-exported here so a controller needs one dependency: [`PlantServices`]
//! (each iceoryx2 service with the settings the server creates it with),
//! [`monotonic_ns`] (the clock of every `*_at_ns` field), and
//! [`new_histogram`] / [`LatencySummary`] (the bounds and percentiles of
//! every latency histogram, the server's telemetry included).
//!
//! # The iceoryx2 domain
//!
//! Every node of this crate (and of the server, `vibroplant ctl`, the bridge
//! and the Python peer) is built from one [`Domain`]: iceoryx2 file prefix
//! `iox2_<name>_`, root directory `/tmp/iceoryx2/<name>/`, name `vibroplant`
//! unless `$VIBROPLANT_DOMAIN` (or a builder's `domain`) says otherwise.
//! Processes see each other only within one domain. An error caused by
//! another user's files says "permission" ([`ClientError::Permission`]).
//!
//! # Features
//!
//! | feature | default | what it adds |
//! |---|---|---|
//! | `testing` | on | [`testing`]: a real `vibroplant serve` per test (brings `toml`) |
//!
//! A controller that only needs the library depends on it with
//! `default-features = false`.
//!
//! # Failure modes
//!
//! Every call returns a [`ClientError`] (or, for [`ControlClient`], a
//! [`ControlError`]) that says what to do; their docs list which call fails
//! how. No call panics.
//!
//! # Limitations
//!
//! - A [`PlantClient`], [`PlantMonitor`] or [`ControlClient`] is bound to the
//!   thread that created it (iceoryx2 `ipc` ports are `!Send`).
//! - Receiving is allocation-free while connected. Sending makes exactly one
//!   small allocation: iceoryx2 0.10's `Publisher::loan_uninit` boxes a
//!   48-byte `Rc` per loaned sample. Reconnecting after a server restart,
//!   liveness checks of a silent server and [`ClientError::Ipc`] allocate.
//! - The server's silence is timed from the first call that finds no state
//!   after the last one (receiving a state reads no clock): time the
//!   controller spends between calls does not count as silence. A spinning
//!   wait reads the clock once per 1024 empty polls (≈ 50 µs), so its
//!   [`ClientError::Timeout`] comes that much late at most.
//! - A server restarted before the client noticed it was gone must reopen
//!   the services the client still holds (iceoryx2 keeps a service while any
//!   live node uses it).

mod client;
mod control_client;
mod error;
mod monitor;
mod open;
mod round_trip;
mod silence;
#[cfg(feature = "testing")]
pub mod testing;

pub use client::{
    DEFAULT_NODE_NAME, DEFAULT_SERVER_TIMEOUT, PlantClient, PlantClientBuilder, WaitMode,
};
pub use control_client::{
    ControlClient, ControlClientBuilder, ControlError, DEFAULT_CONTROL_TIMEOUT,
};
pub use error::{ClientError, GoneReason};
pub use monitor::{DEFAULT_MONITOR_NODE_NAME, PlantMonitor, PlantMonitorBuilder};
pub use round_trip::RoundTrip;
// The wire side, re-exported so a controller needs one dependency.
pub use vibroplant_ipc::{
    CONTROL_MAX_CLIENTS, ControlBuilder, DEFAULT_DOMAIN, DEFAULT_ROOT_PARENT, DOMAIN_ENV,
    DOMAIN_ROOT_ENV, Domain, DomainCheck, DomainError, EVENT_MAX_PORTS, FORCE_BUFFER,
    FORCE_MAX_PUBLISHERS, FORCE_MAX_SUBSCRIBERS, HISTOGRAM_HIGHEST_NS, HISTOGRAM_LOWEST_NS,
    HISTOGRAM_SIGNIFICANT_DIGITS, InvalidServiceName, LatencySummary, PlantServices, PubSubBuilder,
    SHM_DIR, STATE_MAX_BUFFER, STATE_MAX_SUBSCRIBERS, STATUS_MAX_BUFFER, STATUS_MAX_SUBSCRIBERS,
    effective_uid, new_histogram,
};
pub use vibroplant_schemas::{
    ControlRequest, ControlResponse, ForceCommand, PlantState, SCHEMA_VERSION, ServerStatus,
    VoltageCommand, flags, monotonic_ns,
};
