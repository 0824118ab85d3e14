//! The wire side every vibroplant process shares — the server, the client
//! library's controllers and monitors, `vibroplant ctl` and the zenoh bridge:
//!
//! - [`Domain`]: the one iceoryx2 configuration every node is built from, and
//!   its ownership check;
//! - [`PlantServices`]: every service of a plant server with the settings the
//!   server creates it with (a client opens the same builders, so it connects
//!   only to services that have at least those settings);
//! - [`liveness`]: whether a live process publishes a prefix's states;
//! - [`new_histogram`] / [`LatencySummary`]: the bounds and percentiles of every
//!   latency histogram, so the server's telemetry and a controller's round
//!   trips compare directly;
//! - [`signals`]: SIGINT and SIGTERM as a stop flag each process polls.
//!
//! The payload types themselves are `vibroplant-schemas`; this crate adds how
//! they travel. It holds no server and no client: both build on it.
//!
//! ```
//! use vibroplant_ipc::PlantServices;
//!
//! let services = PlantServices::new("lab/rig2").unwrap();
//! assert_eq!(services.names().state, "lab/rig2/state");
//! ```

mod domain;
mod latency;
mod liveness;
mod services;
pub mod signals;

pub use domain::{
    DEFAULT_DOMAIN, DEFAULT_ROOT_PARENT, DOMAIN_ENV, DOMAIN_ROOT_ENV, Domain, DomainCheck,
    DomainError, NodeError, SHM_DIR, effective_uid,
};
pub use latency::{
    HISTOGRAM_HIGHEST_NS, HISTOGRAM_LOWEST_NS, HISTOGRAM_SIGNIFICANT_DIGITS, LatencySummary,
    new_histogram,
};
pub use liveness::{Liveness, liveness};
pub use services::{
    CONTROL_MAX_CLIENTS, ControlBuilder, EVENT_MAX_PORTS, FORCE_BUFFER, FORCE_MAX_PUBLISHERS,
    FORCE_MAX_SUBSCRIBERS, InvalidServiceName, LOCKSTEP_WINDOW, PlantServices, PubSub,
    PubSubBuilder, STATE_MAX_BUFFER, STATE_MAX_SUBSCRIBERS, STATUS_MAX_BUFFER,
    STATUS_MAX_SUBSCRIBERS, StatePublisherError, state_publisher,
};
pub use vibroplant_schemas::monotonic_ns;
