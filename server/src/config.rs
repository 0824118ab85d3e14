//! The TOML configuration (`[plant]`, `[excitation]`, `[integration]`, `[server]`)
//! and `--set KEY=VALUE` overrides, with one-line errors naming the field.

use crate::params::{PLANT_KEYS, PlantParams, RangeError, non_negative, positive};
use crate::stepper::{Integrator, Sine};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Where the excitation force p(t) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// The paper's `P sin ωt`, integrated exactly.
    #[default]
    Internal,
    /// Force samples from a controller process (zero-order hold).
    External,
    /// Internal plus external.
    Sum,
}

/// `[excitation]`: the built-in source `p(t) = P sin ωt` and where force comes from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Excitation {
    /// P, N (480 N: four 120 N exciters).
    pub amplitude_n: f64,
    /// ω, rad/s (314 rad/s ≈ 50 Hz mains).
    pub omega_rad_s: f64,
    pub source: Source,
}

impl Default for Excitation {
    fn default() -> Self {
        Self {
            amplitude_n: 480.0,
            omega_rad_s: 314.0,
            source: Source::Internal,
        }
    }
}

impl Excitation {
    /// The built-in sine, unless the force is external only.
    pub fn sine(&self) -> Option<Sine> {
        (self.source != Source::External).then_some(Sine {
            amplitude_n: self.amplitude_n,
            omega_rad_s: self.omega_rad_s,
        })
    }
}

/// `[integration]`: the fixed step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Integration {
    /// Step, s (1e-4 s = 10 kHz).
    pub dt_s: f64,
    pub integrator: Integrator,
}

impl Default for Integration {
    fn default() -> Self {
        Self {
            dt_s: 1e-4,
            integrator: Integrator::Exact,
        }
    }
}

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
        }
    }
}

/// The server keys, for one-line "unknown key" errors.
const SERVER_KEYS: [&str; 18] = [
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
                    1.0 / dt_s
                ),
            ));
        }
        Ok(())
    }

    pub fn validate(&self) -> Result<(), RangeError> {
        positive("server.rate_hz", self.rate_hz, "Hz")?;
        non_negative("server.hybrid_margin_us", self.hybrid_margin_us, "us")?;
        positive("server.input_timeout_ms", self.input_timeout_ms, "ms")?;
        non_negative("server.ramp_ms", self.ramp_ms, "ms")?;
        positive("server.max_force_n", self.max_force_n, "N")?;
        positive("server.lockstep_timeout_ms", self.lockstep_timeout_ms, "ms")?;
        positive("server.status_period_ms", self.status_period_ms, "ms")?;
        if self.cpu < -1 {
            return Err(RangeError::new(
                "server.cpu",
                self.cpu,
                "-1 (no pinning) or a CPU index >= 0",
            ));
        }
        if !(0..=99).contains(&self.fifo_priority) {
            return Err(RangeError::new(
                "server.fifo_priority",
                self.fifo_priority,
                "0 (SCHED_OTHER) or a SCHED_FIFO priority 1..=99",
            ));
        }
        Ok(())
    }
}

/// The whole configuration. Every section and key is optional; missing ones
/// take the paper's values.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub plant: PlantParams,
    pub excitation: Excitation,
    pub integration: Integration,
    pub server: ServerConfig,
}

/// Keys of each section, for one-line "unknown key" errors.
const SECTIONS: [(&str, &[&str]); 4] = [
    ("plant", &PLANT_KEYS),
    ("excitation", &["amplitude_n", "omega_rad_s", "source"]),
    ("integration", &["dt_s", "integrator"]),
    ("server", &SERVER_KEYS),
];

/// A configuration that cannot be used. Always one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("{0}")]
    Range(#[from] RangeError),
    #[error("unknown key `{key}`: valid keys are {valid}")]
    UnknownKey { key: String, valid: String },
    #[error("{origin}: malformed TOML: {message}")]
    Malformed { origin: String, message: String },
    #[error("--set {arg}: expected KEY=VALUE, e.g. plant.c2=1500")]
    SetSyntax { arg: String },
    #[error("{origin}: {key}: {message}")]
    Type {
        origin: String,
        key: String,
        message: String,
    },
    #[error("{path}: {message}")]
    Io { path: String, message: String },
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn valid_keys() -> String {
    SECTIONS
        .iter()
        .flat_map(|(s, keys)| keys.iter().map(move |k| format!("{s}.{k}")))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Refuses any key that is not part of the configuration.
fn check_keys(table: &toml::Table) -> Result<(), ConfigError> {
    for (section, value) in table {
        let Some((_, keys)) = SECTIONS.iter().find(|(s, _)| s == section) else {
            return Err(ConfigError::UnknownKey {
                key: section.clone(),
                valid: valid_keys(),
            });
        };
        let Some(inner) = value.as_table() else {
            return Err(ConfigError::Type {
                origin: "config".into(),
                key: section.clone(),
                message: "must be a table, e.g. [plant]".into(),
            });
        };
        if let Some(key) = inner.keys().find(|k| !keys.contains(&k.as_str())) {
            return Err(ConfigError::UnknownKey {
                key: format!("{section}.{key}"),
                valid: valid_keys(),
            });
        }
    }
    Ok(())
}

/// Parses a `--set` value: a TOML literal (`1500`, `"rk4"`, `true`) or a bare word.
fn parse_value(raw: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_owned()))
}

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
            None => ("default config".to_owned(), String::new()),
        };
        Self::from_toml(&origin, &text, sets)
    }

    /// Like [`Config::load`] on TOML text; `origin` names it in errors.
    pub fn from_toml(origin: &str, text: &str, sets: &[String]) -> Result<Self, ConfigError> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Malformed {
            origin: origin.to_owned(),
            message: match e.span() {
                Some(span) => {
                    let line = text[..span.start].matches('\n').count() + 1;
                    format!("line {line}: {}", one_line(e.message()))
                }
                None => one_line(e.message()),
            },
        })?;
        check_keys(&table)?;
        for arg in sets {
            let (key, raw) = arg
                .split_once('=')
                .ok_or_else(|| ConfigError::SetSyntax { arg: arg.clone() })?;
            let key = key.trim();
            let unknown = || ConfigError::UnknownKey {
                key: key.to_owned(),
                valid: valid_keys(),
            };
            let (section, field) = key.split_once('.').ok_or_else(unknown)?;
            let keys = SECTIONS
                .iter()
                .find(|(s, _)| *s == section)
                .map(|(_, k)| *k)
                .ok_or_else(unknown)?;
            if !keys.contains(&field) {
                return Err(unknown());
            }
            let entry = table
                .entry(section.to_owned())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if let Some(t) = entry.as_table_mut() {
                t.insert(field.to_owned(), parse_value(raw.trim()));
            }
        }
        let config = Self::from_table(origin, table)?;
        config.validate()?;
        Ok(config)
    }

    fn from_table(origin: &str, table: toml::Table) -> Result<Self, ConfigError> {
        // Deserialize section by section so a type error names its key.
        let mut config = Config::default();
        for (section, value) in table {
            let err = |e: toml::de::Error| ConfigError::Type {
                origin: origin.to_owned(),
                key: section.clone(),
                message: one_line(e.message()),
            };
            match section.as_str() {
                "plant" => config.plant = value.clone().try_into().map_err(err)?,
                "excitation" => config.excitation = value.clone().try_into().map_err(err)?,
                "integration" => config.integration = value.clone().try_into().map_err(err)?,
                "server" => config.server = value.clone().try_into().map_err(err)?,
                _ => unreachable!("check_keys refused `{section}`"),
            }
        }
        Ok(config)
    }

    /// Every range check of the configuration.
    pub fn validate(&self) -> Result<(), RangeError> {
        self.plant.validate()?;
        let e = &self.excitation;
        non_negative("excitation.amplitude_n", e.amplitude_n, "N")?;
        non_negative("excitation.omega_rad_s", e.omega_rad_s, "rad/s")?;
        positive("integration.dt_s", self.integration.dt_s, "s")?;
        self.server.validate()?;
        Ok(())
    }
}
