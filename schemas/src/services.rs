//! iceoryx2 service names, all under one configurable prefix.

/// The prefix used when none is configured.
pub const DEFAULT_PREFIX: &str = "vibroplant";

/// The names of every iceoryx2 service of one plant server.
///
/// Two servers with different prefixes never see each other's samples.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ServiceNames {
    /// Publish–subscribe of [`ForceCommand`](crate::ForceCommand), controllers → server.
    pub force: String,
    /// Publish–subscribe of [`PlantState`](crate::PlantState), server → controllers.
    pub state: String,
    /// Publish–subscribe of [`VoltageCommand`](crate::VoltageCommand), controllers →
    /// server (an electromagnet plant's coil voltages).
    pub voltage: String,
    /// Publish–subscribe of [`ServerStatus`](crate::ServerStatus), server → monitors.
    pub status: String,
    /// Request–response of [`ControlRequest`](crate::ControlRequest) /
    /// [`ControlResponse`](crate::ControlResponse).
    pub control: String,
    /// Event service the server notifies after each `state` sample, so
    /// controllers can sleep on a WaitSet instead of polling.
    pub state_event: String,
    /// Event service controllers notify after each `force` (or `voltage`) sample, so a
    /// lockstep server can wake on input.
    pub force_event: String,
}

impl ServiceNames {
    /// The names `<prefix>/force`, `<prefix>/state`, …
    ///
    /// Trailing `/` of `prefix` are ignored; an empty prefix gives bare
    /// names (`force`, `state`, …).
    pub fn new(prefix: &str) -> Self {
        let prefix = prefix.trim_end_matches('/');
        let name = |leaf: &str| {
            if prefix.is_empty() {
                leaf.to_owned()
            } else {
                format!("{prefix}/{leaf}")
            }
        };
        Self {
            force: name("force"),
            state: name("state"),
            voltage: name("voltage"),
            status: name("status"),
            control: name("control"),
            state_event: name("state_event"),
            force_event: name("force_event"),
        }
    }
}

impl Default for ServiceNames {
    /// The names under [`DEFAULT_PREFIX`].
    fn default() -> Self {
        Self::new(DEFAULT_PREFIX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ServiceName;

    #[test]
    fn default_names_are_under_vibroplant() {
        let names = ServiceNames::default();
        assert_eq!(names.force, "vibroplant/force");
        assert_eq!(names.state, "vibroplant/state");
        assert_eq!(names.voltage, "vibroplant/voltage");
        assert_eq!(names.status, "vibroplant/status");
        assert_eq!(names.control, "vibroplant/control");
        assert_eq!(names.state_event, "vibroplant/state_event");
        assert_eq!(names.force_event, "vibroplant/force_event");
    }

    #[test]
    fn trailing_slashes_and_empty_prefix() {
        assert_eq!(ServiceNames::new("lab/rig2/").force, "lab/rig2/force");
        assert_eq!(ServiceNames::new("").state, "state");
    }

    #[test]
    fn names_are_valid_iceoryx2_service_names() {
        let names = ServiceNames::new("lab/rig2");
        for name in [
            &names.force,
            &names.state,
            &names.voltage,
            &names.status,
            &names.control,
            &names.state_event,
            &names.force_event,
        ] {
            assert!(ServiceName::new(name).is_ok(), "{name}");
        }
    }
}
