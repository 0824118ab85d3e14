//! What arrives: a [`Received`] command of either type, the [`InputLimits`] it is
//! checked against, and the [`Rejection`] of one that is refused.

use vibroplant_schemas::{ForceCommand, VoltageCommand};

use crate::config::{Config, InputLossPolicy, ServerConfig};

/// Which command type a plant takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum InputKind {
    /// [`ForceCommand`]: `value = [force_n, 0]`.
    Force,
    /// [`VoltageCommand`]: `value = voltage_v` (groups A, B).
    Voltage,
}

/// One received command, of either type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Received {
    pub kind: InputKind,
    pub schema_version: u32,
    pub seq: u64,
    pub sent_at_ns: u64,
    pub target_tick: u64,
    pub value: [f64; 2],
}

impl Received {
    pub(super) fn is_lockstep(&self) -> bool {
        self.target_tick != ForceCommand::NOT_LOCKSTEP
    }
}

impl From<&Received> for Received {
    fn from(c: &Received) -> Self {
        *c
    }
}

impl From<&ForceCommand> for Received {
    fn from(c: &ForceCommand) -> Self {
        Self {
            kind: InputKind::Force,
            schema_version: c.schema_version,
            seq: c.seq,
            sent_at_ns: c.sent_at_ns,
            target_tick: c.target_tick,
            value: [c.force_n, 0.0],
        }
    }
}

impl From<&VoltageCommand> for Received {
    fn from(c: &VoltageCommand) -> Self {
        Self {
            kind: InputKind::Voltage,
            schema_version: c.schema_version,
            seq: c.seq,
            sent_at_ns: c.sent_at_ns,
            target_tick: c.target_tick,
            value: c.voltage_v,
        }
    }
}

/// The publisher a command came from (iceoryx2 `UniquePublisherId::value()`).
pub(crate) type Origin = u128;

/// Lockstep: how many ticks ahead (the due tick included) a command may be sent.
pub(crate) const LOCKSTEP_WINDOW: usize = vibroplant_ipc::LOCKSTEP_WINDOW;

/// The limits and policies of the input, from `[server]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct InputLimits {
    /// Whether the plant uses the external input at all (`excitation.source` is
    /// `external` or `sum`). Without it commands only pace lockstep ticks.
    pub uses_force: bool,
    /// The command type the plant takes; the other is rejected.
    pub kind: InputKind,
    /// |value| above this is clamped, N (forces) or V (voltages).
    pub max_force_n: f64,
    /// A command older than this (since it was received) is lost, ns.
    pub timeout_ns: u64,
    pub on_loss: InputLossPolicy,
    /// Length of the `ramp` policy, ticks.
    pub ramp_ticks: u64,
}

impl InputLimits {
    /// The limits of `config`'s plant: forces, or an electromagnet's voltages.
    pub(crate) fn of(config: &Config) -> Self {
        let mut limits = Self::new(
            &config.server,
            config.integration.dt_s,
            config.excitation.uses_force(),
        );
        if config.exciter.is_electromagnet() {
            limits.kind = InputKind::Voltage;
            limits.max_force_n = config.exciter.max_voltage_v;
        }
        limits
    }

    pub(crate) fn new(server: &ServerConfig, dt_s: f64, uses_force: bool) -> Self {
        Self {
            uses_force,
            kind: InputKind::Force,
            max_force_n: server.max_force_n,
            timeout_ns: (server.input_timeout_ms * 1e6).round() as u64,
            on_loss: server.on_input_loss,
            ramp_ticks: (server.ramp_ms * 1e-3 / dt_s).round() as u64,
        }
    }
}

/// Why a command was not applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Rejection {
    /// `schema_version` is not [`SCHEMA_VERSION`](vibroplant_schemas::SCHEMA_VERSION).
    SchemaVersion { got: u32 },
    /// `seq` is 0, which the schema reserves for "no command".
    NoCommand,
    /// `force_n` (or a voltage) is NaN or ±inf.
    NonFinite { force_n: f64 },
    /// A command of the type this plant does not take (a force for an electromagnet
    /// plant, voltages for a force-driven one).
    WrongKind { got: InputKind },
    /// Lockstep: the command is for a tick that has already run.
    PastTick { target_tick: u64 },
    /// Lockstep: the command has no `target_tick` (`ForceCommand::NOT_LOCKSTEP`).
    NotLockstep,
    /// Lockstep: a command for `target_tick` is already waiting (the first one counts).
    DuplicateTick { target_tick: u64 },
    /// Lockstep: `target_tick` is [`LOCKSTEP_WINDOW`] or more ticks ahead of the due tick.
    TooFarAhead { target_tick: u64 },
}
