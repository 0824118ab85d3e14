//! [`ClientError`]: what went wrong, and what to do about it.

use std::sync::Arc;
use std::time::Duration;

/// Why a [`PlantClient`](crate::PlantClient) or
/// [`PlantMonitor`](crate::PlantMonitor) considers its server gone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoneReason {
    /// The node of the process publishing `<prefix>/state` died (iceoryx2
    /// dead-node detection: the process crashed or was killed).
    NodeDead,
    /// Nothing publishes `<prefix>/state` any more: the server stopped.
    Stopped,
    /// The server is still registered but sent no state for
    /// `server_timeout`: it hangs, is stopped (SIGSTOP), or in lockstep waits
    /// for a command for its next tick.
    Silent,
}

impl core::fmt::Display for GoneReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NodeDead => "its process died (dead iceoryx2 node)",
            Self::Stopped => "it stopped publishing (no publisher on the state service)",
            Self::Silent => "it sent no state within the server timeout",
        })
    }
}

/// Everything a [`PlantClient`](crate::PlantClient) or
/// [`PlantMonitor`](crate::PlantMonitor) call can fail with.
///
/// Strings are shared (`Arc<str>`): returning `ServerGone`,
/// `SchemaMismatch` or `Timeout` from the send and receive path does not
/// allocate (only the rare `Ipc` formats its detail).
///
/// | call | can fail with |
/// |---|---|
/// | [`create`](crate::PlantClientBuilder::create) | `ServerNotRunning`, `IncompatibleService`, `InvalidPrefix`, `Permission`, `TooManyControllers`, `Ipc` |
/// | [`send_force`](crate::PlantClient::send_force), [`send_force_for_tick`](crate::PlantClient::send_force_for_tick) | `ServerGone`, `Ipc` |
/// | [`send_voltage`](crate::PlantClient::send_voltage), [`send_voltage_for_tick`](crate::PlantClient::send_voltage_for_tick) | `ServerGone`, `ServerNotRunning` (no `<prefix>/voltage`: not an electromagnet server), `IncompatibleService`, `Ipc` |
/// | [`latest_state`](crate::PlantClient::latest_state), [`status`](crate::PlantClient::status) | `SchemaMismatch`, `ServerGone`, `Ipc` |
/// | [`wait_state`](crate::PlantClient::wait_state), [`next_state`](crate::PlantClient::next_state) | all of the above, and `Timeout` |
/// | [`PlantMonitorBuilder::create`](crate::PlantMonitorBuilder::create) | as `PlantClientBuilder::create` |
/// | [`PlantMonitor`](crate::PlantMonitor)'s `next_state`, `latest_state`, `latest_status` | `SchemaMismatch`, `ServerGone`, `Ipc` |
/// | [`PlantMonitor::wait_state`](crate::PlantMonitor::wait_state) | all of the above, and `Timeout` |
///
/// No call panics.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ClientError {
    /// The server's services do not exist.
    #[error(
        "no vibroplant server on prefix `{prefix}`: service `{service}` does not exist; \
         start one with `vibroplant serve --prefix {prefix}`"
    )]
    ServerNotRunning {
        /// The prefix the client was built with.
        prefix: Arc<str>,
        /// The service that was looked for, e.g. `<prefix>/state`.
        service: Arc<str>,
    },
    /// The prefix gives no valid iceoryx2 service names.
    #[error(
        "prefix `{prefix}` gives invalid iceoryx2 service names: use letters, digits, \
         `-`, `_`, `.` and `/`, e.g. `lab/rig2`"
    )]
    InvalidPrefix {
        /// The prefix the client was built with.
        prefix: Arc<str>,
    },
    /// A received sample carries another `SCHEMA_VERSION` than this client.
    #[error(
        "schema version mismatch: the server sends SCHEMA_VERSION {server}, this client was \
         built with {client}; rebuild the controller and the server from the same \
         vibroplant-schemas"
    )]
    SchemaMismatch {
        /// `schema_version` of the received sample.
        server: u32,
        /// [`SCHEMA_VERSION`](vibroplant_schemas::SCHEMA_VERSION) of this client.
        client: u32,
    },
    /// iceoryx2 refused to connect: the service's payload type (name, size or
    /// alignment) or messaging pattern differs from this client's, or it has
    /// weaker settings than [`PlantServices`](crate::PlantServices) defines
    /// (fewer publishers or subscribers, a smaller buffer or history).
    #[error(
        "service `{service}` is incompatible with this client ({detail}): the server was \
         probably built with another SCHEMA_VERSION; rebuild both from the same \
         vibroplant-schemas"
    )]
    IncompatibleService {
        /// The service that could not be opened.
        service: Arc<str>,
        /// The iceoryx2 error.
        detail: &'static str,
    },
    /// No new state arrived within the timeout given to the call.
    #[error(
        "no new state within {0:?} (in lockstep the server waits for send_force_for_tick \
         of its next tick)"
    )]
    Timeout(Duration),
    /// The server was reachable, and is not any more. The client reconnects
    /// by itself once a server serves the prefix again.
    #[error(
        "vibroplant server on prefix `{prefix}` is gone: {reason}; restart it with \
         `vibroplant serve --prefix {prefix}`, this client reconnects by itself"
    )]
    ServerGone {
        /// The prefix the client was built with.
        prefix: Arc<str>,
        /// How the client noticed.
        reason: GoneReason,
    },
    /// iceoryx2 failed because this process may not use a file or directory
    /// of its domain (another user's, or refused by the OS): see
    /// [`Domain::permission_problem`](crate::Domain::permission_problem).
    #[error("iceoryx2: {operation} failed: {problem}")]
    Permission {
        /// What the client was doing, e.g. `creating the client node`.
        operation: &'static str,
        /// The path, its owner and the fix.
        problem: crate::DomainError,
    },
    /// The server's command service has all its publishers already
    /// ([`FORCE_MAX_PUBLISHERS`](crate::FORCE_MAX_PUBLISHERS) controllers are
    /// connected; iceoryx2 says `ExceedsMaxSupportedPublishers`).
    #[error(
        "service `{service}` takes at most {max} controllers and has {max} connected          already: stop one of them (`vibroplant ctl --prefix {prefix} status` counts them;          a bridge's expose side counts as one) and start this one again"
    )]
    TooManyControllers {
        /// The prefix the client was built with.
        prefix: Arc<str>,
        /// `<prefix>/force` or `<prefix>/voltage`.
        service: Arc<str>,
        /// The publishers the service takes.
        max: usize,
    },
    /// An iceoryx2 operation failed for another reason.
    #[error("iceoryx2: {operation} failed: {detail}")]
    Ipc {
        /// What the client was doing, e.g. `creating a node`.
        operation: &'static str,
        /// The iceoryx2 error (its `Debug` name).
        detail: Arc<str>,
    },
}

impl ClientError {
    /// [`ClientError::Permission`] when the domain has a permission problem
    /// (the real cause of most iceoryx2 `InternalError`s and of a "does not
    /// exist" for services another user's files hide), else `self`.
    pub(crate) fn or_permission(self, domain: &crate::Domain, operation: &'static str) -> Self {
        match domain.permission_problem() {
            Some(problem) => Self::Permission { operation, problem },
            None => self,
        }
    }

    /// A failed [`Domain::create_node`](crate::Domain::create_node): a guarded
    /// registry says why itself, iceoryx2's failure gets the permission check.
    pub(crate) fn node(
        domain: &crate::Domain,
        operation: &'static str,
        error: vibroplant_ipc::NodeError,
    ) -> Self {
        match error {
            vibroplant_ipc::NodeError::Domain(problem) => Self::Permission { operation, problem },
            vibroplant_ipc::NodeError::Create(e) => {
                Self::ipc(operation, e).or_permission(domain, operation)
            }
        }
    }

    /// A failed command publisher of `service`: all taken is
    /// [`ClientError::TooManyControllers`].
    pub(crate) fn publisher(
        prefix: &Arc<str>,
        service: &Arc<str>,
        operation: &'static str,
        error: iceoryx2::port::publisher::PublisherCreateError,
    ) -> Self {
        match error {
            iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers => {
                Self::TooManyControllers {
                    prefix: prefix.clone(),
                    service: service.clone(),
                    max: vibroplant_ipc::FORCE_MAX_PUBLISHERS,
                }
            }
            e => Self::ipc(operation, e),
        }
    }

    pub(crate) fn ipc(operation: &'static str, error: impl core::fmt::Debug) -> Self {
        Self::Ipc {
            operation,
            detail: format!("{error:?}").into(),
        }
    }
}
