//! What crosses between the server's threads: the plain-data types and the bounded
//! channels that carry them, built in one place with named capacities.
//!
//! ```text
//!  supervisor ──Departure──▶ loop ──TickSample, LoopEvent──▶ telemetry
//!  supervisor ──Command────▶ loop ──Ack──▶ supervisor
//!                            loop ──RecordRow──▶ recorder
//!  every thread reads the LoopCounters the loop stores
//! ```
//!
//! The loop writes with `try_send` and reads with `try_recv`: it never waits, and what
//! does not fit is counted (`telemetry_drops`, `record_drops`).

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use crossbeam_channel::{Receiver, Sender, bounded};
use vibroplant_plant::{RangeError, Stepper, Tick};
use vibroplant_schemas::run_state;

use super::events::{LoopEvent, ShortText};
use super::input::{InputCounts, InputLimits, Origin};
use super::transport::Departure;
use crate::config::Config;

/// Tick samples to the telemetry thread: 6.5 s at 10 kHz.
pub(crate) const TICK_CAPACITY: usize = 1 << 16;
/// Events to the telemetry thread (rate-limited there; bursts fit).
pub(crate) const EVENT_CAPACITY: usize = 1024;
/// Rows to the recorder: 6.5 s at 10 kHz.
pub(crate) const ROW_CAPACITY: usize = 1 << 16;
/// Force publishers that left, from the supervisor's watch.
pub(crate) const DEPARTURE_CAPACITY: usize = 64;
/// Control-plane commands to the loop, and their acknowledgements.
pub(crate) const COMMAND_CAPACITY: usize = 8;
/// How often the telemetry and recorder threads drain their channels. They poll instead
/// of blocking so that the loop's `try_send` never has a sleeping receiver to wake (a
/// futex syscall per tick).
pub(crate) const DRAIN_PERIOD: std::time::Duration = std::time::Duration::from_millis(2);

/// The loop's counters since start: written by the tick loop, read by everyone.
#[derive(Debug, Default)]
pub(crate) struct LoopCounters {
    /// Ticks stepped.
    pub ticks: AtomicU64,
    /// Ticks (after the grace period) that started ≥ one period late.
    pub overruns: AtomicU64,
    /// Slots dropped by the overrun policy.
    pub missed_ticks: AtomicU64,
    pub rejected_inputs: AtomicU64,
    pub saturated_inputs: AtomicU64,
    pub input_loss_events: AtomicU64,
    /// Commands the force buffer overwrote before the loop read them.
    pub overflowed_commands: AtomicU64,
    /// Commands of publishers that had left, dropped.
    pub orphaned_commands: AtomicU64,
    /// Tick samples and events the telemetry thread never got.
    pub telemetry_drops: AtomicU64,
    /// Recording rows lost to back-pressure.
    pub record_drops: AtomicU64,
    /// State samples that could not be published.
    pub publish_faults: AtomicU64,
    /// Departures the supervisor could not hand to the loop.
    pub departure_drops: AtomicU64,
    /// The tick the plant is at.
    pub sim_tick: AtomicU64,
    /// One of `run_state`.
    pub run_state: AtomicU32,
}

impl LoopCounters {
    pub(crate) fn new() -> Self {
        let c = Self::default();
        c.run_state.store(run_state::RUNNING, Ordering::Relaxed);
        c
    }

    pub(crate) fn get(counter: &AtomicU64) -> u64 {
        counter.load(Ordering::Relaxed)
    }

    pub(crate) fn bump(counter: &AtomicU64) {
        counter.fetch_add(1, Ordering::Relaxed);
    }

    /// Stores the input's counts (the loop, after each tick and while it waits).
    #[inline]
    pub(crate) fn store_inputs(&self, counts: InputCounts) {
        self.rejected_inputs
            .store(counts.rejected, Ordering::Relaxed);
        self.saturated_inputs
            .store(counts.saturated, Ordering::Relaxed);
        self.input_loss_events
            .store(counts.loss_events, Ordering::Relaxed);
        self.overflowed_commands
            .store(counts.overflowed, Ordering::Relaxed);
        self.orphaned_commands
            .store(counts.orphaned, Ordering::Relaxed);
    }
}

/// What the loop measured in one tick, for the telemetry thread.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TickSample {
    pub tick: u64,
    /// Displacements (tray, frame, armature), m.
    pub x_m: [f64; 3],
    pub flags: u32,
    /// Outside the start-up grace period: the timings below go into the histograms.
    pub measured: bool,
    /// Wake − deadline (real-time mode only), ns.
    pub lateness_ns: Option<u64>,
    /// Tick start − previous tick start, ns.
    pub period_ns: Option<u64>,
    /// Work of the tick: input, step, publish, ns.
    pub step_ns: u64,
    /// Tick start − `sent_at_ns` of the applied command, ns.
    pub input_age_ns: Option<u64>,
    /// Where the tick's time went (the execution-time monitor).
    pub phases: Phases,
}

/// The execution-time monitor of one tick (Simulink Real-Time's TET, OPAL-RT's
/// OpMonitor): each phase of the iteration, ns, from a handful of clock reads on the loop.
/// `u32` keeps the sample small; a phase longer than 4.29 s saturates.
///
/// ```text
///  ... done(k−1) ─idle─▶ wake(k) ─inputs─▶ ─integrate─▶ ─publish─▶ ─notify─▶ ─handoff─▶ done(k)
///                        └──────────────────────── compute (TET) ─────────────────────┘
/// ```
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Phases {
    /// Departures, queued commands, validation, watchdog (`Inbox::take`, `Input::apply`).
    pub inputs_ns: u32,
    /// The plant step and the wire sample.
    pub integrate_ns: u32,
    /// Loan, write and send of the `PlantState` sample.
    pub publish_ns: u32,
    /// The `state_event` notification (0 with `server.state_notify = "off"`).
    pub notify_ns: u32,
    /// Recorder row, shared counters, loop events (the telemetry sample's own
    /// `try_send` falls into the next tick's idle time).
    pub handoff_ns: u32,
    /// Wake-up to the end of the hand-off: the computation time of the tick.
    pub compute_ns: u32,
    /// End of the previous tick's hand-off to this wake-up: the wait, control commands,
    /// the previous telemetry hand-off. `None` for the first tick.
    pub idle_ns: Option<u32>,
}

impl Phases {
    /// `later − earlier` in ns, saturated to `u32`.
    #[inline]
    pub(crate) fn span(earlier_ns: u64, later_ns: u64) -> u32 {
        u32::try_from(later_ns.saturating_sub(earlier_ns)).unwrap_or(u32::MAX)
    }
}

/// One row of the recording: the tick's sample and its `PlantState.flags`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RecordRow {
    pub tick: Tick,
    pub flags: u32,
}

/// A new discretization and input limits, computed off the RT thread. Plain fixed-size
/// data: moving it into the loop and dropping the old one never allocates.
#[derive(Debug, Clone)]
pub(crate) struct Retune {
    pub stepper: Stepper,
    pub limits: InputLimits,
    /// What changed (`plant.m_a=70`), for the loop's event.
    pub what: ShortText,
}

impl Retune {
    /// Discretizes `config` (call off the RT thread).
    pub(crate) fn new(config: &Config) -> Result<Self, RangeError> {
        Ok(Self {
            stepper: Stepper::from_config(&config.physics())?,
            limits: InputLimits::of(config),
            what: ShortText::default(),
        })
    }

    /// Names the change for the event log.
    pub(crate) fn with_what(mut self, what: &str) -> Self {
        self.what = ShortText::new(what);
        self
    }
}

/// What the loop does at the next tick boundary.
#[derive(Debug, Clone)]
// `Retune` travels by value (no `Box`) so the loop never frees memory.
#[allow(clippy::large_enum_variant)]
pub(crate) enum Action {
    /// Stop stepping; keep publishing the frozen state with `PAUSED`.
    Pause,
    Resume,
    /// Rest at tick 0; clears a fault; the next sample carries `RESET`.
    Reset,
    /// New plant or excitation parameters from this tick on.
    Retune(Retune),
}

/// One control command to the loop; `id` pairs it with its [`Ack`].
#[derive(Debug, Clone)]
pub(crate) struct Command {
    pub id: u64,
    pub action: Action,
}

/// The loop applied command `id` before running `tick`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Ack {
    pub id: u64,
    pub tick: u64,
}

/// The loop's events to the telemetry thread; a full channel is a counted drop.
#[derive(Debug, Clone)]
pub(crate) struct EventSink {
    tx: Sender<LoopEvent>,
    counters: Arc<LoopCounters>,
}

impl EventSink {
    #[inline]
    pub(crate) fn emit(&self, event: LoopEvent) {
        if self.tx.try_send(event).is_err() {
            LoopCounters::bump(&self.counters.telemetry_drops);
        }
    }
}

/// The loop's ends of the channels.
#[derive(Debug)]
pub(crate) struct LoopLinks {
    pub counters: Arc<LoopCounters>,
    pub events: EventSink,
    pub ticks: Sender<TickSample>,
    /// `None` without `--record`.
    pub rows: Option<Sender<RecordRow>>,
    /// Force publishers that died or left, from the supervisor.
    pub departures: Receiver<(Origin, Departure)>,
    /// Control-plane commands, from the supervisor, and their acknowledgements.
    pub commands: Receiver<Command>,
    pub acks: Sender<Ack>,
}

/// The other threads' ends.
#[derive(Debug)]
pub(crate) struct PeerLinks {
    pub ticks: Receiver<TickSample>,
    pub events: Receiver<LoopEvent>,
    pub rows: Option<Receiver<RecordRow>>,
    pub departures: Sender<(Origin, Departure)>,
    pub commands: Sender<Command>,
    pub acks: Receiver<Ack>,
}

/// Every channel of one server, with the shared counters.
pub(crate) fn channels(recording: bool) -> (LoopLinks, PeerLinks) {
    let counters = Arc::new(LoopCounters::new());
    let (ticks_tx, ticks_rx) = bounded(TICK_CAPACITY);
    let (events_tx, events_rx) = bounded(EVENT_CAPACITY);
    let (rows_tx, rows_rx) = if recording {
        let (tx, rx) = bounded(ROW_CAPACITY);
        (Some(tx), Some(rx))
    } else {
        (None, None)
    };
    let (departures_tx, departures_rx) = bounded(DEPARTURE_CAPACITY);
    let (commands_tx, commands_rx) = bounded(COMMAND_CAPACITY);
    let (acks_tx, acks_rx) = bounded(COMMAND_CAPACITY);
    let loop_links = LoopLinks {
        events: EventSink {
            tx: events_tx,
            counters: counters.clone(),
        },
        counters,
        ticks: ticks_tx,
        rows: rows_tx,
        departures: departures_rx,
        commands: commands_rx,
        acks: acks_tx,
    };
    let peers = PeerLinks {
        ticks: ticks_rx,
        events: events_rx,
        rows: rows_rx,
        departures: departures_tx,
        commands: commands_tx,
        acks: acks_rx,
    };
    (loop_links, peers)
}
