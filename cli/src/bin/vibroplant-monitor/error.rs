//! Why the monitor cannot watch a prefix, and the exit code each reason ends with.

use std::time::Duration;

use vibroplant_client::{ClientError, SCHEMA_VERSION};
use vibroplant_schemas::ServiceNames;

/// Why the monitor cannot watch the prefix.
#[derive(Debug)]
pub enum MonitorError {
    NotRunning {
        prefix: String,
        service: String,
    },
    Silent {
        prefix: String,
        timeout: Duration,
    },
    SchemaMismatch {
        server: u32,
    },
    Ipc {
        operation: &'static str,
        detail: String,
    },
    /// The domain's files are another user's or damaged: exit 2, as at start.
    Permission {
        operation: &'static str,
        detail: String,
    },
}

impl std::fmt::Display for MonitorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotRunning { prefix, service } => write!(
                f,
                "no vibroplant server on prefix `{prefix}`: service `{service}` does not exist; \
                 start one with `vibroplant serve --prefix {prefix}`"
            ),
            Self::Silent { prefix, timeout } => write!(
                f,
                "the vibroplant server on prefix `{prefix}` sent neither a state nor a status \
                 within {timeout:?}: it stopped or died (restart it with `vibroplant serve \
                 --prefix {prefix}`)"
            ),
            Self::SchemaMismatch { server } => write!(
                f,
                "schema version mismatch: the server sends SCHEMA_VERSION {server}, this monitor \
                 was built with {SCHEMA_VERSION}; rebuild both from the same vibroplant-schemas"
            ),
            Self::Ipc { operation, detail } | Self::Permission { operation, detail } => {
                write!(f, "iceoryx2: {operation} failed: {detail}")
            }
        }
    }
}

impl MonitorError {
    /// The monitor's message for a [`PlantMonitor`](vibroplant_client::PlantMonitor)
    /// error on `prefix`; `None` for a gone server, which the monitor reports only
    /// after its own timeout (as [`MonitorError::Silent`]).
    pub fn from_client(prefix: &str, e: ClientError) -> Option<Self> {
        Some(match e {
            ClientError::ServerGone { .. } => return None,
            ClientError::ServerNotRunning { service, .. } => Self::NotRunning {
                prefix: prefix.to_owned(),
                service: service.to_string(),
            },
            ClientError::InvalidPrefix { .. } => Self::NotRunning {
                prefix: prefix.to_owned(),
                service: ServiceNames::new(prefix).state,
            },
            ClientError::SchemaMismatch { server, .. } => Self::SchemaMismatch { server },
            ClientError::IncompatibleService { detail, .. } => Self::Ipc {
                operation: "opening the state service",
                detail: detail.to_owned(),
            },
            ClientError::Ipc { operation, detail } => Self::Ipc {
                operation,
                detail: detail.to_string(),
            },
            ClientError::Permission { operation, problem } => Self::Permission {
                operation,
                detail: problem.to_string(),
            },
            e @ ClientError::TooManyControllers { .. } => Self::Ipc {
                operation: "opening the force service",
                detail: e.to_string(),
            },
            e @ ClientError::Timeout(_) => Self::Ipc {
                operation: "receiving",
                detail: e.to_string(),
            },
        })
    }
}

/// A failure and its exit code.
pub type Failure = (u8, String);

/// The exit code of `e` (2: no server at start; 1: it went silent or away, or iceoryx2
/// failed) and its message.
pub fn failure(e: MonitorError) -> Failure {
    let code = match e {
        MonitorError::NotRunning { .. } | MonitorError::Permission { .. } => 2,
        _ => 1,
    };
    (code, e.to_string())
}
