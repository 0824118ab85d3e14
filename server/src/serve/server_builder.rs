//! [`ServerBuilder`]: the setters, and `create`'s checks and preparation (the
//! configuration, the plant, the schedule, the outputs, the domain and the prefix),
//! which leave a [`Server`] ready to run.

use std::path::{Path, PathBuf};

use vibroplant_ipc::Domain;
use vibroplant_plant::{MassState, Rig};
use vibroplant_schemas::DEFAULT_PREFIX;

use super::recorder::Recording;
use super::schedule;
use super::server::{ServeError, Server};
use super::transport::{self, TransportError};
use crate::config::{Config, Mode};

/// Builds a [`Server`]: every setter is optional; `create` checks the whole setup.
#[derive(Debug, Clone)]
pub struct ServerBuilder {
    config: Config,
    prefix: String,
    duration_s: Option<f64>,
    record: Option<PathBuf>,
    stats_json: Option<PathBuf>,
    hgrm_dir: Option<PathBuf>,
    events: Option<PathBuf>,
    schedule: Option<PathBuf>,
    initial_state: Option<MassState>,
    record_required: bool,
    domain: Option<Domain>,
}

impl Server {
    /// The builder of a server: `Server::builder().config(..).create()?.run()`.
    pub fn builder() -> ServerBuilder {
        ServerBuilder::default()
    }
}

impl Default for ServerBuilder {
    fn default() -> Self {
        Self {
            config: Config::default(),
            prefix: DEFAULT_PREFIX.to_owned(),
            duration_s: None,
            record: None,
            stats_json: None,
            hgrm_dir: None,
            events: None,
            schedule: None,
            initial_state: None,
            record_required: false,
            domain: None,
        }
    }
}

impl ServerBuilder {
    /// The configuration (default: the paper's plant, real time at 10 kHz).
    pub fn config(mut self, config: Config) -> Self {
        self.config = config;
        self
    }

    /// The service prefix: `<prefix>/state`, `<prefix>/force`, … (default `vibroplant`).
    pub fn prefix(mut self, prefix: impl Into<String>) -> Self {
        self.prefix = prefix.into();
        self
    }

    /// The iceoryx2 domain to serve in (`--domain`; default [`Domain::from_env`]:
    /// `$VIBROPLANT_DOMAIN`, else `vibroplant`). `create` checks who owns it.
    pub fn domain(mut self, domain: Domain) -> Self {
        self.domain = Some(domain);
        self
    }

    /// Stop cleanly after this much simulated time at the tick rate, s (`--duration`).
    pub fn duration_s(mut self, seconds: f64) -> Self {
        self.duration_s = Some(seconds);
        self
    }

    /// Record every stepped tick to this CSV, with its `.meta.toml` (`--record`).
    pub fn record(mut self, path: impl Into<PathBuf>) -> Self {
        self.record = Some(path.into());
        self
    }

    /// Stop the server (exit 1) when the recording cannot be written, e.g. a full disk
    /// (`--record-required`). Without it the server keeps serving and counts the lost
    /// rows: the rig's plant and controllers matter more than the log.
    pub fn record_required(mut self, required: bool) -> Self {
        self.record_required = required;
        self
    }

    /// Write the pinned statistics document here at exit (`--stats-json`).
    pub fn stats_json(mut self, path: impl Into<PathBuf>) -> Self {
        self.stats_json = Some(path.into());
        self
    }

    /// Write the timing histograms as `.hgrm` files into this directory (`--hgrm-dir`).
    pub fn hgrm_dir(mut self, dir: impl Into<PathBuf>) -> Self {
        self.hgrm_dir = Some(dir.into());
        self
    }

    /// Write every event (control actions, schedule changes, input loss and recovery,
    /// rejected and saturated commands, overruns, overloads, faults) here as one JSON
    /// object per line, from the telemetry thread (`--events`). Created at `create`.
    pub fn events(mut self, path: impl Into<PathBuf>) -> Self {
        self.events = Some(path.into());
        self
    }

    /// Apply `set` changes at simulated times from this TOML file (`--schedule`).
    pub fn schedule(mut self, path: impl Into<PathBuf>) -> Self {
        self.schedule = Some(path.into());
        self
    }

    /// Start from this state instead of rest (initial conditions; its tick is kept).
    pub fn initial_state(mut self, state: MassState) -> Self {
        self.initial_state = Some(state);
        self
    }

    /// Checks the configuration, the duration and the prefix, discretizes the plant and
    /// the schedule, opens the recording, removes the stale iceoryx2 resources of dead
    /// nodes and refuses a prefix a live server holds. Nothing runs yet.
    pub fn create(self) -> Result<Server, ServeError> {
        let config = self.config;
        config.validate()?;
        config.server.check_rate(config.integration.dt_s)?;
        let max_slots = match self.duration_s {
            Some(s) if !(s.is_finite() && s > 0.0) => return Err(ServeError::Duration(s)),
            Some(s) => Some((s * config.server.rate_hz).round() as u64),
            None => None,
        };
        transport::check_prefix(&self.prefix)?;
        let mut plant = Rig::new(&config.physics())?;
        if let Some(state) = self.initial_state {
            plant.set_state(state);
        }
        let schedule = match &self.schedule {
            Some(path) => schedule::load(path, &config)?,
            None => Vec::new(),
        };
        // iceoryx2 warns on stderr about things the server reports itself (no config
        // file, dead nodes cleaned); IOX2_LOG_LEVEL=info brings them back.
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
        check_outputs(self.stats_json.as_deref(), self.hgrm_dir.as_deref())?;
        let domain = match self.domain {
            Some(domain) => domain,
            None => Domain::from_env().map_err(TransportError::Domain)?,
        };
        // Before any node: a domain another user could tamper with is refused.
        domain.check().map_err(TransportError::Domain)?;
        if let Some(path) = &self.events {
            std::fs::File::create(path).map_err(|e| ServeError::OutputPath {
                flag: "--events",
                path: path.clone(),
                source: e,
            })?;
        }
        let rate_warning = (config.server.mode == Mode::Realtime)
            .then(|| rate_warning(&plant, config.server.rate_hz))
            .flatten();
        claim(&domain, &self.prefix)?;
        let recording = match &self.record {
            Some(path) => Some(Recording::create(path, &config, &self.prefix, &schedule)?),
            None => None,
        };
        Ok(Server {
            config,
            prefix: self.prefix,
            max_slots,
            duration_s: self.duration_s,
            plant,
            schedule,
            recording,
            stats_json: self.stats_json,
            hgrm_dir: self.hgrm_dir,
            events: self.events,
            record_required: self.record_required,
            rate_warning,
            domain,
        })
    }
}

/// A tick's fixed cost besides the step — take the input, publish, notify, hand off to
/// telemetry — measured ≈ 1–3 µs on the project machine (`cargo bench --bench latency`).
const TICK_OVERHEAD_NS: f64 = 2_000.0;

/// Warns when the rate leaves the loop less than half of each period: the step's cost
/// is measured here, on this machine, with the configured plant.
fn rate_warning(plant: &Rig, rate_hz: f64) -> Option<String> {
    let mut probe = plant.clone();
    let steps = 2_000;
    let started = std::time::Instant::now();
    for _ in 0..steps {
        std::hint::black_box(probe.step(0.0));
    }
    let step_ns = started.elapsed().as_nanos() as f64 / f64::from(steps);
    let period_ns = 1e9 / rate_hz;
    let busy_ns = step_ns + TICK_OVERHEAD_NS;
    (busy_ns > 0.5 * period_ns).then(|| {
        format!(
            "server.rate_hz = {rate_hz}: a tick costs about {:.1} µs here (step {:.2} µs measured now, plus ≈ {:.0} µs to publish and hand off) of its {:.1} µs period; expect overruns and telemetry drops. Lower server.rate_hz and raise integration.dt_s together",
            busy_ns / 1e3,
            step_ns / 1e3,
            TICK_OVERHEAD_NS / 1e3,
            period_ns / 1e3
        )
    })
}

/// `--stats-json` and `--hgrm-dir` are written at exit: refuse at start what could not
/// be written then (a missing directory, no permission), instead of after the run.
fn check_outputs(stats_json: Option<&Path>, hgrm_dir: Option<&Path>) -> Result<(), ServeError> {
    let refuse = |flag: &'static str, path: &Path, e: std::io::Error| ServeError::OutputPath {
        flag,
        path: path.to_owned(),
        source: e,
    };
    if let Some(path) = stats_json {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| refuse("--stats-json", path, e))?;
    }
    if let Some(dir) = hgrm_dir {
        std::fs::create_dir_all(dir).map_err(|e| refuse("--hgrm-dir", dir, e))?;
        let probe = dir.join(".vibroplant-write-check");
        std::fs::write(&probe, b"").map_err(|e| refuse("--hgrm-dir", dir, e))?;
        let _ = std::fs::remove_file(&probe);
    }
    Ok(())
}

/// Removes dead nodes' resources; refuses a prefix a live server holds.
fn claim(domain: &Domain, prefix: &str) -> Result<(), ServeError> {
    let cleanup = transport::cleanup_dead_nodes(domain);
    if cleanup.cleaned + cleanup.failed > 0 {
        let failed = match cleanup.failed {
            0 => String::new(),
            n => format!(" ({n} could not be cleaned)"),
        };
        say!(
            "vibroplant serve: removed the stale iceoryx2 resources of {} dead node(s){failed}",
            cleanup.cleaned
        );
    }
    match transport::live_server(domain, prefix) {
        Some(pid) => Err(TransportError::AlreadyServing {
            prefix: prefix.to_owned(),
            pid,
        }
        .into()),
        None => Ok(()),
    }
}
