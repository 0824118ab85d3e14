//! What the input gives each tick: the [`Applied`] value and its flags, the
//! [`InputEvent`]s worth a log line, and the [`InputCounts`] since start.

use super::command::Rejection;

/// Why the watchdog declared the input lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LossReason {
    /// No valid command for longer than `input_timeout_ms`.
    Timeout { silent_ns: u64 },
    /// The iceoryx2 node of the last command's publisher is dead.
    PublisherDead,
    /// The last command's publisher disconnected.
    PublisherGone,
}

/// An input event worth a log line (printed off the RT thread, rate-limited).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum InputEvent {
    Rejected { tick: u64, rejection: Rejection },
    Saturated { tick: u64, force_n: f64 },
    Lost { tick: u64, reason: LossReason },
    Recovered { tick: u64, lost_ticks: u64 },
}

/// The external force of one tick and what the published sample says about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Applied {
    /// External force over this tick, N (0 when the plant does not use it); for an
    /// electromagnet plant `voltage_v[0]`.
    pub force_n: f64,
    /// External coil voltages over this tick (groups A, B), V; `[force_n, 0]` for a
    /// force-driven plant.
    pub voltage_v: [f64; 2],
    /// `INPUT_*` bits of [`flags`](vibroplant_schemas::flags).
    pub flags: u32,
    /// `seq` of the command the force came from; 0 if none.
    pub seq: u64,
    /// `sent_at_ns` of that command; 0 if none.
    pub sent_at_ns: u64,
    /// Tick time − `sent_at_ns` of that command, when there is one.
    pub age_ns: Option<u64>,
}

impl Applied {
    /// No external force (a paused or faulted plant); keeps the tick's input `flags`.
    pub(crate) fn none(flags: u32) -> Self {
        Self::zero(flags)
    }

    pub(super) fn zero(flags: u32) -> Self {
        Self::of([0.0; 2], flags, 0, 0, None)
    }

    pub(super) fn of(
        value: [f64; 2],
        flags: u32,
        seq: u64,
        sent_at_ns: u64,
        age_ns: Option<u64>,
    ) -> Self {
        Self {
            force_n: value[0],
            voltage_v: value,
            flags,
            seq,
            sent_at_ns,
            age_ns,
        }
    }
}

/// Counters since start (the loop publishes them).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct InputCounts {
    pub rejected: u64,
    pub saturated: u64,
    pub loss_events: u64,
    /// Commands the force buffer overwrote before the loop read them (gaps in a
    /// publisher's `seq`).
    pub overflowed: u64,
    /// Commands of a publisher that had left, dropped (queued or waiting for a tick).
    pub orphaned: u64,
}
