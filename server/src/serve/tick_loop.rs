//! The loop: one iteration per tick, on the real-time thread.
//!
//! Tick k: wait for its start (deadline, lockstep command, or at once), take the newest
//! valid force command, step the plant from t_k to t_{k+1}, publish the sample of tick k
//! (state at t_k, force over [t_k, t_{k+1})) zero-copy and notify `state_event`, then
//! hand the tick's numbers to the telemetry and recorder threads. Control-plane commands
//! and `--schedule` changes are applied at the top of an iteration, before the tick.
//! Nothing in the iteration allocates (except inside iceoryx2's `loan_uninit`, see
//! `tests.rs`), blocks on I/O or logs: results leave through bounded channels with
//! `try_send`, and whatever does not fit is counted.

use std::sync::atomic::Ordering;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender};
use vibroplant_schemas::{PlantState, SCHEMA_VERSION, flags, run_state};

use super::channels::{
    Ack, Action, EventSink, LoopCounters, LoopLinks, Phases, RecordRow, TickSample,
};
use super::events::{ControlAction, LoopEvent};
use super::input::{Applied, Input, InputEvent, LossReason, Origin};
use super::overload::{Overload, OverloadSetup, OverloadWatch};
use super::pacing::TickPacer;
use super::schedule::Scheduled;
use super::signals;
use super::transport::{Departure, LoopPorts};
use crate::config::{Mode, OverloadPolicy, OverrunPolicy};
use crate::rt::{Timing, now_ns};
use vibroplant_plant::{Rig, Tick};

/// Lockstep: how long the loop spins on the subscriber before it sleeps on
/// `force_event` (a controller that answers within this wakes no one).
const LOCKSTEP_SPIN_NS: u64 = 50_000;
/// Lockstep: after this much of [`LOCKSTEP_SPIN_NS`] the spin yields the CPU at each
/// poll. A local controller answers sooner (the latency bench: ≈ 2 µs); one behind a
/// bridge needs the processes that carry its command — on a host with fewer cores
/// than busy threads, a pure spin kept them from running for its whole 50 µs.
const LOCKSTEP_PURE_SPIN_NS: u64 = 5_000;
/// Lockstep: the longest sleep on `force_event` between checks for a stop request, a
/// control command, and commands sent without a notification.
const LOCKSTEP_SLEEP: Duration = Duration::from_millis(1);

/// How the loop runs.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LoopSetup {
    pub mode: Mode,
    pub timing: Timing,
    pub rate_hz: f64,
    pub overrun_policy: OverrunPolicy,
    pub max_catch_up_ticks: u64,
    /// Leading ticks kept out of the timing statistics and the overrun count.
    pub grace_ticks: u64,
    /// Lockstep: the longest wait for a tick's command once a first one arrived, ns.
    pub lockstep_timeout_ns: u64,
    /// Stop after this many ticks (`--duration`); in real time dropped slots count.
    pub max_slots: Option<u64>,
    /// Notify `state_event` after each sample (`server.state_notify = "every_tick"`).
    pub notify_state: bool,
    /// `server.max_overruns`, `overrun_window_s`, `on_overload`.
    pub overload: OverloadSetup,
    /// Test hook: late wake-ups injected into the real-time clock.
    #[cfg(test)]
    pub late_slots: Option<super::pacing::LateSlots>,
}

/// Why the loop returned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum LoopEnd {
    /// SIGINT/SIGTERM (or a stop request).
    Stopped,
    /// `--duration` reached.
    DurationReached,
    /// Lockstep: no command for `tick` within `server.lockstep_timeout_ms`.
    LockstepTimeout { tick: u64, waited_ns: u64 },
    /// `server.on_overload = "stop"`: more than `server.max_overruns` overruns within
    /// `server.overrun_window_s`.
    Overload(Overload),
}

/// Runs ticks until a stop request, the end of `--duration`, or a lockstep timeout.
pub(crate) fn run_loop(
    ports: &LoopPorts,
    plant: &mut Rig,
    input: &mut Input,
    setup: &LoopSetup,
    schedule: &[Scheduled],
    links: &LoopLinks,
) -> LoopEnd {
    let mut clock = Clock::new(setup);
    let mut book = Book::new(setup);
    let mut control = Control::default();
    let events = &links.events;
    let inbox = Inbox {
        ports,
        departures: &links.departures,
        lockstep: setup.mode == Mode::Lockstep,
    };
    loop {
        if signals::stop_requested() {
            return LoopEnd::Stopped;
        }
        if setup.max_slots.is_some_and(|max| book.slots >= max) {
            return LoopEnd::DurationReached;
        }
        control.apply(plant, input, schedule, links);
        let start = match clock.next_start(&inbox, input, plant, control.paused, links) {
            Next::Tick(start) => start,
            Next::Control => continue,
            Next::End(end) => return end,
        };
        let tick = plant.tick();
        if !start.inputs_taken {
            inbox.take(input, events, start.wake_ns, tick);
            if !inbox.lockstep {
                // Commands sent ahead for this tick (real time, fast).
                input.take_due(start.wake_ns, tick, &mut |e| {
                    events.emit(LoopEvent::Input(e))
                });
            }
        }
        let mut applied = input.apply(start.wake_ns, tick, &mut |e| {
            events.emit(LoopEvent::Input(e))
        });
        let inputs_ns = now_ns();
        let frozen = control.paused || plant.is_faulted();
        let state = if frozen {
            applied = Applied::none(applied.flags);
            plant.hold()
        } else if plant.is_electromagnet() {
            plant.step_coil(applied.voltage_v)
        } else {
            plant.step(applied.force_n)
        };
        let stepped = !frozen && !plant.is_faulted();
        if !frozen && plant.is_faulted() {
            let strike = plant.strike();
            events.emit(LoopEvent::Fault { tick, strike });
            control.publish_run_state(plant, &links.counters);
        }
        let flags = applied.flags
            | bit(start.overrun, flags::OVERRUN)
            | bit(plant.is_faulted(), flags::FAULTED)
            | bit(control.paused, flags::PAUSED)
            | bit(std::mem::take(&mut control.reset), flags::RESET);
        let sample = wire_sample(&state, &applied, flags);
        let sent_ns = publish(ports, events, &links.counters, sample, setup.notify_state);
        let end_ns = now_ns();
        if stepped && let Some(rows) = &links.rows {
            record(rows, &links.counters, &state, flags);
        }
        let done = Done {
            start,
            state,
            age_ns: applied.age_ns,
            flags,
            stepped,
            at: [inputs_ns, sample.published_at_ns, sent_ns, end_ns],
        };
        if let Some(overload) = book.account(setup, links, input, &done, plant.tick()) {
            links.events.emit(LoopEvent::Overload {
                overload,
                policy: setup.overload.policy,
            });
            match setup.overload.policy {
                OverloadPolicy::Continue => {}
                OverloadPolicy::Freeze => control.freeze(plant, &links.counters),
                OverloadPolicy::Stop => return LoopEnd::Overload(overload),
            }
        }
    }
}

#[inline]
fn bit(on: bool, flag: u32) -> u32 {
    if on { flag } else { 0 }
}

/// Pause, reset and parameter changes, applied between ticks.
#[derive(Debug, Default)]
struct Control {
    paused: bool,
    /// The next sample carries `RESET`.
    reset: bool,
    /// Index of the next `--schedule` change.
    next_change: usize,
}

impl Control {
    /// Applies the schedule's changes due now and every queued control command.
    #[inline]
    fn apply(
        &mut self,
        plant: &mut Rig,
        input: &mut Input,
        schedule: &[Scheduled],
        links: &LoopLinks,
    ) {
        while let Some(change) = schedule.get(self.next_change)
            && change.tick <= plant.tick()
        {
            let retune = change.retune.clone();
            plant.retune(retune.stepper);
            input.set_limits(retune.limits);
            links.events.emit(LoopEvent::Scheduled {
                index: self.next_change,
                tick: plant.tick(),
            });
            self.next_change += 1;
        }
        while let Ok(command) = links.commands.try_recv() {
            let tick = plant.tick();
            let action = match command.action {
                Action::Pause => {
                    self.paused = true;
                    ControlAction::Pause
                }
                Action::Resume => {
                    self.paused = false;
                    ControlAction::Resume
                }
                Action::Reset => {
                    plant.reset();
                    input.clear_pending();
                    self.reset = true;
                    ControlAction::Reset
                }
                Action::Retune(retune) => {
                    plant.retune(retune.stepper);
                    input.set_limits(retune.limits);
                    ControlAction::Set(retune.what)
                }
            };
            links.events.emit(LoopEvent::Control { tick, action });
            self.publish_run_state(plant, &links.counters);
            let ack = Ack {
                id: command.id,
                tick: plant.tick(),
            };
            let _ = links.acks.try_send(ack);
        }
    }

    /// `on_overload = "freeze"`: hold the state, flagged `PAUSED`, until `resume`.
    fn freeze(&mut self, plant: &Rig, counters: &LoopCounters) {
        self.paused = true;
        self.publish_run_state(plant, counters);
    }

    fn publish_run_state(&self, plant: &Rig, counters: &LoopCounters) {
        let state = if plant.is_faulted() {
            run_state::FAULTED
        } else if self.paused {
            run_state::PAUSED
        } else {
            run_state::RUNNING
        };
        counters.run_state.store(state, Ordering::Relaxed);
    }
}

/// When and how late a tick started.
#[derive(Debug, Clone, Copy)]
struct Start {
    wake_ns: u64,
    /// Real time only.
    lateness_ns: Option<u64>,
    overrun: bool,
    /// Slots dropped by the overrun policy before this tick.
    missed: u64,
    /// Lockstep: the wait for the command has just taken the departures and every queued
    /// command (`Inbox::take`), so the tick does not take them again.
    inputs_taken: bool,
}

impl Start {
    fn at(wake_ns: u64) -> Self {
        Self {
            wake_ns,
            lateness_ns: None,
            overrun: false,
            missed: 0,
            inputs_taken: false,
        }
    }
}

/// What the clock decided.
#[derive(Debug, Clone, Copy)]
enum Next {
    Tick(Start),
    /// Lockstep: a control command arrived while waiting; apply it first.
    Control,
    End(LoopEnd),
}

/// Decides when each tick starts.
#[derive(Debug)]
struct Clock {
    setup: LoopSetup,
    pacer: TickPacer,
    /// Paces a paused or faulted lockstep or fast server: it publishes its frozen state
    /// at the tick rate, sleeping in between. Restarted on entering the frozen state.
    frozen: Option<TickPacer>,
}

impl Clock {
    fn new(setup: &LoopSetup) -> Self {
        #[allow(unused_mut)]
        let mut pacer = Self::pacer(setup, setup.timing);
        #[cfg(test)]
        {
            pacer.late_slots = setup.late_slots;
        }
        Self {
            setup: *setup,
            pacer,
            frozen: None,
        }
    }

    fn pacer(setup: &LoopSetup, timing: Timing) -> TickPacer {
        TickPacer::new(
            timing,
            setup.rate_hz,
            setup.overrun_policy,
            setup.max_catch_up_ticks,
        )
    }

    fn next_start(
        &mut self,
        inbox: &Inbox,
        input: &mut Input,
        plant: &Rig,
        paused: bool,
        links: &LoopLinks,
    ) -> Next {
        if self.setup.mode == Mode::Realtime {
            // New peers are connected in the wait, not inside the tick's send.
            let wake = self.pacer.wait(|| inbox.ports.update_connections());
            return Next::Tick(Start {
                wake_ns: wake.wake_ns,
                lateness_ns: Some(wake.lateness_ns),
                overrun: wake.overrun,
                missed: wake.missed,
                inputs_taken: false,
            });
        }
        if paused || plant.is_faulted() {
            let setup = self.setup;
            let frozen = self
                .frozen
                .get_or_insert_with(|| Self::pacer(&setup, Timing::Sleep));
            let wake = frozen.wait(|| inbox.ports.update_connections());
            if self.setup.mode == Mode::Lockstep && !paused {
                // Faulted: commands are answered with the frozen state, not kept.
                inbox.take(input, &links.events, wake.wake_ns, plant.tick());
                input.clear_pending();
            }
            return Next::Tick(Start::at(wake.wake_ns));
        }
        self.frozen = None;
        match self.setup.mode {
            Mode::Lockstep => {
                // The first command may take as long as the controller needs to start.
                let timeout_ns = input
                    .has_had_input()
                    .then_some(self.setup.lockstep_timeout_ns);
                wait_for_command(inbox, input, plant.tick(), timeout_ns, links)
            }
            _ => Next::Tick(Start::at(now_ns())),
        }
    }
}

/// Lockstep: waits until the command for `tick` has arrived. Spins briefly (yielding the
/// CPU after [`LOCKSTEP_PURE_SPIN_NS`]), then sleeps on `force_event` in short slices.
fn wait_for_command(
    inbox: &Inbox,
    input: &mut Input,
    tick: u64,
    timeout_ns: Option<u64>,
    links: &LoopLinks,
) -> Next {
    // Waiting for the controller is the loop's idle time: connect new peers here, not
    // inside this tick's receive, send or notify.
    inbox.ports.update_connections();
    let began_ns = now_ns();
    let mut spin_until_ns = began_ns + LOCKSTEP_SPIN_NS;
    let mut stored = input.counts();
    loop {
        let now = now_ns();
        inbox.take(input, &links.events, now, tick);
        if input.take_due(now, tick, &mut |e| links.events.emit(LoopEvent::Input(e))) {
            return Next::Tick(Start {
                inputs_taken: true,
                ..Start::at(now)
            });
        }
        if signals::stop_requested() {
            return Next::End(LoopEnd::Stopped);
        }
        if !links.commands.is_empty() {
            return Next::Control;
        }
        // Commands rejected or dropped while the loop waits are counted now, not at the
        // next tick (which may be far off: `ctl status` asks meanwhile).
        let counts = input.counts();
        if counts != stored {
            links.counters.store_inputs(counts);
            stored = counts;
        }
        let waited_ns = now - began_ns;
        if timeout_ns.is_some_and(|t| waited_ns > t) {
            return Next::End(LoopEnd::LockstepTimeout { tick, waited_ns });
        }
        if now < spin_until_ns {
            if now < spin_until_ns - (LOCKSTEP_SPIN_NS - LOCKSTEP_PURE_SPIN_NS) {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
            continue;
        }
        inbox.ports.wait_for_force(LOCKSTEP_SLEEP);
        inbox.ports.update_connections();
        spin_until_ns = now_ns() + LOCKSTEP_SPIN_NS;
    }
}

/// Where the loop's input comes from: the force subscriber and the supervisor's
/// departures. One path for every mode.
struct Inbox<'a> {
    ports: &'a LoopPorts,
    departures: &'a Receiver<(Origin, Departure)>,
    lockstep: bool,
}

impl Inbox<'_> {
    /// Departures first (a dead publisher's held command is lost), then every queued
    /// command: held at once (the newest valid one wins), or, in lockstep, filed under
    /// its target tick.
    #[inline]
    fn take(&self, input: &mut Input, events: &EventSink, now_ns: u64, tick: u64) {
        let mut emit_input = |e: InputEvent| events.emit(LoopEvent::Input(e));
        while let Ok((origin, departure)) = self.departures.try_recv() {
            let reason = match departure {
                Departure::Dead => LossReason::PublisherDead,
                Departure::Gone => LossReason::PublisherGone,
            };
            input.publisher_left(origin, reason, tick, &mut emit_input);
        }
        while let Some((command, origin)) = self.ports.receive() {
            input.receive(
                command,
                origin,
                now_ns,
                tick,
                self.lockstep,
                &mut emit_input,
            );
        }
    }
}

/// Loan, write, send the sample, then (`notify`) wake the `state_event` listeners; a
/// failure is counted and logged, never fatal. Returns when the send ended.
#[inline]
fn publish(
    ports: &LoopPorts,
    events: &EventSink,
    counters: &LoopCounters,
    sample: PlantState,
    notify: bool,
) -> u64 {
    let sent = ports.send(sample);
    let sent_ns = now_ns();
    let notified = match sent {
        Ok(()) if notify => ports.notify(),
        other => other,
    };
    if let Err(fault) = notified {
        LoopCounters::bump(&counters.publish_faults);
        let tick = sample.tick;
        events.emit(LoopEvent::Publish { tick, fault });
    }
    sent_ns
}

/// Hands the row to the recorder; a full channel is a counted loss.
#[inline]
fn record(rows: &Sender<RecordRow>, counters: &LoopCounters, state: &Tick, flags: u32) {
    if rows
        .try_send(RecordRow {
            tick: *state,
            flags,
        })
        .is_err()
    {
        LoopCounters::bump(&counters.record_drops);
    }
}

/// The `PlantState` sample of one tick.
#[inline]
fn wire_sample(state: &Tick, applied: &Applied, flags: u32) -> PlantState {
    let coil = state.coil.unwrap_or_default();
    PlantState {
        schema_version: SCHEMA_VERSION,
        flags,
        tick: state.tick,
        sim_time_s: state.t_s,
        x_m: state.x_m,
        v_m_s: state.v_m_s,
        a_m_s2: state.a_m_s2,
        force_applied_n: state.force_n,
        applied_seq: applied.seq,
        applied_sent_at_ns: applied.sent_at_ns,
        published_at_ns: now_ns(),
        coil_voltage_v: coil.voltage_v,
        coil_current_a: coil.current_a,
        flux_linkage_wb: coil.flux_wb,
        gap_m: coil.gap_m,
        accel_sensor_v: state.sensed.accel_v,
        coil_current_sensed_a: state.sensed.current_a,
    }
}

/// What one finished tick leaves for the bookkeeping.
#[derive(Debug, Clone, Copy)]
struct Done {
    start: Start,
    state: Tick,
    age_ns: Option<u64>,
    flags: u32,
    stepped: bool,
    /// When the inputs were taken, the sample built, sent, and notified (the tick's
    /// end), ns.
    at: [u64; 4],
}

/// The loop's own bookkeeping between ticks.
#[derive(Debug)]
struct Book {
    /// Loop iterations so far (the grace period counts these).
    iterations: u64,
    /// Iterations plus dropped slots (`--duration` counts these).
    slots: u64,
    last_start_ns: Option<u64>,
    ticks: u64,
    overruns: u64,
    missed_ticks: u64,
    /// End of the previous tick's hand-off (the start of the idle time).
    last_done_ns: Option<u64>,
    overload: OverloadWatch,
}

impl Book {
    fn new(setup: &LoopSetup) -> Self {
        Self {
            iterations: 0,
            slots: 0,
            last_start_ns: None,
            ticks: 0,
            overruns: 0,
            missed_ticks: 0,
            last_done_ns: None,
            overload: OverloadWatch::new(&setup.overload),
        }
    }

    /// Counts the tick, updates the shared counters and hands the sample to telemetry;
    /// `Some` when this tick's overrun made an overload.
    #[inline]
    fn account(
        &mut self,
        setup: &LoopSetup,
        links: &LoopLinks,
        input: &Input,
        done: &Done,
        sim_tick: u64,
    ) -> Option<Overload> {
        let Done {
            start,
            state,
            age_ns,
            flags,
            stepped,
            at: [inputs_ns, built_ns, sent_ns, end_ns],
        } = *done;
        let measured = self.iterations >= setup.grace_ticks;
        self.iterations += 1;
        self.slots += 1 + start.missed;
        self.ticks += u64::from(stepped);
        self.missed_ticks += start.missed;
        self.overruns += u64::from(measured && start.overrun);
        let period_ns = self
            .last_start_ns
            .replace(start.wake_ns)
            .map(|last| start.wake_ns.saturating_sub(last));

        let c = &links.counters;
        let counts = input.counts();
        c.ticks.store(self.ticks, Ordering::Relaxed);
        c.overruns.store(self.overruns, Ordering::Relaxed);
        c.missed_ticks.store(self.missed_ticks, Ordering::Relaxed);
        c.store_inputs(counts);
        c.sim_tick.store(sim_tick, Ordering::Relaxed);

        let mut overload = None;
        if start.overrun && measured {
            links.events.emit(LoopEvent::Overrun {
                tick: state.tick,
                lateness_ns: start.lateness_ns.unwrap_or(0),
                missed: start.missed,
            });
            overload = self.overload.overrun(state.tick, start.wake_ns);
        }
        let done_ns = now_ns();
        let phases = Phases {
            inputs_ns: Phases::span(start.wake_ns, inputs_ns),
            integrate_ns: Phases::span(inputs_ns, built_ns),
            publish_ns: Phases::span(built_ns, sent_ns),
            notify_ns: Phases::span(sent_ns, end_ns),
            handoff_ns: Phases::span(end_ns, done_ns),
            compute_ns: Phases::span(start.wake_ns, done_ns),
            idle_ns: self
                .last_done_ns
                .map(|last| Phases::span(last, start.wake_ns)),
        };
        let sample = TickSample {
            tick: state.tick,
            x_m: state.x_m,
            flags,
            measured,
            lateness_ns: start.lateness_ns,
            period_ns,
            step_ns: end_ns.saturating_sub(start.wake_ns),
            input_age_ns: age_ns,
            phases,
        };
        if links.ticks.try_send(sample).is_err() {
            LoopCounters::bump(&c.telemetry_drops);
        }
        self.last_done_ns = Some(done_ns);
        overload
    }
}
