//! The external input — a force, or an electromagnet plant's two coil voltages:
//! validation, zero-order hold, the watchdog and the loss policy.
//!
//! Pure logic, no iceoryx2 and no clock: the tick loop hands every received
//! [`ForceCommand`] or [`VoltageCommand`] (as a [`Received`]) to [`Input::receive`]
//! with the tick's time, in every mode, and then asks for the input of the tick.
//! A force is the value `[force_n, 0]`; every rule below applies to each component
//! of the value alike (the limit being `exciter.max_voltage_v` for voltages). In lockstep a command waits in a window
//! keyed by its `target_tick` ([`LOCKSTEP_WINDOW`] ticks ahead) until its tick is
//! due, so no command — however far ahead, from whichever publisher — can hide
//! the one that is due. In real time a command whose `target_tick` is still ahead
//! waits in the same window (a controller sending ahead); one without a target, or
//! for a tick that has run, applies at once. Nothing here allocates.
//!
//! | situation | force applied | flags |
//! |-----------|---------------|-------|
//! | a valid command arrived this tick | its `force_n` (clamped to `max_force_n`) | `INPUT_SATURATED` if clamped |
//! | none arrived, the last one is younger than `input_timeout_ms` | the last valid one (zero-order hold) | `INPUT_STALE` |
//! | no command ever | 0 | `INPUT_STALE` |
//! | the last one is older than `input_timeout_ms`, or its publisher's node died | `on_input_loss`: 0, hold, or a ramp to 0 | `INPUT_STALE`, `INPUT_LOST` |
//! | a command was rejected this tick (wrong `schema_version`, non-finite `force_n`, lockstep `target_tick` missing, past, a second one for the same tick, or `LOCKSTEP_WINDOW` or more ahead) | unchanged (last valid held) | `INPUT_REJECTED` |

use vibroplant_schemas::{ForceCommand, SCHEMA_VERSION, VoltageCommand, flags};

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
    fn is_lockstep(&self) -> bool {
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
pub(crate) const LOCKSTEP_WINDOW: usize = 64;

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
    /// `schema_version` is not [`SCHEMA_VERSION`].
    SchemaVersion { got: u32 },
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

/// The last valid command.
#[derive(Debug, Clone, Copy)]
struct Held {
    value: [f64; 2],
    saturated: bool,
    seq: u64,
    sent_at_ns: u64,
    received_at_ns: u64,
    origin: Origin,
}

/// The input is lost since `since_tick` (the ramp starts there).
#[derive(Debug, Clone, Copy)]
struct Loss {
    since_tick: u64,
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
    /// `INPUT_*` bits of [`flags`].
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

    fn zero(flags: u32) -> Self {
        Self::of([0.0; 2], flags, 0, 0, None)
    }

    fn of(value: [f64; 2], flags: u32, seq: u64, sent_at_ns: u64, age_ns: Option<u64>) -> Self {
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
}

/// The input state of the loop.
#[derive(Debug)]
pub(crate) struct Input {
    limits: InputLimits,
    held: Option<Held>,
    loss: Option<Loss>,
    /// A valid command was taken this tick.
    fresh: bool,
    /// `INPUT_REJECTED` when a command was rejected this tick.
    tick_flags: u32,
    /// Lockstep: commands waiting for their tick, at `target_tick % LOCKSTEP_WINDOW`.
    window: [Option<(Received, Origin)>; LOCKSTEP_WINDOW],
    counts: InputCounts,
}

impl Input {
    pub(crate) fn new(limits: InputLimits) -> Self {
        Self {
            limits,
            held: None,
            loss: None,
            fresh: false,
            tick_flags: 0,
            window: [None; LOCKSTEP_WINDOW],
            counts: InputCounts::default(),
        }
    }

    pub(crate) fn counts(&self) -> InputCounts {
        self.counts
    }

    /// Whether any valid command has ever arrived.
    pub(crate) fn has_had_input(&self) -> bool {
        self.held.is_some()
    }

    /// Validates one received command; a valid one becomes the held command (the newest
    /// offered wins) and ends a loss.
    pub(crate) fn offer(
        &mut self,
        command: impl Into<Received>,
        origin: Origin,
        now_ns: u64,
        tick: u64,
        on_event: &mut impl FnMut(InputEvent),
    ) {
        let command = &command.into();
        if command.schema_version != SCHEMA_VERSION {
            let rejection = Rejection::SchemaVersion {
                got: command.schema_version,
            };
            self.reject(tick, rejection, on_event);
            return;
        }
        if command.kind != self.limits.kind {
            let rejection = Rejection::WrongKind { got: command.kind };
            self.reject(tick, rejection, on_event);
            return;
        }
        if !self.limits.uses_force {
            self.take(command, [0.0; 2], false, origin, now_ns, tick, on_event);
            return;
        }
        if let Some(&bad) = command.value.iter().find(|v| !v.is_finite()) {
            let rejection = Rejection::NonFinite { force_n: bad };
            self.reject(tick, rejection, on_event);
            return;
        }
        let limit = self.limits.max_force_n;
        let value = command.value.map(|v| v.clamp(-limit, limit));
        let saturated = value != command.value;
        if saturated {
            self.counts.saturated += 1;
            let over = command.value.iter().find(|v| v.abs() > limit);
            on_event(InputEvent::Saturated {
                tick,
                force_n: over.copied().unwrap_or(command.value[0]),
            });
        }
        self.take(command, value, saturated, origin, now_ns, tick, on_event);
    }

    /// Takes one received command: in lockstep it waits in the window for its
    /// `target_tick` (see [`Input::take_due`]). In real time (and fast mode) a
    /// command bound to a later tick waits there too — a controller may send ahead,
    /// so that its own scheduling delays do not leave the plant holding one sample
    /// of a waveform —; any other is offered at once (the newest valid one wins).
    pub(crate) fn receive(
        &mut self,
        command: impl Into<Received>,
        origin: Origin,
        now_ns: u64,
        tick: u64,
        lockstep: bool,
        on_event: &mut impl FnMut(InputEvent),
    ) {
        let command = &command.into();
        if lockstep || (command.is_lockstep() && command.target_tick > tick) {
            self.queue(command, origin, tick, on_event);
        } else {
            self.offer(command, origin, now_ns, tick, on_event);
        }
    }

    /// Lockstep: files a command under its `target_tick`. Commands of another schema
    /// version, without a target tick, for a tick that has run, for a tick that already
    /// has one, or [`LOCKSTEP_WINDOW`] or more ticks ahead of `tick` are rejected.
    fn queue(
        &mut self,
        command: &Received,
        origin: Origin,
        tick: u64,
        on_event: &mut impl FnMut(InputEvent),
    ) {
        let target_tick = command.target_tick;
        let rejection = if command.schema_version != SCHEMA_VERSION {
            Rejection::SchemaVersion {
                got: command.schema_version,
            }
        } else if !command.is_lockstep() {
            Rejection::NotLockstep
        } else if target_tick < tick {
            Rejection::PastTick { target_tick }
        } else if target_tick - tick >= LOCKSTEP_WINDOW as u64 {
            Rejection::TooFarAhead { target_tick }
        } else {
            let slot = &mut self.window[(target_tick % LOCKSTEP_WINDOW as u64) as usize];
            match slot {
                Some((waiting, _)) if waiting.target_tick == target_tick => {
                    Rejection::DuplicateTick { target_tick }
                }
                _ => {
                    *slot = Some((*command, origin));
                    return;
                }
            }
        };
        self.reject(tick, rejection, on_event);
    }

    /// Whether the command filed for `tick` has arrived (lockstep, or sent ahead in
    /// real time); if so it becomes the held command (received "now" for the watchdog: in lockstep every tick has its own
    /// command). A command for `tick` with a non-finite force still runs the tick, with
    /// the last valid force, and still counts as the controller's answer: the watchdog
    /// never trips in lockstep, whatever the machine's scheduling.
    pub(crate) fn take_due(
        &mut self,
        now_ns: u64,
        tick: u64,
        on_event: &mut impl FnMut(InputEvent),
    ) -> bool {
        let slot = &mut self.window[(tick % LOCKSTEP_WINDOW as u64) as usize];
        match *slot {
            Some((command, origin)) if command.target_tick == tick => {
                *slot = None;
                self.offer(command, origin, now_ns, tick, on_event);
                // The controller answered this tick, even if its force was rejected:
                // the link is alive. (In lockstep the wall clock between ticks is the
                // machine's business, never the plant's: nothing here may depend on it.)
                if let Some(held) = &mut self.held {
                    held.received_at_ns = now_ns;
                }
                true
            }
            _ => false,
        }
    }

    /// New limits (a control-plane `set`, e.g. of `excitation.source`); the held
    /// command and a loss stay.
    pub(crate) fn set_limits(&mut self, limits: InputLimits) {
        self.limits = limits;
    }

    /// Forgets the commands waiting for later ticks (after a reset of the tick count,
    /// or while a faulted lockstep plant answers with its frozen state).
    pub(crate) fn clear_pending(&mut self) {
        self.window = [None; LOCKSTEP_WINDOW];
    }

    /// Publisher `origin` died or disconnected (`reason` is `PublisherDead` or
    /// `PublisherGone`): if the held command is from it, the input is lost now.
    pub(crate) fn publisher_left(
        &mut self,
        origin: Origin,
        reason: LossReason,
        tick: u64,
        on_event: &mut impl FnMut(InputEvent),
    ) {
        if self.held.is_some_and(|h| h.origin == origin) && self.loss.is_none() {
            self.lose(tick, reason, on_event);
        }
    }

    /// The external force over `tick`, after the watchdog; ends the tick's bookkeeping.
    pub(crate) fn apply(
        &mut self,
        now_ns: u64,
        tick: u64,
        on_event: &mut impl FnMut(InputEvent),
    ) -> Applied {
        let mut flags = std::mem::take(&mut self.tick_flags);
        let fresh = std::mem::take(&mut self.fresh);
        if !self.limits.uses_force {
            return Applied::zero(flags);
        }
        let Some(held) = self.held else {
            return Applied::zero(flags | flags::INPUT_STALE);
        };
        let silent_ns = now_ns.saturating_sub(held.received_at_ns);
        if self.loss.is_none() && silent_ns > self.limits.timeout_ns {
            self.lose(tick, LossReason::Timeout { silent_ns }, on_event);
        }
        if !fresh {
            flags |= flags::INPUT_STALE;
        }
        let age_ns =
            (held.sent_at_ns != 0 && held.sent_at_ns <= now_ns).then(|| now_ns - held.sent_at_ns);
        let Some(loss) = self.loss else {
            if held.saturated {
                flags |= flags::INPUT_SATURATED;
            }
            return Applied::of(held.value, flags, held.seq, held.sent_at_ns, age_ns);
        };
        flags |= flags::INPUT_LOST;
        let value = match self.limits.on_loss {
            InputLossPolicy::Zero => [0.0; 2],
            InputLossPolicy::Hold => held.value,
            InputLossPolicy::Ramp => {
                let into = tick.saturating_sub(loss.since_tick);
                if into >= self.limits.ramp_ticks {
                    [0.0; 2]
                } else {
                    let left = 1.0 - into as f64 / self.limits.ramp_ticks as f64;
                    held.value.map(|v| v * left)
                }
            }
        };
        if value == [0.0; 2] {
            return Applied::of(value, flags, 0, 0, None);
        }
        if held.saturated {
            flags |= flags::INPUT_SATURATED;
        }
        // A lost input's age is not a measure of the link: kept out of the histogram.
        Applied::of(value, flags, held.seq, held.sent_at_ns, None)
    }

    #[allow(clippy::too_many_arguments)]
    fn take(
        &mut self,
        command: &Received,
        value: [f64; 2],
        saturated: bool,
        origin: Origin,
        now_ns: u64,
        tick: u64,
        on_event: &mut impl FnMut(InputEvent),
    ) {
        self.held = Some(Held {
            value,
            saturated,
            seq: command.seq,
            sent_at_ns: command.sent_at_ns,
            received_at_ns: now_ns,
            origin,
        });
        self.fresh = true;
        if let Some(loss) = self.loss.take() {
            let lost_ticks = tick.saturating_sub(loss.since_tick);
            on_event(InputEvent::Recovered { tick, lost_ticks });
        }
    }

    fn reject(&mut self, tick: u64, rejection: Rejection, on_event: &mut impl FnMut(InputEvent)) {
        self.counts.rejected += 1;
        self.tick_flags |= flags::INPUT_REJECTED;
        on_event(InputEvent::Rejected { tick, rejection });
    }

    fn lose(&mut self, tick: u64, reason: LossReason, on_event: &mut impl FnMut(InputEvent)) {
        self.counts.loss_events += 1;
        self.loss = Some(Loss { since_tick: tick });
        on_event(InputEvent::Lost { tick, reason });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn limits(on_loss: InputLossPolicy) -> InputLimits {
        InputLimits {
            uses_force: true,
            kind: InputKind::Force,
            max_force_n: 100.0,
            timeout_ns: 10 * MS,
            on_loss,
            ramp_ticks: 4,
        }
    }

    fn command(seq: u64, force_n: f64) -> ForceCommand {
        ForceCommand::new(seq, 1, force_n)
    }

    /// Runs `f` with an event sink and returns the events it produced.
    fn events(f: impl FnOnce(&mut dyn FnMut(InputEvent))) -> Vec<InputEvent> {
        let mut out = Vec::new();
        f(&mut |e| out.push(e));
        out
    }

    #[test]
    fn newest_valid_command_wins_and_is_held() {
        let mut input = Input::new(limits(InputLossPolicy::Zero));
        let mut sink = |_| {};
        input.offer(&command(1, 1.0), 7, 0, 0, &mut sink);
        input.offer(&command(2, 2.0), 7, 0, 0, &mut sink);
        let a = input.apply(MS, 0, &mut sink);
        assert_eq!((a.force_n, a.seq, a.flags), (2.0, 2, 0));
        assert_eq!(a.age_ns, Some(MS - 1));
        let a = input.apply(2 * MS, 1, &mut sink);
        assert_eq!((a.force_n, a.seq, a.flags), (2.0, 2, flags::INPUT_STALE));
    }

    #[test]
    fn no_command_yet_is_stale_zero_and_not_a_loss() {
        let mut input = Input::new(limits(InputLossPolicy::Hold));
        let a = input.apply(100 * MS, 0, &mut |_| panic!("no event expected"));
        assert_eq!((a.force_n, a.flags, a.seq), (0.0, flags::INPUT_STALE, 0));
        assert_eq!(input.counts().loss_events, 0);
    }

    #[test]
    fn non_finite_and_wrong_version_are_rejected_and_the_last_valid_held() {
        let mut input = Input::new(limits(InputLossPolicy::Zero));
        let mut sink = |_| {};
        input.offer(&command(1, 5.0), 7, 0, 0, &mut sink);
        input.apply(0, 0, &mut sink);
        let mut wrong = command(3, 9.0);
        wrong.schema_version = SCHEMA_VERSION + 1;
        let got = events(|sink| {
            let mut sink = |e| sink(e);
            input.offer(&command(2, f64::NAN), 7, 0, 1, &mut sink);
            input.offer(&command(2, f64::INFINITY), 7, 0, 1, &mut sink);
            input.offer(&command(2, f64::NEG_INFINITY), 7, 0, 1, &mut sink);
            input.offer(&wrong, 7, 0, 1, &mut sink);
        });
        assert_eq!(got.len(), 4);
        assert!(matches!(
            got[3],
            InputEvent::Rejected {
                rejection: Rejection::SchemaVersion { got },
                ..
            } if got == SCHEMA_VERSION + 1
        ));
        let a = input.apply(0, 1, &mut sink);
        assert_eq!(a.force_n, 5.0);
        assert_eq!(a.flags, flags::INPUT_REJECTED | flags::INPUT_STALE);
        assert_eq!(input.counts().rejected, 4);
        // The flag describes one tick only.
        assert_eq!(input.apply(0, 2, &mut sink).flags, flags::INPUT_STALE);
    }

    #[test]
    fn huge_force_is_saturated_and_flagged_while_held() {
        let mut input = Input::new(limits(InputLossPolicy::Zero));
        let mut sink = |_| {};
        input.offer(&command(1, -1e300), 7, 0, 0, &mut sink);
        let a = input.apply(0, 0, &mut sink);
        assert_eq!((a.force_n, a.flags), (-100.0, flags::INPUT_SATURATED));
        let a = input.apply(0, 1, &mut sink);
        assert_eq!(a.flags, flags::INPUT_SATURATED | flags::INPUT_STALE);
        assert_eq!(input.counts().saturated, 1);
    }

    #[test]
    fn silence_past_the_timeout_is_one_loss_event_and_a_new_command_recovers() {
        let mut input = Input::new(limits(InputLossPolicy::Zero));
        let mut sink = |_| {};
        input.offer(&command(1, 5.0), 7, 0, 0, &mut sink);
        assert_eq!(input.apply(10 * MS, 100, &mut sink).force_n, 5.0);
        let got = events(|sink| {
            let a = input.apply(10 * MS + 1, 101, &mut |e| sink(e));
            assert_eq!(a.force_n, 0.0);
            assert_eq!(a.flags, flags::INPUT_STALE | flags::INPUT_LOST);
            assert_eq!(a.seq, 0);
            input.apply(20 * MS, 102, &mut |e| sink(e));
        });
        assert_eq!(
            got,
            [InputEvent::Lost {
                tick: 101,
                reason: LossReason::Timeout {
                    silent_ns: 10 * MS + 1
                }
            }]
        );
        let got = events(|sink| {
            input.offer(&command(2, 3.0), 7, 30 * MS, 110, &mut |e| sink(e));
        });
        assert_eq!(
            got,
            [InputEvent::Recovered {
                tick: 110,
                lost_ticks: 9
            }]
        );
        let a = input.apply(30 * MS, 110, &mut sink);
        assert_eq!((a.force_n, a.flags), (3.0, 0));
        assert_eq!(input.counts().loss_events, 1);
    }

    #[test]
    fn a_dead_publisher_is_a_loss_only_if_it_sent_the_held_command() {
        let mut input = Input::new(limits(InputLossPolicy::Hold));
        let mut sink = |_| {};
        input.offer(&command(1, 5.0), 7, 0, 0, &mut sink);
        input.publisher_left(8, LossReason::PublisherDead, 0, &mut sink);
        assert_eq!(input.apply(0, 0, &mut sink).flags, 0);
        input.publisher_left(7, LossReason::PublisherDead, 1, &mut sink);
        let a = input.apply(0, 1, &mut sink);
        assert_eq!(a.force_n, 5.0, "hold keeps the last force");
        assert_eq!(a.flags, flags::INPUT_STALE | flags::INPUT_LOST);
        assert_eq!(a.seq, 1);
        assert_eq!(input.counts().loss_events, 1);
    }

    #[test]
    fn ramp_goes_linearly_to_zero() {
        let mut input = Input::new(limits(InputLossPolicy::Ramp));
        let mut sink = |_| {};
        input.offer(&command(1, 8.0), 7, 0, 0, &mut sink);
        let forces: Vec<f64> = (0..7)
            .map(|k| input.apply(11 * MS, 10 + k, &mut sink).force_n)
            .collect();
        assert_eq!(forces, [8.0, 6.0, 4.0, 2.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn without_external_force_commands_only_count_as_ticks() {
        let mut input = Input::new(InputLimits {
            uses_force: false,
            ..limits(InputLossPolicy::Zero)
        });
        let mut sink = |_| panic!("no event expected");
        input.offer(&command(1, f64::NAN), 7, 0, 0, &mut sink);
        let a = input.apply(100 * MS, 0, &mut sink);
        assert_eq!((a.force_n, a.flags, a.seq), (0.0, 0, 0));
    }

    fn receive_all(input: &mut Input, commands: &[ForceCommand], tick: u64) {
        for c in commands {
            input.receive(c, 7, 0, tick, true, &mut |_| {});
        }
    }

    #[test]
    fn lockstep_takes_the_command_for_the_tick_and_keeps_later_ones() {
        let mut input = Input::new(limits(InputLossPolicy::Zero));
        let commands = [
            command(1, 1.0).for_tick(0),
            command(2, 2.0),             // not lockstep: rejected
            command(3, 3.0).for_tick(0), // second one for tick 0: rejected
            command(4, 4.0).for_tick(2),
        ];
        receive_all(&mut input, &commands, 0);
        let mut sink = |_| {};
        assert!(input.take_due(0, 0, &mut sink));
        assert_eq!(input.apply(0, 0, &mut sink).force_n, 1.0);
        assert!(!input.take_due(0, 1, &mut sink));
        assert_eq!(input.counts().rejected, 2);
        assert!(!input.take_due(0, 1, &mut sink), "tick 2's command waits");
        receive_all(&mut input, &[command(5, 5.0).for_tick(3)], 1);
        assert!(input.take_due(0, 2, &mut sink));
        assert_eq!(input.apply(0, 2, &mut sink).force_n, 4.0);
        assert!(input.take_due(0, 3, &mut sink));
    }

    #[test]
    fn real_time_commands_sent_ahead_wait_for_their_tick_and_others_apply_at_once() {
        let mut input = Input::new(limits(InputLossPolicy::Zero));
        let mut sink = |_| {};
        let receive = |input: &mut Input, c: ForceCommand, tick: u64| {
            input.receive(&c, 7, tick * MS / 10, tick, false, &mut |_| {});
        };
        receive(&mut input, command(1, 1.0), 0); // no target tick: at once
        receive(&mut input, command(2, 2.0).for_tick(2), 0);
        receive(&mut input, command(3, 3.0).for_tick(3), 0);
        assert!(!input.take_due(0, 0, &mut sink));
        assert_eq!(input.apply(0, 0, &mut sink).force_n, 1.0);
        assert!(!input.take_due(0, 1, &mut sink));
        let a = input.apply(MS / 10, 1, &mut sink);
        assert_eq!((a.force_n, a.flags), (1.0, flags::INPUT_STALE));
        // Tick 2: the command sent ahead for it is fresh, and feeds the watchdog.
        assert!(input.take_due(2 * MS / 10, 2, &mut sink));
        let a = input.apply(2 * MS / 10, 2, &mut sink);
        assert_eq!((a.force_n, a.flags), (2.0, 0));
        assert_eq!(a.age_ns, Some(2 * MS / 10 - 1), "from its sent_at_ns = 1");
        // A late one (for a tick that has run) applies at once, as without a target;
        // the one due this tick is taken after it and wins.
        receive(&mut input, command(4, 4.0).for_tick(1), 3);
        assert!(input.take_due(3 * MS / 10, 3, &mut sink));
        assert_eq!(input.apply(3 * MS / 10, 3, &mut sink).force_n, 3.0);
        receive(&mut input, command(5, 5.0).for_tick(2), 4);
        assert!(!input.take_due(4 * MS / 10, 4, &mut sink));
        assert_eq!(input.apply(4 * MS / 10, 4, &mut sink).force_n, 5.0);
        assert_eq!(input.counts().rejected, 0);
        // The window's limits hold as in lockstep: a second command for a tick, or one
        // LOCKSTEP_WINDOW or more ahead, is rejected and counted.
        receive(&mut input, command(6, 6.0).for_tick(10), 4);
        receive(&mut input, command(7, 7.0).for_tick(10), 4);
        receive(
            &mut input,
            command(8, 8.0).for_tick(4 + LOCKSTEP_WINDOW as u64),
            4,
        );
        assert_eq!(input.counts().rejected, 2);
    }

    #[test]
    fn lockstep_non_finite_force_runs_the_tick_with_the_held_force() {
        let mut input = Input::new(limits(InputLossPolicy::Zero));
        let commands = [
            command(1, 1.0).for_tick(0),
            command(2, f64::NAN).for_tick(1),
        ];
        receive_all(&mut input, &commands, 0);
        let mut sink = |_| {};
        assert!(input.take_due(0, 0, &mut sink));
        input.apply(0, 0, &mut sink);
        assert!(input.take_due(0, 1, &mut sink));
        let a = input.apply(0, 1, &mut sink);
        assert_eq!(a.force_n, 1.0);
        assert_eq!(a.flags, flags::INPUT_REJECTED | flags::INPUT_STALE);
    }

    #[test]
    fn lockstep_stray_far_future_command_is_rejected_and_never_hides_the_due_one() {
        let mut input = Input::new(limits(InputLossPolicy::Zero));
        // A second publisher's stray command, far ahead, arrives first.
        let stray = command(99, 99.0).for_tick(1_000_000_000);
        input.receive(&stray, 8, 0, 0, true, &mut |_| {});
        // One at the window's edge is refused too; one just inside waits.
        let edge = command(98, 98.0).for_tick(LOCKSTEP_WINDOW as u64);
        let inside = command(97, 97.0).for_tick(LOCKSTEP_WINDOW as u64 - 1);
        receive_all(&mut input, &[edge, inside, command(1, 1.0).for_tick(0)], 0);
        let mut events = Vec::new();
        let mut sink = |e| events.push(e);
        assert!(
            input.take_due(0, 0, &mut sink),
            "the due command is not blocked"
        );
        let applied = input.apply(0, 0, &mut sink);
        assert_eq!(applied.force_n, 1.0);
        assert_eq!(applied.flags & flags::INPUT_REJECTED, flags::INPUT_REJECTED);
        assert_eq!(input.counts().rejected, 2);
        for tick in 1..LOCKSTEP_WINDOW as u64 - 1 {
            receive_all(&mut input, &[command(tick + 1, 0.0).for_tick(tick)], tick);
            assert!(input.take_due(0, tick, &mut sink));
            input.apply(0, tick, &mut sink);
        }
        assert!(input.take_due(0, LOCKSTEP_WINDOW as u64 - 1, &mut sink));
        assert_eq!(
            input
                .apply(0, LOCKSTEP_WINDOW as u64 - 1, &mut sink)
                .force_n,
            97.0
        );
    }

    #[test]
    fn lockstep_reset_forgets_waiting_commands() {
        let mut input = Input::new(limits(InputLossPolicy::Zero));
        receive_all(&mut input, &[command(1, 1.0).for_tick(3)], 0);
        input.clear_pending();
        assert!(!input.take_due(0, 3, &mut |_| {}));
    }

    #[test]
    fn lockstep_rejected_force_for_the_due_tick_keeps_the_watchdog_fed() {
        let mut input = Input::new(limits(InputLossPolicy::Zero));
        let mut sink = |_| {};
        receive_all(&mut input, &[command(1, 10.0).for_tick(0)], 0);
        assert!(input.take_due(0, 0, &mut sink));
        assert_eq!(input.apply(0, 0, &mut sink).force_n, 10.0);
        // The NaN for tick 1 arrives a minute later: a slow machine, not a lost link.
        let later = 60_000 * MS;
        receive_all(&mut input, &[command(2, f64::NAN).for_tick(1)], 1);
        assert!(input.take_due(later, 1, &mut sink));
        let applied = input.apply(later, 1, &mut sink);
        assert_eq!(applied.force_n, 10.0, "held, not lost");
        assert_eq!(applied.flags & flags::INPUT_LOST, 0);
        assert_eq!(input.counts().loss_events, 0);
    }
}
