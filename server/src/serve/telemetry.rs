//! The telemetry thread: histograms, `ServerStatus`, the status line, event log lines,
//! and the exit report (summary, `--stats-json`, `--hgrm-dir`).
//!
//! The loop hands one [`TickSample`] per tick to this thread through a bounded channel
//! and never waits on it: when the channel is full the sample is dropped and counted
//! (`telemetry_drops`). The `LoopCounters` are atomics the loop stores every tick, so they stay
//! exact even when samples are dropped.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use crossbeam_channel::{Receiver, TryRecvError};
use hdrhistogram::Histogram;
use serde::Serialize;
use vibroplant_plant::lockin::DriveLockIn;
use vibroplant_schemas::{SCHEMA_VERSION, ServerStatus, flags, run_state};

use super::channels::{DRAIN_PERIOD, LoopCounters, TickSample};
use super::events::{ControlAction, EventLog, LogContext, LoopEvent, json_line};
use super::transport::StatusPorts;
use crate::config::Mode;
use crate::histogram::{LatencySummary, format_summary_line, new_histogram, write_hgrm};
use crate::rt::now_ns;

/// The timing histograms, ns: the four of `--stats-json`'s first version, then the
/// execution-time monitor's phases ([`super::channels::Phases`]).
#[derive(Debug, Clone)]
struct Histograms {
    lateness: Histogram<u64>,
    period: Histogram<u64>,
    step: Histogram<u64>,
    input_age: Histogram<u64>,
    compute: Histogram<u64>,
    /// `compute` less `notify` of the same tick: the loop's own work.
    compute_without_notify: Histogram<u64>,
    idle: Histogram<u64>,
    inputs: Histogram<u64>,
    integrate: Histogram<u64>,
    publish: Histogram<u64>,
    notify: Histogram<u64>,
    handoff: Histogram<u64>,
}

impl Histograms {
    fn new() -> Self {
        Self {
            lateness: new_histogram(),
            period: new_histogram(),
            step: new_histogram(),
            input_age: new_histogram(),
            compute: new_histogram(),
            compute_without_notify: new_histogram(),
            idle: new_histogram(),
            inputs: new_histogram(),
            integrate: new_histogram(),
            publish: new_histogram(),
            notify: new_histogram(),
            handoff: new_histogram(),
        }
    }

    /// Every histogram with its file and key stem (`compute` → `compute_ns`,
    /// `compute.hgrm`).
    fn named(&self) -> [(&'static str, &Histogram<u64>); 12] {
        [
            ("lateness", &self.lateness),
            ("period", &self.period),
            ("step", &self.step),
            ("input_age", &self.input_age),
            ("compute", &self.compute),
            ("idle", &self.idle),
            ("inputs", &self.inputs),
            ("integrate", &self.integrate),
            ("publish", &self.publish),
            ("notify", &self.notify),
            ("handoff", &self.handoff),
            ("compute_without_notify", &self.compute_without_notify),
        ]
    }

    fn record(&mut self, s: &TickSample) {
        if let Some(ns) = s.lateness_ns {
            self.lateness.saturating_record(ns);
        }
        if let Some(ns) = s.period_ns {
            self.period.saturating_record(ns);
        }
        self.step.saturating_record(s.step_ns);
        if let Some(ns) = s.input_age_ns {
            self.input_age.saturating_record(ns);
        }
        let p = &s.phases;
        self.compute.saturating_record(p.compute_ns.into());
        self.compute_without_notify
            .saturating_record(p.compute_ns.saturating_sub(p.notify_ns).into());
        if let Some(ns) = p.idle_ns {
            self.idle.saturating_record(ns.into());
        }
        self.inputs.saturating_record(p.inputs_ns.into());
        self.integrate.saturating_record(p.integrate_ns.into());
        self.publish.saturating_record(p.publish_ns.into());
        self.notify.saturating_record(p.notify_ns.into());
        self.handoff.saturating_record(p.handoff_ns.into());
    }

    fn reset(&mut self) {
        self.lateness.reset();
        self.period.reset();
        self.step.reset();
        self.input_age.reset();
        self.compute.reset();
        self.compute_without_notify.reset();
        self.idle.reset();
        self.inputs.reset();
        self.integrate.reset();
        self.publish.reset();
        self.notify.reset();
        self.handoff.reset();
    }
}

/// Tray, frame and armature extremes over a window, for the amplitudes,
/// and the lock-in at the drive frequency over the window's whole drive periods.
#[derive(Debug, Clone, Copy)]
struct AmplitudeWindow {
    min_m: [f64; 3],
    max_m: [f64; 3],
    ticks: u64,
    stale: u64,
    overruns: u64,
    dt_s: f64,
    lockin: DriveLockIn,
    last_tick: Option<u64>,
}

impl AmplitudeWindow {
    fn new(omega_rad_s: f64, dt_s: f64) -> Self {
        Self {
            min_m: [f64::INFINITY; 3],
            max_m: [f64::NEG_INFINITY; 3],
            ticks: 0,
            stale: 0,
            overruns: 0,
            dt_s,
            lockin: DriveLockIn::new(omega_rad_s),
            last_tick: None,
        }
    }

    fn record(&mut self, s: &TickSample) {
        if self.last_tick.is_some_and(|last| s.tick <= last) {
            // A reset restarted the tick count: the drive's phase restarted too.
            self.lockin.restart(self.lockin.omega_rad_s());
        }
        self.last_tick = Some(s.tick);
        self.lockin.push(s.tick as f64 * self.dt_s, s.x_m);
        for i in 0..3 {
            self.min_m[i] = self.min_m[i].min(s.x_m[i]);
            self.max_m[i] = self.max_m[i].max(s.x_m[i]);
        }
        self.ticks += 1;
        self.stale += u64::from(s.flags & flags::INPUT_STALE != 0);
        self.overruns += u64::from(s.flags & flags::OVERRUN != 0);
    }

    /// Half the peak-to-peak displacement of each mass, m.
    fn amplitude_m(&self) -> Option<[f64; 3]> {
        (self.ticks > 0).then(|| std::array::from_fn(|i| (self.max_m[i] - self.min_m[i]) / 2.0))
    }
}

/// What the telemetry thread needs to know about the run.
#[derive(Debug, Clone)]
pub(crate) struct TelemetrySetup {
    pub mode: Mode,
    pub dt_s: f64,
    pub status_period: Duration,
    pub grace_ticks: u64,
    /// The plant uses the external force (source external or sum).
    pub uses_force: bool,
    /// The drive frequency of the status line's lock-in (`excitation.omega_rad_s`), rad/s.
    pub omega_rad_s: f64,
    pub stats_json: Option<PathBuf>,
    pub hgrm_dir: Option<PathBuf>,
    /// `--events FILE.jsonl`: every loop event as one JSON line (created at start).
    pub events: Option<PathBuf>,
}

/// The loop's event counts at one moment: the head of the `--stats-json` document,
/// and what the status and the exit report carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub(crate) struct Totals {
    pub ticks: u64,
    pub overruns: u64,
    pub missed_ticks: u64,
    pub rejected_inputs: u64,
    pub saturated_inputs: u64,
    pub input_loss_events: u64,
    pub telemetry_drops: u64,
    /// Commands the force buffer overwrote before the loop read them (gaps in a
    /// publisher's `seq`).
    pub overflowed_commands: u64,
    /// Commands of publishers that had left, dropped.
    pub orphaned_commands: u64,
}

impl Totals {
    /// The counts in `c` now.
    pub(crate) fn of(c: &LoopCounters) -> Self {
        Self {
            ticks: LoopCounters::get(&c.ticks),
            overruns: LoopCounters::get(&c.overruns),
            missed_ticks: LoopCounters::get(&c.missed_ticks),
            rejected_inputs: LoopCounters::get(&c.rejected_inputs),
            saturated_inputs: LoopCounters::get(&c.saturated_inputs),
            input_loss_events: LoopCounters::get(&c.input_loss_events),
            telemetry_drops: LoopCounters::get(&c.telemetry_drops),
            overflowed_commands: LoopCounters::get(&c.overflowed_commands),
            orphaned_commands: LoopCounters::get(&c.orphaned_commands),
        }
    }
}

/// The pinned `--stats-json` document (keys are only ever added): the [`Totals`]
/// first, then the latency summaries.
#[derive(Debug, Clone, Copy, Serialize)]
pub(crate) struct StatsJson {
    #[serde(flatten)]
    pub totals: Totals,
    pub lateness_ns: LatencySummary,
    pub period_ns: LatencySummary,
    pub step_ns: LatencySummary,
    pub input_age_ns: LatencySummary,
    /// The execution-time monitor: wake-up to the end of the hand-off (TET).
    pub compute_ns: LatencySummary,
    /// End of one tick's hand-off to the next wake-up.
    pub idle_ns: LatencySummary,
    /// The phases of `compute_ns`.
    pub inputs_ns: LatencySummary,
    pub integrate_ns: LatencySummary,
    pub publish_ns: LatencySummary,
    pub notify_ns: LatencySummary,
    pub handoff_ns: LatencySummary,
    /// `compute_ns` less `notify_ns`, tick by tick: the loop's own work without the
    /// `state_event` system call (both are reported; the TET is `compute_ns`).
    pub compute_without_notify_ns: LatencySummary,
}

/// What the telemetry thread leaves behind.
#[derive(Debug, Clone)]
pub(crate) struct TelemetryReport {
    /// Lines of the exit summary.
    pub summary: Vec<String>,
    /// Problems writing `--stats-json` / `--hgrm-dir`.
    pub errors: Vec<String>,
}

/// The telemetry thread's state.
struct Telemetry {
    setup: TelemetrySetup,
    counters: Arc<LoopCounters>,
    ports: StatusPorts,
    log: EventLog,
    total: Histograms,
    window: Histograms,
    amplitudes: AmplitudeWindow,
    measured_ticks: u64,
    started_ns: u64,
    events_file: Option<EventsFile>,
}

/// The new `excitation.omega_rad_s` a `ctl set` or a schedule change applies, if any.
fn new_omega_rad_s(event: &LoopEvent, cx: &LogContext) -> Option<f64> {
    let text = match event {
        LoopEvent::Control {
            action: ControlAction::Set(what),
            ..
        } => what.as_str(),
        LoopEvent::Scheduled { index, .. } => cx.schedule.get(*index)?.as_str(),
        _ => return None,
    };
    omega_in(text)
}

/// `…excitation.omega_rad_s=300…` → 300 (the last one if several).
fn omega_in(text: &str) -> Option<f64> {
    const KEY: &str = "excitation.omega_rad_s=";
    let at = text.rfind(KEY)? + KEY.len();
    let value = text[at..].split([',', ' ', ')']).next()?;
    value
        .trim()
        .parse()
        .ok()
        .filter(|w: &f64| w.is_finite() && *w > 0.0)
}

/// `--events FILE.jsonl`, written by this (non-real-time) thread: one JSON object per
/// event, every event (the log lines are rate-limited, the file is not), flushed after
/// each drain so a crash keeps what was logged.
struct EventsFile {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
    dirty: bool,
}

impl EventsFile {
    fn open(path: &Path) -> Option<Self> {
        match std::fs::OpenOptions::new().append(true).open(path) {
            Ok(file) => Some(Self {
                path: path.to_owned(),
                out: std::io::BufWriter::new(file),
                dirty: false,
            }),
            Err(e) => {
                say!(
                    "vibroplant serve: --events {}: {e}; no event file",
                    path.display()
                );
                None
            }
        }
    }

    /// Writes one line; `false` (after saying so) if the file cannot be written.
    fn write(&mut self, line: &str) -> bool {
        use std::io::Write as _;
        self.dirty = true;
        match writeln!(self.out, "{line}") {
            Ok(()) => true,
            Err(e) => self.gave_up(&e),
        }
    }

    /// Says why the file takes no more events; `false`.
    fn gave_up(&self, e: &std::io::Error) -> bool {
        say!(
            "vibroplant serve: --events {}: {e}; no more events are written",
            self.path.display()
        );
        false
    }

    fn flush(&mut self) -> bool {
        use std::io::Write as _;
        if !std::mem::take(&mut self.dirty) {
            return true;
        }
        match self.out.flush() {
            Ok(()) => true,
            Err(e) => self.gave_up(&e),
        }
    }
}

/// Runs the telemetry thread until both channels are disconnected (the loop ended),
/// then publishes the final status and writes the exit report.
pub(crate) fn run_telemetry(
    setup: TelemetrySetup,
    counters: Arc<LoopCounters>,
    ports: StatusPorts,
    log: EventLog,
    ticks: Receiver<TickSample>,
    events: Receiver<LoopEvent>,
) -> TelemetryReport {
    let mut t = Telemetry {
        setup: setup.clone(),
        counters,
        ports,
        log,
        total: Histograms::new(),
        window: Histograms::new(),
        amplitudes: AmplitudeWindow::new(setup.omega_rad_s, setup.dt_s),
        measured_ticks: 0,
        started_ns: now_ns(),
        events_file: setup.events.as_deref().and_then(EventsFile::open),
    };
    let status_period_ns = t.setup.status_period.as_nanos() as u64;
    let mut next_status_ns = now_ns() + status_period_ns;
    t.publish_status(run_state_of(&t.counters));
    loop {
        std::thread::sleep(DRAIN_PERIOD);
        let ticks_done = t.drain_ticks(&ticks);
        let events_done = t.drain_events(&events);
        if now_ns() >= next_status_ns {
            next_status_ns += status_period_ns;
            t.end_period();
        }
        if ticks_done && events_done {
            break;
        }
    }
    t.publish_status(run_state::STOPPING);
    t.report()
}

fn run_state_of(counters: &LoopCounters) -> u32 {
    counters.run_state.load(Ordering::Relaxed)
}

impl Telemetry {
    /// Records every queued sample; `true` once the loop has hung up.
    fn drain_ticks(&mut self, ticks: &Receiver<TickSample>) -> bool {
        loop {
            match ticks.try_recv() {
                Ok(s) => {
                    self.amplitudes.record(&s);
                    if s.measured {
                        self.measured_ticks += 1;
                        self.total.record(&s);
                        self.window.record(&s);
                    }
                }
                Err(TryRecvError::Empty) => return false,
                Err(TryRecvError::Disconnected) => return true,
            }
        }
    }

    fn drain_events(&mut self, events: &Receiver<LoopEvent>) -> bool {
        loop {
            match events.try_recv() {
                Ok(e) => {
                    if let Some(omega) = new_omega_rad_s(&e, self.log.context()) {
                        // The drive frequency changed: the lock-in follows it.
                        self.setup.omega_rad_s = omega;
                        self.amplitudes.lockin.restart(omega);
                    }
                    if let Some(line) = self.log.line(&e) {
                        say!("vibroplant serve: {line}");
                    }
                    if let Some(file) = &mut self.events_file
                        && !file.write(&json_line(&e, self.log.context()))
                    {
                        self.events_file = None;
                    }
                }
                Err(e) => {
                    if let Some(file) = &mut self.events_file
                        && !file.flush()
                    {
                        self.events_file = None;
                    }
                    return e == TryRecvError::Disconnected;
                }
            }
        }
    }

    /// One status period: `ServerStatus`, the status line, suppressed-event counts.
    fn end_period(&mut self) {
        let state = run_state_of(&self.counters);
        self.publish_status(state);
        say!("{}", self.status_line(state));
        for line in self.log.end_period(self.setup.status_period.as_secs_f64()) {
            say!("vibroplant serve: {line}");
        }
        self.window.reset();
        self.amplitudes = AmplitudeWindow::new(self.setup.omega_rad_s, self.setup.dt_s);
    }

    fn publish_status(&self, state: u32) {
        let c = &self.counters;
        let t = Totals::of(c);
        let lateness = LatencySummary::from(&self.window.lateness);
        let step = LatencySummary::from(&self.window.step);
        let period = LatencySummary::from(&self.window.period);
        let age = LatencySummary::from(&self.window.input_age);
        let compute = LatencySummary::from(&self.window.compute);
        let notify = LatencySummary::from(&self.window.notify);
        let idle = LatencySummary::from(&self.window.idle);
        let status = ServerStatus {
            schema_version: SCHEMA_VERSION,
            run_state: state,
            ticks: t.ticks,
            overruns: t.overruns,
            missed_ticks: t.missed_ticks,
            rejected_inputs: t.rejected_inputs,
            saturated_inputs: t.saturated_inputs,
            input_loss_events: t.input_loss_events,
            telemetry_drops: t.telemetry_drops,
            connected_controllers: self.ports.connected_controllers(),
            _pad0: 0,
            lateness_p50_ns: lateness.p50_ns,
            lateness_p99_ns: lateness.p99_ns,
            lateness_p999_ns: lateness.p999_ns,
            lateness_max_ns: lateness.max_ns,
            step_p50_ns: step.p50_ns,
            step_p99_ns: step.p99_ns,
            step_max_ns: step.max_ns,
            period_p50_ns: period.p50_ns,
            period_p99_ns: period.p99_ns,
            input_age_p50_ns: age.p50_ns,
            input_age_p99_ns: age.p99_ns,
            published_at_ns: now_ns(),
            sim_time_s: LoopCounters::get(&c.sim_tick) as f64 * self.setup.dt_s,
            compute_p50_ns: compute.p50_ns,
            compute_p99_ns: compute.p99_ns,
            compute_max_ns: compute.max_ns,
            notify_p50_ns: notify.p50_ns,
            notify_p99_ns: notify.p99_ns,
            idle_p50_ns: idle.p50_ns,
            idle_min_ns: idle.min_ns,
            period_max_ns: period.max_ns,
        };
        self.ports.publish(status);
    }

    /// `t=12.000 s  tray 0.699 mm  frame 0.059 mm  armature 2.346 mm | at ω tray 0.699 mm
    /// frame 0.059 mm  armature 0.017 mm  drift 0.396 m/s | lateness p99 3.2 µs
    /// | overruns 0 | inputs: 1 controller, 100 % fresh, 0 rejected, 0 saturated, 0 lost`
    fn status_line(&self, state: u32) -> String {
        let c = &self.counters;
        let t_s = LoopCounters::get(&c.sim_tick) as f64 * self.setup.dt_s;
        let amplitudes = match self.amplitudes.amplitude_m() {
            Some([tray, frame, armature]) => format!(
                "tray {:.3} mm  frame {:.3} mm  armature {:.3} mm",
                tray * 1e3,
                frame * 1e3,
                armature * 1e3
            ),
            None => "no ticks".to_owned(),
        };
        let at_omega = match self.amplitudes.lockin.components() {
            Some([tray, frame, armature]) => format!(
                " | at ω tray {:.3} mm  frame {:.3} mm  armature {:.3} mm  drift {:.3} m/s",
                tray.amplitude_m * 1e3,
                frame.amplitude_m * 1e3,
                armature.amplitude_m * 1e3,
                armature.drift_m_s
            ),
            None => String::new(),
        };
        let timing = match self.setup.mode {
            Mode::Realtime if self.window.lateness.is_empty() => "lateness -".to_owned(),
            Mode::Realtime => format!(
                "lateness p99 {:.1} µs",
                self.window.lateness.value_at_quantile(0.99) as f64 / 1e3
            ),
            Mode::Lockstep | Mode::Fast => format!(
                "{:.0} ticks/s",
                self.amplitudes.ticks as f64 / self.setup.status_period.as_secs_f64()
            ),
        };
        let monitor = self.monitor();
        let fresh = if self.setup.uses_force && self.amplitudes.ticks > 0 {
            let fresh = self.amplitudes.ticks - self.amplitudes.stale;
            format!(
                ", {:.0} % fresh",
                100.0 * fresh as f64 / self.amplitudes.ticks as f64
            )
        } else {
            String::new()
        };
        let state = match state {
            run_state::PAUSED => " | PAUSED",
            run_state::FAULTED => " | FAULTED",
            _ => "",
        };
        let controllers = self.ports.connected_controllers();
        format!(
            "t={t_s:.3} s  {amplitudes}{at_omega} | {timing}{monitor} | overruns {} | inputs: {controllers} controller{}{fresh}, {} rejected, {} saturated, {} lost{state}",
            LoopCounters::get(&c.overruns),
            if controllers == 1 { "" } else { "s" },
            LoopCounters::get(&c.rejected_inputs),
            LoopCounters::get(&c.saturated_inputs),
            LoopCounters::get(&c.input_loss_events),
        )
    }

    /// The execution-time monitor's part of the status line, over the period:
    /// ` | compute p50/p99/max 5.2/30.4/45.0 µs (notify p50 3.9, without notify p50 1.3), idle
    /// p50 94.1 µs, step size p50/max 100.0/145.2 µs`
    /// (the step size is the real one: tick start to tick start).
    fn monitor(&self) -> String {
        let w = &self.window;
        if w.compute.is_empty() {
            return String::new();
        }
        let us = |ns: u64| ns as f64 / 1e3;
        let mut line = format!(
            " | compute p50/p99/max {:.1}/{:.1}/{:.1} µs",
            us(w.compute.value_at_quantile(0.5)),
            us(w.compute.value_at_quantile(0.99)),
            us(w.compute.max())
        );
        if !w.notify.is_empty() && w.notify.max() > 0 {
            line += &format!(
                " (notify p50 {:.1}, without notify p50 {:.1})",
                us(w.notify.value_at_quantile(0.5)),
                us(w.compute_without_notify.value_at_quantile(0.5))
            );
        }
        if !w.idle.is_empty() {
            line += &format!(", idle p50 {:.1} µs", us(w.idle.value_at_quantile(0.5)));
        }
        if !w.period.is_empty() {
            line += &format!(
                ", step size p50/max {:.1}/{:.1} µs",
                us(w.period.value_at_quantile(0.5)),
                us(w.period.max())
            );
        }
        line
    }

    fn report(&self) -> TelemetryReport {
        let c = &self.counters;
        let stats = StatsJson {
            totals: Totals::of(c),
            lateness_ns: LatencySummary::from(&self.total.lateness),
            period_ns: LatencySummary::from(&self.total.period),
            step_ns: LatencySummary::from(&self.total.step),
            input_age_ns: LatencySummary::from(&self.total.input_age),
            compute_ns: LatencySummary::from(&self.total.compute),
            idle_ns: LatencySummary::from(&self.total.idle),
            inputs_ns: LatencySummary::from(&self.total.inputs),
            integrate_ns: LatencySummary::from(&self.total.integrate),
            publish_ns: LatencySummary::from(&self.total.publish),
            notify_ns: LatencySummary::from(&self.total.notify),
            handoff_ns: LatencySummary::from(&self.total.handoff),
            compute_without_notify_ns: LatencySummary::from(&self.total.compute_without_notify),
        };
        let wall_s = (now_ns() - self.started_ns) as f64 / 1e9;
        let mut summary = vec![format!(
            "{} ticks ({:.3} s simulated, {wall_s:.1} s wall); overruns {} ({:.1} per 100k measured ticks), missed ticks {}, rejected {}, saturated {}, input losses {}, telemetry drops {}",
            stats.totals.ticks,
            LoopCounters::get(&c.sim_tick) as f64 * self.setup.dt_s,
            stats.totals.overruns,
            per_100k(stats.totals.overruns, self.measured_ticks),
            stats.totals.missed_ticks,
            stats.totals.rejected_inputs,
            stats.totals.saturated_inputs,
            stats.totals.input_loss_events,
            stats.totals.telemetry_drops,
        )];
        let (overflowed, orphaned) = (
            stats.totals.overflowed_commands,
            stats.totals.orphaned_commands,
        );
        if overflowed + orphaned > 0 {
            summary.push(format!("commands dropped: {overflowed} overwritten in the force buffer before the loop read them (a publisher sent more than {} between two reads), {orphaned} of publishers that had left", vibroplant_ipc::FORCE_BUFFER));
        }
        summary.push(format!(
            "timing statistics exclude the first {} ticks ({:.3} s, server.grace_ticks: start-up grace)",
            self.setup.grace_ticks,
            self.setup.grace_ticks as f64 * self.setup.dt_s
        ));
        let rows = [
            ("lateness", &stats.lateness_ns),
            ("period", &stats.period_ns),
            ("step", &stats.step_ns),
            ("input age", &stats.input_age_ns),
            ("compute (TET)", &stats.compute_ns),
            ("idle", &stats.idle_ns),
            ("  inputs", &stats.inputs_ns),
            ("  integrate", &stats.integrate_ns),
            ("  publish", &stats.publish_ns),
            ("  notify", &stats.notify_ns),
            ("  hand-off", &stats.handoff_ns),
            ("compute without notify", &stats.compute_without_notify_ns),
        ];
        for (name, s) in rows {
            if s.count > 0 {
                summary.push(format_summary_line(name, s));
            }
        }
        let mut errors = Vec::new();
        if let Some(path) = &self.setup.stats_json
            && let Err(e) = write_stats_json(path, &stats)
        {
            errors.push(format!("--stats-json {}: {e}", path.display()));
        }
        if let Some(dir) = &self.setup.hgrm_dir
            && let Err(e) = self.write_hgrms(dir)
        {
            errors.push(format!("--hgrm-dir {}: {e}", dir.display()));
        }
        TelemetryReport { summary, errors }
    }

    /// `lateness.hgrm`, `period.hgrm`, `step.hgrm`, `input_age.hgrm`, then the phases
    /// (`compute.hgrm`, `idle.hgrm`, …), values in µs.
    fn write_hgrms(&self, dir: &Path) -> std::io::Result<()> {
        std::fs::create_dir_all(dir)?;
        for (name, h) in self.total.named() {
            write_hgrm(dir.join(format!("{name}.hgrm")), h, 1_000.0)?;
        }
        Ok(())
    }
}

fn per_100k(count: u64, of: u64) -> f64 {
    if of == 0 {
        0.0
    } else {
        count as f64 * 1e5 / of as f64
    }
}

fn write_stats_json(path: &Path, stats: &StatsJson) -> std::io::Result<()> {
    let mut text = serde_json::to_string_pretty(stats).map_err(std::io::Error::other)?;
    text.push('\n');
    std::fs::write(path, text)
}

#[cfg(test)]
mod tests;
