//! Test support: a real `vibroplant serve` process per test, on a fresh
//! prefix, stopped and cleaned up on drop.
//!
//! ```no_run
//! use std::time::Duration;
//! use vibroplant_client::testing::TestServer;
//!
//! let server = TestServer::builder()
//!     .set("excitation.source", "external")
//!     .record()
//!     .spawn()
//!     .unwrap();
//! let mut client = server.client().unwrap();
//! // Lockstep: tick k runs once the command for tick k arrived; the state of
//! // tick k is the state at t_k and the force applied over [t_k, t_k+1).
//! for tick in 0..100 {
//!     client.send_force_for_tick(tick, 10.0).unwrap();
//!     client.next_state(Duration::from_secs(5)).unwrap();
//! }
//! drop(client);
//! let exit = server.terminate().unwrap();
//! assert!(exit.status.success(), "{}", exit.stderr);
//! let recording = std::fs::read_to_string(exit.record_path.as_ref().unwrap()).unwrap();
//! assert_eq!(recording.lines().count(), 1 + 100); // header + ticks 0..=99
//! ```
//!
//! # Finding the binary
//!
//! [`TestServerBuilder::binary`] if given, else `$VIBROPLANT_BIN`, else a
//! `vibroplant` next to the test executable's directory (cargo puts test
//! executables in `target/<profile>/deps/` and binaries in
//! `target/<profile>/`), else `vibroplant` on `PATH`. Build it first:
//! `cargo build -p vibroplant-cli` (cargo does not build the binaries of
//! other packages before running a package's tests).
//!
//! # Failure modes
//!
//! | call | fails when |
//! |---|---|
//! | [`TestServerBuilder::spawn`] | no binary found, the process exits early (the error carries its stderr), or no service appears within the startup timeout |
//! | [`TestServer::client`] | as [`PlantClientBuilder::create`] |
//! | [`TestServer::terminate`], [`TestServer::wait_exit`] | the process does not exit within the timeout (it is then killed) |
//!
//! Dropping a [`TestServer`] never fails: it sends SIGTERM, kills the
//! process after the stop timeout, removes the iceoryx2 resources the
//! process left behind, and deletes its work directory (kept when the
//! thread is panicking, so a failed test's logs survive; the path is
//! printed).

use std::collections::BTreeSet;
use std::collections::hash_map::RandomState;
use std::ffi::OsString;
use std::fmt;
use std::fs::{self, File};
use std::hash::{BuildHasher, Hasher};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::service_hash::ServiceHash;
use vibroplant_schemas::ServiceNames;

use crate::{ClientError, DOMAIN_ROOT_ENV, Domain, PlantClient, PlantClientBuilder};

/// Env variable naming the `vibroplant` binary for [`TestServer`].
pub const BINARY_ENV: &str = "VIBROPLANT_BIN";

/// Default of [`TestServerBuilder::startup_timeout`].
pub const DEFAULT_STARTUP_TIMEOUT: Duration = Duration::from_secs(30);
/// Default of [`TestServerBuilder::stop_timeout`].
pub const DEFAULT_STOP_TIMEOUT: Duration = Duration::from_secs(10);

/// Why a [`TestServer`] could not be started or stopped.
#[derive(Debug, thiserror::Error)]
pub enum TestServerError {
    /// No `vibroplant` binary was found.
    #[error(
        "no `vibroplant` binary found (looked at: {looked_at}); build it with \
         `cargo build -p vibroplant-cli`, or set {BINARY_ENV}=/path/to/vibroplant"
    )]
    BinaryNotFound {
        /// The places searched, in order.
        looked_at: String,
    },
    /// Starting the process or preparing its files failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The config given to [`TestServerBuilder::config_toml`] is not TOML.
    #[error("config_toml is not valid TOML: {0}")]
    Config(String),
    /// The process exited before its services appeared.
    #[error("`{command}` exited with {status} before serving; its stderr:\n{stderr}")]
    ExitedEarly {
        /// The command line.
        command: String,
        /// How it exited.
        status: ExitStatus,
        /// Everything it wrote to stderr.
        stderr: String,
    },
    /// The services did not appear within the startup timeout.
    #[error("`{command}` did not serve within {timeout:?}; its stderr so far:\n{stderr}")]
    StartTimeout {
        /// The command line.
        command: String,
        /// The startup timeout.
        timeout: Duration,
        /// Everything it wrote to stderr.
        stderr: String,
    },
    /// The process did not exit within the timeout and was killed.
    #[error("the server did not exit within {timeout:?} and was killed; its stderr:\n{stderr}")]
    StopTimeout {
        /// The timeout.
        timeout: Duration,
        /// Everything it wrote to stderr.
        stderr: String,
    },
}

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

/// How a [`TestServer`] process ended. Owns the server's work directory
/// (recording, stats), which it removes when dropped.
#[derive(Debug)]
pub struct ServerExit {
    /// The exit status (`success()` for exit code 0).
    pub status: ExitStatus,
    /// Everything it wrote to stdout.
    pub stdout: String,
    /// Everything it wrote to stderr.
    pub stderr: String,
    /// The `--record` file, if [`TestServerBuilder::record`] was set.
    pub record_path: Option<PathBuf>,
    /// The `--stats-json` file, if [`TestServerBuilder::stats_json`] was set.
    pub stats_json_path: Option<PathBuf>,
    work_dir: WorkDir,
}

impl ServerExit {
    /// The server's work directory, removed when `self` is dropped.
    pub fn work_dir(&self) -> &Path {
        &self.work_dir.0
    }
}

/// A directory removed on drop, unless the thread is panicking (then its
/// path is printed, so a failed test's logs survive).
#[derive(Debug)]
struct WorkDir(PathBuf);

impl Drop for WorkDir {
    fn drop(&mut self) {
        if self.0.as_os_str().is_empty() {
            return;
        }
        if std::thread::panicking() {
            eprintln!("vibroplant TestServer: files kept in {}", self.0.display());
        } else {
            let _ = fs::remove_dir_all(&self.0);
        }
    }
}

/// A `vibroplant serve` process on its own prefix, for one test.
///
/// See the [module docs](self).
pub struct TestServer {
    child: Option<Child>,
    pid: u32,
    prefix: String,
    binary: PathBuf,
    command_line: String,
    work_dir: WorkDir,
    stdout_path: PathBuf,
    stderr_path: PathBuf,
    record_path: Option<PathBuf>,
    stats_json_path: Option<PathBuf>,
    stop_timeout: Duration,
    exit: Option<ExitStatus>,
    /// Set by [`TestServer::kill`]: a crash leaves its resources behind.
    leave_stale_resources: bool,
    domain: Domain,
}

impl fmt::Debug for TestServer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("TestServer")
            .field("pid", &self.pid)
            .field("prefix", &self.prefix)
            .field("binary", &self.binary)
            .field("work_dir", &self.work_dir.0)
            .finish_non_exhaustive()
    }
}

impl TestServer {
    /// A builder: lockstep, unique prefix, binary found as in the module docs.
    pub fn builder() -> TestServerBuilder {
        TestServerBuilder::default()
    }

    /// The prefix the server serves.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The iceoryx2 domain it serves in.
    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    /// Its service names.
    pub fn service_names(&self) -> ServiceNames {
        ServiceNames::new(&self.prefix)
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.pid
    }

    /// The binary that runs.
    pub fn binary(&self) -> &Path {
        &self.binary
    }

    /// A directory of this server's files (config, logs, recording), removed
    /// on drop (or handed to the [`ServerExit`] of [`terminate`](Self::terminate)
    /// and [`wait_exit`](Self::wait_exit)); a test may put its own files here.
    pub fn work_dir(&self) -> &Path {
        &self.work_dir.0
    }

    /// The `--record` file, if [`TestServerBuilder::record`] was set.
    pub fn record_path(&self) -> Option<&Path> {
        self.record_path.as_deref()
    }

    /// The `--stats-json` file, if [`TestServerBuilder::stats_json`] was set.
    pub fn stats_json_path(&self) -> Option<&Path> {
        self.stats_json_path.as_deref()
    }

    /// Everything the server wrote to stdout so far.
    pub fn stdout(&self) -> String {
        fs::read_to_string(&self.stdout_path).unwrap_or_default()
    }

    /// Everything the server wrote to stderr so far.
    pub fn stderr(&self) -> String {
        fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    /// A client builder for this server's prefix.
    pub fn client_builder(&self) -> PlantClientBuilder {
        PlantClient::builder()
            .prefix(self.prefix.clone())
            .domain(self.domain.clone())
    }

    /// A client with the default settings on this server's prefix.
    pub fn client(&self) -> Result<PlantClient, ClientError> {
        self.client_builder().create()
    }

    /// Whether the process still runs.
    pub fn is_running(&mut self) -> bool {
        self.poll_exit().is_none()
    }

    /// Sends `signal` (e.g. `libc::SIGKILL`) to the process; no effect once
    /// it has exited.
    pub fn signal(&mut self, signal: i32) {
        if self.poll_exit().is_none() {
            // SAFETY: kill(2) on our own child, which has not been reaped.
            unsafe { libc::kill(self.pid as libc::pid_t, signal) };
        }
    }

    /// Sends SIGTERM and waits for the exit (SIGKILL after the stop timeout).
    pub fn terminate(mut self) -> Result<ServerExit, TestServerError> {
        self.signal(libc::SIGTERM);
        self.finish(self.stop_timeout)
    }

    /// Waits up to `timeout` for the process to exit on its own (e.g. after
    /// `--duration`); kills it and fails if it does not.
    pub fn wait_exit(mut self, timeout: Duration) -> Result<ServerExit, TestServerError> {
        self.finish(timeout)
    }

    /// SIGKILL, like a crash; the stale resources stay until the next server
    /// on the prefix, a client, or [`remove_stale_resources_of`] cleans them.
    /// Returns the dead process's id.
    pub fn kill(mut self) -> u32 {
        self.signal(libc::SIGKILL);
        let _ = self.wait_for_exit(self.stop_timeout);
        let pid = self.pid;
        self.child = None;
        self.leave_stale_resources = true;
        pid
    }

    fn finish(&mut self, timeout: Duration) -> Result<ServerExit, TestServerError> {
        let status = match self.wait_for_exit(timeout) {
            Some(status) => status,
            None => {
                self.signal(libc::SIGKILL);
                let _ = self.wait_for_exit(self.stop_timeout);
                remove_stale_resources_of(self.pid);
                return Err(TestServerError::StopTimeout {
                    timeout,
                    stderr: self.stderr(),
                });
            }
        };
        remove_stale_resources_of(self.pid);
        Ok(ServerExit {
            status,
            stdout: self.stdout(),
            stderr: self.stderr(),
            record_path: self.record_path.clone(),
            stats_json_path: self.stats_json_path.clone(),
            work_dir: WorkDir(std::mem::take(&mut self.work_dir.0)),
        })
    }

    fn poll_exit(&mut self) -> Option<ExitStatus> {
        if self.exit.is_none()
            && let Some(child) = &mut self.child
            && let Ok(Some(status)) = child.try_wait()
        {
            self.exit = Some(status);
        }
        if self.child.is_none() && self.exit.is_none() {
            // Killed and reaped by `kill`: report it as gone.
            return Some(ExitStatus::default());
        }
        self.exit
    }

    fn wait_for_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.poll_exit() {
                return Some(status);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn wait_ready(&mut self, timeout: Duration) -> Result<(), TestServerError> {
        let names = self.service_names();
        let wanted: Vec<ServiceName> = [&names.force, &names.state, &names.status]
            .into_iter()
            .filter_map(|n| ServiceName::new(n).ok())
            .collect();
        // The supervisor creates `control` last: a test's first `ctl` must find it.
        let control = ServiceName::new(&names.control).ok();
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.poll_exit() {
                return Err(TestServerError::ExitedEarly {
                    command: self.command_line.clone(),
                    status,
                    stderr: self.stderr(),
                });
            }
            let ready = wanted.iter().all(|name| {
                ipc::Service::does_exist(
                    name,
                    self.domain.config(),
                    MessagingPattern::PublishSubscribe,
                )
                .unwrap_or(false)
            }) && control.as_ref().is_none_or(|name| {
                ipc::Service::does_exist(
                    name,
                    self.domain.config(),
                    MessagingPattern::RequestResponse,
                )
                .unwrap_or(false)
            });
            if ready {
                return Ok(());
            }
            if Instant::now() >= deadline {
                return Err(TestServerError::StartTimeout {
                    command: self.command_line.clone(),
                    timeout,
                    stderr: self.stderr(),
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        if self.child.is_some() && self.poll_exit().is_none() {
            self.signal(libc::SIGTERM);
            if self.wait_for_exit(self.stop_timeout).is_none() {
                self.signal(libc::SIGKILL);
                let _ = self.wait_for_exit(self.stop_timeout);
            }
        }
        if !self.leave_stale_resources {
            remove_stale_resources_in(&self.domain, self.pid);
        }
        if std::thread::panicking() {
            eprintln!(
                "vibroplant TestServer on prefix `{}` was pid {}",
                self.prefix, self.pid
            );
        }
        // `self.work_dir` drops after this: removed unless panicking.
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

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// 32 random bits, from the std hasher's per-process random keys.
fn random_u32() -> u32 {
    let mut hasher = RandomState::new().build_hasher();
    hasher.write_u64(COUNTER.load(Ordering::Relaxed));
    hasher.finish() as u32
}

/// A prefix no other process uses: `vibroplant-test/<tag>-<pid>-<n>-<random>`.
pub fn unique_prefix(tag: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!(
        "vibroplant-test/{tag}-{}-{n}-{:08x}",
        std::process::id(),
        random_u32()
    )
}

fn unique_work_dir() -> Result<PathBuf, TestServerError> {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!(
        "vibroplant-test-{}-{n}-{:08x}",
        std::process::id(),
        random_u32()
    ));
    fs::create_dir_all(&dir).map_err(|source| TestServerError::Io {
        what: format!("creating {}", dir.display()),
        source,
    })?;
    Ok(dir)
}

/// Removes the iceoryx2 resources of the dead nodes of process `pid` (a
/// server or controller that was killed). Returns how many nodes were
/// removed; live nodes are left alone.
pub fn remove_stale_resources_of(pid: u32) -> usize {
    remove_stale_resources_in(&env_domain(), pid)
}

/// [`remove_stale_resources_of`] in `domain`.
pub fn remove_stale_resources_in(domain: &Domain, pid: u32) -> usize {
    let mut removed = 0;
    let _ = Node::<ipc::Service>::list(domain.config(), |state| {
        if let NodeState::Dead(view) = state
            && node_pid(view.id(), view.details()) == Some(pid)
        {
            let (id, details_gone) = (view.id().value(), view.details().is_none());
            if view.try_remove_stale_resources().is_ok()
                || (details_gone && domain.remove_dead_node_leftovers(id))
            {
                removed += 1;
            }
        }
        CallbackProgression::Continue
    });
    removed
}

fn node_pid(
    id: &iceoryx2::identifiers::UniqueNodeId,
    details: &Option<iceoryx2::node::NodeDetails>,
) -> Option<u32> {
    match details {
        Some(details) => Some(details.process_id().value() as u32),
        None => id.pid::<ipc::Service>().ok().map(|p| p.value() as u32),
    }
}

/// The iceoryx2 nodes (alive or dead) that process `pid` registered and
/// that still exist, as `"<id> alive|dead|…"`.
pub fn nodes_of_process(pid: u32) -> Vec<String> {
    nodes_of_process_in(&env_domain(), pid)
}

/// [`nodes_of_process`] in `domain`.
pub fn nodes_of_process_in(domain: &Domain, pid: u32) -> Vec<String> {
    let mut found = Vec::new();
    let _ = Node::<ipc::Service>::list(domain.config(), |state| {
        let (kind, id, pid_of) = match &state {
            NodeState::Alive(v) => ("alive", *v.id(), node_pid(v.id(), v.details())),
            NodeState::Dead(v) => ("dead", *v.id(), node_pid(v.id(), v.details())),
            NodeState::Inaccessible(id) => ("inaccessible", *id, node_pid(id, &None)),
            NodeState::Undefined(id) => ("undefined", *id, node_pid(id, &None)),
        };
        if pid_of == Some(pid) {
            found.push(format!("{id} {kind}"));
        }
        CallbackProgression::Continue
    });
    found
}

/// What a prefix left behind: services that still exist and files in the
/// iceoryx2 directories (`/dev/shm`, `/tmp/iceoryx2`) named after them.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Residue {
    /// `"<service name> (<messaging pattern>)"` of each existing service.
    pub services: Vec<String>,
    /// Files whose name contains the hash of one of the prefix's services.
    pub files: Vec<PathBuf>,
}

impl Residue {
    /// Nothing left.
    pub fn is_empty(&self) -> bool {
        self.services.is_empty() && self.files.is_empty()
    }
}

/// The iceoryx2 resources under `prefix` that still exist, found by name:
/// its services, and files named after their hashes. Ports' files (named by
/// ids, not by the prefix) are only found by a [`Resources`] captured while
/// they existed.
pub fn residue(prefix: &str) -> Residue {
    Resources {
        prefix: prefix.to_owned(),
        domain: env_domain(),
        ..Resources::default()
    }
    .with_hashes()
    .left()
}

/// Every iceoryx2 resource of one prefix, as names to look for: the services'
/// hashes and ids, and the ids of every node registered at them and of
/// those nodes' ports (data segments, event and connection files are named
/// after these). Capture it while the processes run, then check
/// [`Resources::left`] after they stopped.
///
/// ```no_run
/// use vibroplant_client::testing::{Resources, TestServer};
///
/// let server = TestServer::builder().spawn().unwrap();
/// let client = server.client().unwrap();
/// let resources = Resources::capture(server.prefix());
/// drop(client);
/// server.terminate().unwrap();
/// assert!(resources.left().is_empty(), "{:?}", resources.left());
/// ```
#[derive(Debug, Clone, Default)]
pub struct Resources {
    prefix: String,
    domain: Domain,
    /// Service hashes: matched as substrings of file names.
    hashes: BTreeSet<String>,
    /// Node, port and service ids: matched as whole `_`/`.`-separated tokens.
    ids: BTreeSet<String>,
}

impl Resources {
    /// The resources of `prefix` that exist now, in the domain of
    /// [`Domain::from_env`].
    pub fn capture(prefix: &str) -> Self {
        Self::capture_in(&env_domain(), prefix)
    }

    /// The resources of `prefix` in `domain` that exist now.
    pub fn capture_in(domain: &Domain, prefix: &str) -> Self {
        let mut resources = Self {
            prefix: prefix.to_owned(),
            domain: domain.clone(),
            ..Self::default()
        };
        resources.add_now();
        resources
    }

    /// Adds the resources of the prefix that exist now (ports created since
    /// the last capture, nodes that joined).
    pub fn add_now(&mut self) {
        let mut node_ids = BTreeSet::new();
        for (name, pattern) in service_names_and_patterns(&self.prefix) {
            let hash =
                ServiceHash::new::<<ipc::Service as Service>::ServiceNameHasher>(&name, pattern);
            self.hashes.insert(hash.as_str().to_owned());
            if let Ok(Some(details)) = ipc::Service::details(&name, self.domain.config(), pattern) {
                let id = details.static_details.unique_service_id().value();
                self.ids.insert(id.to_string());
                for node in details.dynamic_details.iter().flat_map(|d| &d.nodes) {
                    node_ids.insert(node.node_id().value().to_string());
                }
            }
        }
        // A node's directory lists the services it uses (`<hash>.service_tag`)
        // and its ports (`<port id>.port_tag`).
        let nodes_dir = self.domain.root().join("nodes");
        let file_prefix = self.domain.file_prefix();
        for entry in fs::read_dir(&nodes_dir).into_iter().flatten().flatten() {
            let node_id = entry.file_name().to_string_lossy().into_owned();
            let Ok(tags) = fs::read_dir(entry.path()) else {
                continue;
            };
            let tags: Vec<String> = tags
                .flatten()
                .map(|t| t.file_name().to_string_lossy().into_owned())
                .collect();
            let uses_prefix = tags.iter().any(|t| {
                t.ends_with(".service_tag") && self.hashes.iter().any(|h| t.contains(h.as_str()))
            });
            if uses_prefix || node_ids.contains(&node_id) {
                for tag in &tags {
                    if let Some(port) = tag.strip_suffix(".port_tag") {
                        let port = port.trim_start_matches(file_prefix.as_str());
                        self.ids.insert(port.to_owned());
                    }
                }
                self.ids.insert(node_id);
            }
        }
        self.ids.extend(node_ids);
    }

    /// What still exists: services of the prefix, and files in `/dev/shm`
    /// and the iceoryx2 root named after any captured resource.
    pub fn left(&self) -> Residue {
        let mut residue = Residue::default();
        for (name, pattern) in service_names_and_patterns(&self.prefix) {
            if ipc::Service::does_exist(&name, self.domain.config(), pattern).unwrap_or(false) {
                residue
                    .services
                    .push(format!("{} ({pattern:?})", name.as_str()));
            }
        }
        let matches = |file_name: &str| {
            self.hashes.iter().any(|h| file_name.contains(h.as_str()))
                || file_name
                    .split(['_', '.'])
                    .any(|token| self.ids.contains(token))
        };
        for dir in self.domain.dirs() {
            scan_with(&dir, &matches, &mut residue.files);
        }
        residue
    }
}

impl Resources {
    fn with_hashes(mut self) -> Self {
        for (name, pattern) in service_names_and_patterns(&self.prefix) {
            let hash =
                ServiceHash::new::<<ipc::Service as Service>::ServiceNameHasher>(&name, pattern);
            self.hashes.insert(hash.as_str().to_owned());
        }
        self
    }
}

fn service_names_and_patterns(prefix: &str) -> Vec<(ServiceName, MessagingPattern)> {
    let names = ServiceNames::new(prefix);
    let patterns = [
        MessagingPattern::PublishSubscribe,
        MessagingPattern::Event,
        MessagingPattern::RequestResponse,
        MessagingPattern::Blackboard,
    ];
    [
        &names.force,
        &names.state,
        &names.status,
        &names.control,
        &names.state_event,
        &names.force_event,
    ]
    .into_iter()
    .filter_map(|n| ServiceName::new(n).ok())
    .flat_map(|n| patterns.map(|p| (n, p)))
    .collect()
}

/// The domain of [`Domain::from_env`], or the default one when the env names
/// an invalid domain (the server then refuses to start and says why).
fn env_domain() -> Domain {
    Domain::from_env().unwrap_or_default()
}

fn scan_with(dir: &Path, matches: &impl Fn(&str) -> bool, found: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if matches(&entry.file_name().to_string_lossy()) {
            found.push(path.clone());
        }
        if entry.file_type().is_ok_and(|t| t.is_dir()) {
            scan_with(&path, matches, found);
        }
    }
}

/// The directories iceoryx2 keeps `ipc` resources in: `/dev/shm` and the
/// root of the domain of [`Domain::from_env`].
pub fn iceoryx2_dirs() -> Vec<PathBuf> {
    env_domain().dirs()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unique_prefixes_differ_and_are_valid_service_names() {
        let a = unique_prefix("t");
        let b = unique_prefix("t");
        assert_ne!(a, b);
        assert!(
            ServiceName::new(&ServiceNames::new(&a).state).is_ok(),
            "{a}"
        );
    }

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
