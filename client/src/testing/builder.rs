//! [`TestServerBuilder`]: the `vibroplant serve` command line of one test, its
//! configuration file, and the binary it runs.

use std::ffi::OsString;
use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use super::resources::env_domain;
use super::server::{TestServer, WorkDir};
use super::unique::{unique_prefix, unique_work_dir};
use super::{BINARY_ENV, DEFAULT_STARTUP_TIMEOUT, DEFAULT_STOP_TIMEOUT, TestServerError};
use crate::{DOMAIN_ROOT_ENV, Domain};

/// Builds a [`TestServer`]: `TestServer::builder().set("server.mode", "fast").spawn()?`.
#[derive(Debug, Clone)]
pub struct TestServerBuilder {
    binary: Option<PathBuf>,
    config_toml: String,
    sets: Vec<(String, String)>,
    args: Vec<OsString>,
    prefix: Option<String>,
    record: bool,
    stats_json: bool,
    startup_timeout: Duration,
    stop_timeout: Duration,
    domain: Option<Domain>,
}

impl Default for TestServerBuilder {
    fn default() -> Self {
        Self {
            binary: None,
            config_toml: String::new(),
            sets: Vec::new(),
            args: Vec::new(),
            prefix: None,
            record: false,
            stats_json: false,
            startup_timeout: DEFAULT_STARTUP_TIMEOUT,
            stop_timeout: DEFAULT_STOP_TIMEOUT,
            domain: None,
        }
    }
}

impl TestServerBuilder {
    /// The `vibroplant` binary to run (see the module docs for the default).
    pub fn binary(mut self, path: impl Into<PathBuf>) -> Self {
        self.binary = Some(path.into());
        self
    }

    /// A configuration file's text (`[plant]`, `[excitation]`, `[server]`, …),
    /// passed as `--config`. `server.mode` defaults to `lockstep` unless this
    /// text or a [`set`](Self::set) gives it.
    pub fn config_toml(mut self, text: impl Into<String>) -> Self {
        self.config_toml = text.into();
        self
    }

    /// One `--set KEY=VALUE` override, e.g. `.set("server.mode", "realtime")`.
    pub fn set(mut self, key: impl Into<String>, value: impl ToString) -> Self {
        self.sets.push((key.into(), value.to_string()));
        self
    }

    /// The damped electromagnet plant of the README, driven from outside by voltages
    /// (`exciter.kind = electromagnet`, `plant.c2 = 1e6`, `plant.mu1 = 290`,
    /// `plant.mu_i3 = 500`, `excitation.source = external`).
    pub fn electromagnet_external(self) -> Self {
        self.set("exciter.kind", "electromagnet")
            .set("plant.c2", "1e6")
            .set("plant.mu1", 290)
            .set("plant.mu_i3", 500)
            .set("excitation.source", "external")
    }

    /// Extra arguments after `serve …`, e.g. `--duration 2`.
    pub fn arg(mut self, arg: impl Into<OsString>) -> Self {
        self.args.push(arg.into());
        self
    }

    /// Serve this prefix instead of a fresh [`unique_prefix`].
    pub fn prefix(mut self, prefix: impl Into<String>) -> Self {
        self.prefix = Some(prefix.into());
        self
    }

    /// Serve in this iceoryx2 domain (`--domain NAME`, and its root in
    /// `VIBROPLANT_DOMAIN_ROOT`) instead of [`Domain::from_env`].
    pub fn domain(mut self, domain: Domain) -> Self {
        self.domain = Some(domain);
        self
    }

    /// Pass `--record <work dir>/record.csv`; see [`TestServer::record_path`].
    pub fn record(mut self) -> Self {
        self.record = true;
        self
    }

    /// Pass `--stats-json <work dir>/stats.json`; see [`TestServer::stats_json_path`].
    pub fn stats_json(mut self) -> Self {
        self.stats_json = true;
        self
    }

    /// How long [`spawn`](Self::spawn) waits for the services; default 30 s.
    pub fn startup_timeout(mut self, timeout: Duration) -> Self {
        self.startup_timeout = timeout;
        self
    }

    /// How long stopping waits after SIGTERM before SIGKILL; default 10 s.
    pub fn stop_timeout(mut self, timeout: Duration) -> Self {
        self.stop_timeout = timeout;
        self
    }

    /// Starts `vibroplant serve` and waits until its `force`, `state`,
    /// `status` and `control` services exist.
    pub fn spawn(self) -> Result<TestServer, TestServerError> {
        let binary = match self.binary {
            Some(path) => path,
            None => find_binary()?,
        };
        let prefix = self.prefix.unwrap_or_else(|| unique_prefix("server"));
        let domain = match self.domain {
            Some(domain) => domain,
            None => env_domain(),
        };
        // Removed on every early return below, and with the server.
        let work = WorkDir(unique_work_dir()?);
        let work_dir = work.0.clone();
        let io = |what: &str, path: &Path| {
            let what = format!("{what} {}", path.display());
            move |source| TestServerError::Io { what, source }
        };

        let config_path = work_dir.join("config.toml");
        let mode_given = self.sets.iter().any(|(k, _)| k == "server.mode");
        let config = with_default_mode(&self.config_toml, !mode_given)?;
        fs::write(&config_path, config).map_err(io("writing", &config_path))?;

        let mut command = Command::new(&binary);
        command
            .arg("serve")
            .arg("--config")
            .arg(&config_path)
            .arg("--prefix")
            .arg(&prefix)
            .arg("--domain")
            .arg(domain.name())
            .env(DOMAIN_ROOT_ENV, domain.root());
        for (key, value) in &self.sets {
            command.arg("--set").arg(format!("{key}={value}"));
        }
        let record_path = self.record.then(|| work_dir.join("record.csv"));
        if let Some(path) = &record_path {
            command.arg("--record").arg(path);
        }
        let stats_json_path = self.stats_json.then(|| work_dir.join("stats.json"));
        if let Some(path) = &stats_json_path {
            command.arg("--stats-json").arg(path);
        }
        command.args(&self.args);
        let command_line = format!("{command:?}");

        let stdout_path = work_dir.join("stdout.log");
        let stderr_path = work_dir.join("stderr.log");
        let stdout = File::create(&stdout_path).map_err(io("creating", &stdout_path))?;
        let stderr = File::create(&stderr_path).map_err(io("creating", &stderr_path))?;
        let child = command
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(stderr)
            .spawn()
            .map_err(io("starting", &binary))?;

        let mut server = TestServer {
            child: Some(child),
            pid: 0,
            prefix,
            binary,
            command_line,
            work_dir: work,
            stdout_path,
            stderr_path,
            record_path,
            stats_json_path,
            stop_timeout: self.stop_timeout,
            exit: None,
            leave_stale_resources: false,
            domain,
        };
        server.pid = server.child.as_ref().map_or(0, Child::id);
        server.wait_ready(self.startup_timeout)?;
        Ok(server)
    }
}

/// `config` with `[server] mode = "lockstep"` added unless it has a mode
/// or `add_mode` is false.
fn with_default_mode(config: &str, add_mode: bool) -> Result<String, TestServerError> {
    let mut table: toml::Table =
        toml::from_str(config).map_err(|e| TestServerError::Config(e.to_string()))?;
    if add_mode {
        let server = table
            .entry("server")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let Some(server) = server.as_table_mut() {
            server
                .entry("mode")
                .or_insert_with(|| toml::Value::String("lockstep".into()));
        }
    }
    Ok(table.to_string())
}

fn find_binary() -> Result<PathBuf, TestServerError> {
    let name = format!("vibroplant{}", std::env::consts::EXE_SUFFIX);
    let mut looked_at = Vec::new();
    if let Some(path) = std::env::var_os(BINARY_ENV) {
        let path = PathBuf::from(path);
        if path.is_file() {
            return Ok(path);
        }
        looked_at.push(format!("${BINARY_ENV}={}", path.display()));
    }
    if let Ok(exe) = std::env::current_exe() {
        // target/<profile>/deps/<test> → target/<profile>/vibroplant;
        // target/<profile>/examples/<example> likewise.
        for dir in exe.ancestors().skip(1).take(2) {
            let candidate = dir.join(&name);
            if candidate.is_file() {
                return Ok(candidate);
            }
            looked_at.push(candidate.display().to_string());
        }
    }
    if let Some(path) = std::env::var_os("PATH") {
        for dir in std::env::split_paths(&path) {
            let candidate = dir.join(&name);
            if candidate.is_file() {
                return Ok(candidate);
            }
        }
        looked_at.push("PATH".into());
    }
    Err(TestServerError::BinaryNotFound {
        looked_at: looked_at.join(", "),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lockstep_is_the_default_mode_unless_given() {
        let config = with_default_mode("", true).unwrap();
        assert!(config.contains("mode = \"lockstep\""), "{config}");
        let config = with_default_mode("[server]\nmode = \"fast\"\n", true).unwrap();
        assert!(config.contains("mode = \"fast\""), "{config}");
        assert!(!config.contains("lockstep"), "{config}");
        let config = with_default_mode("[plant]\nc2 = 1500\n", false).unwrap();
        assert!(!config.contains("mode"), "{config}");
        assert!(with_default_mode("[plant", true).is_err());
    }

    #[test]
    fn missing_binary_says_how_to_build_it() {
        let err = TestServer::builder()
            .binary("/nonexistent/vibroplant")
            .spawn()
            .unwrap_err();
        assert!(err.to_string().contains("/nonexistent/vibroplant"), "{err}");
    }
}
