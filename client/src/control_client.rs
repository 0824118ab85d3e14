//! [`ControlClient`]: the control plane of a plant server (pause, resume,
//! reset, status, set), over iceoryx2 request–response on `<prefix>/control`.

use std::time::{Duration, Instant};

use iceoryx2::port::client::Client;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use iceoryx2::service::port_factory::client::ClientCreateError;
use vibroplant_schemas::{ControlRequest, ControlResponse, DEFAULT_PREFIX, TextError, op};

use vibroplant_ipc::Domain;
use vibroplant_ipc::PlantServices;

/// Default of [`ControlClientBuilder::timeout`].
pub const DEFAULT_CONTROL_TIMEOUT: Duration = Duration::from_secs(3);

/// Pause between two polls for the server's answer.
const POLL_INTERVAL: Duration = Duration::from_millis(1);

/// Everything a [`ControlClient`] call can fail with. The texts are the ones
/// `vibroplant ctl` prints after `vibroplant ctl: `.
///
/// | call | can fail with |
/// |---|---|
/// | [`create`](ControlClientBuilder::create) | `ServerNotRunning`, `InvalidPrefix`, `Permission`, `Node`, `Busy`, `Client` |
/// | [`pause`](ControlClient::pause) … [`request`](ControlClient::request) | `Refused`, `NoAnswer`, `Lost`, `Send` |
/// | [`set`](ControlClient::set) | also `Text` |
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ControlError {
    /// `<prefix>/control` does not exist (or cannot be opened).
    #[error(
        "no vibroplant server on prefix `{prefix}`: service `{service}` does not exist; \
         start one with `vibroplant serve --prefix {prefix}`"
    )]
    ServerNotRunning { prefix: String, service: String },
    /// The prefix gives no valid iceoryx2 service names.
    #[error("invalid prefix `{prefix}`: {detail}")]
    InvalidPrefix { prefix: String, detail: String },
    /// The server answered and did not carry out the request; nothing changed.
    #[error("refused: {message}")]
    Refused { message: String },
    /// The server sent no answer within the timeout.
    #[error("no answer from the server on `{prefix}` within {}", seconds(*.timeout))]
    NoAnswer { prefix: String, timeout: Duration },
    /// The connection to the server broke while waiting for the answer.
    #[error("lost the server on `{prefix}`: {detail}")]
    Lost { prefix: String, detail: String },
    /// A `set` key or value does not fit the request's 64-byte text fields.
    #[error("set {key}={value}: {error}")]
    Text {
        key: String,
        value: String,
        error: TextError,
    },
    /// This process may not use a file or directory of the iceoryx2 domain
    /// (another user's, or refused by the OS); the text names the path.
    #[error("{0}")]
    Permission(crate::DomainError),
    /// iceoryx2 could not create the client's node.
    #[error("cannot create an iceoryx2 node: {0}")]
    Node(String),
    /// Every control-plane client slot of the server is taken.
    #[error(
        "busy: the control plane of prefix `{prefix}` already serves {max} clients; close one (a process holding ControlClients) and retry"
    )]
    Busy { prefix: String, max: usize },
    /// iceoryx2 could not create the request–response client port.
    #[error("cannot create a control client: {0}")]
    Client(String),
    /// iceoryx2 could not send the request.
    #[error("cannot send the request: {0}")]
    Send(String),
}

/// `3 s` for whole seconds (as `vibroplant ctl` always printed), else `{:?}`.
fn seconds(d: Duration) -> String {
    if d.subsec_nanos() == 0 {
        format!("{} s", d.as_secs())
    } else {
        format!("{d:?}")
    }
}

/// Builds a [`ControlClient`]:
/// `ControlClient::builder().prefix("lab/rig2").timeout(Duration::from_secs(1)).create()?`.
#[derive(Debug, Clone)]
pub struct ControlClientBuilder {
    prefix: String,
    timeout: Duration,
    domain: Option<Domain>,
}

impl Default for ControlClientBuilder {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.to_owned(),
            timeout: DEFAULT_CONTROL_TIMEOUT,
            domain: None,
        }
    }
}

impl ControlClientBuilder {
    crate::open::server_setters!();

    /// How long each request waits for the server's answer; default 3 s.
    pub fn timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    /// Opens `<prefix>/control`; fails with [`ControlError::ServerNotRunning`]
    /// when no server serves the prefix.
    pub fn create(self) -> Result<ControlClient, ControlError> {
        let services =
            PlantServices::new(&self.prefix).map_err(|e| ControlError::InvalidPrefix {
                prefix: self.prefix.clone(),
                detail: format!("{:?}", e.detail),
            })?;
        let domain =
            Domain::given_or_env(self.domain).map_err(|e| ControlError::Node(e.to_string()))?;
        let permission =
            |domain: &Domain| domain.permission_problem().map(ControlError::Permission);
        let builder = domain
            .node_builder()
            // A library must not take over the application's SIGINT/SIGTERM.
            .signal_handling_mode(SignalHandlingMode::Disabled);
        let node = domain
            .create_node::<ipc::Service>(builder)
            .map_err(|e| match e {
                vibroplant_ipc::NodeError::Domain(problem) => ControlError::Permission(problem),
                vibroplant_ipc::NodeError::Create(e) => {
                    permission(&domain).unwrap_or(ControlError::Node(format!("{e:?}")))
                }
            })?;
        let service = services.control(&node).open().map_err(|e| match e {
            RequestResponseOpenError::ExceedsMaxNumberOfNodes => ControlError::Busy {
                prefix: self.prefix.clone(),
                max: vibroplant_ipc::CONTROL_MAX_CLIENTS,
            },
            _ => permission(&domain).unwrap_or(ControlError::ServerNotRunning {
                prefix: self.prefix.clone(),
                service: services.names().control.clone(),
            }),
        })?;
        let client = service.client_builder().create().map_err(|e| match e {
            ClientCreateError::ExceedsMaxSupportedClients => ControlError::Busy {
                prefix: self.prefix.clone(),
                max: vibroplant_ipc::CONTROL_MAX_CLIENTS,
            },
            e => ControlError::Client(format!("{e:?}")),
        })?;
        Ok(ControlClient {
            client,
            prefix: self.prefix,
            timeout: self.timeout,
            _node: node,
        })
    }
}

/// A control-plane connection to the server of one prefix; what `vibroplant
/// ctl` uses.
///
/// Each call sends one [`ControlRequest`] and waits up to the timeout for
/// its [`ControlResponse`]: `Ok` when the server carried it out (its message
/// says what it did), [`ControlError::Refused`] with the server's reason
/// when it did not. Bound to its thread (`!Send`, iceoryx2 `ipc` ports).
#[derive(Debug)]
pub struct ControlClient {
    client: Client<ipc::Service, ControlRequest, (), ControlResponse, ()>,
    prefix: String,
    timeout: Duration,
    _node: Node<ipc::Service>,
}

impl ControlClient {
    /// A builder with the defaults: prefix [`DEFAULT_PREFIX`], timeout 3 s.
    pub fn builder() -> ControlClientBuilder {
        ControlClientBuilder::default()
    }

    /// Freezes the plant; the server keeps publishing states with `flags::PAUSED`.
    pub fn pause(&self) -> Result<ControlResponse, ControlError> {
        self.request(ControlRequest::new(op::PAUSE))
    }

    /// Continues after [`ControlClient::pause`].
    pub fn resume(&self) -> Result<ControlResponse, ControlError> {
        self.request(ControlRequest::new(op::RESUME))
    }

    /// Returns the plant to its initial conditions (tick 0) and clears a fault.
    pub fn reset(&self) -> Result<ControlResponse, ControlError> {
        self.request(ControlRequest::new(op::RESET))
    }

    /// A one-line status summary in the response's message.
    pub fn status(&self) -> Result<ControlResponse, ControlError> {
        self.request(ControlRequest::new(op::STATUS))
    }

    /// Sets the config key `key` (e.g. `plant.m_a`) to `value` (text, in the
    /// key's unit), applied at a tick boundary.
    pub fn set(&self, key: &str, value: &str) -> Result<ControlResponse, ControlError> {
        let request =
            ControlRequest::set_config(key, value).map_err(|error| ControlError::Text {
                key: key.to_owned(),
                value: value.to_owned(),
                error,
            })?;
        self.request(request)
    }

    /// Sends `request` and waits for its answer.
    pub fn request(&self, request: ControlRequest) -> Result<ControlResponse, ControlError> {
        let pending = self
            .client
            .send_copy(request)
            .map_err(|e| ControlError::Send(format!("{e:?}")))?;
        let started = Instant::now();
        let response = loop {
            match pending.receive() {
                Ok(Some(response)) => break *response,
                Ok(None) if started.elapsed() < self.timeout => std::thread::sleep(POLL_INTERVAL),
                Ok(None) => {
                    return Err(ControlError::NoAnswer {
                        prefix: self.prefix.clone(),
                        timeout: self.timeout,
                    });
                }
                Err(e) => {
                    return Err(ControlError::Lost {
                        prefix: self.prefix.clone(),
                        detail: format!("{e:?}"),
                    });
                }
            }
        };
        if response.is_ok() {
            Ok(response)
        } else {
            Err(ControlError::Refused {
                message: message_of(&response).to_owned(),
            })
        }
    }
}

/// The response's message, or a note when a peer sent invalid UTF-8.
fn message_of(response: &ControlResponse) -> &str {
    response.message().unwrap_or("(message not UTF-8)")
}
