//! Two hosts on one machine: the plant host is the default iceoryx2 domain,
//! the "remote" host a second domain (its own iceoryx2 root and file prefix,
//! from a `config/iceoryx2.toml` in the remote processes' working directory —
//! iceoryx2's project-local config file), zenoh over 127.0.0.1 between them,
//! authenticated with the rig's credentials ([`RemoteDomain::credentials`]).

#![allow(dead_code, unused_imports)]

pub mod link;

use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use vibroplant_client::testing::run_to_success;
use vibroplant_testkit::cli_bin;
/// Bridge tests run one at a time (real servers, two cores): [`serial`].
pub use vibroplant_testkit::{Csv, STATE_COLUMNS, assert_no_residue, free_port, serial};

/// Generous: waits that only end early when things work.
pub const PATIENCE: Duration = Duration::from_secs(30);

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// The `vibroplant` server binary.
pub fn server_bin() -> PathBuf {
    cli_bin("vibroplant")
}

/// The `vibroplant-drive` controller binary.
pub fn drive_bin() -> PathBuf {
    cli_bin("vibroplant-drive")
}

/// This package's binary.
pub fn bridge_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_vibroplant-bridge"))
}

/// The "remote host": its own iceoryx2 domain (`VIBROPLANT_DOMAIN`) and working
/// directory for every process started with [`RemoteDomain::command`]. Dropping it
/// removes the directory, the domain's root and its `/dev/shm` files.
#[derive(Debug)]
pub struct RemoteDomain {
    pub dir: PathBuf,
    pub domain: vibroplant_client::Domain,
    /// The rig's credentials (`vibroplant-bridge credentials --file`), for both hosts:
    /// they run as one user.
    pub credentials: PathBuf,
}

impl RemoteDomain {
    pub fn new() -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let name = format!("vpr{}x{n}", std::process::id());
        let dir = std::env::temp_dir().join(format!("vibroplant-remote-{name}"));
        fs::create_dir_all(&dir).expect("remote dir");
        // The remote host's own iceoryx2 domain: `--domain` through the env, as a
        // deployment would set it; the root at its default (/tmp/iceoryx2/<name>/).
        let domain = vibroplant_client::Domain::with(
            &name,
            format!("{}/{name}/", vibroplant_client::DEFAULT_ROOT_PARENT),
        )
        .expect("remote domain");
        let credentials = dir.join("bridge/credentials");
        run_to_success(
            Command::new(bridge_bin())
                .args(["credentials", "--file"])
                .arg(&credentials),
            "vibroplant-bridge credentials",
        );
        Self {
            dir,
            domain,
            credentials,
        }
    }

    /// `program` in this domain (`VIBROPLANT_DOMAIN`, `VIBROPLANT_DOMAIN_ROOT`), with
    /// its own working directory.
    pub fn command(&self, program: &Path) -> Command {
        let mut command = Command::new(program);
        command
            .current_dir(&self.dir)
            .env(vibroplant_client::DOMAIN_ENV, self.domain.name())
            .env(vibroplant_client::DOMAIN_ROOT_ENV, self.domain.root());
        command
    }

    /// Files of this domain in `/dev/shm`.
    pub fn shm_files(&self) -> Vec<String> {
        fs::read_dir("/dev/shm")
            .map(|entries| {
                entries
                    .flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|name| name.starts_with(&self.domain.file_prefix()))
                    .collect()
            })
            .unwrap_or_default()
    }
}

impl Drop for RemoteDomain {
    fn drop(&mut self) {
        for name in self.shm_files() {
            let _ = fs::remove_file(Path::new("/dev/shm").join(name));
        }
        let _ = fs::remove_dir_all(self.domain.root());
        let _ = fs::remove_dir_all(&self.dir);
    }
}

/// A child process with its stderr in a file; killed on drop.
#[derive(Debug)]
pub struct Proc {
    pub name: String,
    child: Option<Child>,
    pub stderr_path: PathBuf,
    pub stdout_path: PathBuf,
    exit: Option<ExitStatus>,
}

impl Proc {
    pub fn spawn(name: &str, mut command: Command) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let base = std::env::temp_dir().join(format!(
            "vibroplant-bridge-test-{}-{n}-{name}",
            std::process::id()
        ));
        let stderr_path = base.with_extension("stderr");
        let stdout_path = base.with_extension("stdout");
        let child = command
            .stdin(Stdio::null())
            .stdout(File::create(&stdout_path).expect("stdout file"))
            .stderr(File::create(&stderr_path).expect("stderr file"))
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        Self {
            name: name.to_owned(),
            child: Some(child),
            stderr_path,
            stdout_path,
            exit: None,
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    pub fn stderr(&self) -> String {
        fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    pub fn stdout(&self) -> String {
        fs::read_to_string(&self.stdout_path).unwrap_or_default()
    }

    /// Waits until stderr contains `text`; panics (with stderr) if the
    /// process exits first or [`PATIENCE`] passes.
    pub fn wait_for_stderr(&mut self, text: &str) {
        let deadline = Instant::now() + PATIENCE;
        loop {
            if self.stderr().contains(text) {
                return;
            }
            if let Some(status) = self.try_exit() {
                panic!(
                    "{} exited with {status} before saying {text:?}:\n{}",
                    self.name,
                    self.stderr()
                );
            }
            assert!(
                Instant::now() < deadline,
                "{} never said {text:?}:\n{}",
                self.name,
                self.stderr()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    pub fn try_exit(&mut self) -> Option<ExitStatus> {
        if self.exit.is_none()
            && let Some(child) = self.child.as_mut()
        {
            self.exit = child.try_wait().ok().flatten();
        }
        self.exit
    }

    pub fn is_running(&mut self) -> bool {
        self.try_exit().is_none()
    }

    pub fn signal(&self, signal: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(self.pid() as i32, signal);
        }
    }

    /// Waits for the exit, up to [`PATIENCE`] (then kills and panics).
    pub fn wait(&mut self) -> ExitStatus {
        self.wait_within(PATIENCE)
    }

    /// Waits for the exit, up to `patience` (then kills and panics): for a process
    /// that runs longer than [`PATIENCE`] by design (a real-time drive of 30 s).
    pub fn wait_within(&mut self, patience: Duration) -> ExitStatus {
        let deadline = Instant::now() + patience;
        loop {
            if let Some(status) = self.try_exit() {
                return status;
            }
            if Instant::now() >= deadline {
                self.signal(libc::SIGKILL);
                panic!(
                    "{} did not exit within {patience:?}:\n{}",
                    self.name,
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGTERM and wait.
    pub fn terminate(&mut self) -> ExitStatus {
        self.signal(libc::SIGTERM);
        self.wait()
    }

    /// SIGKILL and wait.
    pub fn kill(&mut self) -> ExitStatus {
        self.signal(libc::SIGKILL);
        self.wait()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.is_running() {
            self.signal(libc::SIGKILL);
            let _ = self.wait();
        }
        if std::thread::panicking() {
            eprintln!("--- {} stderr ---\n{}", self.name, self.stderr());
        }
        let _ = fs::remove_file(&self.stderr_path);
        let _ = fs::remove_file(&self.stdout_path);
    }
}

/// `vibroplant-bridge expose` on the plant host, listening on `tcp/127.0.0.1:port`
/// with the rig's credentials ([`RemoteDomain::credentials`]).
pub fn expose(
    remote: &RemoteDomain,
    prefix: &str,
    port: u16,
    stats: &Path,
    extra: &[&str],
) -> Proc {
    let command = Command::new(bridge_bin());
    started(
        "expose", command, "--listen", remote, prefix, port, stats, extra,
    )
}

/// `vibroplant-bridge attach` in the remote domain, connected to `tcp/127.0.0.1:port`.
pub fn attach(
    remote: &RemoteDomain,
    prefix: &str,
    port: u16,
    stats: &Path,
    extra: &[&str],
) -> Proc {
    let command = remote.command(&bridge_bin());
    started(
        "attach",
        command,
        "--connect",
        remote,
        prefix,
        port,
        stats,
        extra,
    )
}

/// `command` (`vibroplant-bridge`) as `side` with its endpoint on `port` and the rig's
/// credentials, once it says it is up.
#[allow(clippy::too_many_arguments)]
fn started(
    side: &str,
    mut command: Command,
    endpoint: &str,
    remote: &RemoteDomain,
    prefix: &str,
    port: u16,
    stats: &Path,
    extra: &[&str],
) -> Proc {
    command.args([side, "--prefix", prefix, endpoint]);
    command.arg(format!("tcp/127.0.0.1:{port}"));
    command.arg("--credentials").arg(&remote.credentials);
    command.arg("--stats-json").arg(stats).args(extra);
    let mut proc = Proc::spawn(side, command);
    proc.wait_for_stderr("Ctrl-C to stop");
    proc
}

/// A zenoh client session of the test's own to the expose bridge on `port`, with
/// the rig's credentials.
pub fn zenoh_session(remote: &RemoteDomain, port: u16) -> zenoh::Session {
    vibroplant_bridge::session::open(
        &vibroplant_bridge::session::SessionOptions {
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            credentials: Some(vibroplant_bridge::credentials::Credentials::new(
                &remote.credentials,
            )),
            ..Default::default()
        },
        "client",
    )
    .expect("a zenoh session with the rig's credentials")
}

/// expose for `prefix` on a free port, its `--stats-json` `remote.dir/expose.json`,
/// its iceoryx2 resources added to `resources`.
pub fn exposed(
    remote: &RemoteDomain,
    prefix: &str,
    resources: &mut vibroplant_client::testing::Resources,
) -> (u16, Proc) {
    let port = free_port();
    let exposer = expose(remote, prefix, port, &remote.dir.join("expose.json"), &[]);
    resources.add_now();
    (port, exposer)
}

/// expose on the plant host and attach on `remote`, joined over a free loopback port.
pub struct Bridged {
    pub port: u16,
    pub exposer: Proc,
    pub attacher: Proc,
    /// Their `--stats-json` files, in `remote.dir`.
    pub expose_stats: PathBuf,
    pub attach_stats: PathBuf,
}

/// Starts [`Bridged`] for `prefix`, both bridges with the `extra` arguments; the
/// exposer's iceoryx2 resources join `resources` (the attacher's live on the remote
/// domain).
pub fn bridge(
    remote: &RemoteDomain,
    prefix: &str,
    resources: &mut vibroplant_client::testing::Resources,
    extra: &[&str],
) -> Bridged {
    let expose_stats = remote.dir.join("expose.json");
    let attach_stats = remote.dir.join("attach.json");
    let port = free_port();
    let exposer = expose(remote, prefix, port, &expose_stats, extra);
    resources.add_now();
    let attacher = attach(remote, prefix, port, &attach_stats, extra);
    Bridged {
        port,
        exposer,
        attacher,
        expose_stats,
        attach_stats,
    }
}

/// The JSON in `path`.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}: {text}", path.display()))
}
