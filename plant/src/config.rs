//! The physics sections of the configuration — `[plant]`, `[excitation]`,
//! `[integration]` — and the TOML machinery every section shares: unknown keys
//! refused, `--set KEY=VALUE` overrides, one-line errors naming the key.
//!
//! The server adds its `[server]` section on top (`vibroplant_server::Config`);
//! this crate never reads it.

use crate::exciter::{EXCITER_KEYS, ExciterConfig, check_stability};
use crate::model::MassState;
use crate::params::{PLANT_KEYS, PlantParams, RangeError, clip, non_negative, within};
use crate::sensors::{SENSOR_KEYS, SensorConfig};
use crate::stepper::{Integrator, START_CHECK_S, Sine, Stepper};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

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

    /// True when a controller's force enters the plant (`external` or `sum`).
    pub fn uses_force(&self) -> bool {
        self.source != Source::Internal
    }

    /// True when the built-in source runs (`internal` or `sum`).
    pub fn uses_builtin(&self) -> bool {
        self.source != Source::External
    }

    /// P in [0, [`MAX_AMPLITUDE_N`]], ω in [0, [`MAX_OMEGA_RAD_S`]].
    pub fn validate(&self) -> Result<(), RangeError> {
        non_negative(
            "excitation.amplitude_n",
            self.amplitude_n,
            MAX_AMPLITUDE_N,
            "N",
        )?;
        non_negative(
            "excitation.omega_rad_s",
            self.omega_rad_s,
            MAX_OMEGA_RAD_S,
            "rad/s",
        )
    }
}

/// The largest built-in excitation amplitude P, N.
pub const MAX_AMPLITUDE_N: f64 = 1e6;
/// The largest drive frequency ω, rad/s (about 160 kHz).
pub const MAX_OMEGA_RAD_S: f64 = 1e6;
/// The shortest integration step, s (a 10 MHz tick).
pub const MIN_DT_S: f64 = 1e-7;
/// The longest integration step, s (a 100 Hz tick).
pub const MAX_DT_S: f64 = 1e-2;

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

impl Integration {
    /// `dt_s` in [[`MIN_DT_S`], [`MAX_DT_S`]].
    pub fn validate(&self) -> Result<(), RangeError> {
        within("integration.dt_s", self.dt_s, MIN_DT_S, MAX_DT_S, "s")
    }
}

/// Everything that determines a run's physics: the plant, its excitation and
/// the fixed step. What `simulate` needs, and what a replay must reproduce.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    pub plant: PlantParams,
    pub excitation: Excitation,
    pub integration: Integration,
    pub exciter: ExciterConfig,
    pub sensors: SensorConfig,
}

impl PlantConfig {
    /// Every range check of the three sections.
    pub fn validate(&self) -> Result<(), RangeError> {
        self.plant.validate()?;
        self.excitation.validate()?;
        self.integration.validate()?;
        self.exciter.validate()?;
        self.sensors.validate()?;
        if self.exciter.is_electromagnet() && self.excitation.source == Source::Sum {
            return Err(RangeError::new(
                "excitation.source",
                "sum",
                "internal (the built-in supply) or external (a controller's voltages) with exciter.kind = electromagnet",
            ));
        }
        Ok(())
    }

    /// Parses TOML text with only the physics sections (a `[server]` section is
    /// refused as an unknown key); `origin` names the text in errors.
    pub fn from_toml(origin: &str, text: &str, sets: &[String]) -> Result<Self, ConfigError> {
        let mut config = Self::default();
        let defaults = toml::Table::try_from(Self::default()).unwrap_or_default();
        for (section, value) in parse_sections(origin, text, sets, &PHYSICS_SECTIONS, &defaults)? {
            config.set_section(origin, &section, value)?;
        }
        config.validate()?;
        Ok(config)
    }

    /// Deserializes one of the physics sections into `self`; returns
    /// `Ok(false)` for a section that is not one of them.
    pub fn set_section(
        &mut self,
        origin: &str,
        section: &str,
        value: toml::Value,
    ) -> Result<bool, ConfigError> {
        match section {
            "plant" => self.plant = deserialize_section(origin, section, value)?,
            "excitation" => self.excitation = deserialize_section(origin, section, value)?,
            "integration" => self.integration = deserialize_section(origin, section, value)?,
            "exciter" => self.exciter = deserialize_section(origin, section, value)?,
            "sensors" => self.sensors = deserialize_section(origin, section, value)?,
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// The discretized plant (the matrix exponential: call off any real-time thread).
    pub fn stepper(&self) -> Result<Stepper, RangeError> {
        Stepper::from_config(self)
    }
}

// The constructor from a configuration lives beside the configuration, so that the
// stepper knows only plain parameters and the modules depend one way (config → stepper).
impl Stepper {
    /// The configured plant, excitation and integrator, discretized. An
    /// electromagnet plant must be statically stable ([`check_stability`]) and
    /// survive its built-in supply switching on from rest ([`START_CHECK_S`]).
    pub fn from_config(config: &PlantConfig) -> Result<Self, RangeError> {
        config.integration.validate()?;
        if config.exciter.is_electromagnet() {
            check_stability(
                &config.exciter,
                &config.plant,
                config.excitation.omega_rad_s,
            )?;
            let supply = config
                .excitation
                .uses_builtin()
                .then_some(config.excitation.omega_rad_s);
            let stepper = Self::electromagnet(
                &config.plant,
                config.integration.dt_s,
                config.exciter,
                supply,
            )?;
            if supply.is_some() {
                check_start(&stepper, config)?;
            }
            return Ok(stepper);
        }
        Self::new(
            &config.plant,
            config.integration.dt_s,
            config.integration.integrator,
            config.excitation.sine(),
        )
    }
}

/// Refuses an electromagnet plant whose armature strikes the core when its built-in
/// supply switches on at full voltage from rest: the static check
/// ([`check_stability`]) holds in steady operation, but the start's transient swings
/// the armature further (docs/exciter.md, "Hard start"). Runs [`START_CHECK_S`] of
/// the plant (a few ms of work).
fn check_start(stepper: &Stepper, config: &PlantConfig) -> Result<(), RangeError> {
    let Some(coupled) = stepper.coupled() else {
        return Ok(());
    };
    let mut state = MassState::default();
    let ticks = (START_CHECK_S / config.integration.dt_s).ceil() as u64;
    for _ in 0..ticks {
        if let Err(strike) = coupled.step(&mut state, [0.0; 2]) {
            return Err(RangeError::new(
                "plant.c2",
                config.plant.c2,
                format!(
                    "large enough that the armature does not strike the core when the built-in supply \
                     (exciter.voltage_amplitude_v = {} V) switches on from rest: it struck magnet group {} \
                     (gap {:.2e} m) at t = {:.1} ms; raise plant.c2 or damping, or lower the voltage \
                     (docs/exciter.md)",
                    config.exciter.voltage_amplitude_v,
                    ["A", "B"][strike.group],
                    strike.gap_m,
                    state.tick as f64 * config.integration.dt_s * 1e3
                ),
            ));
        }
        state.tick += 1;
    }
    Ok(())
}

/// The keys of each physics section, for "unknown key" errors.
pub const PHYSICS_SECTIONS: [(&str, &[&str]); 5] = [
    ("plant", &PLANT_KEYS),
    ("excitation", &["amplitude_n", "omega_rad_s", "source"]),
    ("integration", &["dt_s", "integrator"]),
    ("exciter", &EXCITER_KEYS),
    ("sensors", &SENSOR_KEYS),
];

/// A configuration that cannot be used. Always one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("{0}")]
    Range(#[from] RangeError),
    #[error("{}unknown key `{}`{}: valid keys are {valid}", where_(.origin), clip(.key), suggestion(.nearest))]
    UnknownKey {
        key: String,
        /// `FILE line N` or `--set`.
        origin: Option<String>,
        /// The closest valid key, when one is close.
        nearest: Option<String>,
        valid: String,
    },
    #[error("{origin}: malformed TOML: {message}")]
    Malformed { origin: String, message: String },
    #[error("--set {}: expected KEY=VALUE, e.g. plant.c2=1500", clip(.arg))]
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

/// The sections a configuration file may hold, each with its keys.
pub type Sections<'a> = &'a [(&'a str, &'a [&'a str])];

fn where_(origin: &Option<String>) -> String {
    origin
        .as_ref()
        .map(|o| format!("{o}: "))
        .unwrap_or_default()
}

fn suggestion(nearest: &Option<String>) -> String {
    nearest
        .as_ref()
        .map(|n| format!(" (did you mean `{n}`?)"))
        .unwrap_or_default()
}

/// The valid key closest to `key`, if it is close (a typo, not another word).
fn nearest_key(key: &str, sections: Sections) -> Option<String> {
    sections
        .iter()
        .flat_map(|(s, keys)| keys.iter().map(move |k| format!("{s}.{k}")))
        .map(|candidate| (strsim::damerau_levenshtein(key, &candidate), candidate))
        .filter(|(distance, candidate)| *distance <= 2.max(candidate.len() / 4))
        .min_by_key(|(distance, _)| *distance)
        .map(|(_, candidate)| candidate)
}

/// The line of `text` that sets `field` inside `[section]`, 1-based.
fn line_of(text: &str, section: &str, field: &str) -> Option<usize> {
    let mut current = String::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = name.trim().to_owned();
            continue;
        }
        let key = line.split('=').next().unwrap_or("").trim();
        let dotted = format!("{section}.{field}");
        if (current == section && key == field) || (current.is_empty() && key == dotted) {
            return Some(n + 1);
        }
    }
    None
}

/// Where a key's value came from: `FILE line N`, or the `--set` that gave it.
fn origin_of(origin: &str, text: &str, section: &str, field: &str, set: Option<&str>) -> String {
    match set {
        Some(arg) => format!("--set {}", clip(arg)),
        None => match line_of(text, section, field) {
            Some(line) => format!("{origin} line {line}"),
            None => origin.to_owned(),
        },
    }
}

/// What TOML type a key's default has, in words, if `value` does not fit it.
fn type_mismatch(default: &toml::Value, value: &toml::Value) -> Option<&'static str> {
    use toml::Value::*;
    let expected = match default {
        Float(_) => "a number",
        Integer(_) => "an integer",
        Boolean(_) => "true or false",
        String(_) => "a word (e.g. \"exact\")",
        _ => return None,
    };
    let fits = matches!(
        (default, value),
        (Float(_), Float(_) | Integer(_))
            | (Integer(_), Integer(_))
            | (Boolean(_), Boolean(_))
            | (String(_), String(_))
    );
    (!fits).then_some(expected)
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// `message` with every `quoted` part (a value serde or toml echoes) cut by [`clip`].
fn clip_quoted(message: &str) -> String {
    message
        .split('`')
        .enumerate()
        .map(|(i, part)| {
            if i % 2 == 1 {
                clip(part)
            } else {
                part.to_owned()
            }
        })
        .collect::<Vec<_>>()
        .join("`")
}

/// One section's keys, `plant.m_a, plant.m_n, …`.
fn section_keys(section: &str, keys: &[&str]) -> String {
    keys.iter()
        .map(|k| format!("{section}.{k}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn valid_keys(sections: Sections) -> String {
    sections
        .iter()
        .flat_map(|(s, keys)| keys.iter().map(move |k| format!("{s}.{k}")))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Refuses any key that is not one of `sections`, naming where it came from.
fn check_keys(
    origin: &str,
    text: &str,
    table: &toml::Table,
    sections: Sections,
) -> Result<(), ConfigError> {
    for (section, value) in table {
        let Some((_, keys)) = sections.iter().find(|(s, _)| s == section) else {
            return Err(ConfigError::UnknownKey {
                key: section.clone(),
                origin: Some(origin.to_owned()),
                nearest: nearest_key(section, sections),
                valid: valid_keys(sections),
            });
        };
        let Some(inner) = value.as_table() else {
            return Err(ConfigError::Type {
                origin: origin.to_owned(),
                key: section.clone(),
                message: "must be a table, e.g. [plant]".into(),
            });
        };
        if let Some(key) = inner.keys().find(|k| !keys.contains(&k.as_str())) {
            let dotted = format!("{section}.{key}");
            return Err(ConfigError::UnknownKey {
                origin: Some(origin_of(origin, text, section, key, None)),
                nearest: nearest_key(&dotted, sections),
                key: dotted,
                valid: section_keys(section, keys),
            });
        }
    }
    Ok(())
}

/// Refuses a value whose type does not fit its key (a string for a number …),
/// naming the key and where it came from.
fn check_types(
    origin: &str,
    text: &str,
    table: &toml::Table,
    defaults: &toml::Table,
    sets: &[(String, String)],
) -> Result<(), ConfigError> {
    for (section, value) in table {
        let (Some(inner), Some(default)) = (
            value.as_table(),
            defaults.get(section).and_then(|d| d.as_table()),
        ) else {
            continue;
        };
        for (field, value) in inner {
            let Some(expected) = default.get(field).and_then(|d| type_mismatch(d, value)) else {
                continue;
            };
            let dotted = format!("{section}.{field}");
            let set = sets
                .iter()
                .rev()
                .find(|(k, _)| *k == dotted)
                .map(|(_, a)| a.as_str());
            return Err(ConfigError::Type {
                origin: origin_of(origin, text, section, field, set),
                key: dotted,
                message: format!("expected {expected}, got {}", clip(&value.to_string())),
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

/// Parses TOML `text`, refuses keys outside `sections`, and applies the
/// `--set KEY=VALUE` overrides in order. Returns the sections' tables,
/// still to be deserialized (see [`deserialize_section`]).
pub fn parse_sections(
    origin: &str,
    text: &str,
    sets: &[String],
    sections: Sections,
    defaults: &toml::Table,
) -> Result<toml::Table, ConfigError> {
    let mut table: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Malformed {
        origin: origin.to_owned(),
        message: match e.span() {
            Some(span) => {
                let line = text[..span.start].matches('\n').count() + 1;
                format!("line {line}: {}", clip_quoted(&one_line(e.message())))
            }
            None => clip_quoted(&one_line(e.message())),
        },
    })?;
    check_keys(origin, text, &table, sections)?;
    let mut applied = Vec::with_capacity(sets.len());
    for arg in sets {
        let (key, raw) = arg
            .split_once('=')
            .ok_or_else(|| ConfigError::SetSyntax { arg: arg.clone() })?;
        let key = key.trim();
        let unknown = || ConfigError::UnknownKey {
            key: key.to_owned(),
            origin: Some("--set".to_owned()),
            nearest: nearest_key(key, sections),
            valid: valid_keys(sections),
        };
        let (section, field) = key.split_once('.').ok_or_else(unknown)?;
        let keys = sections
            .iter()
            .find(|(s, _)| *s == section)
            .map(|(_, k)| *k)
            .ok_or_else(unknown)?;
        if !keys.contains(&field) {
            return Err(ConfigError::UnknownKey {
                key: key.to_owned(),
                origin: Some("--set".to_owned()),
                nearest: nearest_key(key, sections),
                valid: section_keys(section, keys),
            });
        }
        let entry = table
            .entry(section.to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let Some(t) = entry.as_table_mut() {
            t.insert(field.to_owned(), parse_value(raw.trim()));
        }
        applied.push((key.to_owned(), arg.clone()));
    }
    check_types(origin, text, &table, defaults, &applied)?;
    Ok(table)
}

/// Deserializes one section's table; an error names the key that caused it (found
/// by trying the keys one at a time).
pub fn deserialize_section<T: DeserializeOwned>(
    origin: &str,
    section: &str,
    value: toml::Value,
) -> Result<T, ConfigError> {
    let error = match value.clone().try_into::<T>() {
        Ok(parsed) => return Ok(parsed),
        Err(e) => e,
    };
    let culprit = value.as_table().and_then(|table| {
        table.iter().find_map(|(key, v)| {
            let alone = toml::Value::Table(toml::Table::from_iter([(key.clone(), v.clone())]));
            alone
                .try_into::<T>()
                .err()
                .map(|e| (format!("{section}.{key}"), one_line(e.message())))
        })
    });
    let (key, message) = culprit.unwrap_or((section.to_owned(), one_line(error.message())));
    let message = clip_quoted(&message);
    Err(ConfigError::Type {
        origin: origin.to_owned(),
        key,
        message,
    })
}
