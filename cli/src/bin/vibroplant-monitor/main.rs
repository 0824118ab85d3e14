//! `vibroplant-monitor`: a live terminal view of one vibroplant server, for a
//! person at the rig; `--once --json` prints one snapshot for scripts.
//!
//! ```text
//! vibroplant-monitor --prefix lab/rig2          # refreshes once a second
//! vibroplant-monitor --once --json | jq .tray   # one snapshot, exit 0
//! ```
//!
//! The monitor only listens: it subscribes to `<prefix>/state` and
//! `<prefix>/status` and never opens a force publisher, so it is not counted
//! as a controller and cannot disturb the plant. Per window (the last second
//! of simulated time by default) it shows, per mass, half the peak-to-peak
//! displacement (every mode included, e.g. the isolator bounce mode), the
//! force's amplitude and frequency (from its zero crossings), the command →
//! state latency seen in the states' echo (`published_at_ns −
//! applied_sent_at_ns`, one value per command), the flags, and the newest
//! [`ServerStatus`].
//!
//! Exit status (README, "Exit codes"): 0 after `--once` or Ctrl-C; 1 when the
//! server goes silent or away (nothing arrives within `--timeout-ms`); 2 when no
//! server serves the prefix at start (its services do not exist) or on bad
//! arguments. Every message names the prefix.

use std::collections::VecDeque;
use std::io::{IsTerminal, Write};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;
use iceoryx2::prelude::SignalHandlingMode;
use serde::Serialize;
use vibroplant_client::{
    ClientError, Domain, PlantMonitor, PlantState, RoundTrip, SCHEMA_VERSION, ServerStatus, flags,
};
use vibroplant_plant::lockin::DriveLockIn;
use vibroplant_schemas::{DEFAULT_PREFIX, ServiceNames, run_state};

#[derive(Parser, Debug)]
#[command(
    name = "vibroplant-monitor",
    version,
    about = "Live view of one vibroplant server: amplitudes, status, latency, flags"
)]
struct Cli {
    /// The server's service prefix (`vibroplant serve --prefix`).
    #[arg(long, default_value = DEFAULT_PREFIX)]
    prefix: String,
    /// The server's iceoryx2 domain [default: $VIBROPLANT_DOMAIN, else vibroplant].
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
    /// Print one snapshot (after one window) and exit.
    #[arg(long)]
    once: bool,
    /// Print snapshots as JSON (one object per line when live).
    #[arg(long)]
    json: bool,
    /// Window of the amplitudes and counts, simulated time, s.
    #[arg(long, default_value_t = 1.0)]
    window_s: f64,
    /// Give up when neither a state nor a status arrives for this long, ms.
    #[arg(long, default_value_t = 2000)]
    timeout_ms: u64,
    /// Stop the live view after this many seconds of wall-clock time.
    #[arg(long)]
    duration: Option<f64>,
}

/// Why the monitor cannot watch the prefix.
#[derive(Debug)]
enum MonitorError {
    NotRunning {
        prefix: String,
        service: String,
    },
    Silent {
        prefix: String,
        timeout: Duration,
    },
    SchemaMismatch {
        server: u32,
    },
    Ipc {
        operation: &'static str,
        detail: String,
    },
    /// The domain's files are another user's or damaged: exit 2, as at start.
    Permission {
        operation: &'static str,
        detail: String,
    },
}

impl std::fmt::Display for MonitorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotRunning { prefix, service } => write!(
                f,
                "no vibroplant server on prefix `{prefix}`: service `{service}` does not exist; \
                 start one with `vibroplant serve --prefix {prefix}`"
            ),
            Self::Silent { prefix, timeout } => write!(
                f,
                "the vibroplant server on prefix `{prefix}` sent neither a state nor a status \
                 within {timeout:?}: it stopped or died (restart it with `vibroplant serve \
                 --prefix {prefix}`)"
            ),
            Self::SchemaMismatch { server } => write!(
                f,
                "schema version mismatch: the server sends SCHEMA_VERSION {server}, this monitor \
                 was built with {SCHEMA_VERSION}; rebuild both from the same vibroplant-schemas"
            ),
            Self::Ipc { operation, detail } | Self::Permission { operation, detail } => {
                write!(f, "iceoryx2: {operation} failed: {detail}")
            }
        }
    }
}

impl MonitorError {
    /// The monitor's message for a [`PlantMonitor`] error on `prefix`; `None`
    /// for a gone server, which the monitor reports only after its own
    /// timeout (as [`MonitorError::Silent`]).
    fn from_client(prefix: &str, e: ClientError) -> Option<Self> {
        Some(match e {
            ClientError::ServerGone { .. } => return None,
            ClientError::ServerNotRunning { service, .. } => Self::NotRunning {
                prefix: prefix.to_owned(),
                service: service.to_string(),
            },
            ClientError::InvalidPrefix { .. } => Self::NotRunning {
                prefix: prefix.to_owned(),
                service: ServiceNames::new(prefix).state,
            },
            ClientError::SchemaMismatch { server, .. } => Self::SchemaMismatch { server },
            ClientError::IncompatibleService { detail, .. } => Self::Ipc {
                operation: "opening the state service",
                detail: detail.to_owned(),
            },
            ClientError::Ipc { operation, detail } => Self::Ipc {
                operation,
                detail: detail.to_string(),
            },
            ClientError::Permission { operation, problem } => Self::Permission {
                operation,
                detail: problem.to_string(),
            },
            e @ ClientError::Timeout(_) => Self::Ipc {
                operation: "receiving",
                detail: e.to_string(),
            },
        })
    }
}

/// What one window of states shows of one mass.
#[derive(Debug, Clone, Copy, Default, Serialize)]
struct MassView {
    /// Half the peak-to-peak displacement over the window. Unit: m.
    half_peak_to_peak_m: f64,
    /// Mean displacement over the window. Unit: m.
    mean_m: f64,
    /// Newest displacement. Unit: m.
    x_m: f64,
    /// Newest velocity. Unit: m/s.
    v_m_s: f64,
    /// Amplitude at the drive frequency (the lock-in of the server's status line, over
    /// the window's whole drive periods, drift removed); `None` without a drive
    /// frequency (fewer than two upward zero crossings of the force). Unit: m.
    drive_amplitude_m: Option<f64>,
    /// Phase of that component against `sin ωt`. Unit: rad.
    drive_phase_rad: Option<f64>,
    /// The linear drift removed with it. Unit: m/s.
    drift_m_s: Option<f64>,
}

/// The applied force over the window.
#[derive(Debug, Clone, Copy, Default, Serialize)]
struct ForceView {
    /// Largest |p|. Unit: N.
    peak_n: f64,
    /// Root mean square. Unit: N.
    rms_n: f64,
    /// From the upward zero crossings; `None` with fewer than two. Unit: Hz.
    frequency_hz: Option<f64>,
    /// Newest applied force. Unit: N.
    last_n: f64,
}

/// Command → state latency over the window, from the states' echo. Unit: ns.
#[derive(Debug, Clone, Copy, Default, Serialize)]
struct LatencyView {
    count: u64,
    p50_ns: u64,
    p99_ns: u64,
    max_ns: u64,
}

/// States of the window carrying each flag. Unit: count.
#[derive(Debug, Clone, Copy, Default, Serialize)]
struct FlagView {
    input_stale: u64,
    input_rejected: u64,
    input_saturated: u64,
    overrun: u64,
    faulted: u64,
    paused: u64,
    input_lost: u64,
    reset: u64,
}

const FLAG_NAMES: [(u32, &str); 8] = [
    (flags::INPUT_STALE, "INPUT_STALE"),
    (flags::INPUT_REJECTED, "INPUT_REJECTED"),
    (flags::INPUT_SATURATED, "INPUT_SATURATED"),
    (flags::OVERRUN, "OVERRUN"),
    (flags::FAULTED, "FAULTED"),
    (flags::PAUSED, "PAUSED"),
    (flags::INPUT_LOST, "INPUT_LOST"),
    (flags::RESET, "RESET"),
];

impl FlagView {
    fn add(&mut self, bits: u32) {
        let fields = [
            &mut self.input_stale,
            &mut self.input_rejected,
            &mut self.input_saturated,
            &mut self.overrun,
            &mut self.faulted,
            &mut self.paused,
            &mut self.input_lost,
            &mut self.reset,
        ];
        for ((bit, _), n) in FLAG_NAMES.iter().zip(fields) {
            *n += u64::from(bits & bit != 0);
        }
    }
}

/// The newest [`ServerStatus`], with `run_state` spelled out.
#[derive(Debug, Clone, Copy, Serialize)]
struct StatusView {
    run_state: &'static str,
    sim_time_s: f64,
    ticks: u64,
    overruns: u64,
    missed_ticks: u64,
    rejected_inputs: u64,
    saturated_inputs: u64,
    input_loss_events: u64,
    telemetry_drops: u64,
    connected_controllers: u32,
    lateness_p50_ns: u64,
    lateness_p99_ns: u64,
    lateness_p999_ns: u64,
    lateness_max_ns: u64,
    step_p50_ns: u64,
    step_p99_ns: u64,
    step_max_ns: u64,
    period_p50_ns: u64,
    period_p99_ns: u64,
    input_age_p50_ns: u64,
    input_age_p99_ns: u64,
    /// The execution-time monitor: computation time per tick (TET), with the
    /// `state_event` notification's part of it, idle time, real step size.
    compute_p50_ns: u64,
    compute_p99_ns: u64,
    compute_max_ns: u64,
    notify_p50_ns: u64,
    notify_p99_ns: u64,
    idle_p50_ns: u64,
    idle_min_ns: u64,
    period_max_ns: u64,
    /// Age of this status when the snapshot was taken. Unit: ns.
    age_ns: u64,
}

fn run_state_name(state: u32) -> &'static str {
    match state {
        run_state::RUNNING => "running",
        run_state::PAUSED => "paused",
        run_state::FAULTED => "faulted",
        run_state::STOPPING => "stopping",
        _ => "unknown",
    }
}

impl StatusView {
    fn new(s: &ServerStatus, now_ns: u64) -> Self {
        Self {
            run_state: run_state_name(s.run_state),
            sim_time_s: s.sim_time_s,
            ticks: s.ticks,
            overruns: s.overruns,
            missed_ticks: s.missed_ticks,
            rejected_inputs: s.rejected_inputs,
            saturated_inputs: s.saturated_inputs,
            input_loss_events: s.input_loss_events,
            telemetry_drops: s.telemetry_drops,
            connected_controllers: s.connected_controllers,
            lateness_p50_ns: s.lateness_p50_ns,
            lateness_p99_ns: s.lateness_p99_ns,
            lateness_p999_ns: s.lateness_p999_ns,
            lateness_max_ns: s.lateness_max_ns,
            step_p50_ns: s.step_p50_ns,
            step_p99_ns: s.step_p99_ns,
            step_max_ns: s.step_max_ns,
            period_p50_ns: s.period_p50_ns,
            period_p99_ns: s.period_p99_ns,
            input_age_p50_ns: s.input_age_p50_ns,
            input_age_p99_ns: s.input_age_p99_ns,
            compute_p50_ns: s.compute_p50_ns,
            compute_p99_ns: s.compute_p99_ns,
            compute_max_ns: s.compute_max_ns,
            notify_p50_ns: s.notify_p50_ns,
            notify_p99_ns: s.notify_p99_ns,
            idle_p50_ns: s.idle_p50_ns,
            idle_min_ns: s.idle_min_ns,
            period_max_ns: s.period_max_ns,
            age_ns: now_ns.saturating_sub(s.published_at_ns),
        }
    }
}

/// One snapshot: what `--json` prints.
#[derive(Debug, Clone, Serialize)]
struct Snapshot {
    prefix: String,
    /// The window asked for, simulated time. Unit: s.
    window_s: f64,
    /// States in the window. Unit: count.
    states: u64,
    /// Ticks the monitor did not see (it fell behind the server). Unit: count.
    missed_by_monitor: u64,
    first_tick: Option<u64>,
    last_tick: Option<u64>,
    /// Simulated time of the newest state. Unit: s.
    sim_time_s: Option<f64>,
    tray: Option<MassView>,
    frame: Option<MassView>,
    armature: Option<MassView>,
    force: Option<ForceView>,
    latency: LatencyView,
    flags: FlagView,
    /// Flags of the newest state, by name.
    current_flags: Vec<&'static str>,
    status: Option<StatusView>,
}

/// The states of the current window and the newest status.
struct Window {
    window_s: f64,
    states: VecDeque<PlantState>,
    missed: VecDeque<(f64, u64)>,
    status: Option<ServerStatus>,
    /// What the view says instead of the last status's `run_state` when the server
    /// went quiet (`stale`) or is known to be gone (`gone`).
    liveness: Option<&'static str>,
}

impl Window {
    fn new(window_s: f64) -> Self {
        Self {
            window_s,
            states: VecDeque::with_capacity((window_s * 10_500.0) as usize + 16),
            missed: VecDeque::new(),
            status: None,
            liveness: None,
        }
    }

    fn push(&mut self, state: PlantState) {
        if let Some(last) = self.states.back() {
            if state.tick < last.tick || state.flags & flags::RESET != 0 {
                self.states.clear();
                self.missed.clear();
            } else if state.tick > last.tick + 1 {
                self.missed
                    .push_back((state.sim_time_s, state.tick - last.tick - 1));
            }
        }
        let from = state.sim_time_s - self.window_s;
        self.states.push_back(state);
        while self.states.front().is_some_and(|s| s.sim_time_s <= from) {
            self.states.pop_front();
        }
        while self.missed.front().is_some_and(|(t, _)| *t <= from) {
            self.missed.pop_front();
        }
    }

    fn snapshot(&self, prefix: &str) -> Snapshot {
        let states = &self.states;
        let n = states.len();
        let force = states.back().map(|last| {
            let mut peak: f64 = 0.0;
            let mut square = 0.0;
            let mut crossings = Vec::new();
            let mut previous: Option<&PlantState> = None;
            for s in states {
                peak = peak.max(s.force_applied_n.abs());
                square += s.force_applied_n * s.force_applied_n;
                if let Some(p) = previous
                    && p.force_applied_n < 0.0
                    && s.force_applied_n >= 0.0
                {
                    let frac = -p.force_applied_n / (s.force_applied_n - p.force_applied_n);
                    crossings.push(p.sim_time_s + frac * (s.sim_time_s - p.sim_time_s));
                }
                previous = Some(s);
            }
            let frequency_hz = match (crossings.first(), crossings.last()) {
                (Some(a), Some(b)) if crossings.len() >= 2 && b > a => {
                    Some((crossings.len() - 1) as f64 / (b - a))
                }
                _ => None,
            };
            ForceView {
                peak_n: peak,
                rms_n: (square / n as f64).sqrt(),
                frequency_hz,
                last_n: last.force_applied_n,
            }
        });
        // The drive frequency is the force's: the same lock-in as the server's status line.
        let drive = force.and_then(|f| f.frequency_hz).and_then(|hz| {
            let mut lockin = DriveLockIn::new(std::f64::consts::TAU * hz);
            for s in states {
                lockin.push(s.sim_time_s, s.x_m);
            }
            lockin.components()
        });
        let mass = |i: usize| {
            let last = states.back()?;
            let at_drive = drive.map(|d| d[i]);
            let (mut lo, mut hi, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
            for s in states {
                lo = lo.min(s.x_m[i]);
                hi = hi.max(s.x_m[i]);
                sum += s.x_m[i];
            }
            Some(MassView {
                half_peak_to_peak_m: 0.5 * (hi - lo),
                mean_m: sum / n as f64,
                x_m: last.x_m[i],
                v_m_s: last.v_m_s[i],
                drive_amplitude_m: at_drive.map(|d| d.amplitude_m),
                drive_phase_rad: at_drive.map(|d| d.phase_rad),
                drift_m_s: at_drive.map(|d| d.drift_m_s),
            })
        };
        let mut latency = RoundTrip::new();
        let mut flag_view = FlagView::default();
        for s in states {
            // Command → state publication, one value per command.
            latency.record_at(s, s.published_at_ns);
            flag_view.add(s.flags);
        }
        let l = latency.summary();
        let current_flags = states
            .back()
            .map(|s| {
                FLAG_NAMES
                    .iter()
                    .filter(|(bit, _)| s.flags & bit != 0)
                    .map(|(_, name)| *name)
                    .collect()
            })
            .unwrap_or_default();
        Snapshot {
            prefix: prefix.to_owned(),
            window_s: self.window_s,
            states: n as u64,
            missed_by_monitor: self.missed.iter().map(|(_, m)| m).sum(),
            first_tick: states.front().map(|s| s.tick),
            last_tick: states.back().map(|s| s.tick),
            sim_time_s: states.back().map(|s| s.sim_time_s),
            tray: mass(0),
            frame: mass(1),
            armature: mass(2),
            force,
            latency: LatencyView {
                count: l.count,
                p50_ns: l.p50_ns,
                p99_ns: l.p99_ns,
                max_ns: l.max_ns,
            },
            flags: flag_view,
            current_flags,
            status: self.status.as_ref().map(|s| {
                let mut view = StatusView::new(s, vibroplant_client::monotonic_ns());
                if let Some(liveness) = self.liveness {
                    view.run_state = liveness;
                }
                view
            }),
        }
    }
}

/// Drains the monitor's states and status; returns whether anything
/// arrived. A gone server counts as nothing arriving.
fn drain(monitor: &mut PlantMonitor, window: &mut Window) -> Result<bool, MonitorError> {
    let prefix = monitor.prefix().to_owned();
    let fail = |e| MonitorError::from_client(&prefix, e);
    let mut any = false;
    loop {
        match monitor.next_state() {
            Ok(Some(state)) => {
                window.push(state);
                window.liveness = None;
                any = true;
            }
            Ok(None) => break,
            Err(e) => match fail(e) {
                Some(e) => return Err(e),
                None => {
                    // Gone (dead node or stopped): say so now; the timeout still ends it.
                    window.liveness = Some("gone");
                    return Ok(any);
                }
            },
        }
    }
    match monitor.latest_status() {
        Ok(Some(status)) => {
            window.status = Some(status);
            any = true;
        }
        Ok(None) => {}
        Err(e) => {
            if let Some(e) = fail(e) {
                return Err(e);
            }
        }
    }
    Ok(any)
}

fn mm(v: Option<&MassView>) -> String {
    v.map(|m| format!("{:9.4} mm", m.half_peak_to_peak_m * 1e3))
        .unwrap_or_else(|| "        - mm".into())
}

fn us(ns: u64) -> String {
    format!("{:.1} us", ns as f64 / 1e3)
}

fn render(s: &Snapshot) -> String {
    let mut out = String::new();
    let line = |out: &mut String, text: String| {
        out.push_str(&text);
        out.push('\n');
    };
    line(
        &mut out,
        format!(
            "vibroplant-monitor  prefix {}  sim time {}  states {} in the last {} s{}",
            s.prefix,
            s.sim_time_s
                .map(|t| format!("{t:.3} s"))
                .unwrap_or_else(|| "-".into()),
            s.states,
            s.window_s,
            if s.missed_by_monitor > 0 {
                format!("  ({} ticks missed by the monitor)", s.missed_by_monitor)
            } else {
                String::new()
            }
        ),
    );
    line(
        &mut out,
        format!(
            "amplitude (half peak-to-peak)  tray {}  frame {}  armature {}",
            mm(s.tray.as_ref()),
            mm(s.frame.as_ref()),
            mm(s.armature.as_ref())
        ),
    );
    let drive_mm = |v: Option<&MassView>| {
        v.and_then(|m| m.drive_amplitude_m)
            .map_or_else(|| "-".to_owned(), |a| format!("{:.3} mm", a * 1e3))
    };
    line(
        &mut out,
        format!(
            "amplitude at the drive frequency  tray {}  frame {}  armature {}  armature drift {}",
            drive_mm(s.tray.as_ref()),
            drive_mm(s.frame.as_ref()),
            drive_mm(s.armature.as_ref()),
            s.armature
                .and_then(|m| m.drift_m_s)
                .map_or_else(|| "-".to_owned(), |d| format!("{d:.3} m/s"))
        ),
    );
    if let Some(f) = &s.force {
        line(
            &mut out,
            format!(
                "force  peak {:.1} N  rms {:.1} N  frequency {}  now {:+.1} N",
                f.peak_n,
                f.rms_n,
                f.frequency_hz
                    .map(|h| format!("{h:.3} Hz ({:.2} rad/s)", h * std::f64::consts::TAU))
                    .unwrap_or_else(|| "-".into()),
                f.last_n
            ),
        );
    }
    line(
        &mut out,
        if s.latency.count > 0 {
            format!(
                "command -> state  {} commands  p50 {}  p99 {}  max {}",
                s.latency.count,
                us(s.latency.p50_ns),
                us(s.latency.p99_ns),
                us(s.latency.max_ns)
            )
        } else {
            "command -> state  no commands applied in the window".into()
        },
    );
    let f = &s.flags;
    line(
        &mut out,
        format!(
            "flags in window  stale {}  rejected {}  saturated {}  overrun {}  faulted {}  paused {}  lost {}  reset {}   now [{}]",
            f.input_stale,
            f.input_rejected,
            f.input_saturated,
            f.overrun,
            f.faulted,
            f.paused,
            f.input_lost,
            f.reset,
            s.current_flags.join(" ")
        ),
    );
    match &s.status {
        Some(st) => {
            line(
                &mut out,
                format!(
                    "server {}  ticks {}  controllers {}  overruns {}  missed {}  rejected {}  saturated {}  input losses {}  telemetry drops {}",
                    st.run_state,
                    st.ticks,
                    st.connected_controllers,
                    st.overruns,
                    st.missed_ticks,
                    st.rejected_inputs,
                    st.saturated_inputs,
                    st.input_loss_events,
                    st.telemetry_drops
                ),
            );
            line(
                &mut out,
                format!(
                    "  lateness p50 {} p99 {} p99.9 {} max {}  step p50 {} p99 {} max {}",
                    us(st.lateness_p50_ns),
                    us(st.lateness_p99_ns),
                    us(st.lateness_p999_ns),
                    us(st.lateness_max_ns),
                    us(st.step_p50_ns),
                    us(st.step_p99_ns),
                    us(st.step_max_ns)
                ),
            );
            line(
                &mut out,
                format!(
                    "  period p50 {} p99 {}  input age p50 {} p99 {}  (status {:.0} ms old)",
                    us(st.period_p50_ns),
                    us(st.period_p99_ns),
                    us(st.input_age_p50_ns),
                    us(st.input_age_p99_ns),
                    st.age_ns as f64 / 1e6
                ),
            );
            line(
                &mut out,
                format!(
                    "  compute p50 {} p99 {} max {} (notify p50 {} p99 {})  idle p50 {} min {}  step size max {}",
                    us(st.compute_p50_ns),
                    us(st.compute_p99_ns),
                    us(st.compute_max_ns),
                    us(st.notify_p50_ns),
                    us(st.notify_p99_ns),
                    us(st.idle_p50_ns),
                    us(st.idle_min_ns),
                    us(st.period_max_ns)
                ),
            );
        }
        None => line(&mut out, "server status: none received yet".into()),
    }
    out
}

fn print_snapshot(s: &Snapshot, json: bool, live: bool) -> Result<(), String> {
    let mut stdout = std::io::stdout().lock();
    let result = if json {
        let text = if live {
            serde_json::to_string(s)
        } else {
            serde_json::to_string_pretty(s)
        }
        .map_err(|e| e.to_string())?;
        writeln!(stdout, "{text}")
    } else if live && std::io::stdout().is_terminal() {
        // Clear the screen and home the cursor.
        write!(stdout, "\x1b[2J\x1b[H{}", render(s))
    } else {
        writeln!(stdout, "{}", render(s))
    };
    result
        .and_then(|()| stdout.flush())
        .map_err(|e| format!("writing to stdout: {e}"))
}

/// One monitor: its subscriptions and the current window.
struct Monitor {
    plant: PlantMonitor,
    window: Window,
    prefix: String,
    timeout: Duration,
    last_data: Instant,
}

impl Monitor {
    /// Subscribes to the server on `prefix`; fails when it does not exist.
    fn open(
        domain: &Domain,
        prefix: &str,
        window_s: f64,
        timeout: Duration,
    ) -> Result<Self, MonitorError> {
        let plant = PlantMonitor::builder()
            .prefix(prefix)
            .domain(domain.clone())
            .server_timeout(timeout)
            // Ctrl-C ends the live view (see `sleep`).
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create()
            .map_err(|e| {
                MonitorError::from_client(prefix, e).unwrap_or(MonitorError::Silent {
                    prefix: prefix.to_owned(),
                    timeout,
                })
            })?;
        Ok(Self {
            plant,
            window: Window::new(window_s),
            prefix: prefix.to_owned(),
            timeout,
            last_data: Instant::now(),
        })
    }

    /// Takes everything that arrived; fails when nothing did for the timeout.
    fn poll(&mut self) -> Result<(), MonitorError> {
        let now = Instant::now();
        if drain(&mut self.plant, &mut self.window)? {
            self.last_data = now;
        } else if now - self.last_data > self.timeout {
            return Err(MonitorError::Silent {
                prefix: self.prefix.clone(),
                timeout: self.timeout,
            });
        } else if now - self.last_data > STALE_AFTER && self.window.liveness.is_none() {
            // A server publishes a state every tick: a second of silence is news.
            self.window.liveness = Some("stale");
        }
        Ok(())
    }

    fn snapshot(&self) -> Snapshot {
        self.window.snapshot(&self.prefix)
    }

    /// Sleeps `d`; `false` on SIGINT/SIGTERM.
    fn sleep(&self, d: Duration) -> bool {
        self.plant.node().wait(d).is_ok()
    }
}

/// Silence after which the view marks the server `stale` (before `--timeout-ms` ends it).
const STALE_AFTER: Duration = Duration::from_secs(1);

/// The state queue holds 0.1 s at 10 kHz: drain well within that.
const POLL: Duration = Duration::from_millis(10);

/// One window's snapshot of the server on `prefix`, with a status (waited
/// for up to `timeout` after the window).
fn snapshot_once(
    domain: &Domain,
    prefix: &str,
    window_s: f64,
    timeout: Duration,
) -> Result<Snapshot, MonitorError> {
    let mut monitor = Monitor::open(domain, prefix, window_s, timeout)?;
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs_f64(window_s) {
        monitor.poll()?;
        if !monitor.sleep(POLL) {
            break;
        }
    }
    // The server publishes its status once per `server.status_period_ms`
    // (1 s by default): wait for one, up to the timeout.
    let waiting = Instant::now();
    monitor.poll()?;
    while monitor.window.status.is_none() && waiting.elapsed() < monitor.timeout {
        if !monitor.sleep(POLL) {
            break;
        }
        monitor.poll()?;
    }
    Ok(monitor.snapshot())
}

/// A failure and its exit code.
type Failure = (u8, String);

fn failure(e: MonitorError) -> Failure {
    let code = match e {
        MonitorError::NotRunning { .. } | MonitorError::Permission { .. } => 2,
        _ => 1,
    };
    (code, e.to_string())
}

fn monitor(cli: &Cli) -> Result<(), Failure> {
    if !(cli.window_s.is_finite() && cli.window_s > 0.0) {
        return Err((
            2,
            format!(
                "--window-s {} is invalid: must be finite and > 0 (s)",
                cli.window_s
            ),
        ));
    }
    let timeout = Duration::from_millis(cli.timeout_ms.max(1));
    let domain = Domain::from_arg(cli.domain.as_deref()).map_err(|e| (2, e.to_string()))?;
    if cli.once {
        let snapshot =
            snapshot_once(&domain, &cli.prefix, cli.window_s, timeout).map_err(failure)?;
        return print_snapshot(&snapshot, cli.json, false).map_err(|e| (1, e));
    }
    let mut monitor =
        Monitor::open(&domain, &cli.prefix, cli.window_s, timeout).map_err(failure)?;
    let started = Instant::now();
    let mut next_refresh = started + Duration::from_secs(1);
    loop {
        monitor.poll().map_err(failure)?;
        let now = Instant::now();
        if now >= next_refresh {
            print_snapshot(&monitor.snapshot(), cli.json, true).map_err(|e| (1, e))?;
            next_refresh += Duration::from_secs(1);
        }
        if cli
            .duration
            .is_some_and(|d| (now - started).as_secs_f64() >= d)
            || !monitor.sleep(POLL)
        {
            return Ok(());
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match monitor(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err((code, message)) => {
            eprintln!("vibroplant-monitor: {message}");
            ExitCode::from(code)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibroplant_client::testing::{TestServer, unique_prefix};

    fn state(tick: u64, x1: f64, force: f64) -> PlantState {
        PlantState {
            tick,
            sim_time_s: tick as f64 * 1e-4,
            x_m: [x1, 0.0, 0.0],
            force_applied_n: force,
            ..PlantState::default()
        }
    }

    #[test]
    fn window_keeps_the_last_second_and_measures_it() {
        let mut window = Window::new(1.0);
        let w = 314.0;
        for k in 0..30_000u64 {
            let t = k as f64 * 1e-4;
            let amplitude = if t < 2.0 { 5e-3 } else { 7e-4 };
            window.push(state(k, amplitude * (w * t).sin(), 480.0 * (w * t).sin()));
        }
        let s = window.snapshot("p");
        assert_eq!(s.states, 10_000);
        assert_eq!((s.first_tick, s.last_tick), (Some(20_000), Some(29_999)));
        let tray = s.tray.unwrap();
        assert!(
            (tray.half_peak_to_peak_m / 7e-4 - 1.0).abs() < 1e-3,
            "{tray:?}"
        );
        let force = s.force.unwrap();
        let hz = force.frequency_hz.unwrap();
        assert!(
            (hz / (w / std::f64::consts::TAU) - 1.0).abs() < 1e-3,
            "{hz}"
        );
        assert!((force.peak_n / 480.0 - 1.0).abs() < 1e-3);
        assert_eq!(s.missed_by_monitor, 0);
        // The lock-in at the force's frequency: the same 0.7 mm, in phase with it.
        let at_drive = tray.drive_amplitude_m.unwrap();
        assert!((at_drive / 7e-4 - 1.0).abs() < 1e-3, "{at_drive}");
        assert!(tray.drive_phase_rad.unwrap().abs() < 1e-2);
    }

    #[test]
    fn drive_amplitude_ignores_the_slow_mode_and_the_drift_that_peak_to_peak_includes() {
        // The paper plant from rest: 0.727 mm at ω on the tray plus 1.2 mm of the
        // 4.56 Hz mode; the armature 1.262 mm at ω on a 0.396 m/s drift.
        let mut window = Window::new(1.0);
        let w = 314.0;
        for k in 0..20_000u64 {
            let t = k as f64 * 1e-4;
            let mut s = state(
                k,
                0.727e-3 * (w * t).sin() + 1.2e-3 * (std::f64::consts::TAU * 4.556 * t).sin(),
                480.0 * (w * t).sin(),
            );
            s.x_m[2] = 1.262e-3 * (w * t + std::f64::consts::PI).sin() + 0.396 * t;
            window.push(s);
        }
        let s = window.snapshot("p");
        let (tray, armature) = (s.tray.unwrap(), s.armature.unwrap());
        assert!(tray.half_peak_to_peak_m > 1.5e-3, "{tray:?}");
        let a = tray.drive_amplitude_m.unwrap();
        assert!((a / 0.727e-3 - 1.0).abs() < 0.02, "{a}");
        assert!(armature.half_peak_to_peak_m > 0.1, "{armature:?}");
        let a = armature.drive_amplitude_m.unwrap();
        assert!((a / 1.262e-3 - 1.0).abs() < 1e-3, "{a}");
        assert!((armature.drift_m_s.unwrap() / 0.396 - 1.0).abs() < 1e-6);
    }

    #[test]
    fn window_counts_gaps_and_restarts_on_reset() {
        let mut window = Window::new(1.0);
        window.push(state(10, 0.0, 0.0));
        window.push(state(15, 0.0, 0.0));
        assert_eq!(window.snapshot("p").missed_by_monitor, 4);
        let mut reset = state(0, 0.0, 0.0);
        reset.flags = flags::RESET;
        window.push(reset);
        let s = window.snapshot("p");
        assert_eq!((s.states, s.missed_by_monitor), (1, 0));
        assert_eq!(s.current_flags, vec!["RESET"]);
    }

    #[test]
    fn no_server_is_a_clear_error() {
        let prefix = unique_prefix("monitor-nobody");
        let err = snapshot_once(&Domain::default(), &prefix, 0.1, Duration::from_millis(200))
            .expect_err("no server");
        let message = err.to_string();
        assert!(
            message.contains(&format!("`{prefix}/state` does not exist")),
            "{message}"
        );
        assert!(
            message.contains(&format!("vibroplant serve --prefix {prefix}")),
            "{message}"
        );
    }

    #[test]
    fn snapshot_of_a_running_server_shows_the_internal_drive() {
        // Realtime, the paper's internal source (480 N at 314 rad/s).
        let server = TestServer::builder()
            .set("server.mode", "realtime")
            .spawn()
            .expect("vibroplant serve");
        let s = snapshot_once(
            server.domain(),
            server.prefix(),
            0.5,
            Duration::from_secs(5),
        )
        .expect("snapshot");
        assert!(s.states > 1000, "{s:?}");
        let force = s.force.expect("force");
        let hz = force.frequency_hz.expect("frequency");
        assert!((hz - 314.0 / std::f64::consts::TAU).abs() < 0.5, "{hz}");
        assert!(
            force.peak_n > 400.0 && force.peak_n <= 480.0 + 1e-9,
            "{force:?}"
        );
        assert!(s.tray.is_some_and(|t| t.half_peak_to_peak_m > 0.0));
        let status = s.status.expect("a status within the timeout");
        assert_eq!(status.run_state, "running");
        assert_eq!(
            status.connected_controllers, 0,
            "the monitor is no controller"
        );
    }

    #[test]
    fn a_killed_server_shows_as_gone_or_stale_within_the_monitors_timeout() {
        let server = TestServer::builder()
            .set("server.mode", "realtime")
            .spawn()
            .expect("vibroplant serve");
        let timeout = Duration::from_secs(30);
        let mut monitor =
            Monitor::open(server.domain(), server.prefix(), 0.2, timeout).expect("monitor");
        let deadline = Instant::now() + Duration::from_secs(20);
        while monitor.snapshot().status.is_none() {
            monitor.poll().expect("poll");
            assert!(Instant::now() < deadline, "no status");
            std::thread::sleep(POLL);
        }
        assert_eq!(monitor.snapshot().status.unwrap().run_state, "running");
        server.kill();
        // Long before the 30 s timeout, the view stops claiming "running".
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            monitor.poll().expect("still within the timeout");
            let state = monitor.snapshot().status.unwrap().run_state;
            if state == "gone" || state == "stale" {
                break;
            }
            assert!(Instant::now() < deadline, "still {state}");
            std::thread::sleep(POLL);
        }
    }
}
