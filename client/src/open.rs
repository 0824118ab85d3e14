//! Opening a server's services from a client: a missing one means no
//! server, one of other types or weaker settings is incompatible.

use std::sync::Arc;

use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use vibroplant_ipc::{PubSub, PubSubBuilder};

use crate::error::ClientError;

/// Opens a server's publish–subscribe service for a client: a missing one
/// means no server, one of other types or weaker settings is incompatible.
pub(crate) fn open_pub_sub<T: core::fmt::Debug + ZeroCopySend + 'static>(
    builder: PubSubBuilder<T>,
    service: &Arc<str>,
    prefix: &Arc<str>,
) -> Result<PubSub<T>, ClientError> {
    use PublishSubscribeOpenError as E;
    let incompatible = |detail| ClientError::IncompatibleService {
        service: service.clone(),
        detail,
    };
    builder.open().map_err(|e| match e {
        E::DoesNotExist | E::IsMarkedForDestruction => ClientError::ServerNotRunning {
            prefix: prefix.clone(),
            service: service.clone(),
        },
        E::IncompatibleTypes => incompatible("IncompatibleTypes"),
        E::IncompatibleMessagingPattern => incompatible("IncompatibleMessagingPattern"),
        E::IncompatibleOverflowBehavior => incompatible("IncompatibleOverflowBehavior"),
        E::DoesNotSupportRequestedMinBufferSize => {
            incompatible("DoesNotSupportRequestedMinBufferSize")
        }
        E::DoesNotSupportRequestedMinHistorySize => {
            incompatible("DoesNotSupportRequestedMinHistorySize")
        }
        E::DoesNotSupportRequestedAmountOfPublishers => {
            incompatible("DoesNotSupportRequestedAmountOfPublishers")
        }
        E::DoesNotSupportRequestedAmountOfSubscribers => {
            incompatible("DoesNotSupportRequestedAmountOfSubscribers")
        }
        e => ClientError::ipc("opening a service", e),
    })
}
