//! `vibroplant serve`: the real-time plant server.
//!
//! Threads and what joins them:
//!
//! ```text
//!  main (supervisor) ──departures──▶ loop (RT) ──TickSample, LoopEvent──▶ telemetry ──▶ status, stderr
//!   watches `force` publishers        │ state, state_event                              --stats-json, --hgrm-dir
//!                                     └──RecordRow──▶ recorder ──▶ --record FILE.csv
//! ```
//!
//! The loop ([`tick_loop`]) owns the plant, the input state and its iceoryx2 ports; every
//! channel out of it is bounded and written with `try_send`. Each thread has its own
//! iceoryx2 node ([`transport`]).

/// `eprintln!` that never panics: a server whose stderr was closed keeps serving.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

mod control;
mod events;
mod input;
mod pacing;
mod record;
mod schedule;
mod signals;
mod stats;
mod tick_loop;
mod transport;

#[cfg(test)]
mod tests;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::bounded;
use vibroplant_schemas::{ServiceNames, run_state};

use crate::config::{Config, ConfigError, Mode, ServerConfig, Source, TimingKind};
use crate::rt::{KnobReport, Knobs, Timing};
use control::ControlPlane;
use events::{EventLog, LogContext};
use input::{Input, InputLimits};
use record::Recording;
use schedule::Scheduled;
use stats::{Counters, TelemetryReport, TelemetrySetup};
use tick_loop::{Links, LoopEnd, LoopSetup};
use transport::{LoopPorts, StatusPorts, SupervisorPorts, TransportError};
use vibroplant_plant::Rig;
use vibroplant_plant::params::RangeError;

pub use record::{RECORD_HEADER, meta_path};

/// How often the supervisor looks for force publishers that died or left.
const WATCH_PERIOD: Duration = Duration::from_millis(20);

/// Command-line options of `vibroplant serve`.
#[derive(Debug, Clone, Default)]
pub struct ServeOptions {
    pub config: Option<PathBuf>,
    pub sets: Vec<String>,
    pub prefix: String,
    pub duration_s: Option<f64>,
    pub stats_json: Option<PathBuf>,
    pub hgrm_dir: Option<PathBuf>,
    pub record: Option<PathBuf>,
}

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
    Record(String),
    #[error("{0}")]
    Schedule(String),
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
}

impl ServeError {
    /// 2: the server refused to start (configuration, prefix in use); 1: it failed while
    /// running.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_)
            | Self::Range(_)
            | Self::Duration(_)
            | Self::Record(_)
            | Self::Schedule(_) => 2,
            Self::Transport(
                TransportError::AlreadyServing { .. } | TransportError::BadPrefix { .. },
            ) => 2,
            _ => 1,
        }
    }
}

/// Runs the server until SIGINT/SIGTERM, the end of `--duration` or a lockstep timeout.
pub fn run(opts: ServeOptions) -> ExitCode {
    run_scheduled(opts, None)
}

/// [`run`] with `--schedule FILE.toml`: `set` commands at given simulated times (see
/// the `schedule` module for the file format).
pub fn run_scheduled(opts: ServeOptions, schedule: Option<PathBuf>) -> ExitCode {
    match serve(&opts, schedule.as_deref()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            say!("vibroplant serve: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn serve(opts: &ServeOptions, schedule: Option<&std::path::Path>) -> Result<(), ServeError> {
    signals::reset();
    let config = Config::load(opts.config.as_deref(), &opts.sets)?;
    let dt_s = config.integration.dt_s;
    config.server.check_rate(dt_s)?;
    let max_slots = match opts.duration_s {
        Some(s) if !(s.is_finite() && s > 0.0) => return Err(ServeError::Duration(s)),
        Some(s) => Some((s * config.server.rate_hz).round() as u64),
        None => None,
    };
    transport::check_prefix(&opts.prefix)?;
    signals::install().map_err(ServeError::Signals)?;
    // iceoryx2 warns on stderr about things the server reports itself (no config file,
    // dead nodes cleaned); IOX2_LOG_LEVEL=info brings them back.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);

    let cleanup = transport::cleanup_dead_nodes();
    if cleanup.cleaned + cleanup.failed > 0 {
        say!(
            "vibroplant serve: removed the stale iceoryx2 resources of {} dead node(s){}",
            cleanup.cleaned,
            if cleanup.failed > 0 {
                format!(" ({} could not be cleaned)", cleanup.failed)
            } else {
                String::new()
            }
        );
    }
    if let Some(pid) = transport::live_server(&opts.prefix) {
        return Err(TransportError::AlreadyServing {
            prefix: opts.prefix.clone(),
            pid,
        }
        .into());
    }

    let plant = Rig::new(&config.physics())?;
    let schedule: Vec<Scheduled> = match schedule {
        Some(path) => schedule::load(path, &config).map_err(ServeError::Schedule)?,
        None => Vec::new(),
    };
    let schedule_text: Vec<String> = schedule.iter().map(|c| c.text.clone()).collect();
    let recording = match &opts.record {
        Some(path) => {
            Some(Recording::create(path, &config, &opts.prefix).map_err(ServeError::Record)?)
        }
        None => None,
    };

    let counters = Arc::new(Counters::new());
    let (ticks_tx, ticks_rx) = bounded(stats::TICK_CHANNEL);
    let (events_tx, events_rx) = bounded(stats::EVENT_CHANNEL);
    let (rows_tx, rows_rx) = match recording {
        Some(_) => {
            let (tx, rx) = bounded(record::ROW_CHANNEL);
            (Some(tx), Some(rx))
        }
        None => (None, None),
    };
    let (departures_tx, departures_rx) = bounded(64);
    let (commands_tx, commands_rx) = bounded(control::COMMAND_CHANNEL);
    let (acks_tx, acks_rx) = bounded(control::COMMAND_CHANNEL);
    let links = Links {
        counters: counters.clone(),
        ticks: ticks_tx,
        events: events_tx,
        rows: rows_tx,
        departures: departures_rx,
        commands: commands_rx,
        acks: acks_tx,
    };
    let uses_force = config.excitation.source != Source::Internal;
    let server = &config.server;
    let loop_setup = LoopSetup {
        mode: server.mode,
        timing: timing(server),
        rate_hz: server.rate_hz,
        overrun_policy: server.overrun_policy,
        max_catch_up_ticks: server.max_catch_up_ticks,
        grace_ticks: server.grace_ticks,
        lockstep_timeout_ns: (server.lockstep_timeout_ms * 1e6).round() as u64,
        max_slots,
    };
    let input = Input::new(InputLimits::new(server, dt_s, uses_force));
    let (loop_thread, knob_reports) = spawn_loop(
        &opts.prefix,
        knobs(server),
        loop_setup,
        plant,
        input,
        schedule,
        links,
    )?;

    // Threads inherit the affinity of their creator: telemetry and recorder too.
    keep_off_cpu(knobs(server).cpu);
    banner(&config, &opts.prefix, &knob_reports, timing(server));

    let telemetry_setup = TelemetrySetup {
        mode: server.mode,
        dt_s,
        status_period: Duration::from_secs_f64(server.status_period_ms * 1e-3),
        grace_ticks: server.grace_ticks,
        uses_force,
        stats_json: opts.stats_json.clone(),
        hgrm_dir: opts.hgrm_dir.clone(),
    };
    let log = EventLog::new(LogContext {
        max_force_n: server.max_force_n,
        input_timeout_ms: server.input_timeout_ms,
        on_input_loss: server.on_input_loss,
        ramp_ms: server.ramp_ms,
        dt_s,
        schedule: schedule_text,
    });
    let telemetry_thread = spawn_telemetry(
        &opts.prefix,
        telemetry_setup,
        counters.clone(),
        log,
        ticks_rx,
        events_rx,
    );
    let recorder_thread = match (recording, rows_rx) {
        (Some(recording), Some(rows)) => {
            let counters = counters.clone();
            Some(
                std::thread::Builder::new()
                    .name("vp-recorder".into())
                    .spawn(move || recording.run(rows, counters))
                    .map_err(|e| ServeError::Thread("recorder", e.to_string()))?,
            )
        }
        _ => None,
    };

    // Supervise until the loop ends: control requests, force publishers that left.
    let recording = opts.record.is_some();
    let mut control = ControlPlane::new(config.clone(), commands_tx, acks_rx, recording);
    let mut watch = SupervisorPorts::open(&opts.prefix);
    if let Err(e) = &watch {
        say!("vibroplant serve: warning: no control plane and no dead-controller detection: {e}");
    }
    let mut next_watch = Instant::now();
    while !loop_thread.is_finished() {
        std::thread::sleep(Duration::from_millis(2));
        let Ok(watch) = &mut watch else { continue };
        let controllers = watch.connected_controllers();
        watch.serve_control(|request| control.handle(request, &counters, controllers));
        if Instant::now() >= next_watch {
            next_watch += WATCH_PERIOD;
            watch.scan(|origin, departure| {
                let _ = departures_tx.try_send((origin, departure));
            });
        }
    }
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
            format!("--duration {} s reached", opts.duration_s.unwrap_or(0.0))
        }
        (LoopEnd::LockstepTimeout { tick, .. }, _) => format!("lockstep timeout at tick {tick}"),
    };
    say!("vibroplant serve: {how}");
    let mut failure = None;
    match telemetry {
        Ok(Ok(report)) => print_report(&report, &mut failure),
        Ok(Err(e)) => failure = Some(e),
        Err(_) => failure = Some(ServeError::Thread("telemetry", "panicked".into())),
    }
    match recorded {
        Some(Ok(Ok(r))) => {
            let lost = counters.record_drops.load(Ordering::Relaxed);
            say!(
                "vibroplant serve: recorded {} rows to {} ({lost} lost{}); replay: vibroplant simulate --force-from {}",
                r.rows,
                r.path.display(),
                if lost > 0 {
                    ": the tick column has gaps"
                } else {
                    ""
                },
                r.path.display()
            );
        }
        Some(Ok(Err(e))) => failure = Some(ServeError::Record(e)),
        Some(Err(_)) => failure = Some(ServeError::Thread("recorder", "panicked".into())),
        None => {}
    }
    if let LoopEnd::LockstepTimeout { tick, waited_ns } = end {
        return Err(ServeError::LockstepTimeout {
            tick,
            service: ServiceNames::new(&opts.prefix).force,
            waited_ms: waited_ns as f64 / 1e6,
            timeout_ms: server.lockstep_timeout_ms,
            controllers,
        });
    }
    failure.map_or(Ok(()), Err)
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
    prefix: &str,
    knobs: Knobs,
    setup: LoopSetup,
    mut plant: Rig,
    mut input: Input,
    schedule: Vec<Scheduled>,
    links: Links,
) -> Result<(JoinHandle<LoopEnd>, Vec<KnobReport>), ServeError> {
    let (ready_tx, ready_rx) = bounded(1);
    let prefix = prefix.to_owned();
    let thread = std::thread::Builder::new()
        .name("vp-loop".into())
        .spawn(move || {
            let (_guard, reports) = knobs.apply();
            let ports = match LoopPorts::open(&prefix) {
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

fn spawn_telemetry(
    prefix: &str,
    setup: TelemetrySetup,
    counters: Arc<Counters>,
    log: EventLog,
    ticks: crossbeam_channel::Receiver<stats::TickSample>,
    events: crossbeam_channel::Receiver<events::LoopEvent>,
) -> JoinHandle<Result<TelemetryReport, ServeError>> {
    let prefix = prefix.to_owned();
    std::thread::Builder::new()
        .name("vp-telemetry".into())
        .spawn(move || {
            let ports = StatusPorts::open(&prefix).inspect_err(|_| signals::request_stop())?;
            Ok(stats::run_telemetry(
                setup, counters, ports, log, ticks, events,
            ))
        })
        .expect("spawn the telemetry thread")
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
    for r in knobs {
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

fn print_report(report: &TelemetryReport, failure: &mut Option<ServeError>) {
    for line in &report.summary {
        say!("vibroplant serve: {line}");
    }
    for e in &report.errors {
        say!("vibroplant serve: {e}");
        *failure = Some(ServeError::Output(e.clone()));
    }
}
