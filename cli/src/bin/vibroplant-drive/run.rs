//! The loop that couples a [`Controller`] to a server: real time or lockstep,
//! a status line per second, a summary at the end.

use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use serde::Serialize;
use vibroplant_client::{
    ClientError, Domain, GoneReason, LatencySummary, PlantClient, PlantState, RoundTrip, WaitMode,
    flags,
};
use vibroplant_ipc::signals::stop_requested;

use crate::controller::{Controller, Report};
use crate::impulse::ImpulseBalance;

/// How to run a controller.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub prefix: String,
    /// The server's iceoryx2 domain.
    pub domain: Domain,
    /// When the server goes away, wait for a server on the same prefix and
    /// resume, instead of stopping.
    pub reconnect: bool,
    /// Stop after driving the plant this long (simulated time); `None`: until
    /// SIGINT/SIGTERM. Unit: s.
    pub duration_s: Option<f64>,
    pub lockstep: bool,
    pub wait: WaitMode,
    /// Longest wait for one state before giving up.
    pub timeout: Duration,
    /// Step assumed until the state stream shows the server's. Unit: s.
    pub dt_s: f64,
    /// No status lines.
    pub quiet: bool,
}

/// Builds the controller for a step `dt_s` (again if the server's step turns
/// out to differ from `--dt-s`).
pub type Factory<'a> = dyn Fn(f64) -> Box<dyn Controller> + 'a;

/// Why the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// `--duration` reached.
    Duration,
    /// SIGINT or SIGTERM.
    Signal,
    /// The plant faulted (a state flagged `FAULTED`, e.g. a struck armature): a drive
    /// trips, it does not drive a frozen plant.
    Faulted,
    /// A client error (in `error`).
    Error,
}

/// Counts of states that carried each flag.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct FlagCounts {
    pub input_stale: u64,
    pub input_rejected: u64,
    pub input_saturated: u64,
    pub overrun: u64,
    pub faulted: u64,
    pub paused: u64,
    pub input_lost: u64,
    pub reset: u64,
}

impl FlagCounts {
    fn add(&mut self, bits: u32) {
        let count = |bit: u32, n: &mut u64| *n += u64::from(bits & bit != 0);
        count(flags::INPUT_STALE, &mut self.input_stale);
        count(flags::INPUT_REJECTED, &mut self.input_rejected);
        count(flags::INPUT_SATURATED, &mut self.input_saturated);
        count(flags::OVERRUN, &mut self.overrun);
        count(flags::FAULTED, &mut self.faulted);
        count(flags::PAUSED, &mut self.paused);
        count(flags::INPUT_LOST, &mut self.input_lost);
        count(flags::RESET, &mut self.reset);
    }

    /// The non-zero counts as `name n` pairs, or `-`.
    fn brief(&self) -> String {
        let all = [
            ("stale", self.input_stale),
            ("rejected", self.input_rejected),
            ("saturated", self.input_saturated),
            ("overrun", self.overrun),
            ("faulted", self.faulted),
            ("paused", self.paused),
            ("lost", self.input_lost),
            ("reset", self.reset),
        ];
        let set: Vec<String> = all
            .iter()
            .filter(|(_, n)| *n > 0)
            .map(|(name, n)| format!("{name} {n}"))
            .collect();
        if set.is_empty() {
            "-".into()
        } else {
            set.join(", ")
        }
    }
}

/// Everything the run measured; `--json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub controller: &'static str,
    pub prefix: String,
    /// `lockstep` or `realtime`.
    pub mode: &'static str,
    pub stop_reason: StopReason,
    /// The client error that ended the run, if any.
    pub error: Option<String>,
    /// States received. Unit: count.
    pub states: u64,
    /// Commands sent. Unit: count.
    pub commands: u64,
    /// Times a gone server was replaced by a new one and the run resumed
    /// (`--reconnect`). Unit: count.
    pub reconnects: u64,
    /// First and last tick seen. Unit: tick.
    pub first_tick: Option<u64>,
    pub last_tick: Option<u64>,
    /// The tick of the first `FAULTED` state (the run stopped there).
    pub faulted_at_tick: Option<u64>,
    /// Simulated time driven (last − first tick). Unit: s.
    pub sim_time_s: f64,
    /// Wall-clock time of the run. Unit: s.
    pub wall_s: f64,
    /// The step the controller used. Unit: s.
    pub dt_s: f64,
    /// The controller's last view (its keys inline, `tray_amplitude_m` … `coil`;
    /// `coil` only for the coil drive: frequency, voltage, accelerometer amplitude,
    /// searches).
    #[serde(flatten)]
    pub report: Report,
    /// The force of the last command. Unit: N.
    pub last_force_n: f64,
    /// `coil` only: the coil voltages of the last command (groups A, B). Unit: V.
    pub last_voltage_v: Option<[f64; 2]>,
    /// Real time: the largest summed impulse error of late commands before it
    /// was paid back (see `impulse.rs`). Unit: N·s.
    pub worst_impulse_error_n_s: f64,
    /// Command → state latency, ns (keys `min_ns`, `p50_ns`, …).
    #[serde(serialize_with = "LatencySummary::serialize_ns_keys")]
    pub latency: LatencySummary,
    /// Time spent in the controller's `update` per state.
    pub compute: ComputeJson,
    pub flags: FlagCounts,
}

/// Duration of the controller's `update`, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ComputeJson {
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

/// The run's bookkeeping, shared by both modes.
struct Book<'a> {
    name: &'static str,
    options: &'a RunOptions,
    factory: &'a Factory<'a>,
    controller: Box<dyn Controller>,
    dt_s: f64,
    dt_checked: bool,
    started: Instant,
    total: RoundTrip,
    window: RoundTrip,
    compute: Histogram<u64>,
    flags: FlagCounts,
    window_flags: FlagCounts,
    states: u64,
    commands: u64,
    first_tick: Option<u64>,
    last_tick: Option<u64>,
    /// The tick of the first `FAULTED` state.
    faulted_at: Option<u64>,
    /// Ticks driven on servers before the last reconnect.
    ticks_before: u64,
    reconnects: u64,
    last_force_n: f64,
    last_voltage_v: Option<[f64; 2]>,
    worst_impulse_error_n_s: f64,
    next_status: Instant,
    /// The state that ended a stall (`--reconnect`): it answers the last command, so a
    /// lockstep run continues from it.
    resume: Option<PlantState>,
}

impl<'a> Book<'a> {
    fn new(name: &'static str, options: &'a RunOptions, factory: &'a Factory<'a>) -> Self {
        let now = Instant::now();
        Self {
            name,
            options,
            factory,
            controller: factory(options.dt_s),
            dt_s: options.dt_s,
            dt_checked: false,
            started: now,
            total: RoundTrip::new(),
            window: RoundTrip::new(),
            compute: Histogram::new_with_bounds(1, 10_000_000_000, 3)
                .expect("constant histogram bounds are valid"),
            flags: FlagCounts::default(),
            window_flags: FlagCounts::default(),
            states: 0,
            commands: 0,
            first_tick: None,
            last_tick: None,
            faulted_at: None,
            ticks_before: 0,
            reconnects: 0,
            last_force_n: 0.0,
            last_voltage_v: None,
            worst_impulse_error_n_s: 0.0,
            next_status: now + Duration::from_secs(1),
            resume: None,
        }
    }

    /// Books a received state and returns the controller's force for the
    /// next tick.
    fn on_state(&mut self, state: &PlantState) -> f64 {
        self.total.record(state);
        self.window.record(state);
        self.flags.add(state.flags);
        self.window_flags.add(state.flags);
        self.states += 1;
        self.first_tick.get_or_insert(state.tick);
        self.last_tick = Some(state.tick);
        if state.flags & flags::FAULTED != 0 {
            self.faulted_at.get_or_insert(state.tick);
        }
        self.check_dt(state);
        let began = Instant::now();
        let force = self.controller.update(state);
        let compute_ns = began.elapsed().as_nanos().min(u128::from(u64::MAX)) as u64;
        self.compute.saturating_record(compute_ns);
        if !self.options.quiet && Instant::now() >= self.next_status {
            self.status_line(state);
        }
        force
    }

    /// The first state past tick 0 shows the server's step: rebuild the
    /// controller if it differs from the one assumed.
    fn check_dt(&mut self, state: &PlantState) {
        if self.dt_checked || state.tick == 0 {
            return;
        }
        self.dt_checked = true;
        let dt = state.sim_time_s / state.tick as f64;
        if dt.is_finite() && dt > 0.0 && (dt / self.dt_s - 1.0).abs() > 1e-9 {
            eprintln!(
                "vibroplant-drive: the server steps dt = {dt:e} s, not {:e} s: using the server's",
                self.dt_s
            );
            self.dt_s = dt;
            self.controller = (self.factory)(dt);
        }
    }

    fn status_line(&mut self, state: &PlantState) {
        let report = self.controller.report();
        let lat = self.window.summary();
        if let Some(coil) = report.coil {
            eprintln!(
                "t {:8.3} s  {:<10}  f {:7.3} Hz  U {:6.1} V{}  accel {} of {:.3} g  tray {}  I_rms {}  a/I {}  searches {}  latency p50 {} p99 {}  flags {}",
                state.sim_time_s,
                format!("{:?}", coil.phase),
                coil.frequency_hz,
                coil.voltage_amplitude_v,
                if coil.saturated { " (max)" } else { "" },
                coil.accel_amplitude_m_s2
                    .map(|a| format!("{:.3} g", a / crate::coil::G))
                    .unwrap_or_else(|| "-".into()),
                coil.accel_target_m_s2 / crate::coil::G,
                amplitude_mm(report.tray_amplitude_m),
                coil.current_rms_a
                    .map(|i| format!("{i:.3} A"))
                    .unwrap_or_else(|| "-".into()),
                coil.accel_per_ampere
                    .map(|m| format!("{m:.2} m/s2/A"))
                    .unwrap_or_else(|| "-".into()),
                coil.searches,
                micros(lat.p50_ns, lat.count),
                micros(lat.p99_ns, lat.count),
                self.window_flags.brief(),
            );
            self.next_status_after_line();
            return;
        }
        eprintln!(
            "t {:8.3} s  tray {}  P {:7.1} N  force {:+8.1} N  omega {:7.3} rad/s{}  latency p50 {} p99 {}  flags {}",
            state.sim_time_s,
            amplitude_mm(report.tray_amplitude_m),
            report.drive_amplitude_n,
            state.force_applied_n,
            report.omega_rad_s,
            report
                .natural_omega_rad_s
                .map(|w| format!(" (omega_n {w:.3})"))
                .unwrap_or_default(),
            micros(lat.p50_ns, lat.count),
            micros(lat.p99_ns, lat.count),
            self.window_flags.brief(),
        );
        self.next_status_after_line();
    }

    fn next_status_after_line(&mut self) {
        self.window.reset();
        self.window_flags = FlagCounts::default();
        self.next_status += Duration::from_secs(1);
        let now = Instant::now();
        if self.next_status < now {
            self.next_status = now + Duration::from_secs(1);
        }
    }

    fn done(&self) -> bool {
        if stop_requested() || self.faulted_at.is_some() {
            return true;
        }
        match self.options.duration_s {
            Some(d) => self.driven_ticks() as f64 * self.dt_s >= d,
            None => false,
        }
    }

    /// Ticks driven: on earlier servers, and from the first to the last tick of this one.
    fn driven_ticks(&self) -> u64 {
        let now = match (self.first_tick, self.last_tick) {
            (Some(a), Some(b)) => b.saturating_sub(a),
            _ => 0,
        };
        self.ticks_before + now
    }

    /// A new server took over: its ticks count from its first state on.
    fn reconnected(&mut self) {
        self.ticks_before = self.driven_ticks();
        self.first_tick = None;
        self.last_tick = None;
        self.reconnects += 1;
    }

    fn summary(&self, stop_reason: StopReason, error: Option<String>) -> Summary {
        let sim_ticks = self.driven_ticks();
        Summary {
            controller: self.name,
            prefix: self.options.prefix.clone(),
            mode: if self.options.lockstep {
                "lockstep"
            } else {
                "realtime"
            },
            stop_reason,
            error,
            states: self.states,
            commands: self.commands,
            reconnects: self.reconnects,
            first_tick: self.first_tick,
            last_tick: self.last_tick,
            faulted_at_tick: self.faulted_at,
            sim_time_s: sim_ticks as f64 * self.dt_s,
            wall_s: self.started.elapsed().as_secs_f64(),
            dt_s: self.dt_s,
            report: self.controller.report(),
            last_force_n: self.last_force_n,
            last_voltage_v: self.last_voltage_v,
            worst_impulse_error_n_s: self.worst_impulse_error_n_s,
            latency: self.total.summary(),
            compute: ComputeJson {
                p50_ns: self.compute.value_at_quantile(0.5),
                p99_ns: self.compute.value_at_quantile(0.99),
                max_ns: self.compute.max(),
            },
            flags: self.flags,
        }
    }
}

fn amplitude_mm(a: Option<f64>) -> String {
    match a {
        Some(a) => format!("{:.4} mm", a * 1e3),
        None => "   -    mm".into(),
    }
}

fn micros(ns: u64, count: u64) -> String {
    if count == 0 {
        "-".into()
    } else {
        format!("{:.1} us", ns as f64 / 1e3)
    }
}

/// Runs `name` on the server of `options.prefix` until the duration, a signal
/// or an error. The summary is returned in every case; `Err` carries the
/// error that ended the run (after the summary).
pub fn run(
    name: &'static str,
    options: &RunOptions,
    factory: &Factory<'_>,
) -> Result<Summary, (Box<Summary>, ClientError)> {
    let mut book = Book::new(name, options, factory);
    let mut client = match PlantClient::builder()
        .prefix(&options.prefix)
        .domain(options.domain.clone())
        .wait(options.wait)
        .server_timeout(options.timeout)
        .node_name("vibroplant-drive")
        .create()
    {
        Ok(client) => client,
        Err(e) => {
            return Err((
                Box::new(book.summary(StopReason::Error, Some(e.to_string()))),
                e,
            ));
        }
    };
    let mut result = drive(&mut client, &mut book);
    let result = loop {
        match result {
            // A stalled server is not a gone one: its node lives (the client keeps its
            // ports), it only sends nothing (SIGSTOP, starved of CPU).
            Err(
                ClientError::Timeout(_)
                | ClientError::ServerGone {
                    reason: GoneReason::Silent,
                    ..
                },
            ) if options.reconnect && !stop_requested() && client.is_connected() => {
                let prefix = &options.prefix;
                eprintln!(
                    "vibroplant-drive: the server on prefix `{prefix}` sent no state within {:?}, but its process lives (stopped or starved?); --reconnect: waiting up to {STALL_LIMIT:?} for it",
                    options.timeout
                );
                result = match wait_through_stall(&mut client, options.lockstep) {
                    Ok(Some(AfterStall::State(state))) => {
                        eprintln!(
                            "vibroplant-drive: the server on prefix `{prefix}` answers again (tick {}): resuming",
                            state.tick
                        );
                        book.resume = Some(*state);
                        drive(&mut client, &mut book)
                    }
                    Ok(Some(AfterStall::Resync)) => {
                        eprintln!(
                            "vibroplant-drive: the lockstep server on prefix `{prefix}` runs but waits for another tick than ours (its status): continuing at its tick"
                        );
                        book.resume = None;
                        drive(&mut client, &mut book)
                    }
                    Ok(None) => break Ok(()), // Ctrl-C while waiting
                    Err(e) => Err(e),
                };
            }
            Err(ClientError::ServerGone { prefix, reason })
                if options.reconnect && !stop_requested() =>
            {
                eprintln!(
                    "vibroplant-drive: the vibroplant server on prefix `{prefix}` is gone: {reason}; --reconnect: waiting for a server on prefix `{prefix}` (Ctrl-C to stop)"
                );
                match wait_for_server(&mut client) {
                    Ok(Some(newest)) => {
                        book.reconnected();
                        book.resume = newest;
                        eprintln!(
                            "vibroplant-drive: a server serves prefix `{prefix}` again: resuming (reconnect {})",
                            book.reconnects
                        );
                        result = drive(&mut client, &mut book);
                    }
                    Ok(None) => break Ok(()), // Ctrl-C while waiting
                    Err(e) => break Err(e),
                }
            }
            other => break other,
        }
    };
    match result {
        Ok(()) => {
            let reason = if book.faulted_at.is_some() {
                StopReason::Faulted
            } else if stop_requested() {
                StopReason::Signal
            } else {
                StopReason::Duration
            };
            Ok(book.summary(reason, None))
        }
        // A signal interrupts a wait (iceoryx2's `InterruptSignal`): a normal stop.
        Err(_) if stop_requested() => Ok(book.summary(StopReason::Signal, None)),
        Err(e) => Err((
            Box::new(book.summary(StopReason::Error, Some(e.to_string()))),
            e,
        )),
    }
}

/// Drives the plant in the run's mode until the end or an error.
fn drive(client: &mut PlantClient, book: &mut Book<'_>) -> Result<(), ClientError> {
    if book.options.lockstep {
        lockstep(client, book)
    } else {
        book.resume = None;
        realtime(client, book)
    }
}

/// Pause between two looks for a new server (`--reconnect`).
const RECONNECT_POLL: Duration = Duration::from_millis(20);

/// `--reconnect`: the longest wait through a stall — a server whose process lives
/// but that sends no state (stopped with SIGSTOP, starved of CPU) — before the drive
/// gives up (exit 1). A server found dead or stopped meanwhile is waited for as any
/// gone one.
pub const STALL_LIMIT: Duration = Duration::from_secs(30);

/// Lockstep, resuming: the longest wait for the server's status, which names the tick
/// it waits for (it publishes one per `server.status_period_ms`, 1 s by default).
const STATUS_WAIT: Duration = Duration::from_secs(3);

/// How a stall ended.
enum AfterStall {
    /// The next state arrived.
    State(Box<PlantState>),
    /// Lockstep: the server publishes status again but no state: it runs, and waits
    /// for a command of another tick than the one sent (lost, or rejected).
    Resync,
}

/// Waits through a stall, up to [`STALL_LIMIT`]; `None` when a signal asks to stop.
/// Fails as soon as the server is found dead or stopped (`ServerGone`, for the
/// caller's reconnect), or at the limit.
fn wait_through_stall(
    client: &mut PlantClient,
    lockstep: bool,
) -> Result<Option<AfterStall>, ClientError> {
    let began = Instant::now();
    let published = |client: &mut PlantClient| {
        client
            .status()
            .map(|status| status.map(|s| s.published_at_ns))
    };
    let before = published(client)?;
    loop {
        if stop_requested() {
            return Ok(None);
        }
        match client.wait_state(RECONNECT_POLL) {
            Ok(state) => return Ok(Some(AfterStall::State(Box::new(state)))),
            Err(
                ClientError::Timeout(_)
                | ClientError::ServerGone {
                    reason: GoneReason::Silent,
                    ..
                },
            ) if client.is_connected() => {
                if lockstep && published(client)? != before {
                    return Ok(Some(AfterStall::Resync));
                }
                if began.elapsed() >= STALL_LIMIT {
                    return Err(ClientError::Timeout(STALL_LIMIT));
                }
            }
            Err(e) => return Err(e),
        }
    }
}

/// Waits until the client is connected to a server again (`Some`, with the newest
/// state seen: a lockstep server that already ran shows its last one, which says
/// where to continue), or a signal asks to stop (`None`). The client reopens the
/// services by itself.
fn wait_for_server(client: &mut PlantClient) -> Result<Option<Option<PlantState>>, ClientError> {
    loop {
        if stop_requested() {
            return Ok(None);
        }
        match client.latest_state() {
            Ok(state) if client.is_connected() => return Ok(Some(state)),
            Ok(_) | Err(ClientError::ServerGone { .. } | ClientError::ServerNotRunning { .. }) => {
                std::thread::sleep(RECONNECT_POLL)
            }
            Err(e) => return Err(e),
        }
    }
}

/// Real time: take every queued state in order (the controller sees each
/// tick), answer the newest with the force for the next tick. The server
/// applies it at the first tick that starts after it arrived; holds and skips of
/// late commands are paid back by the [`ImpulseBalance`].
fn realtime(client: &mut PlantClient, book: &mut Book<'_>) -> Result<(), ClientError> {
    let mut balance = ImpulseBalance::new(book.dt_s);
    // A voltage drive sending ahead: the last tick it has sent voltages for.
    let mut sent_through: Option<u64> = None;
    while !book.done() {
        let mut state = client.next_state(book.options.timeout)?;
        let (tick, intended) = loop {
            balance.observe(&state);
            let intended = book.on_state(&state);
            balance.intend(state.tick + 1, intended);
            match client.next_state(Duration::ZERO) {
                Ok(newer) => state = newer,
                Err(ClientError::Timeout(_)) => break (state.tick + 1, intended),
                Err(e) => return Err(e),
            }
        };
        if let Some(voltage_v) = book.controller.voltages_v() {
            // Voltages are sent as they are: the impulse balance is a force's.
            send_voltages(client, book, tick, voltage_v, &mut sent_through)?;
            continue;
        }
        let force = balance.command(intended);
        let seq = client.send_force(force)?;
        balance.sent(seq, tick);
        book.commands += 1;
        book.last_force_n = force;
        book.worst_impulse_error_n_s = balance.worst_n_s();
    }
    Ok(())
}

/// Real time: a voltage drive's command for tick `next`. With a lead, each tick up to
/// `lead` ticks after `next` is sent once, bound to its tick (the server files it until
/// then); a tick that has run is not sent. `sent_through`: the last tick sent.
fn send_voltages(
    client: &mut PlantClient,
    book: &mut Book<'_>,
    next: u64,
    voltage_v: [f64; 2],
    sent_through: &mut Option<u64>,
) -> Result<(), ClientError> {
    let lead = book.controller.lead_ticks();
    if lead == 0 {
        client.send_voltage(voltage_v)?;
        book.commands += 1;
        book.last_voltage_v = Some(voltage_v);
        return Ok(());
    }
    if sent_through.is_some_and(|t| t > next + lead) {
        *sent_through = None; // the server's tick count restarted (a reset)
    }
    let from = sent_through.map_or(next, |t| t + 1).max(next);
    for tick in from..=next + lead {
        let v = if tick == next {
            voltage_v
        } else {
            book.controller.voltages_at_v(tick)
        };
        client.send_voltage_for_tick(tick, v)?;
        book.commands += 1;
        book.last_voltage_v = Some(v);
    }
    *sent_through = Some(next + lead);
    Ok(())
}

/// Lockstep: the tick to send first. A server that already ran shows its last state
/// (the state service keeps one sample of history): continue after it. Resuming with
/// no state to see — an attach bridge whose expose side restarted has none, and a
/// lockstep server sends none before our command; or after a command that was lost —
/// the server's status names the tick it waits for. Else 0: a fresh server waits for
/// tick 0.
fn first_tick(client: &mut PlantClient, book: &Book<'_>) -> Result<u64, ClientError> {
    match client.wait_state(Duration::from_millis(50)) {
        Ok(state) => return Ok(state.tick + 1),
        Err(ClientError::Timeout(_)) => {}
        Err(e) => return Err(e),
    }
    if book.states == 0 {
        return Ok(0);
    }
    let deadline = Instant::now() + STATUS_WAIT;
    while Instant::now() < deadline && !stop_requested() {
        if let Some(status) = client.status()? {
            return Ok((status.sim_time_s / book.dt_s).round() as u64);
        }
        if let Ok(state) = client.wait_state(RECONNECT_POLL) {
            return Ok(state.tick + 1);
        }
    }
    Ok(0)
}

/// Lockstep: one command per tick; the server steps tick k once the command for
/// k arrived, and its state is what the command for k + 1 is computed from.
fn lockstep(client: &mut PlantClient, book: &mut Book<'_>) -> Result<(), ClientError> {
    let (mut tick, mut force) = match book.resume.take() {
        // The state that ended a stall answers the last command.
        Some(state) => (state.tick + 1, book.on_state(&state)),
        None => {
            let tick = first_tick(client, book)?;
            (tick, book.controller.start(tick))
        }
    };
    while !book.done() {
        match book.controller.voltages_v() {
            Some(voltage_v) => {
                client.send_voltage_for_tick(tick, voltage_v)?;
                book.last_voltage_v = Some(voltage_v);
            }
            None => {
                client.send_force_for_tick(tick, force)?;
                book.last_force_n = force;
            }
        }
        book.commands += 1;
        let state = loop {
            let state = client.next_state(book.options.timeout)?;
            // Older states (history, or queued before this command) are skipped;
            // a later or restarted tick (another controller, a reset) resyncs.
            if state.tick >= tick || state.flags & flags::RESET != 0 {
                break state;
            }
        };
        force = book.on_state(&state);
        tick = state.tick + 1;
    }
    Ok(())
}
