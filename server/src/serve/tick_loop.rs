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

use super::channels::{Ack, Action, Counters, EventSink, LoopLinks, RecordRow, TickSample};
use super::events::LoopEvent;
use super::input::{Applied, Input, InputEvent, LossReason, Origin};
use super::pacing::Pacer;
use super::schedule::Scheduled;
use super::signals;
use super::transport::{Departure, LoopPorts};
use crate::config::{Mode, OverrunPolicy};
use crate::rt::{Timing, now_ns};
use vibroplant_plant::{Rig, Tick};

/// Lockstep: how long the loop spins on the subscriber before it sleeps on
/// `force_event` (a controller that answers within this wakes no one).
const LOCKSTEP_SPIN_NS: u64 = 50_000;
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
    let mut book = Book::default();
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
        inbox.take(input, events, start.wake_ns, tick);
        let mut applied = input.apply(start.wake_ns, tick, &mut |e| {
            events.emit(LoopEvent::Input(e))
        });
        let frozen = control.paused || plant.is_faulted();
        let state = if frozen {
            applied = Applied::none(applied.flags);
            plant.hold()
        } else {
            plant.step(applied.force_n)
        };
        let stepped = !frozen && !plant.is_faulted();
        if !frozen && plant.is_faulted() {
            events.emit(LoopEvent::Fault { tick });
            control.publish_run_state(plant, &links.counters);
        }
        let flags = applied.flags
            | bit(start.overrun, flags::OVERRUN)
            | bit(plant.is_faulted(), flags::FAULTED)
            | bit(control.paused, flags::PAUSED)
            | bit(std::mem::take(&mut control.reset), flags::RESET);
        let sample = wire_sample(&state, &applied, flags);
        publish(ports, events, &links.counters, sample);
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
            end_ns,
        };
        book.account(setup, links, input, &done, plant.tick());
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
            match command.action {
                Action::Pause => self.paused = true,
                Action::Resume => self.paused = false,
                Action::Reset => {
                    plant.reset();
                    input.clear_pending();
                    self.reset = true;
                }
                Action::Retune(retune) => {
                    plant.retune(retune.stepper);
                    input.set_limits(retune.limits);
                }
            }
            self.publish_run_state(plant, &links.counters);
            let ack = Ack {
                id: command.id,
                tick: plant.tick(),
            };
            let _ = links.acks.try_send(ack);
        }
    }

    fn publish_run_state(&self, plant: &Rig, counters: &Counters) {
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
}

impl Start {
    fn at(wake_ns: u64) -> Self {
        Self {
            wake_ns,
            lateness_ns: None,
            overrun: false,
            missed: 0,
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
    pacer: Pacer,
    /// Paces a paused or faulted lockstep or fast server: it publishes its frozen state
    /// at the tick rate, sleeping in between. Restarted on entering the frozen state.
    frozen: Option<Pacer>,
}

impl Clock {
    fn new(setup: &LoopSetup) -> Self {
        Self {
            setup: *setup,
            pacer: Self::pacer(setup, setup.timing),
            frozen: None,
        }
    }

    fn pacer(setup: &LoopSetup, timing: Timing) -> Pacer {
        Pacer::new(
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
            let wake = self.pacer.wait();
            return Next::Tick(Start {
                wake_ns: wake.wake_ns,
                lateness_ns: Some(wake.lateness_ns),
                overrun: wake.overrun,
                missed: wake.missed,
            });
        }
        if paused || plant.is_faulted() {
            let setup = self.setup;
            let frozen = self
                .frozen
                .get_or_insert_with(|| Self::pacer(&setup, Timing::Sleep));
            let wake = frozen.wait();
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

/// Lockstep: waits until the command for `tick` has arrived. Spins briefly, then sleeps
/// on `force_event` in short slices.
fn wait_for_command(
    inbox: &Inbox,
    input: &mut Input,
    tick: u64,
    timeout_ns: Option<u64>,
    links: &LoopLinks,
) -> Next {
    let began_ns = now_ns();
    let mut spin_until_ns = began_ns + LOCKSTEP_SPIN_NS;
    loop {
        let now = now_ns();
        inbox.take(input, &links.events, now, tick);
        if input.take_due(now, tick, &mut |e| links.events.emit(LoopEvent::Input(e))) {
            return Next::Tick(Start::at(now));
        }
        if signals::stop_requested() {
            return Next::End(LoopEnd::Stopped);
        }
        if !links.commands.is_empty() {
            return Next::Control;
        }
        let waited_ns = now - began_ns;
        if timeout_ns.is_some_and(|t| waited_ns > t) {
            return Next::End(LoopEnd::LockstepTimeout { tick, waited_ns });
        }
        if now < spin_until_ns {
            std::hint::spin_loop();
            continue;
        }
        inbox.ports.wait_for_force(LOCKSTEP_SLEEP);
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
                &command,
                origin,
                now_ns,
                tick,
                self.lockstep,
                &mut emit_input,
            );
        }
    }
}

/// Loan, write, send the sample; a failure is counted and logged, never fatal.
#[inline]
fn publish(ports: &LoopPorts, events: &EventSink, counters: &Counters, sample: PlantState) {
    if let Err(fault) = ports.publish(sample) {
        Counters::bump(&counters.publish_faults);
        let tick = sample.tick;
        events.emit(LoopEvent::Publish { tick, fault });
    }
}

/// Hands the row to the recorder; a full channel is a counted loss.
#[inline]
fn record(rows: &Sender<RecordRow>, counters: &Counters, state: &Tick, flags: u32) {
    if rows
        .try_send(RecordRow {
            tick: *state,
            flags,
        })
        .is_err()
    {
        Counters::bump(&counters.record_drops);
    }
}

/// The `PlantState` sample of one tick.
#[inline]
fn wire_sample(state: &Tick, applied: &Applied, flags: u32) -> PlantState {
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
    end_ns: u64,
}

/// The loop's own bookkeeping between ticks.
#[derive(Debug, Default)]
struct Book {
    /// Loop iterations so far (the grace period counts these).
    iterations: u64,
    /// Iterations plus dropped slots (`--duration` counts these).
    slots: u64,
    last_start_ns: Option<u64>,
    ticks: u64,
    overruns: u64,
    missed_ticks: u64,
}

impl Book {
    /// Counts the tick, updates the shared counters and hands the sample to telemetry.
    #[inline]
    fn account(
        &mut self,
        setup: &LoopSetup,
        links: &LoopLinks,
        input: &Input,
        done: &Done,
        sim_tick: u64,
    ) {
        let Done {
            start,
            state,
            age_ns,
            flags,
            stepped,
            end_ns,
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
        c.rejected_inputs.store(counts.rejected, Ordering::Relaxed);
        c.saturated_inputs
            .store(counts.saturated, Ordering::Relaxed);
        c.input_loss_events
            .store(counts.loss_events, Ordering::Relaxed);
        c.sim_tick.store(sim_tick, Ordering::Relaxed);

        if start.overrun && measured {
            links.events.emit(LoopEvent::Overrun {
                tick: state.tick,
                lateness_ns: start.lateness_ns.unwrap_or(0),
                missed: start.missed,
            });
        }
        let sample = TickSample {
            tick: state.tick,
            x_m: state.x_m,
            flags,
            measured,
            lateness_ns: start.lateness_ns,
            period_ns,
            step_ns: end_ns.saturating_sub(start.wake_ns),
            input_age_ns: age_ns,
        };
        if links.ticks.try_send(sample).is_err() {
            Counters::bump(&c.telemetry_drops);
        }
    }
}
