//! Shared by the top-level tests: the programs, waits on the state stream, runs of
//! `vibroplant`, helper processes; with what every crate's tests share
//! ([`vibroplant_testkit`]: CSV files, one server test at a time, residue checks).

#![allow(dead_code)]

use std::ops::Deref;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};
use std::sync::MutexGuard;
use std::time::{Duration, Instant};

use vibroplant_client::testing::{
    Resources, ServerExit, TestServer, TestServerBuilder, TestServerError,
};
use vibroplant_client::{ClientError, ForceCommand, PlantClient, PlantState};
use vibroplant_schemas::ServiceNames;
pub use vibroplant_testkit::{
    ChildGuard, Csv, STATE_COLUMNS, assert_bit_identical, assert_gone, assert_no_residue,
    assert_no_residue_in, cli_bin, forces, serial,
};

/// The `vibroplant` binary of this build profile (built once per test process).
pub fn bin() -> PathBuf {
    cli_bin("vibroplant")
}

/// The `vibroplant-drive` binary of this build profile.
pub fn drive_bin() -> PathBuf {
    cli_bin("vibroplant-drive")
}

/// The `vibroplant-monitor` binary of this build profile.
pub fn monitor_bin() -> PathBuf {
    cli_bin("vibroplant-monitor")
}

/// Generous: waits that only end early when things work.
pub const PATIENCE: Duration = Duration::from_secs(20);

/// Waits for the first state that satisfies `done`, within [`PATIENCE`].
pub fn state_where(
    client: &mut PlantClient,
    mut done: impl FnMut(&PlantState) -> bool,
) -> Result<PlantState, ClientError> {
    let deadline = Instant::now() + PATIENCE;
    loop {
        let state = client.next_state(PATIENCE)?;
        if done(&state) {
            return Ok(state);
        }
        assert!(
            Instant::now() < deadline,
            "no such state within {PATIENCE:?}; last {state:?}"
        );
    }
}

/// Sends `command` on `prefix`'s force service from a second publisher of a peer
/// named `peer`, opened with iceoryx2's defaults as a peer of another build would.
/// The sample lives as long as its publisher: keep the returned value until the
/// server has taken it.
pub fn send_from_raw_peer(
    prefix: &str,
    peer: &str,
    command: ForceCommand,
) -> Result<impl Sized, Box<dyn core::error::Error>> {
    let node = vibroplant_client::testing::peer_node(peer)?;
    let service = node
        .service_builder(&ServiceNames::new(prefix).force.as_str().try_into()?)
        .publish_subscribe::<ForceCommand>()
        .open()?;
    let publisher = service.publisher_builder().create()?;
    publisher.send_copy(command)?;
    Ok((node, service, publisher))
}

/// A [`TestServerBuilder`] for the binary of [`bin`].
pub fn server() -> TestServerBuilder {
    vibroplant_client::testing::TestServer::builder().binary(bin())
}

/// A server for one test: [`serial`] held, the iceoryx2 resources of its prefix
/// captured (add the clients' with `resources.add_now()`). [`Served::stop`] ends it
/// and fails unless it exited 0 and left nothing behind. The server's methods are
/// the value's own.
pub struct Served {
    server: TestServer,
    pub resources: Resources,
    _serial: MutexGuard<'static, ()>,
}

impl Served {
    /// Starts `builder` once no other server test runs.
    pub fn start(builder: TestServerBuilder) -> Result<Self, TestServerError> {
        let serial = serial();
        let server = builder.spawn()?;
        let resources = Resources::capture(server.prefix());
        Ok(Self {
            server,
            resources,
            _serial: serial,
        })
    }

    /// A client that has received a state, its ports counted in `resources`.
    pub fn connected_client(&mut self) -> Result<PlantClient, ClientError> {
        let mut client = self.server.client()?;
        client.wait_state(PATIENCE)?;
        self.resources.add_now();
        Ok(client)
    }

    /// SIGTERM: fails unless the server exits 0 and no residue is left of it or of
    /// `helpers` (processes of the test that used its services); its exit.
    pub fn stop(self, helpers: &[u32]) -> Result<ServerExit, TestServerError> {
        let pid = self.server.pid();
        let exit = self.server.terminate()?;
        assert!(exit.status.success(), "{}", exit.stderr);
        let pids: Vec<u32> = [pid].iter().chain(helpers).copied().collect();
        assert_no_residue(&self.resources, &pids);
        Ok(exit)
    }
}

impl Deref for Served {
    type Target = TestServer;

    fn deref(&self) -> &TestServer {
        &self.server
    }
}

/// The server exited 0 and its log has `text`.
#[track_caller]
pub fn assert_exit_logs(exit: &ServerExit, text: &str) {
    assert!(exit.status.success(), "{}", exit.stderr);
    assert!(
        exit.stderr.contains(text),
        "the server did not log `{text}`:\n{}",
        exit.stderr
    );
}

/// `simulate --force-from` of a recording (with its `.meta.toml`) equals the
/// recording bit for bit: a row per tick from 0, every state column and the force
/// of every row. The number of rows.
pub fn assert_replays_bit_identically(exit: &ServerExit) -> usize {
    let record_path = exit.record_path.as_deref().expect("recorded");
    let record = Csv::read(record_path);
    let replay_path = exit.work_dir().join("replay.csv");
    run_ok(&[
        "simulate",
        "--force-from",
        record_path.to_str().expect("path"),
        "--csv",
        replay_path.to_str().expect("path"),
    ]);
    for k in 0..record.rows.len() {
        assert_eq!(record.u64(k, "tick"), k as u64, "the recording has no gaps");
    }
    assert_bit_identical(record_path, &replay_path);
    record.rows.len()
}

/// `simulate` of an external-force plant of the default config from the forces
/// in `forces` (a `tick,force_n` CSV, or a recording), its states to `csv`; it must
/// succeed.
pub fn simulate_force_from(forces: &std::path::Path, csv: &std::path::Path) {
    run_ok(&[
        "simulate",
        "--set",
        "excitation.source=external",
        "--assume-defaults",
        "--force-from",
        forces.to_str().expect("path"),
        "--csv",
        csv.to_str().expect("path"),
    ]);
}

/// Runs the binary to completion.
pub fn run(args: &[&str]) -> Output {
    Command::new(bin())
        .args(args)
        .output()
        .expect("run vibroplant")
}

/// Runs the binary and fails with its stderr unless it exits 0.
pub fn run_ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "vibroplant {args:?} failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Env variable that runs a test executable as a child helper process.
pub const CHILD_ENV: &str = "VIBROPLANT_TEST_CHILD";

/// Starts this test executable running only `test` (a test that checks
/// [`CHILD_ENV`] and acts as a helper process, named with its module:
/// `serve::child_force_publisher`), with `CHILD_ENV=value`; killed on drop.
pub fn spawn_child(test: &str, value: &str) -> ChildGuard {
    vibroplant_testkit::spawn_self(test, CHILD_ENV, value)
}

/// The value of [`CHILD_ENV`] if this process is a child helper.
pub fn child_role() -> Option<String> {
    std::env::var(CHILD_ENV).ok()
}
/// Values every numeric config key is tried at: zero, negatives, the ends of `f64`,
/// subnormals, NaN (TOML's `nan`, and `NaN`, a word), infinities and the `i64`/`u64`
/// extremes.
pub const HOSTILE_VALUES: [&str; 18] = [
    "0",
    "-0.0",
    "-1",
    "1",
    "1e-308",
    "-1e-308",
    "1e308",
    "-1e308",
    "5e-324",
    "-5e-324",
    "nan",
    "inf",
    "-inf",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551615",
    "4294967297",
    "NaN",
];

/// How long [`run_bounded`] lets a run take before it kills it and fails: generous,
/// since what it catches is a hang, not a slow machine.
pub const HANG_LIMIT: Duration = Duration::from_secs(120);

/// Runs the binary with `args` to its end; kills it and fails after [`HANG_LIMIT`].
pub fn run_bounded(args: &[String]) -> Output {
    use std::io::Read;
    let mut child = Command::new(bin())
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run vibroplant");
    // Both pipes drain on threads, so a chatty child never blocks on a full pipe.
    let drain = |mut pipe: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            let _ = pipe.read_to_end(&mut buf);
            buf
        })
    };
    let stdout = drain(Box::new(child.stdout.take().expect("piped")));
    let stderr = drain(Box::new(child.stderr.take().expect("piped")));
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait for vibroplant") {
            break status;
        }
        if started.elapsed() > HANG_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{args:?}: still running after {HANG_LIMIT:?}: killed (a hang)");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    Output {
        status,
        stdout: stdout.join().expect("stdout"),
        stderr: stderr.join().expect("stderr"),
    }
}
