//! [`TestServer`]: one running `vibroplant serve`, its stop (SIGTERM, then SIGKILL)
//! and its files; [`ServerExit`]: how it ended.

use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use vibroplant_schemas::ServiceNames;

use super::resources::{remove_stale_resources_in, remove_stale_resources_of};
use super::{TestServerBuilder, TestServerError};
use crate::{ClientError, Domain, PlantClient, PlantClientBuilder};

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
pub(super) struct WorkDir(pub(super) PathBuf);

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
/// See the [module docs](super).
pub struct TestServer {
    pub(super) child: Option<Child>,
    pub(super) pid: u32,
    pub(super) prefix: String,
    pub(super) binary: PathBuf,
    pub(super) command_line: String,
    pub(super) work_dir: WorkDir,
    pub(super) stdout_path: PathBuf,
    pub(super) stderr_path: PathBuf,
    pub(super) record_path: Option<PathBuf>,
    pub(super) stats_json_path: Option<PathBuf>,
    pub(super) stop_timeout: Duration,
    pub(super) exit: Option<ExitStatus>,
    /// Set by [`TestServer::kill`]: a crash leaves its resources behind.
    pub(super) leave_stale_resources: bool,
    pub(super) domain: Domain,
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

    pub(super) fn wait_ready(&mut self, timeout: Duration) -> Result<(), TestServerError> {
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
