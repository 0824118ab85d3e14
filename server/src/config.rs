//! The configuration file of `vibroplant serve`: the physics sections of
//! [`vibroplant_plant::PlantConfig`] (`[plant]`, `[excitation]`, `[integration]`)
//! plus `[server]`, with `--set KEY=VALUE` overrides and one-line errors naming
//! the field.

use serde::{Deserialize, Serialize};
use std::path::Path;
pub use vibroplant_plant::config::{ConfigError, Excitation, Integration, PlantConfig, Source};
use vibroplant_plant::config::{PHYSICS_SECTIONS, deserialize_section, parse_sections};
use vibroplant_plant::params::{
    PlantParams, RangeError, int_within, non_negative, number, positive, within,
};
use vibroplant_plant::{ExciterConfig, SensorConfig};

/// How the server paces its ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// One tick per period of wall time.
    #[default]
    Realtime,
    /// Tick k runs only once the controller's command for tick k has arrived.
    Lockstep,
    /// As fast as possible, with the last received force.
    Fast,
}

/// How a tick waits for its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TimingKind {
    /// `clock_nanosleep` to `hybrid_margin_us` before the deadline, then spin.
    #[default]
    Hybrid,
    Sleep,
    Spin,
}

/// What a tick that starts ≥ one period late does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OverrunPolicy {
    /// Run the missed steps back to back (bounded by `max_catch_up_ticks`) so sim
    /// time tracks wall time.
    #[default]
    CatchUp,
    /// Drop the missed deadlines: sim time slips behind wall time.
    Skip,
}

/// What the server does when more than `max_overruns` overruns fall within
/// `overrun_window_s` (an overload).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OverloadPolicy {
    /// Log one line per overload and keep running.
    #[default]
    Continue,
    /// Hold the plant's state (flag `PAUSED`, run state `PAUSED`) until the control
    /// plane's `resume`.
    Freeze,
    /// End the run: exit code 3 and one line naming the overruns and the window.
    Stop,
}

/// Whether the loop notifies `<prefix>/state_event` after each published sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateNotify {
    /// One notification per tick (event-driven controllers wake on it).
    #[default]
    EveryTick,
    /// Never: controllers must poll `<prefix>/state` (saves a system call per tick).
    Off,
}

/// Whether the server applies the real-time knobs on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Realtime {
    /// Only the knobs set one by one (`cpu`, `fifo_priority`, `mlockall`,
    /// `cpu_dma_latency`, `timer_slack_ns`).
    #[default]
    Off,
    /// Additionally pin the loop to the last allowed CPU, SCHED_FIFO 80, `mlockall` and
    /// `/dev/cpu_dma_latency`, each when permitted; one start-up line says what was
    /// applied and what was refused.
    Auto,
}

/// The force applied while the external input is lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InputLossPolicy {
    /// Zero force at once.
    #[default]
    Zero,
    /// Hold the last valid force.
    Hold,
    /// Ramp the last valid force linearly to zero over `ramp_ms`.
    Ramp,
}

/// `[server]`: the real-time plant server (`vibroplant serve`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServerConfig {
    pub mode: Mode,
    /// Tick rate, Hz. Must equal `1 / integration.dt_s` so sim time tracks wall time.
    pub rate_hz: f64,
    pub timing: TimingKind,
    /// Spin phase of `hybrid` timing, µs.
    pub hybrid_margin_us: f64,
    pub overrun_policy: OverrunPolicy,
    /// Upper bound of back-to-back catch-up steps after one late wake-up.
    pub max_catch_up_ticks: u64,
    /// Ticks at start excluded from the timing statistics (caches, page faults).
    pub grace_ticks: u64,
    /// External force older than this is lost, ms.
    pub input_timeout_ms: f64,
    pub on_input_loss: InputLossPolicy,
    /// Ramp-down time of `on_input_loss = "ramp"`, ms.
    pub ramp_ms: f64,
    /// |force| above this is saturated, N.
    pub max_force_n: f64,
    /// Lockstep: how long a tick waits for its command before failing, ms.
    pub lockstep_timeout_ms: f64,
    /// `ServerStatus` and status-line period, ms.
    pub status_period_ms: f64,
    /// Pin the loop thread to this CPU (-1: no pinning).
    pub cpu: i64,
    /// SCHED_FIFO priority of the loop thread, 1–99 (0: leave SCHED_OTHER).
    pub fifo_priority: i64,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub mlockall: bool,
    /// Hold `/dev/cpu_dma_latency` at 0 while running.
    pub cpu_dma_latency: bool,
    /// Loop thread timer slack, ns (`prctl(PR_SET_TIMERSLACK)`; 0 keeps the kernel's 50 µs).
    pub timer_slack_ns: u64,
    /// Overload: more than this many overruns within `overrun_window_s`.
    pub max_overruns: u64,
    /// The sliding window of the overload check, s.
    pub overrun_window_s: f64,
    pub on_overload: OverloadPolicy,
    pub state_notify: StateNotify,
    pub realtime: Realtime,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Realtime,
            rate_hz: 10_000.0,
            timing: TimingKind::Hybrid,
            hybrid_margin_us: 50.0,
            overrun_policy: OverrunPolicy::CatchUp,
            max_catch_up_ticks: 100,
            grace_ticks: 1000,
            input_timeout_ms: 10.0,
            on_input_loss: InputLossPolicy::Zero,
            ramp_ms: 50.0,
            max_force_n: 5000.0,
            lockstep_timeout_ms: 5000.0,
            status_period_ms: 1000.0,
            cpu: -1,
            fifo_priority: 0,
            mlockall: false,
            cpu_dma_latency: false,
            timer_slack_ns: 1,
            max_overruns: 100,
            overrun_window_s: 1.0,
            on_overload: OverloadPolicy::Continue,
            state_notify: StateNotify::EveryTick,
            realtime: Realtime::Off,
        }
    }
}

/// The server keys, for one-line "unknown key" errors.
const SERVER_KEYS: [&str; 23] = [
    "mode",
    "rate_hz",
    "timing",
    "hybrid_margin_us",
    "overrun_policy",
    "max_catch_up_ticks",
    "grace_ticks",
    "input_timeout_ms",
    "on_input_loss",
    "ramp_ms",
    "max_force_n",
    "lockstep_timeout_ms",
    "status_period_ms",
    "cpu",
    "fifo_priority",
    "mlockall",
    "cpu_dma_latency",
    "timer_slack_ns",
    "max_overruns",
    "overrun_window_s",
    "on_overload",
    "state_notify",
    "realtime",
];

impl ServerConfig {
    /// The tick rate must match the integration step (checked by `serve` only, so
    /// offline runs can use any `dt_s`).
    pub fn check_rate(&self, dt_s: f64) -> Result<(), RangeError> {
        if (self.rate_hz * dt_s - 1.0).abs() > 1e-9 {
            return Err(RangeError::new(
                "server.rate_hz",
                self.rate_hz,
                format!(
                    "1 / integration.dt_s = {} Hz (set both, e.g. --set server.rate_hz=5000 --set integration.dt_s=2e-4)",
                    number(1.0 / dt_s)
                ),
            ));
        }
        Ok(())
    }

    /// Every key within its range (one hour is the longest time any of them takes):
    ///
    /// | key | range |
    /// |-----|-------|
    /// | `rate_hz` | [100, 1e7] Hz (and `1 / integration.dt_s`, [`Self::check_rate`]) |
    /// | `hybrid_margin_us` | [0, 1e4] µs |
    /// | `max_catch_up_ticks` | 0..=1000000 ticks |
    /// | `grace_ticks` | 0..=1000000000 ticks |
    /// | `input_timeout_ms` | [1e-3, 3.6e6] ms |
    /// | `ramp_ms` | [0, 3.6e6] ms |
    /// | `max_force_n` | (0, 1e6] N |
    /// | `lockstep_timeout_ms` | [1, 3.6e6] ms |
    /// | `status_period_ms` | [1, 3.6e6] ms |
    /// | `cpu` | -1..=1023 |
    /// | `fifo_priority` | 0..=99 |
    /// | `timer_slack_ns` | 0..=[`MAX_TIMER_SLACK_NS`] ns |
    /// | `max_overruns` | 0..=1000000000 |
    /// | `overrun_window_s` | [1e-3, 3600] s |
    pub fn validate(&self) -> Result<(), RangeError> {
        within("server.rate_hz", self.rate_hz, 100.0, 1e7, "Hz")?;
        non_negative("server.hybrid_margin_us", self.hybrid_margin_us, 1e4, "us")?;
        int_within(
            "server.max_catch_up_ticks",
            self.max_catch_up_ticks,
            0,
            1_000_000,
            "ticks",
        )?;
        int_within(
            "server.grace_ticks",
            self.grace_ticks,
            0,
            1_000_000_000,
            "ticks",
        )?;
        within(
            "server.input_timeout_ms",
            self.input_timeout_ms,
            1e-3,
            HOUR_MS,
            "ms",
        )?;
        non_negative("server.ramp_ms", self.ramp_ms, HOUR_MS, "ms")?;
        positive("server.max_force_n", self.max_force_n, 1e6, "N")?;
        within(
            "server.lockstep_timeout_ms",
            self.lockstep_timeout_ms,
            1.0,
            HOUR_MS,
            "ms",
        )?;
        within(
            "server.status_period_ms",
            self.status_period_ms,
            1.0,
            HOUR_MS,
            "ms",
        )?;
        int_within(
            "server.max_overruns",
            self.max_overruns,
            0,
            1_000_000_000,
            "overruns",
        )?;
        within(
            "server.overrun_window_s",
            self.overrun_window_s,
            1e-3,
            3600.0,
            "s",
        )?;
        if !(-1..=MAX_CPU).contains(&self.cpu) {
            return Err(RangeError::new(
                "server.cpu",
                self.cpu,
                format!("-1 (no pinning) or a CPU index >= 0 and <= {MAX_CPU}"),
            ));
        }
        if !(0..=99).contains(&self.fifo_priority) {
            return Err(RangeError::new(
                "server.fifo_priority",
                self.fifo_priority,
                "0 (SCHED_OTHER) or a SCHED_FIFO priority >= 1 and <= 99",
            ));
        }
        int_within(
            "server.timer_slack_ns",
            self.timer_slack_ns,
            0,
            MAX_TIMER_SLACK_NS,
            "ns; 0 keeps the kernel's default",
        )
    }
}

/// One hour, ms: the longest timeout, ramp or status period.
const HOUR_MS: f64 = 3.6e6;

/// The highest `server.cpu`: the last CPU a `cpu_set_t` holds.
pub const MAX_CPU: i64 = 1023;

pub use crate::rt::MAX_TIMER_SLACK_NS;

/// The whole configuration. Every section and key is optional; missing ones
/// take the paper's values.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub plant: PlantParams,
    pub excitation: Excitation,
    pub integration: Integration,
    pub exciter: ExciterConfig,
    pub sensors: SensorConfig,
    pub server: ServerConfig,
}

/// Keys of each section, for one-line "unknown key" errors.
const SECTIONS: [(&str, &[&str]); 6] = [
    PHYSICS_SECTIONS[0],
    PHYSICS_SECTIONS[1],
    PHYSICS_SECTIONS[2],
    PHYSICS_SECTIONS[3],
    PHYSICS_SECTIONS[4],
    ("server", &SERVER_KEYS),
];

impl Config {
    /// Reads `path` (when given), applies `--set KEY=VALUE` overrides in order,
    /// and validates the result.
    pub fn load(path: Option<&Path>, sets: &[String]) -> Result<Self, ConfigError> {
        let (origin, text) = match path {
            Some(p) => (
                p.display().to_string(),
                std::fs::read_to_string(p).map_err(|e| ConfigError::Io {
                    path: p.display().to_string(),
                    message: e.to_string(),
                })?,
            ),
            // Without a file only a `--set` can be wrong: never blame the defaults.
            None => ("--set".to_owned(), String::new()),
        };
        Self::from_toml(&origin, &text, sets)
    }

    /// Like [`Config::load`] on TOML text; `origin` names it in errors.
    pub fn from_toml(origin: &str, text: &str, sets: &[String]) -> Result<Self, ConfigError> {
        let mut physics = PlantConfig::default();
        let mut server = ServerConfig::default();
        let defaults = toml::Table::try_from(Self::default()).unwrap_or_default();
        for (section, value) in parse_sections(origin, text, sets, &SECTIONS, &defaults)? {
            if !physics.set_section(origin, &section, value.clone())? {
                server = deserialize_section(origin, &section, value)?;
            }
        }
        let config = Self::new(physics, server);
        config.validate()?;
        Ok(config)
    }

    /// This configuration with `KEY=VALUE` overrides applied, checked like `--set`
    /// (same one-line messages; `origin` names them).
    pub fn with_sets(&self, origin: &str, sets: &[String]) -> Result<Self, ConfigError> {
        let text = toml::to_string(self).map_err(|e| ConfigError::Malformed {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        Self::from_toml(origin, &text, sets)
    }

    /// Every key a running server can change (`plant.*`, `excitation.*`) as
    /// `KEY=VALUE`, shortest round-trip floats: [`Config::with_sets`] of these on any
    /// configuration gives this one's physics.
    pub fn physics_sets(&self) -> Vec<String> {
        let p = &self.plant;
        let e = &self.excitation;
        let source = match e.source {
            Source::Internal => "internal",
            Source::External => "external",
            Source::Sum => "sum",
        };
        let mut sets: Vec<String> = [
            ("m_a", p.m_a),
            ("m_n", p.m_n),
            ("m_p", p.m_p),
            ("c1", p.c1),
            ("c2", p.c2),
            ("c_i3", p.c_i3),
            ("mu1", p.mu1),
            ("mu2", p.mu2),
            ("mu_i3", p.mu_i3),
        ]
        .iter()
        .map(|(k, v)| format!("plant.{k}={v:?}"))
        .collect();
        sets.push(format!("excitation.amplitude_n={:?}", e.amplitude_n));
        sets.push(format!("excitation.omega_rad_s={:?}", e.omega_rad_s));
        sets.push(format!("excitation.source={source}"));
        sets
    }

    /// The physics sections and `[server]`, as one configuration.
    pub fn new(physics: PlantConfig, server: ServerConfig) -> Self {
        Self {
            plant: physics.plant,
            excitation: physics.excitation,
            integration: physics.integration,
            exciter: physics.exciter,
            sensors: physics.sensors,
            server,
        }
    }

    /// The sections that determine the physics (what a replay must reproduce).
    pub fn physics(&self) -> PlantConfig {
        PlantConfig {
            plant: self.plant,
            excitation: self.excitation,
            integration: self.integration,
            exciter: self.exciter,
            sensors: self.sensors,
        }
    }

    /// Every range check of the configuration.
    pub fn validate(&self) -> Result<(), RangeError> {
        self.physics().validate()?;
        self.server.validate()
    }
}
