//! A zenoh bridge for the vibroplant plant server: controllers on other
//! hosts couple to the plant as if it were local.
//!
//! ```text
//! plant host:       vibroplant-bridge credentials          # once; copy the file over
//!                   vibroplant serve --prefix rig2
//!                   vibroplant-bridge expose --prefix rig2 --listen tcp/0.0.0.0:7447
//! controller host:  vibroplant-bridge attach --prefix rig2 --connect tcp/plant-host:7447
//!                   vibroplant-drive sine --prefix rig2 --lockstep      # unchanged
//! ```
//!
//! On zenoh every payload is one `#[repr(C)]` sample, byte for byte as in
//! shared memory ([`wire`]), on the keys of [`BridgeKeys`]:
//!
//! ```
//! use vibroplant_bridge::{BridgeKeys, wire};
//! use vibroplant_schemas::ForceCommand;
//!
//! let keys = BridgeKeys::new("lab/rig2");
//! assert_eq!(keys.force, "vibroplant/lab/rig2/force");
//! let command = ForceCommand::new(1, 0, 120.0).for_tick(0);
//! let bytes = wire::to_bytes(&command);
//! let back: ForceCommand = wire::from_bytes(bytes).unwrap();
//! assert_eq!(back.force_n, 120.0);
//! assert!(wire::from_bytes::<ForceCommand>(&bytes[..8]).is_err()); // wrong size: refused
//! ```
//!
//! The bridge is its own process: it never runs on, or blocks, the server's
//! loop. Each bridge has one thread for its iceoryx2 ports; zenoh's callbacks
//! reach it through bounded channels, and what does not fit is dropped and
//! counted ([`stats::BridgeCounters`]). A lockstep sample is the exception: its
//! callback takes the ports (thread-safe [`Ipc`] ports behind one lock) and
//! answers from zenoh's thread, as zenoh's own ping-pong does
//! ([`pump::ANSWER_WAIT`]).
//!
//! # Exit codes
//!
//! | code | when |
//! |---:|---|
//! | 0 | stopped by SIGINT/SIGTERM (summary on stderr, `--stats-json` written) |
//! | 1 | a runtime error (zenoh or iceoryx2 failed) |
//! | 2 | usage: bad arguments, bad `--zenoh-config`, missing or exposed credentials, an unauthenticated endpoint without `--insecure-listener` ([`credentials`]); no server (expose) or no expose bridge (attach) |

pub mod attach;
pub mod credentials;
pub mod expose;
pub mod keys;
pub mod pump;
pub mod session;
pub mod stats;
pub mod wake;
pub mod wire;
pub mod zenoh_plant;

pub use keys::BridgeKeys;

use iceoryx2::prelude::*;

/// The iceoryx2 service type of the bridge's ports: the thread-safe variant of
/// `ipc::Service` (the same services, so the server and its clients see no
/// difference), so zenoh's callback threads may use them.
pub type Ipc = ipc_threadsafe::Service;

/// Why a bridge stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// Bad arguments or configuration (exit code 2).
    #[error("{0}")]
    Usage(String),
    /// Nothing to bridge: no server (expose), no expose bridge (attach) (exit code 2).
    #[error("{0}")]
    NoServer(String),
    /// zenoh or iceoryx2 failed while running (exit code 1).
    #[error("{0}")]
    Runtime(String),
}

impl BridgeError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Usage(_) | Self::NoServer(_) => 2,
            Self::Runtime(_) => 1,
        }
    }
}

impl From<session::SessionError> for BridgeError {
    fn from(e: session::SessionError) -> Self {
        match e {
            session::SessionError::Config(_) | session::SessionError::Unauthenticated(_) => {
                Self::Usage(e.to_string())
            }
            session::SessionError::Open(_) => Self::Runtime(e.to_string()),
        }
    }
}

/// The bridge's iceoryx2 node; SIGINT/SIGTERM stay with the bridge. First
/// removes the stale resources of dead nodes (a killed bridge, server or
/// controller), as the server does at start, so a restarted bridge finds
/// clean services.
pub(crate) fn create_node(
    domain: &vibroplant_ipc::Domain,
    name: &str,
) -> Result<Node<Ipc>, BridgeError> {
    let mut dead = Vec::new();
    let _ = Node::<Ipc>::list(domain.config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    for view in dead {
        let _ = view.try_remove_stale_resources();
    }
    let node_name =
        NodeName::new(name).map_err(|e| BridgeError::Runtime(format!("iceoryx2: {e:?}")))?;
    let builder = domain
        .node_builder()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled);
    domain.create_node::<Ipc>(builder).map_err(|e| {
        let problem = match e {
            vibroplant_ipc::NodeError::Domain(ref problem) => Some(problem.clone()),
            vibroplant_ipc::NodeError::Create(_) => domain.permission_problem(),
        };
        match problem {
            Some(problem) => {
                BridgeError::Runtime(format!("iceoryx2: creating the node: {problem}"))
            }
            None => BridgeError::Runtime(format!("iceoryx2: creating the node: {e}")),
        }
    })
}

/// Refuses a prefix whose keys are no valid zenoh key expressions.
pub(crate) fn check_keys(keys: &BridgeKeys) -> Result<(), BridgeError> {
    for key in [
        &keys.force,
        &keys.voltage,
        &keys.state,
        &keys.status,
        &keys.control,
    ] {
        zenoh::key_expr::KeyExpr::try_from(key.as_str()).map_err(|e| {
            BridgeError::Usage(format!("`{key}` is not a valid zenoh key expression: {e}"))
        })?;
    }
    Ok(())
}
