//! Is the server of a prefix alive? Asked of the publishers of its
//! `<prefix>/state` service, by the client library's `PlantClient` and
//! `PlantMonitor` and the zenoh bridge's expose side alike.

use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use vibroplant_schemas::PlantState;

use crate::services::PubSub;

/// Publishers of `<prefix>/state` tracked by one liveness check.
const MAX_TRACKED_PUBLISHERS: usize = 8;

/// What a liveness check found on `<prefix>/state`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveness {
    /// A live process publishes states.
    Alive,
    /// Nothing publishes: the server stopped.
    NoPublisher,
    /// The publishing process died (dead iceoryx2 node).
    Dead,
}

/// Whether a live process publishes on `<prefix>/state`.
pub fn liveness<S: Service>(state_service: &PubSub<PlantState, S>) -> Liveness {
    let mut ids = [None; MAX_TRACKED_PUBLISHERS];
    let mut count = 0;
    state_service.dynamic_config().list_publishers(|details| {
        if count < ids.len() {
            ids[count] = Some(details.node_id);
            count += 1;
        }
        CallbackProgression::Continue
    });
    if count == 0 {
        return Liveness::NoPublisher;
    }
    let ids = &ids[..count];
    let mut alive = false;
    let listed = state_service.nodes(|node| {
        let publishes = ids.contains(&Some(*node.node_id()));
        match node {
            NodeState::Alive(_) | NodeState::Inaccessible(_) | NodeState::Undefined(_)
                if publishes =>
            {
                alive = true;
                CallbackProgression::Stop
            }
            _ => CallbackProgression::Continue,
        }
    });
    match (alive, listed) {
        (true, _) => Liveness::Alive,
        // The node list could not be read: do not declare anything dead.
        (false, Err(_)) => Liveness::Alive,
        (false, Ok(())) => Liveness::Dead,
    }
}
