//! The private iceoryx2 domain: a server refuses a domain another user could
//! tamper with (naming the path and the fix), tightens iceoryx2's world-writable
//! node registry, and a process of another user gets an error that says
//! "permission" instead of iceoryx2's `InternalError` or "does not exist".
//!
//! Each test has its own domain (name and root), so they never see each other or
//! the other tests' servers. The tests that need a second user (chown, setpriv)
//! run only as root and say so otherwise.

use std::fs;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use crate::support::{assert_no_residue_in, bin, drive_bin, monitor_bin, serial, server};
use vibroplant_client::testing::{Resources, unique_prefix};
use vibroplant_client::{DOMAIN_ENV, DOMAIN_ROOT_ENV, Domain, effective_uid};

type TestResult = Result<(), Box<dyn core::error::Error>>;

/// `nobody` on Debian and most Linux distributions.
const OTHER_UID: u32 = 65534;

/// A domain of its own for one test, removed (root and `/dev/shm` files) on drop.
struct Scratch(Domain);

impl Scratch {
    fn new(tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let name = format!(
            "vpt{}-{tag}{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        let root = std::env::temp_dir().join(format!("vibroplant-domain-{name}"));
        Self(Domain::with(&name, root).expect("a valid test domain"))
    }

    /// `vibroplant ARGS` in this domain (by the env, as a deployment sets it).
    fn command(&self, args: &[&str]) -> Command {
        let mut command = Command::new(bin());
        command
            .args(args)
            .env(DOMAIN_ENV, self.0.name())
            .env(DOMAIN_ROOT_ENV, self.0.root());
        command
    }

    fn serve_briefly(&self) -> Output {
        self.command(&[
            "serve",
            "--prefix",
            &unique_prefix("domain"),
            "--set",
            "server.mode=fast",
            "--duration",
            "0.01",
        ])
        .output()
        .expect("run vibroplant serve")
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        for file in self.0.shm_files() {
            let _ = fs::remove_file(file);
        }
        let _ = fs::remove_dir_all(self.0.root());
    }
}

impl Scratch {
    /// `program ARGS` in this domain, killed after `limit` if it has not exited: a
    /// hang fails the test (the limit is generous; nothing here is timed).
    fn run_bounded(&self, program: &Path, args: &[&str], limit: Duration) -> Output {
        let mut child = Command::new(program)
            .args(args)
            .env(DOMAIN_ENV, self.0.name())
            .env(DOMAIN_ROOT_ENV, self.0.root())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        let start = Instant::now();
        while child.try_wait().expect("wait").is_none() {
            if start.elapsed() > limit {
                let _ = child.kill();
                let out = child.wait_with_output().expect("wait");
                panic!(
                    "{} {args:?} hung on the domain (killed after {limit:?}); stderr: {}",
                    program.display(),
                    stderr(&out)
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        child.wait_with_output().expect("output")
    }

    fn node_registry(&self) -> Vec<PathBuf> {
        self.0
            .shm_files()
            .into_iter()
            .filter(|p| p.to_string_lossy().ends_with(".global_mgmt"))
            .collect()
    }
}

/// Generous: every command below ends within a second or two when it works.
const HANG_LIMIT: Duration = Duration::from_secs(60);

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn root_text(domain: &Domain) -> String {
    domain.root().display().to_string()
}

fn chown(path: &Path, uid: u32) {
    std::os::unix::fs::chown(path, Some(uid), Some(uid)).expect("chown (needs root)");
}

fn is_root() -> bool {
    if effective_uid() != 0 {
        eprintln!("skipped: needs root to act as a second user");
        return false;
    }
    true
}

/// `path` is readable and writable by its owner only (0600); `context` leads a
/// failure's message.
#[track_caller]
fn assert_owner_only(path: &std::path::Path, context: &str) {
    let mode = fs::metadata(path).unwrap().mode();
    assert_eq!(
        mode & 0o777,
        0o600,
        "{context}{} mode {mode:o}",
        path.display()
    );
}

#[test]
fn a_fresh_domain_is_created_private_and_its_node_registry_is_tightened() {
    let scratch = Scratch::new("fresh");
    let out = scratch.serve_briefly();
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains(&format!("iceoryx2 domain \"{}\"", scratch.0.name())),
        "{err}"
    );
    assert!(err.contains("not writable by group or others"), "{err}");
    // iceoryx2 creates the registry mode 0666; the server's node creation set it
    // to 0600 (checked below) before the domain check could report it.
    let mode = fs::metadata(scratch.0.root()).unwrap().mode();
    assert_eq!(mode & 0o777, 0o700, "root mode {mode:o}");
    let registry: Vec<PathBuf> = scratch
        .0
        .shm_files()
        .into_iter()
        .filter(|p| p.to_string_lossy().ends_with(".global_mgmt"))
        .collect();
    assert_eq!(registry.len(), 1, "{registry:?}");
    assert_owner_only(&registry[0], "");
}

#[test]
fn a_world_writable_domain_root_is_refused_naming_the_path_and_the_fix() {
    let scratch = Scratch::new("open");
    fs::create_dir_all(scratch.0.root()).unwrap();
    fs::set_permissions(scratch.0.root(), fs::Permissions::from_mode(0o777)).unwrap();
    let out = scratch.serve_briefly();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("permission"), "{err}");
    assert!(
        err.contains(root_text(&scratch.0).trim_end_matches('/')),
        "{err}"
    );
    assert!(err.contains("writable by group and others"), "{err}");
    assert!(err.contains("chmod go-w"), "{err}");
    // Nothing was created in the refused domain.
    assert!(
        scratch.0.shm_files().is_empty(),
        "{:?}",
        scratch.0.shm_files()
    );
}

#[test]
fn a_domain_root_owned_by_another_user_is_refused() {
    if !is_root() {
        return;
    }
    let scratch = Scratch::new("squat");
    fs::create_dir_all(scratch.0.root()).unwrap();
    fs::set_permissions(scratch.0.root(), fs::Permissions::from_mode(0o700)).unwrap();
    chown(scratch.0.root(), OTHER_UID);
    let out = scratch.serve_briefly();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("permission"), "{err}");
    assert!(
        err.contains(&format!("belongs to uid {OTHER_UID}")),
        "{err}"
    );
    assert!(
        err.contains(root_text(&scratch.0).trim_end_matches('/')),
        "{err}"
    );
    assert!(err.contains("--domain"), "{err}");
}

#[test]
fn a_node_registry_planted_by_another_user_is_refused() {
    if !is_root() {
        return;
    }
    let scratch = Scratch::new("planted");
    let planted = Path::new("/dev/shm").join(format!(
        "{}node.0_10_0.global_mgmt",
        scratch.0.file_prefix()
    ));
    fs::write(&planted, [0u8; 64]).unwrap();
    fs::set_permissions(&planted, fs::Permissions::from_mode(0o666)).unwrap();
    chown(&planted, OTHER_UID);
    let out = scratch.serve_briefly();
    let err = stderr(&out);
    let _ = fs::remove_file(&planted);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("permission"), "{err}");
    assert!(err.contains(&planted.display().to_string()), "{err}");
    assert!(
        err.contains(&format!("belongs to uid {OTHER_UID}")),
        "{err}"
    );
}

/// Another user (`nobody`, through `setpriv`) neither sees nor drives the rig's
/// server: `vibroplant ctl` exits 2 with a message that says "permission" and names
/// the path, not "no server" or `InternalError`. The rig's own user still can.
#[test]
fn another_user_gets_a_permission_error_from_ctl_not_no_server() -> TestResult {
    if !is_root() {
        return Ok(());
    }
    if Command::new("setpriv").arg("--version").output().is_err() {
        eprintln!("skipped: no setpriv");
        return Ok(());
    }
    let _serial = serial();
    let scratch = Scratch::new("other");
    let server = server().domain(scratch.0.clone()).spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let resources = Resources::capture_in(&scratch.0, &prefix);
    let ctl = |as_other: bool| {
        let args = ["ctl", "--prefix", prefix.as_str(), "status"];
        let mut command = if as_other {
            let mut c = Command::new("setpriv");
            c.arg(format!("--reuid={OTHER_UID}"))
                .arg(format!("--regid={OTHER_UID}"))
                .arg("--clear-groups")
                .arg(bin())
                .args(args);
            c
        } else {
            let mut c = Command::new(bin());
            c.args(args);
            c
        };
        command
            .env(DOMAIN_ENV, scratch.0.name())
            .env(DOMAIN_ROOT_ENV, scratch.0.root())
            .output()
            .expect("run vibroplant ctl")
    };
    let own = ctl(false);
    assert!(own.status.success(), "{}", stderr(&own));
    let other = ctl(true);
    let err = stderr(&other);
    assert_eq!(other.status.code(), Some(2), "{err}");
    assert!(err.contains("permission"), "{err}");
    assert!(!err.contains("InternalError"), "{err}");
    assert!(err.contains(&format!("uid {OTHER_UID}")), "{err}");
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert_no_residue_in(&scratch.0, &resources, &[pid]);
    Ok(())
}

/// A controller-only host: the first process of the domain is a client
/// (`ctl`, the monitor, a drive), not the server. iceoryx2 creates the node
/// registry mode 0666; a client that leaves it so lets any local user truncate
/// it and hang every process of the domain. Each client leaves it 0600.
#[test]
fn a_client_that_creates_the_node_registry_leaves_it_0600() {
    let prefix = unique_prefix("registry");
    for (program, args) in [
        (bin(), vec!["ctl", "--prefix", &prefix, "status"]),
        (monitor_bin(), vec!["--once", "--prefix", &prefix]),
        (
            drive_bin(),
            vec!["sine", "--prefix", &prefix, "--duration", "0.1"],
        ),
    ] {
        let scratch = Scratch::new("client");
        let out = scratch.run_bounded(&program, &args, HANG_LIMIT);
        // No server: each exits 2 saying so; its node was created (and removed) first.
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        let registry = scratch.node_registry();
        assert_eq!(registry.len(), 1, "{args:?}: {registry:?}");
        assert_owner_only(&registry[0], &format!("{args:?}: "));
    }
}

/// A truncated (empty) node registry made `serve`, `ctl` and `vibroplant-drive`
/// wait in iceoryx2 for ever, deaf to SIGINT. Each now refuses it at once with
/// exit 2, naming the file and the fix.
#[test]
fn an_empty_node_registry_is_refused_by_every_process_instead_of_hanging() {
    let (scratch, prefix, path) = spoilt_node_registry("empty", |registry| {
        fs::File::create(registry).unwrap(); // truncates it, as the intruder did
    });
    assert_every_process_refuses(&scratch, &prefix, &["node registry", &format!("rm {path}")]);
}

/// A node registry planted at the registry's path (a squatted domain: here a page of
/// zeros, of this user) made iceoryx2 fail with a bare `UnableToGenerateUniqueNodeId`
/// (exit 1). Every process now says which file cannot be used and the fix, exit 2.
#[test]
fn a_planted_node_registry_is_named_with_the_fix_not_a_bare_iceoryx2_error() {
    let (scratch, prefix, path) = spoilt_node_registry("squatted", |registry| {
        fs::write(registry, [0u8; 4096]).unwrap();
    });
    assert_every_process_refuses(
        &scratch,
        &prefix,
        &["cannot be used", &format!("rm -rf {path}")],
    );
}

/// A scratch domain whose one node registry (made by a `ctl status` that finds no
/// server) `spoil` has changed; the prefix, and the registry's path.
fn spoilt_node_registry(name: &str, spoil: impl FnOnce(&Path)) -> (Scratch, String, String) {
    let scratch = Scratch::new(name);
    let prefix = unique_prefix(name);
    let out = scratch.run_bounded(&bin(), &["ctl", "--prefix", &prefix, "status"], HANG_LIMIT);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let registry = scratch.node_registry();
    assert_eq!(registry.len(), 1, "{registry:?}");
    spoil(&registry[0]);
    let path = registry[0].display().to_string();
    (scratch, prefix, path)
}

/// `ctl`, `serve`, `vibroplant-drive` and `vibroplant-monitor` on `prefix` each exit 2
/// with every one of `says` in their stderr.
fn assert_every_process_refuses(scratch: &Scratch, prefix: &str, says: &[&str]) {
    for (program, args) in [
        (bin(), vec!["ctl", "--prefix", prefix, "status"]),
        (
            bin(),
            vec![
                "serve",
                "--prefix",
                prefix,
                "--set",
                "server.mode=fast",
                "--duration",
                "0.01",
            ],
        ),
        (
            drive_bin(),
            vec!["sine", "--prefix", prefix, "--duration", "0.1"],
        ),
        (monitor_bin(), vec!["--once", "--prefix", prefix]),
    ] {
        let out = scratch.run_bounded(&program, &args, HANG_LIMIT);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        for said in says {
            assert!(err.contains(said), "{args:?}: {err}");
        }
    }
}
