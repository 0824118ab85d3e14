//! The external input — a force, or an electromagnet plant's two coil voltages:
//! validation, zero-order hold, the watchdog and the loss policy.
//!
//! Pure logic, no iceoryx2 and no clock: the tick loop hands every received
//! [`ForceCommand`](vibroplant_schemas::ForceCommand) or
//! [`VoltageCommand`](vibroplant_schemas::VoltageCommand) (as a [`Received`]) to
//! [`Input::receive`] with the tick's time, in every mode, and then asks for the input of the tick.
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
//! | a command was rejected this tick (wrong `schema_version`, `seq` 0 ("no command"), non-finite `force_n`, lockstep `target_tick` missing, past, a second one for the same tick, or `LOCKSTEP_WINDOW` or more ahead) | unchanged (last valid held) | `INPUT_REJECTED` |
//!
//! Commands that never reach these rules are counted too ([`admission`]): those the
//! force buffer overwrote (`overflowed`, from the gaps in a publisher's `seq`) and
//! those of a publisher that has left (`orphaned`: dropped, its commands waiting in
//! the window with them).

mod admission;
mod command;
mod outcome;
#[cfg(test)]
mod tests;

use vibroplant_schemas::{SCHEMA_VERSION, flags};

use crate::config::InputLossPolicy;
use admission::{Admission, Publishers};

pub(crate) use command::{InputKind, InputLimits, LOCKSTEP_WINDOW, Origin, Received, Rejection};
pub(crate) use outcome::{Applied, InputCounts, InputEvent, LossReason};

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
    publishers: Publishers,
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
            publishers: Publishers::new(),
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
        if command.seq == 0 {
            self.reject(tick, Rejection::NoCommand, on_event);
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
        match self.publishers.admit(origin, command.seq) {
            Admission::Orphaned => {
                self.counts.orphaned += 1;
                return;
            }
            Admission::Admitted { overflowed } => self.counts.overflowed += overflowed,
        }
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
        } else if command.seq == 0 {
            Rejection::NoCommand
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
    /// `PublisherGone`): if the held command is from it, the input is lost now. Its
    /// commands waiting for later ticks are dropped, and so is whatever of it is still
    /// queued (counted as `orphaned`): a controller that has gone does not drive on.
    pub(crate) fn publisher_left(
        &mut self,
        origin: Origin,
        reason: LossReason,
        tick: u64,
        on_event: &mut impl FnMut(InputEvent),
    ) {
        self.publishers.left(origin);
        for slot in &mut self.window {
            if slot.is_some_and(|(_, o)| o == origin) {
                *slot = None;
                self.counts.orphaned += 1;
            }
        }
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
