//! The zenoh key expressions of one prefix: `vibroplant/` followed by the
//! iceoryx2 service name (`schemas/LAYOUT.md`, "zenoh keys").

use vibroplant_schemas::ServiceNames;

/// The first chunk of every key.
pub const ROOT: &str = "vibroplant";

/// The key expressions of the plant on one prefix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BridgeKeys {
    /// `vibroplant/<prefix>/force`: `ForceCommand` bytes, controllers → expose.
    pub force: String,
    /// `vibroplant/<prefix>/voltage`: `VoltageCommand` bytes (an electromagnet
    /// plant's coil voltages), controllers → expose.
    pub voltage: String,
    /// `vibroplant/<prefix>/state`: `PlantState` bytes, expose → controllers.
    pub state: String,
    /// `vibroplant/<prefix>/status`: `ServerStatus` bytes, expose → monitors.
    pub status: String,
    /// `vibroplant/<prefix>/control`: queryable; query payload `ControlRequest`,
    /// reply payload `ControlResponse`.
    pub control: String,
    /// `vibroplant/<prefix>/alive/expose`: liveliness token of an expose bridge
    /// that holds a live server.
    pub expose_alive: String,
    /// `vibroplant/<prefix>/alive/controller`: under it, one liveliness token per
    /// attach bridge or zenoh controller (`…/controller/<zenoh id>`).
    pub controller_alive: String,
}

impl BridgeKeys {
    /// The keys of `prefix` (`vibroplant serve --prefix`).
    pub fn new(prefix: &str) -> Self {
        let names = ServiceNames::new(prefix);
        let key = |service: &str| format!("{ROOT}/{service}");
        let base = key(names.state.trim_end_matches("state").trim_end_matches('/'));
        Self {
            force: key(&names.force),
            voltage: key(&names.voltage),
            state: key(&names.state),
            status: key(&names.status),
            control: key(&names.control),
            expose_alive: format!("{base}/alive/expose"),
            controller_alive: format!("{base}/alive/controller"),
        }
    }

    /// The liveliness token key of one controller-side peer.
    pub fn controller_token(&self, id: &str) -> String {
        format!("{}/{id}", self.controller_alive)
    }

    /// The key expression matching every controller token.
    pub fn controller_tokens(&self) -> String {
        format!("{}/*", self.controller_alive)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_the_service_names_under_the_root() {
        let keys = BridgeKeys::new("lab/rig2");
        assert_eq!(keys.force, "vibroplant/lab/rig2/force");
        assert_eq!(keys.voltage, "vibroplant/lab/rig2/voltage");
        assert_eq!(keys.state, "vibroplant/lab/rig2/state");
        assert_eq!(keys.status, "vibroplant/lab/rig2/status");
        assert_eq!(keys.control, "vibroplant/lab/rig2/control");
        assert_eq!(keys.expose_alive, "vibroplant/lab/rig2/alive/expose");
        assert_eq!(
            keys.controller_token("ab12"),
            "vibroplant/lab/rig2/alive/controller/ab12"
        );
        for key in [&keys.force, &keys.voltage, &keys.state, &keys.expose_alive] {
            assert!(
                zenoh::key_expr::KeyExpr::try_from(key.as_str()).is_ok(),
                "{key}"
            );
        }
    }

    #[test]
    fn the_default_prefix_gives_a_doubled_root() {
        assert_eq!(
            BridgeKeys::new("vibroplant").state,
            "vibroplant/vibroplant/state"
        );
    }
}
