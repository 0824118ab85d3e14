//! Events of the loop and their log lines.
//!
//! The loop never logs: it hands a [`LoopEvent`] (plain `Copy` data) to the telemetry
//! thread through a bounded channel, which prints it. Each kind of event prints at most
//! one line per status period; the rest of that period's events of the kind are
//! counted and summed up in one line when the period ends.

use vibroplant_schemas::SCHEMA_VERSION;

use serde_json::{Value, json};

use super::input::{InputEvent, LossReason, Rejection};
use super::overload::Overload;
use super::transport::PublishFault;
use crate::config::{InputLossPolicy, OverloadPolicy};

/// Something the loop wants logged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum LoopEvent {
    Input(InputEvent),
    /// A tick started `lateness_ns` late, ≥ one period; `missed` slots were dropped.
    Overrun {
        tick: u64,
        lateness_ns: u64,
        missed: u64,
    },
    /// The step of `tick` would have left a non-finite state.
    Fault {
        tick: u64,
        /// The armature struck the core (an electromagnet plant), else a non-finite step.
        strike: Option<vibroplant_plant::Strike>,
    },
    /// A state sample could not be published.
    Publish {
        tick: u64,
        fault: PublishFault,
    },
    /// `--schedule` change `index` was applied before `tick`.
    Scheduled {
        index: usize,
        tick: u64,
    },
    /// More than `server.max_overruns` overruns within `server.overrun_window_s`.
    Overload {
        overload: Overload,
        policy: OverloadPolicy,
    },
    /// The control plane's command, applied before `tick` (for a reset: the tick it
    /// left; the plant is then at tick 0).
    Control {
        tick: u64,
        action: ControlAction,
    },
}

/// What a control-plane command did (`vibroplant ctl`, `ControlClient`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum ControlAction {
    Pause,
    Resume,
    Reset,
    /// `set KEY=VALUE`: the change, as asked.
    Set(ShortText),
}

/// The kinds that are rate-limited separately.
const KINDS: [&str; 17] = [
    "commands rejected (wrong schema_version)",
    "commands rejected (non-finite force_n)",
    "commands rejected (target_tick already run)",
    "commands rejected (no target_tick in lockstep mode)",
    "commands rejected (second command for a tick)",
    "commands rejected (target_tick too far ahead)",
    "commands saturated",
    "input losses",
    "input recoveries",
    "overruns",
    "faults",
    "publish failures",
    "schedule changes",
    "overloads",
    "control actions",
    "commands rejected (wrong command type for the plant)",
    "commands rejected (seq 0: no command)",
];

impl LoopEvent {
    fn kind(&self) -> usize {
        match self {
            Self::Input(InputEvent::Rejected { rejection, .. }) => match rejection {
                Rejection::SchemaVersion { .. } => 0,
                Rejection::NonFinite { .. } => 1,
                Rejection::PastTick { .. } => 2,
                Rejection::NotLockstep => 3,
                Rejection::DuplicateTick { .. } => 4,
                Rejection::TooFarAhead { .. } => 5,
                Rejection::WrongKind { .. } => 15,
                Rejection::NoCommand => 16,
            },
            Self::Input(InputEvent::Saturated { .. }) => 6,
            Self::Input(InputEvent::Lost { .. }) => 7,
            Self::Input(InputEvent::Recovered { .. }) => 8,
            Self::Overrun { .. } => 9,
            Self::Fault { .. } => 10,
            Self::Publish { .. } => 11,
            Self::Scheduled { .. } => 12,
            Self::Overload { .. } => 13,
            Self::Control { .. } => 14,
        }
    }

    /// The tick the event belongs to.
    fn tick(&self) -> u64 {
        match *self {
            Self::Input(
                InputEvent::Rejected { tick, .. }
                | InputEvent::Saturated { tick, .. }
                | InputEvent::Lost { tick, .. }
                | InputEvent::Recovered { tick, .. },
            )
            | Self::Overrun { tick, .. }
            | Self::Fault { tick, .. }
            | Self::Publish { tick, .. }
            | Self::Scheduled { tick, .. }
            | Self::Control { tick, .. } => tick,
            Self::Overload { overload, .. } => overload.tick,
        }
    }
}

/// What the log lines need to know about the server.
#[derive(Debug, Clone)]
pub(crate) struct LogContext {
    pub max_force_n: f64,
    pub input_timeout_ms: f64,
    pub on_input_loss: InputLossPolicy,
    pub ramp_ms: f64,
    pub dt_s: f64,
    /// The `--schedule` changes, described.
    pub schedule: Vec<String>,
    /// `server.max_overruns` and `server.overrun_window_s`.
    pub max_overruns: u64,
    pub overrun_window_s: f64,
}

/// The text of one event.
pub(crate) fn describe(event: &LoopEvent, cx: &LogContext) -> String {
    let policy = || match cx.on_input_loss {
        InputLossPolicy::Zero => "applying zero force (on_input_loss = zero)".to_owned(),
        InputLossPolicy::Hold => "holding the last force (on_input_loss = hold)".to_owned(),
        InputLossPolicy::Ramp => format!(
            "ramping the last force to zero over {} ms (on_input_loss = ramp)",
            cx.ramp_ms
        ),
    };
    match *event {
        LoopEvent::Input(InputEvent::Rejected { tick, rejection }) => match rejection {
            Rejection::SchemaVersion { got } => format!(
                "input: command rejected at tick {tick}: schema_version {got}, this server speaks {SCHEMA_VERSION}"
            ),
            Rejection::NonFinite { force_n } => format!(
                "input: command rejected at tick {tick}: force_n = {force_n} is not finite; holding the last valid force"
            ),
            Rejection::PastTick { target_tick } => format!(
                "input: command rejected at tick {tick}: target_tick {target_tick} has already run"
            ),
            Rejection::NoCommand => format!(
                "input: command rejected at tick {tick}: seq 0 means \"no command\" (number commands from 1, one more each)"
            ),
            Rejection::NotLockstep => format!(
                "input: command rejected at tick {tick}: no target_tick, but the server runs in lockstep (send one per tick with target_tick = k)"
            ),
            Rejection::DuplicateTick { target_tick } => format!(
                "input: command rejected at tick {tick}: a command for target_tick {target_tick} is already waiting (the first one counts)"
            ),
            Rejection::WrongKind { got } => format!(
                "input: command rejected at tick {tick}: {}",
                match got {
                    super::input::InputKind::Force =>
                        "a ForceCommand, but this plant is an electromagnet (exciter.kind = electromagnet): send VoltageCommands on the `voltage` service",
                    super::input::InputKind::Voltage =>
                        "a VoltageCommand, but this plant takes forces (exciter.kind = force): send ForceCommands on the `force` service",
                }
            ),
            Rejection::TooFarAhead { target_tick } => format!(
                "input: command rejected at tick {tick}: target_tick {target_tick} is more than {} ticks ahead",
                super::input::LOCKSTEP_WINDOW - 1
            ),
        },
        LoopEvent::Input(InputEvent::Saturated { tick, force_n }) => format!(
            "input: force_n = {force_n} N saturated to ±{} N (server.max_force_n) at tick {tick}",
            cx.max_force_n
        ),
        LoopEvent::Input(InputEvent::Lost { tick, reason }) => {
            let why = match reason {
                LossReason::Timeout { silent_ns } => format!(
                    "no valid command for {:.1} ms (server.input_timeout_ms = {})",
                    silent_ns as f64 / 1e6,
                    cx.input_timeout_ms
                ),
                LossReason::PublisherDead => "the controller's process died".to_owned(),
                LossReason::PublisherGone => "the controller disconnected".to_owned(),
            };
            format!("input: lost at tick {tick}: {why}; {}", policy())
        }
        LoopEvent::Input(InputEvent::Recovered { tick, lost_ticks }) => format!(
            "input: recovered at tick {tick} after {:.3} s without a controller",
            lost_ticks as f64 * cx.dt_s
        ),
        LoopEvent::Overrun {
            tick,
            lateness_ns,
            missed,
        } => {
            let dropped = if missed > 0 {
                format!(", {missed} ticks dropped by the overrun policy")
            } else {
                String::new()
            };
            format!(
                "overrun: tick {tick} started {:.1} µs late{dropped}",
                lateness_ns as f64 / 1e3
            )
        }
        LoopEvent::Fault { tick, strike: None } => format!(
            "FAULT at tick {tick}: the step would leave a non-finite plant state; the plant is frozen (flag FAULTED) until a reset or stop"
        ),
        LoopEvent::Fault {
            tick,
            strike: Some(strike),
        } => format!(
            "FAULT at tick {tick}: the armature struck the core of magnet group {}: gap {:.3e} m < exciter.min_gap_m; the plant is frozen (flag FAULTED) until a reset or stop",
            ["A", "B"][strike.group],
            strike.gap_m
        ),
        LoopEvent::Publish { tick, fault } => {
            format!("transport: state of tick {tick} not published ({fault:?} failed)")
        }
        LoopEvent::Overload { overload, policy } => {
            let what = match policy {
                OverloadPolicy::Continue => "continuing (server.on_overload = continue)",
                OverloadPolicy::Freeze => {
                    "plant frozen (flag PAUSED) until the control plane's resume (server.on_overload = freeze)"
                }
                OverloadPolicy::Stop => "stopping (server.on_overload = stop)",
            };
            format!(
                "OVERLOAD at tick {}: {} overruns within {} s (server.max_overruns = {}); {what}",
                overload.tick, overload.overruns, cx.overrun_window_s, cx.max_overruns
            )
        }
        LoopEvent::Scheduled { index, tick } => format!(
            "schedule: change {} applied before tick {tick} ({})",
            index + 1,
            cx.schedule.get(index).map_or("?", |s| s.as_str())
        ),
        LoopEvent::Control { tick, action } => match action {
            ControlAction::Pause => format!("control: paused before tick {tick}"),
            ControlAction::Resume => format!("control: resumed before tick {tick}"),
            ControlAction::Reset => format!(
                "control: reset after tick {}: the plant is at rest at tick 0 (t = 0 s)",
                tick.saturating_sub(1)
            ),
            ControlAction::Set(what) => {
                format!("control: set {} before tick {tick}", what.as_str())
            }
        },
    }
}

/// One line of `--events FILE.jsonl`: `tick`, `t_s` (its simulated time), `kind`,
/// `message` (the log line's text) and the event's own fields. Keys are only ever added.
pub(crate) fn json_line(event: &LoopEvent, cx: &LogContext) -> String {
    let tick = event.tick();
    let (kind, details): (&str, Value) = match *event {
        LoopEvent::Input(InputEvent::Rejected { rejection, .. }) => {
            let (reason, extra) = match rejection {
                Rejection::SchemaVersion { got } => {
                    ("schema_version", json!({"schema_version": got}))
                }
                Rejection::NonFinite { force_n } => {
                    ("non_finite", json!({"force_n": format!("{force_n}")}))
                }
                Rejection::PastTick { target_tick } => {
                    ("past_tick", json!({"target_tick": target_tick}))
                }
                Rejection::NotLockstep => ("no_target_tick", json!({})),
                Rejection::NoCommand => ("seq_zero", json!({})),
                Rejection::DuplicateTick { target_tick } => {
                    ("duplicate_tick", json!({"target_tick": target_tick}))
                }
                Rejection::TooFarAhead { target_tick } => {
                    ("too_far_ahead", json!({"target_tick": target_tick}))
                }
                Rejection::WrongKind { got } => (
                    "wrong_command_type",
                    json!({"got": match got {
                        super::input::InputKind::Force => "ForceCommand",
                        super::input::InputKind::Voltage => "VoltageCommand",
                    }}),
                ),
            };
            let mut extra = extra;
            extra["reason"] = json!(reason);
            ("input_rejected", extra)
        }
        LoopEvent::Input(InputEvent::Saturated { force_n, .. }) => (
            "input_saturated",
            json!({"force_n": force_n, "max_force_n": cx.max_force_n}),
        ),
        LoopEvent::Input(InputEvent::Lost { reason, .. }) => {
            let reason = match reason {
                LossReason::Timeout { .. } => "timeout",
                LossReason::PublisherDead => "publisher_dead",
                LossReason::PublisherGone => "publisher_gone",
            };
            ("input_lost", json!({"reason": reason}))
        }
        LoopEvent::Input(InputEvent::Recovered { lost_ticks, .. }) => {
            ("input_recovered", json!({"lost_ticks": lost_ticks}))
        }
        LoopEvent::Overrun {
            lateness_ns,
            missed,
            ..
        } => (
            "overrun",
            json!({"lateness_ns": lateness_ns, "missed_ticks": missed}),
        ),
        LoopEvent::Fault { strike: None, .. } => ("fault", json!({})),
        LoopEvent::Fault {
            strike: Some(strike),
            ..
        } => ("fault", {
            let group = ["A", "B"][strike.group];
            json!({"struck_group": group, "gap_m": strike.gap_m})
        }),
        LoopEvent::Publish { fault, .. } => {
            ("publish_failure", json!({"fault": format!("{fault:?}")}))
        }
        LoopEvent::Scheduled { index, .. } => (
            "schedule_change",
            json!({"index": index, "change": cx.schedule.get(index)}),
        ),
        LoopEvent::Overload { overload, policy } => (
            "overload",
            json!({"overruns": overload.overruns, "policy": format!("{policy:?}").to_lowercase()}),
        ),
        LoopEvent::Control { action, .. } => {
            let (name, what) = match action {
                ControlAction::Pause => ("pause", None),
                ControlAction::Resume => ("resume", None),
                ControlAction::Reset => ("reset", None),
                ControlAction::Set(what) => ("set", Some(what.as_str().to_owned())),
            };
            let mut v = json!({"action": name});
            if let Some(what) = what {
                v["set"] = json!(what);
            }
            ("control", v)
        }
    };
    let mut line = json!({
        "tick": tick,
        "t_s": tick as f64 * cx.dt_s,
        "kind": kind,
        "message": describe(event, cx),
    });
    if let (Value::Object(line), Value::Object(details)) = (&mut line, details) {
        line.extend(details);
    }
    line.to_string()
}

/// Prints events, at most one line per kind and period.
#[derive(Debug)]
pub(crate) struct EventLog {
    context: LogContext,
    /// Events of each kind suppressed in the current period; `None` when none was
    /// printed in it yet.
    suppressed: [Option<u64>; KINDS.len()],
}

impl EventLog {
    pub(crate) fn new(context: LogContext) -> Self {
        Self {
            context,
            suppressed: [None; KINDS.len()],
        }
    }

    /// What the lines are written with.
    pub(crate) fn context(&self) -> &LogContext {
        &self.context
    }

    /// The line to print for `event`, or `None` when its kind already printed one this
    /// period.
    pub(crate) fn line(&mut self, event: &LoopEvent) -> Option<String> {
        if matches!(
            event,
            LoopEvent::Scheduled { .. } | LoopEvent::Control { .. }
        ) {
            // Few and planned: every one is worth its line.
            return Some(describe(event, &self.context));
        }
        let slot = &mut self.suppressed[event.kind()];
        match slot {
            Some(n) => {
                *n += 1;
                None
            }
            None => {
                *slot = Some(0);
                Some(describe(event, &self.context))
            }
        }
    }

    /// Ends a period: one line per kind with suppressed events.
    pub(crate) fn end_period(&mut self, period_s: f64) -> Vec<String> {
        let mut lines = Vec::new();
        for (kind, slot) in KINDS.iter().zip(self.suppressed.iter_mut()) {
            if let Some(n) = slot.take()
                && n > 0
            {
                lines.push(format!("{n} more {kind} in the last {period_s:.1} s"));
                // Still noisy: keep this kind quiet in the next period too.
                *slot = Some(0);
            }
        }
        lines
    }
}

/// A short text that travels in `Copy` events without allocating: up to
/// [`ShortText::CAPACITY`] bytes, cut on a character boundary (then ending in `…`).
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) struct ShortText {
    bytes: [u8; ShortText::CAPACITY],
    len: u8,
}

impl ShortText {
    pub(crate) const CAPACITY: usize = 64;

    pub(crate) fn new(text: &str) -> Self {
        let mut out = Self::default();
        let mut end = text.len().min(Self::CAPACITY);
        if end < text.len() {
            end = Self::CAPACITY - '…'.len_utf8();
            while !text.is_char_boundary(end) {
                end -= 1;
            }
        }
        out.bytes[..end].copy_from_slice(&text.as_bytes()[..end]);
        let mut len = end;
        if end < text.len() {
            let dots = "…".as_bytes();
            out.bytes[end..end + dots.len()].copy_from_slice(dots);
            len += dots.len();
        }
        out.len = len as u8;
        out
    }

    pub(crate) fn as_str(&self) -> &str {
        std::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("?")
    }
}

impl Default for ShortText {
    fn default() -> Self {
        Self {
            bytes: [0; Self::CAPACITY],
            len: 0,
        }
    }
}

impl std::fmt::Debug for ShortText {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.as_str().fmt(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_strike_names_the_magnet_group_and_its_gap() {
        let event = LoopEvent::Fault {
            tick: 30,
            strike: Some(vibroplant_plant::Strike {
                group: 1,
                gap_m: 9.5e-5,
            }),
        };
        let line = describe(&event, &cx());
        assert!(
            line.starts_with(
                "FAULT at tick 30: the armature struck the core of magnet group B: gap 9.500e-5 m"
            ),
            "{line}"
        );
    }

    fn cx() -> LogContext {
        LogContext {
            max_force_n: 5000.0,
            input_timeout_ms: 10.0,
            on_input_loss: InputLossPolicy::Zero,
            ramp_ms: 50.0,
            dt_s: 1e-4,
            schedule: Vec::new(),
            max_overruns: 100,
            overrun_window_s: 1.0,
        }
    }

    fn nan(tick: u64) -> LoopEvent {
        LoopEvent::Input(InputEvent::Rejected {
            tick,
            rejection: Rejection::NonFinite { force_n: f64::NAN },
        })
    }

    #[test]
    fn one_line_per_kind_and_period_then_a_count() {
        let mut log = EventLog::new(cx());
        let first = log.line(&nan(1)).unwrap();
        assert!(first.contains("force_n = NaN is not finite"), "{first}");
        assert!(log.line(&nan(2)).is_none());
        assert!(log.line(&nan(3)).is_none());
        let other = LoopEvent::Input(InputEvent::Saturated {
            tick: 4,
            force_n: 1e9,
        });
        assert!(log.line(&other).is_some());
        assert_eq!(
            log.end_period(1.0),
            ["2 more commands rejected (non-finite force_n) in the last 1.0 s"]
        );
        // The kind stayed noisy: the next period only counts it.
        assert!(log.line(&nan(5)).is_none());
        assert_eq!(log.end_period(1.0).len(), 1);
        // A quiet period re-arms it.
        assert!(log.end_period(1.0).is_empty());
        assert!(log.line(&nan(6)).is_some());
    }

    #[test]
    fn loss_lines_name_the_reason_and_the_policy() {
        let lost = LoopEvent::Input(InputEvent::Lost {
            tick: 9,
            reason: LossReason::Timeout {
                silent_ns: 10_100_000,
            },
        });
        assert_eq!(
            describe(&lost, &cx()),
            "input: lost at tick 9: no valid command for 10.1 ms (server.input_timeout_ms = 10); applying zero force (on_input_loss = zero)"
        );
    }
}
