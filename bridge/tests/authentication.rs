//! Who can reach a plant through `vibroplant-bridge expose`: the holders of the rig's
//! credentials (`vibroplant-bridge credentials`), and nobody else — not another local
//! user on loopback either. As root (the tests run as root; otherwise they say they
//! are skipped), the other user is `nobody`, through `setpriv`.
//!
//! No test asserts a time: they assert exit codes, messages and counts.

mod support;

use std::fs;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use support::{
    Csv, PATIENCE, Proc, RemoteDomain, assert_no_residue, bridge_bin, drive_bin, free_port,
    read_json, serial, server_bin,
};
use vibroplant_client::testing::{Resources, TestServer, unique_prefix};

type TestResult = Result<(), Box<dyn core::error::Error>>;

/// `nobody` on Debian and most Linux distributions.
const OTHER_UID: u32 = 65534;

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Whether this test can act as a second user.
fn can_be_another_user() -> bool {
    // SAFETY: geteuid(2) has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root to act as a second user");
        return false;
    }
    if Command::new("setpriv").arg("--version").output().is_err() {
        eprintln!("skipped: no setpriv");
        return false;
    }
    true
}

/// `vibroplant-bridge ARGS` as `nobody`, in an iceoryx2 domain of its own (root `home`).
fn as_nobody(home: &Path, domain: &str, args: &[&str]) -> Output {
    Command::new("setpriv")
        .arg(format!("--reuid={OTHER_UID}"))
        .arg(format!("--regid={OTHER_UID}"))
        .arg("--clear-groups")
        .arg(bridge_bin())
        .args(args)
        .env("XDG_CONFIG_HOME", home.join("config"))
        .env(vibroplant_client::DOMAIN_ENV, domain)
        .env(
            vibroplant_client::DOMAIN_ROOT_ENV,
            format!("{}/", home.join("iceoryx2").display()),
        )
        .current_dir(home)
        .output()
        .expect("run vibroplant-bridge as nobody")
}

/// `command` (`vibroplant-bridge` `args`, the side first) as the rig's user, its
/// credentials in the default file under `config` (`XDG_CONFIG_HOME`), once it is up.
fn rigs_bridge(mut command: Command, args: [&str; 5], stats: &Path, config: &Path) -> Proc {
    command
        .args(args)
        .arg("--stats-json")
        .arg(stats)
        .env("XDG_CONFIG_HOME", config);
    let mut proc = Proc::spawn(args[0], command);
    proc.wait_for_stderr("Ctrl-C to stop");
    proc
}

/// A directory of `nobody`'s, removed with its iceoryx2 files on drop.
struct NobodysHome {
    dir: PathBuf,
    domain: String,
}

impl NobodysHome {
    fn new() -> Self {
        let domain = format!("vpnobody{}", std::process::id());
        let dir = std::env::temp_dir().join(format!("vibroplant-{domain}"));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir(&dir).expect("nobody's dir");
        fs::set_permissions(&dir, fs::Permissions::from_mode(0o700)).expect("chmod");
        std::os::unix::fs::chown(&dir, Some(OTHER_UID), Some(OTHER_UID)).expect("chown");
        Self { dir, domain }
    }
}

impl Drop for NobodysHome {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.dir);
        let prefix = format!("iox2_{}_", self.domain);
        for entry in fs::read_dir("/dev/shm").into_iter().flatten().flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = fs::remove_file(entry.path());
            }
        }
    }
}

/// The finding: a lockstep server behind an expose bridge started the default way
/// (`tcp/` on loopback, the rig's credentials in their default file). `nobody` tries
/// what a local user could do with a plain zenoh session before — and gets no
/// session at all: with no credentials (a plain session, `--insecure-listener`), with
/// the rig's credentials file (unreadable to it) and with credentials of its own.
/// The server has run no tick and answered no control request when the rig's own
/// attach (same user, default credentials) then drives it from tick 0.
#[test]
fn another_local_user_gets_nothing_through_a_default_expose_and_the_rigs_attach_drives_it()
-> TestResult {
    if !can_be_another_user() {
        return Ok(());
    }
    let _serial = serial();
    let prefix = unique_prefix("bridge-nobody");
    let remote = RemoteDomain::new();
    // The rig's user makes its credentials once, in the default file.
    let config = remote.dir.join("config");
    let made = Command::new(bridge_bin())
        .arg("credentials")
        .env("XDG_CONFIG_HOME", &config)
        .output()?;
    assert!(made.status.success(), "{}", stderr(&made));
    let credentials = config.join("vibroplant/bridge/credentials");
    assert!(
        String::from_utf8_lossy(&made.stdout).contains(&credentials.display().to_string()),
        "credentials names its file: {}",
        String::from_utf8_lossy(&made.stdout)
    );
    assert_eq!(fs::metadata(&credentials)?.mode() & 0o777, 0o600);
    let dir = credentials.parent().ok_or("its directory")?;
    assert_eq!(fs::metadata(dir)?.mode() & 0o777, 0o700);

    let server = TestServer::builder()
        .binary(server_bin())
        .prefix(&prefix)
        .set("excitation.source", "external")
        .record()
        .spawn()?;
    let mut resources = Resources::capture(&prefix);
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let expose_stats = remote.dir.join("expose.json");
    let mut exposer = rigs_bridge(
        Command::new(bridge_bin()),
        ["expose", "--prefix", &prefix, "--listen", &endpoint],
        &expose_stats,
        &config,
    );
    assert!(
        exposer.stderr().contains("peers authenticated"),
        "{}",
        exposer.stderr()
    );
    resources.add_now();

    let home = NobodysHome::new();
    let nobody = |args: &[&str]| as_nobody(&home.dir, &home.domain, args);
    let timeout = ["--connect-timeout-ms", "2000"];
    // 1. The finding's plain zenoh session (as attach makes it with --insecure-listener).
    let plain = nobody(
        &[
            &[
                "attach",
                "--prefix",
                &prefix,
                "--insecure-listener",
                "--connect",
                &endpoint,
            ][..],
            &timeout,
        ]
        .concat(),
    );
    // 2. The rig's credentials: not readable by nobody.
    let rigs = credentials.to_string_lossy().into_owned();
    let borrowed = nobody(
        &[
            &[
                "attach",
                "--prefix",
                &prefix,
                "--connect",
                &endpoint,
                "--credentials",
                &rigs,
            ][..],
            &timeout,
        ]
        .concat(),
    );
    // 3. Credentials of its own (it can make them: the command is anyone's).
    let own = nobody(&["credentials"]);
    assert!(
        own.status.success(),
        "nobody's credentials: {}",
        stderr(&own)
    );
    let forged = nobody(
        &[
            &["attach", "--prefix", &prefix, "--connect", &endpoint][..],
            &timeout,
        ]
        .concat(),
    );
    for (what, out) in [
        ("a plain session", &plain),
        ("the rig's credentials", &borrowed),
        ("its own credentials", &forged),
    ] {
        let err = stderr(out);
        eprintln!(
            "nobody with {what}: exit {:?}: {}",
            out.status.code(),
            err.trim()
        );
        assert_eq!(out.status.code(), Some(2), "nobody with {what}: {err}");
        assert!(
            !err.contains("Ctrl-C to stop"),
            "nobody with {what} connected: {err}"
        );
    }
    for (what, out) in [
        ("a plain session", &plain),
        ("its own credentials", &forged),
    ] {
        let err = stderr(out);
        assert!(
            err.contains("cannot reach an expose bridge")
                || err.contains("no `vibroplant-bridge expose`"),
            "nobody with {what}: {err}"
        );
    }
    let err = stderr(&borrowed);
    assert!(
        err.contains("permission") && err.contains(&format!("uid {OTHER_UID}")),
        "{err}"
    );
    assert!(exposer.is_running(), "{}", exposer.stderr());

    // The rig's own attach (default credentials) drives the server from tick 0: it
    // stepped no tick for nobody.
    let attach_stats = remote.dir.join("attach.json");
    let mut attacher = rigs_bridge(
        remote.command(&bridge_bin()),
        ["attach", "--prefix", &prefix, "--connect", &endpoint],
        &attach_stats,
        &config,
    );
    let mut controller = {
        let mut command = remote.command(&drive_bin());
        command
            .args(["sine", "--lockstep", "--duration", "0.01"])
            .args(["--prefix", &prefix, "--quiet", "--json"]);
        Proc::spawn("drive", command)
    };
    let status = controller.wait_within(PATIENCE);
    assert!(status.success(), "drive: {status}\n{}", controller.stderr());
    let summary: serde_json::Value = serde_json::from_str(controller.stdout().trim())?;
    assert_eq!(summary["first_tick"], 0, "{summary}");
    let commands = summary["commands"].as_u64().ok_or("commands")?;
    assert!(commands >= 100, "{summary}");

    assert!(attacher.terminate().success(), "{}", attacher.stderr());
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    let (exposed, attached) = (read_json(&expose_stats), read_json(&attach_stats));
    // Every command expose forwarded was the rig's; no control request reached it.
    assert_eq!(exposed["forces"], commands, "{exposed}");
    assert_eq!(attached["forces"], commands, "{attached}");
    assert_eq!(exposed["control_requests"], 0, "{exposed}");
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    let recorded = Csv::read(exit.record_path.as_deref().ok_or("recorded")?);
    assert_eq!(
        recorded.rows.len() as u64,
        commands,
        "the server stepped one tick per command of the rig's drive"
    );
    assert_no_residue(&resources, &[]);
    Ok(())
}

/// Expose refuses to start without authentication (exit 2, naming the fix): no
/// credentials, on loopback too, without `--insecure-listener`. With the flag it
/// starts and its banner says so.
#[test]
fn expose_without_credentials_refuses_unless_insecure_listener() -> TestResult {
    let _serial = serial();
    let remote = RemoteDomain::new();
    let prefix = unique_prefix("bridge-refuse");
    let port = free_port();
    let plain = format!("tcp/127.0.0.1:{port}");
    let no_credentials = Command::new(bridge_bin())
        .args(["expose", "--prefix", &prefix, "--listen", &plain])
        .env("XDG_CONFIG_HOME", remote.dir.join("empty"))
        .output()?;
    let err = stderr(&no_credentials);
    assert_eq!(no_credentials.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no bridge credentials")
            && err.contains("`vibroplant-bridge credentials`")
            && err.contains("--insecure-listener"),
        "{err}"
    );

    let server = TestServer::builder()
        .binary(server_bin())
        .prefix(&prefix)
        .spawn()?;
    let mut resources = Resources::capture(&prefix);
    let mut command = Command::new(bridge_bin());
    command
        .args([
            "expose",
            "--prefix",
            &prefix,
            "--insecure-listener",
            "--listen",
            &plain,
        ])
        .env("XDG_CONFIG_HOME", remote.dir.join("empty"));
    let mut exposer = Proc::spawn("expose", command);
    exposer.wait_for_stderr("Ctrl-C to stop");
    resources.add_now();
    assert!(
        exposer.stderr().contains(&format!(
            "UNAUTHENTICATED listener {plain} (--insecure-listener): anyone who reaches it can \
             read the states and drive the plant"
        )),
        "{}",
        exposer.stderr()
    );
    assert!(exposer.terminate().success(), "{}", exposer.stderr());
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert_no_residue(&resources, &[]);
    Ok(())
}
