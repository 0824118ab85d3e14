//! The bench's processes: a second iceoryx2 domain (the "remote host") and the
//! children it starts and stops.

use super::*;

/// A second iceoryx2 domain: processes started in `dir` read its `config/iceoryx2.toml`.
pub(crate) struct RemoteDomain {
    dir: PathBuf,
    root: PathBuf,
    file_prefix: String,
    name: String,
}

impl RemoteDomain {
    /// A second iceoryx2 domain (`VIBROPLANT_DOMAIN` and `VIBROPLANT_DOMAIN_ROOT`
    /// for the processes started with [`RemoteDomain::env`]), as the tests use.
    pub(crate) fn new() -> Self {
        let name = format!(
            "vpb{}b{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        );
        let dir = std::env::temp_dir().join(format!("vibroplant-bench-remote-{name}"));
        let root = PathBuf::from(format!(
            "{}/{name}/",
            vibroplant_client::DEFAULT_ROOT_PARENT
        ));
        fs::create_dir_all(&dir).expect("remote dir");
        let domain = vibroplant_client::Domain::with(&name, root.clone()).expect("remote domain");
        Self {
            dir,
            root,
            file_prefix: domain.file_prefix(),
            name,
        }
    }

    /// `command` in this domain, run from its own directory.
    pub(crate) fn env<'a>(&self, command: &'a mut Command) -> &'a mut Command {
        command
            .current_dir(&self.dir)
            .env(vibroplant_client::DOMAIN_ENV, &self.name)
            .env(vibroplant_client::DOMAIN_ROOT_ENV, &self.root)
    }
}

impl Drop for RemoteDomain {
    fn drop(&mut self) {
        if let Ok(entries) = fs::read_dir("/dev/shm") {
            for entry in entries.flatten() {
                if entry
                    .file_name()
                    .to_string_lossy()
                    .starts_with(&self.file_prefix)
                {
                    let _ = fs::remove_file(entry.path());
                }
            }
        }
        let _ = fs::remove_dir_all(&self.root);
        let _ = fs::remove_dir_all(&self.dir);
    }
}

/// A child with its stderr in a file; SIGTERM (then SIGKILL) on drop.
pub(crate) struct Proc {
    child: Child,
    stderr: PathBuf,
}

impl Proc {
    pub(crate) fn spawn(command: &mut Command) -> Self {
        let stderr = std::env::temp_dir().join(format!(
            "vibroplant-bench-{}-{}.stderr",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        let child = command
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(fs::File::create(&stderr).expect("stderr file"))
            .spawn()
            .expect("spawn");
        Self { child, stderr }
    }

    pub(crate) fn wait_for_stderr(&mut self, text: &str) {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let said = fs::read_to_string(&self.stderr).unwrap_or_default();
            if said.contains(text) {
                return;
            }
            if let Ok(Some(status)) = self.child.try_wait() {
                panic!("exited with {status} before {text:?}:\n{said}");
            }
            assert!(Instant::now() < deadline, "never said {text:?}:\n{said}");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    pub(crate) fn stop(&mut self) {
        // SAFETY: kill(2) on our own child.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGTERM);
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.stop();
        }
        let _ = fs::remove_file(&self.stderr);
    }
}

/// `vibroplant-bridge attach` on `remote`'s domain to `plant`'s expose bridge, with
/// `extra` arguments, once it is up.
pub(crate) fn spawn_attach<S: AsRef<std::ffi::OsStr>>(
    bins: &Bins,
    plant: &Plant,
    remote: &RemoteDomain,
    extra: &[S],
) -> Proc {
    let mut command = Command::new(&bins.bridge);
    remote.env(&mut command).args([
        "attach",
        "--quiet",
        "--prefix",
        &plant.prefix,
        "--connect",
        &format!("tcp/127.0.0.1:{}", plant.port),
    ]);
    command.arg("--credentials").arg(&bins.credentials.file);
    command.args(extra);
    let mut attach = Proc::spawn(&mut command);
    attach.wait_for_stderr("Ctrl-C to stop");
    attach
}
