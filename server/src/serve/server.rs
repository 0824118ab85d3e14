//! [`Server`]: one plant server, built by `ServerBuilder` (`server_builder.rs`) and
//! run to its end.
//!
//! ```no_run
//! use vibroplant_server::config::Config;
//! use vibroplant_server::serve::Server;
//!
//! # fn main() -> Result<(), vibroplant_server::serve::ServeError> {
//! let report = Server::builder()
//!     .config(Config::default())
//!     .prefix("lab/rig2")
//!     .duration_s(10.0)
//!     .create()? // checks everything and claims the prefix; nothing runs yet
//!     .run()?; // until SIGINT/SIGTERM or the duration
//! println!("{} ticks", report.ticks);
//! # Ok(())
//! # }
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::bounded;
use vibroplant_ipc::Domain;
use vibroplant_plant::{RangeError, Rig};
use vibroplant_schemas::{ServiceNames, run_state};

use super::channels::{self, LoopCounters, LoopLinks, PeerLinks};
use super::control_plane::ControlPlane;
use super::events::{EventLog, LogContext};
use super::input::{Input, InputLimits};
use super::overload::OverloadSetup;
use super::recorder::{self, RecordError, RecordReport, Recording};
use super::schedule::{ScheduleError, Scheduled};
use super::signals;
use super::supervisor;
use super::telemetry::{self, TelemetryReport, TelemetrySetup};
use super::tick_loop::{self, LoopEnd, LoopSetup};
use super::transport::{LoopPorts, StatusPorts, SupervisorPorts, TransportError};
use crate::config::{
    Config, ConfigError, Mode, Realtime, ServerConfig, Source, StateNotify, TimingKind,
};
use crate::rt::{KnobReport, Knobs, Timing};

/// Why the server did not start or did not end cleanly. One line each.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("{0}")]
    Config(#[from] ConfigError),
    #[error("{0}")]
    Range(#[from] RangeError),
    #[error("{0}")]
    Transport(#[from] TransportError),
    #[error("--duration {0}: must be finite and > 0 (s)")]
    Duration(f64),
    #[error("{0}")]
    Record(#[from] RecordError),
    #[error("{0}")]
    Schedule(#[from] ScheduleError),
    #[error("{flag} {}: {source}", path.display())]
    OutputPath {
        flag: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot install the SIGINT/SIGTERM handlers: {0}")]
    Signals(std::io::Error),
    #[error("{0}")]
    Output(String),
    #[error("the {0} thread failed: {1}")]
    Thread(&'static str, String),
    #[error(
        "lockstep: no ForceCommand for tick {tick} on \"{service}\" within {waited_ms:.0} ms (server.lockstep_timeout_ms = {timeout_ms}); {controllers} controller(s) connected. Send one command per tick with target_tick = k"
    )]
    LockstepTimeout {
        tick: u64,
        service: String,
        waited_ms: f64,
        timeout_ms: f64,
        controllers: u32,
    },
    #[error(
        "overload: {overruns} overruns within {window_s} s at tick {tick} (server.max_overruns = {max_overruns}, server.on_overload = stop)"
    )]
    Overload {
        tick: u64,
        overruns: u64,
        window_s: f64,
        max_overruns: u64,
    },
}

impl ServeError {
    /// 2: the server refused to start (configuration, prefix in use); 3: it stopped on
    /// an overload (`server.on_overload = "stop"`); 1: it failed while running.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Overload { .. } => 3,
            Self::Config(_)
            | Self::Range(_)
            | Self::Duration(_)
            | Self::Record(_)
            | Self::Schedule(_)
            | Self::OutputPath { .. } => 2,
            Self::Transport(
                TransportError::AlreadyServing { .. }
                | TransportError::BadPrefix { .. }
                | TransportError::Domain(_),
            ) => 2,
            _ => 1,
        }
    }
}

/// A checked, discretized server, ready to [`run`](Server::run).
#[derive(Debug)]
pub struct Server {
    pub(super) config: Config,
    pub(super) prefix: String,
    pub(super) max_slots: Option<u64>,
    pub(super) duration_s: Option<f64>,
    pub(super) plant: Rig,
    pub(super) schedule: Vec<Scheduled>,
    pub(super) recording: Option<Recording>,
    pub(super) stats_json: Option<PathBuf>,
    pub(super) hgrm_dir: Option<PathBuf>,
    pub(super) events: Option<PathBuf>,
    pub(super) record_required: bool,
    /// A tick rate the loop cannot keep up with, measured at `create`.
    pub(super) rate_warning: Option<String>,
    pub(super) domain: Domain,
}

/// How a run ended and what it did.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// `stopped by SIGINT`, `--duration 2 s reached`, …
    pub end: String,
    /// Ticks stepped (not paused or faulted ones).
    pub ticks: u64,
    pub overruns: u64,
    pub rejected_inputs: u64,
    pub saturated_inputs: u64,
    pub input_loss_events: u64,
    pub telemetry_drops: u64,
    /// Commands the force buffer overwrote before the loop read them.
    pub overflowed_commands: u64,
    /// Commands of publishers that had left, dropped.
    pub orphaned_commands: u64,
    /// Recording rows written, and lost to back-pressure.
    pub recorded_rows: Option<u64>,
    pub record_drops: u64,
    /// The exit summary, as printed.
    pub summary: Vec<String>,
}

impl Server {
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Runs until SIGINT/SIGTERM (handlers installed here), the end of the duration or a
    /// lockstep timeout: the loop on its own (real-time) thread, telemetry and recorder
    /// on theirs, the supervisor on this one. Prints the status lines and the exit
    /// summary on stderr.
    pub fn run(self) -> Result<Report, ServeError> {
        signals::reset();
        signals::install().map_err(ServeError::Signals)?;
        let Server {
            config,
            prefix,
            max_slots,
            duration_s,
            plant,
            schedule,
            recording,
            stats_json,
            hgrm_dir,
            events: events_file,
            record_required,
            rate_warning,
            domain,
        } = self;
        let server = &config.server;
        let dt_s = config.integration.dt_s;
        let (loop_links, peers) = channels::channels(recording.is_some());
        let record_meta = recording.as_ref().map(|r| recorder::meta_path(r.path()));
        let PeerLinks {
            ticks,
            events,
            rows,
            departures,
            commands,
            acks,
        } = peers;
        let counters = loop_links.counters.clone();
        let schedule_text: Vec<String> = schedule.iter().map(|c| c.text.clone()).collect();
        let input = Input::new(InputLimits::of(&config));
        let (loop_knobs, auto_refused) = loop_knobs(server);
        let (loop_domain, loop_prefix) = (domain.clone(), prefix.clone());
        let voltage = plant.is_electromagnet();
        let (loop_thread, mut knob_reports) = spawn_loop(
            move || LoopPorts::open(&loop_domain, &loop_prefix, voltage),
            loop_knobs.clone(),
            loop_setup(server, max_slots),
            plant,
            input,
            schedule,
            loop_links,
        )?;

        // Threads inherit the affinity of their creator: telemetry and recorder too.
        keep_off_cpu(loop_knobs.cpu);
        knob_reports.extend(auto_refused);
        banner(&config, &prefix, &knob_reports, timing(server));
        domain_line(&domain);
        if let Some(w) = &rate_warning {
            say!("vibroplant serve: warning: {w}");
        }

        let telemetry_setup = TelemetrySetup {
            mode: server.mode,
            dt_s,
            status_period: Duration::from_secs_f64(server.status_period_ms * 1e-3),
            grace_ticks: server.grace_ticks,
            uses_force: config.excitation.uses_force(),
            omega_rad_s: config.excitation.omega_rad_s,
            stats_json,
            hgrm_dir,
            events: events_file,
        };
        let log = EventLog::new(LogContext {
            max_force_n: server.max_force_n,
            input_timeout_ms: server.input_timeout_ms,
            on_input_loss: server.on_input_loss,
            ramp_ms: server.ramp_ms,
            dt_s,
            schedule: schedule_text,
            max_overruns: server.max_overruns,
            overrun_window_s: server.overrun_window_s,
        });
        let telemetry_thread = spawn_telemetry(
            &domain,
            &prefix,
            voltage,
            telemetry_setup,
            counters.clone(),
            log,
            (ticks, events),
        );
        let recorder_thread = match (recording, rows) {
            (Some(recording), Some(rows)) => {
                let counters = counters.clone();
                Some(
                    std::thread::Builder::new()
                        .name("vp-recorder".into())
                        .spawn(move || {
                            crate::rt::background_current_thread();
                            recording.run(rows, counters, record_required)
                        })
                        .map_err(|e| ServeError::Thread("recorder", e.to_string()))?,
                )
            }
            _ => None,
        };

        let mut control = ControlPlane::new(config.clone(), commands, acks, record_meta);
        let watch = supervisor::supervise(
            &loop_thread,
            SupervisorPorts::open(&domain, &prefix, voltage),
            &mut control,
            &departures,
            &counters,
        );
        let end = loop_thread
            .join()
            .map_err(|_| ServeError::Thread("loop", "panicked".into()))?;
        counters
            .run_state
            .store(run_state::STOPPING, Ordering::Relaxed);
        let telemetry = telemetry_thread.join();
        let recorded = recorder_thread.map(|t| t.join());
        let controllers = watch.as_ref().map_or(0, |w| w.connected_controllers());
        drop(watch);

        let how = match (end, signals::received()) {
            (LoopEnd::Stopped, Some(signal)) => format!("stopped by {signal}"),
            (LoopEnd::Stopped, None) => "stopped".to_owned(),
            (LoopEnd::DurationReached, _) => {
                format!("--duration {} s reached", duration_s.unwrap_or(0.0))
            }
            (LoopEnd::LockstepTimeout { tick, .. }, _) => {
                format!("lockstep timeout at tick {tick}")
            }
            (LoopEnd::Overload(o), _) => format!("stopped on overload at tick {}", o.tick),
        };
        say!("vibroplant serve: {how}");
        let mut failure = None;
        let mut summary = Vec::new();
        match telemetry {
            Ok(Ok(report)) => summary = print_report(&report, &mut failure),
            Ok(Err(e)) => failure = Some(e),
            Err(_) => failure = Some(ServeError::Thread("telemetry", "panicked".into())),
        }
        let record_drops = LoopCounters::get(&counters.record_drops);
        let mut recorded_rows = None;
        match recorded {
            Some(Ok(Ok(r))) => {
                print_recorded(&r, record_drops, control.not_replayable());
                recorded_rows = Some(r.rows);
            }
            Some(Ok(Err(e))) => failure = Some(ServeError::Output(e)),
            Some(Err(_)) => failure = Some(ServeError::Thread("recorder", "panicked".into())),
            None => {}
        }
        if let LoopEnd::LockstepTimeout { tick, waited_ns } = end {
            return Err(ServeError::LockstepTimeout {
                tick,
                service: ServiceNames::new(&prefix).force,
                waited_ms: waited_ns as f64 / 1e6,
                timeout_ms: server.lockstep_timeout_ms,
                controllers,
            });
        }
        if let LoopEnd::Overload(o) = end {
            return Err(ServeError::Overload {
                tick: o.tick,
                overruns: o.overruns,
                window_s: server.overrun_window_s,
                max_overruns: server.max_overruns,
            });
        }
        if let Some(e) = failure {
            return Err(e);
        }
        let totals = super::telemetry::Totals::of(&counters);
        Ok(Report {
            end: how,
            ticks: totals.ticks,
            overruns: totals.overruns,
            rejected_inputs: totals.rejected_inputs,
            saturated_inputs: totals.saturated_inputs,
            input_loss_events: totals.input_loss_events,
            telemetry_drops: totals.telemetry_drops,
            overflowed_commands: totals.overflowed_commands,
            orphaned_commands: totals.orphaned_commands,
            recorded_rows,
            record_drops,
            summary,
        })
    }

    /// The loop's parts, to run [`tick_loop::run_loop`] on a test's own thread.
    #[cfg(test)]
    pub(crate) fn into_loop_parts(self) -> (LoopSetup, Rig, Input, LoopLinks, PeerLinks) {
        let (links, peers) = channels::channels(true);
        let input = Input::new(InputLimits::of(&self.config));
        (
            loop_setup(&self.config.server, self.max_slots),
            self.plant,
            input,
            links,
            peers,
        )
    }
}

fn loop_setup(server: &ServerConfig, max_slots: Option<u64>) -> LoopSetup {
    LoopSetup {
        mode: server.mode,
        timing: timing(server),
        rate_hz: server.rate_hz,
        overrun_policy: server.overrun_policy,
        max_catch_up_ticks: server.max_catch_up_ticks,
        grace_ticks: server.grace_ticks,
        lockstep_timeout_ns: (server.lockstep_timeout_ms * 1e6).round() as u64,
        max_slots,
        notify_state: server.state_notify == StateNotify::EveryTick,
        overload: OverloadSetup {
            max_overruns: server.max_overruns,
            window_ns: (server.overrun_window_s * 1e9).round() as u64,
            policy: server.on_overload,
        },
        #[cfg(test)]
        late_slots: None,
    }
}

/// With `server.cpu` set, the other threads (supervisor, telemetry, recorder) keep off
/// the loop's CPU, so their wake-ups never preempt it. Best effort: silent when the CPU
/// set does not allow it.
fn keep_off_cpu(cpu: Option<usize>) {
    let Some(cpu) = cpu else { return };
    // SAFETY: cpu_set_t is plain bits; the calls only read and write `set`, which is
    // valid for its size; pid 0 is the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of_val(&set), &mut set) != 0
            || cpu >= 8 * std::mem::size_of_val(&set)
        {
            return;
        }
        libc::CPU_CLR(cpu, &mut set);
        if libc::CPU_COUNT(&set) > 0 {
            libc::sched_setaffinity(0, std::mem::size_of_val(&set), &set);
        }
    }
}

fn timing(server: &ServerConfig) -> Timing {
    match server.timing {
        TimingKind::Hybrid => Timing::Hybrid {
            margin_ns: (server.hybrid_margin_us * 1e3).round() as u64,
        },
        TimingKind::Sleep => Timing::Sleep,
        TimingKind::Spin => Timing::Spin,
    }
}

/// The loop's knobs: `[server]`'s, plus with `server.realtime = "auto"` every other knob
/// the process is permitted (and the reasons for the ones it is not).
fn loop_knobs(server: &ServerConfig) -> (Knobs, Vec<KnobReport>) {
    match server.realtime {
        Realtime::Off => (knobs(server), Vec::new()),
        Realtime::Auto => {
            let plan = crate::rt::plan_auto(&knobs(server), &crate::rt::Privileges::current());
            (plan.knobs, plan.refused)
        }
    }
}

fn knobs(server: &ServerConfig) -> Knobs {
    Knobs {
        cpu: usize::try_from(server.cpu).ok(),
        fifo_priority: (server.fifo_priority > 0).then_some(server.fifo_priority as i32),
        mlockall: server.mlockall,
        cpu_dma_latency: server.cpu_dma_latency,
        timer_slack_ns: (server.timer_slack_ns > 0).then_some(server.timer_slack_ns),
    }
}

/// Starts the loop thread: knobs, iceoryx2 ports, then the loop. Returns once the ports
/// are open (or failed to open).
fn spawn_loop(
    open_ports: impl FnOnce() -> Result<LoopPorts, TransportError> + Send + 'static,
    knobs: Knobs,
    setup: LoopSetup,
    mut plant: Rig,
    mut input: Input,
    schedule: Vec<Scheduled>,
    links: LoopLinks,
) -> Result<(JoinHandle<LoopEnd>, Vec<KnobReport>), ServeError> {
    let (ready_tx, ready_rx) = bounded(1);
    let thread = std::thread::Builder::new()
        .name("vp-loop".into())
        .spawn(move || {
            let (_guard, reports) = knobs.apply();
            let ports = match open_ports() {
                Ok(ports) => ports,
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return LoopEnd::Stopped;
                }
            };
            let _ = ready_tx.send(Ok(reports));
            tick_loop::run_loop(&ports, &mut plant, &mut input, &setup, &schedule, &links)
            // Ports, node and the knob guard drop here: services released.
        })
        .map_err(|e| ServeError::Thread("loop", e.to_string()))?;
    match ready_rx.recv() {
        Ok(Ok(reports)) => Ok((thread, reports)),
        Ok(Err(e)) => {
            let _ = thread.join();
            Err(e.into())
        }
        Err(_) => Err(ServeError::Thread("loop", "panicked while starting".into())),
    }
}

type TelemetryInputs = (
    crossbeam_channel::Receiver<channels::TickSample>,
    crossbeam_channel::Receiver<super::events::LoopEvent>,
);

/// `voltage`: the plant takes voltage commands (its publishers are controllers too).
fn spawn_telemetry(
    domain: &Domain,
    prefix: &str,
    voltage: bool,
    setup: TelemetrySetup,
    counters: Arc<LoopCounters>,
    log: EventLog,
    (ticks, events): TelemetryInputs,
) -> JoinHandle<Result<TelemetryReport, ServeError>> {
    let prefix = prefix.to_owned();
    let domain = domain.clone();
    std::thread::Builder::new()
        .name("vp-telemetry".into())
        .spawn(move || {
            crate::rt::background_current_thread();
            let ports = StatusPorts::open(&domain, &prefix, voltage)
                .inspect_err(|_| signals::request_stop())?;
            Ok(telemetry::run_telemetry(
                setup, counters, ports, log, ticks, events,
            ))
        })
        .expect("spawn the telemetry thread")
}

/// The domain line: which iceoryx2 domain, and the result of its ownership check now
/// that the nodes exist (iceoryx2 creates its node registry mode 0666; ours is
/// tightened to 0600 here).
fn domain_line(domain: &Domain) {
    let root = domain.root().display();
    let files = format!("/dev/shm/{}*", domain.file_prefix());
    match domain.check() {
        Ok(check) => {
            let tightened = if check.tightened.is_empty() {
                String::new()
            } else {
                let paths: Vec<String> = check
                    .tightened
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect();
                format!("; set to mode 0600: {}", paths.join(", "))
            };
            say!(
                "vibroplant serve: iceoryx2 domain \"{}\" (root {root}, files {files}): owned by uid {}, not writable by group or others{tightened}",
                domain.name(),
                vibroplant_ipc::effective_uid()
            );
        }
        Err(e) => say!("vibroplant serve: WARNING: {e}"),
    }
}

fn banner(config: &Config, prefix: &str, knobs: &[KnobReport], timing: Timing) {
    let names = ServiceNames::new(prefix);
    let s = &config.server;
    let e = &config.excitation;
    let source = match e.source {
        Source::Internal => format!(
            "internal (P = {} N, ω = {} rad/s)",
            e.amplitude_n, e.omega_rad_s
        ),
        Source::External => format!("external (ForceCommand on {})", names.force),
        Source::Sum => format!(
            "sum: internal P = {} N, ω = {} rad/s plus ForceCommand on {}",
            e.amplitude_n, e.omega_rad_s, names.force
        ),
    };
    let mode = match s.mode {
        Mode::Realtime => format!(
            "realtime {} Hz, timing {timing}, overrun policy {:?}",
            s.rate_hz, s.overrun_policy
        ),
        Mode::Lockstep => format!(
            "lockstep (tick k runs when the command with target_tick = k arrives), dt {} s",
            config.integration.dt_s
        ),
        Mode::Fast => format!(
            "fast (as fast as possible), dt {} s",
            config.integration.dt_s
        ),
    };
    say!(
        "vibroplant serve: prefix \"{prefix}\": state on {}, force on {}, status on {}; {mode}; source {source}; status every {} ms; Ctrl-C to stop",
        names.state,
        names.force,
        names.status,
        s.status_period_ms
    );
    if s.realtime == Realtime::Auto {
        say!("vibroplant serve: {}", crate::rt::auto_line(knobs));
    }
    for r in knobs.iter().filter(|_| s.realtime == Realtime::Off) {
        if r.applied {
            say!("vibroplant serve: knob {}: {}", r.knob, r.detail);
        } else {
            say!(
                "vibroplant serve: knob {} NOT applied: {}",
                r.knob,
                r.detail
            );
        }
    }
    if config.plant.armature_is_free() && e.source != Source::External {
        say!(
            "vibroplant serve: warning: {}",
            vibroplant_plant::analysis::FREE_ARMATURE_WARNING
        );
    }
    if s.timing == TimingKind::Spin
        && s.fifo_priority > 0
        && let Some(w) = crate::rt::rt_throttling_warning()
    {
        say!("vibroplant serve: warning: {w}");
    }
}

/// Prints the summary; the errors become the run's failure (printed once, by the caller).
fn print_report(report: &TelemetryReport, failure: &mut Option<ServeError>) -> Vec<String> {
    for line in &report.summary {
        say!("vibroplant serve: {line}");
    }
    if !report.errors.is_empty() {
        *failure = Some(ServeError::Output(report.errors.join("; ")));
    }
    report.summary.clone()
}

/// The recording's exit line; it offers the replay command only for a run that replays.
fn print_recorded(r: &RecordReport, lost: u64, not_replayable: Option<&str>) {
    let path = r.path.display();
    let why_not = match (lost, not_replayable) {
        (0, None) => None,
        (0, Some(why)) => Some(why.to_owned()),
        (lost, _) => Some(format!("{lost} rows were lost, the tick column has gaps")),
    };
    match why_not {
        None => say!(
            "vibroplant serve: recorded {} rows to {path} (0 lost); replay: vibroplant simulate --force-from {path}",
            r.rows
        ),
        Some(why) => say!(
            "vibroplant serve: recorded {} rows to {path} ({lost} lost); not replayable as a whole: {why}",
            r.rows
        ),
    }
}

/// Reads the configuration the way the command line gives it (`--config`, `--set`).
pub fn load_config(path: Option<&Path>, sets: &[String]) -> Result<Config, ServeError> {
    Ok(Config::load(path, sets)?)
}
