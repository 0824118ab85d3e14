//! Shared by the top-level tests that run the real server: the binary, one
//! server test at a time, residue checks, CSV reading, child processes.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard, Once};
use std::time::{Duration, Instant};

use vibroplant_client::testing::{
    Resources, TestServerBuilder, nodes_of_process_in, remove_stale_resources_in,
};
use vibroplant_client::{ClientError, Domain, PlantClient, PlantState};

/// The `vibroplant` binary of this build profile, built on demand: it belongs
/// to the `vibroplant-cli` package, which cargo does not build for the
/// tests of this package (`cargo build --workspace --bins` beforehand makes
/// this a no-op).
pub fn bin() -> PathBuf {
    static BUILT: Once = Once::new();
    built_bin(&BUILT, "vibroplant-cli", "vibroplant")
}

/// The `vibroplant-drive` binary of this build profile, built on demand like
/// [`bin`] (it belongs to `vibroplant-cli`).
pub fn drive_bin() -> PathBuf {
    static BUILT: Once = Once::new();
    built_bin(&BUILT, "vibroplant-cli", "vibroplant-drive")
}

/// The `vibroplant-monitor` binary of this build profile, built on demand like
/// [`bin`] (it belongs to `vibroplant-cli`).
pub fn monitor_bin() -> PathBuf {
    static BUILT: Once = Once::new();
    built_bin(&BUILT, "vibroplant-cli", "vibroplant-monitor")
}

/// `target/<profile>/<name>`, built once per test process with
/// `cargo build -p <package> --bin <name>` of the same profile.
fn built_bin(once: &Once, package: &str, name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>")
        .to_path_buf();
    once.call_once(|| {
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(["build", "-q", "-p", package, "--bin", name]);
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        assert!(
            cmd.status().expect("run cargo").success(),
            "building {name} failed"
        );
    });
    dir.join(name)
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

/// A [`TestServerBuilder`] for the binary of [`bin`].
pub fn server() -> TestServerBuilder {
    vibroplant_client::testing::TestServer::builder().binary(bin())
}

/// Server tests run one at a time: each real-time server spins on a CPU for
/// part of every tick, and this machine may have only two.
pub fn serial() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Fails if anything captured in `resources` (the prefix's services, and
/// every node and port that used them) is still in `/dev/shm` or the
/// iceoryx2 root, or if a process of `pids` still has a node. Removes the
/// stale nodes of `pids` first: processes the test killed on purpose, whose
/// resources the next server or client would otherwise clean.
pub fn assert_no_residue(resources: &Resources, pids: &[u32]) {
    assert_no_residue_in(&Domain::from_env().unwrap_or_default(), resources, pids);
}

/// [`assert_no_residue`] for processes of `domain` (`resources` captured in it).
pub fn assert_no_residue_in(domain: &Domain, resources: &Resources, pids: &[u32]) {
    // A process that just exited may still be releasing; give it a moment.
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        // On every look: a removal that raced with another process's cleanup (the
        // next server's, a client's) is retried instead of failing the test.
        for &pid in pids {
            remove_stale_resources_in(domain, pid);
        }
        let left = resources.left();
        let nodes: Vec<String> = pids
            .iter()
            .flat_map(|&p| nodes_of_process_in(domain, p))
            .collect();
        if left.is_empty() && nodes.is_empty() {
            return;
        }
        if Instant::now() >= deadline {
            panic!("iceoryx2 residue: {left:#?}; nodes of {pids:?}: {nodes:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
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

/// One CSV file: its header and rows of fields.
#[derive(Debug, Clone)]
pub struct Csv {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Csv {
    pub fn read(path: &Path) -> Self {
        let text =
            std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            text.ends_with('\n'),
            "{}: last line incomplete",
            path.display()
        );
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .expect("header")
            .split(',')
            .map(str::to_owned)
            .collect();
        let rows: Vec<Vec<String>> = lines
            .map(|l| l.split(',').map(str::to_owned).collect())
            .collect();
        for (i, row) in rows.iter().enumerate() {
            assert_eq!(
                row.len(),
                header.len(),
                "{}: row {i} {row:?}",
                path.display()
            );
        }
        Self { header, rows }
    }

    pub fn column(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    /// The bits of `f64` column `name` in row `row`.
    pub fn bits(&self, row: usize, name: &str) -> u64 {
        let text = &self.rows[row][self.column(name)];
        text.parse::<f64>()
            .unwrap_or_else(|e| panic!("row {row} {name} = {text:?}: {e}"))
            .to_bits()
    }

    pub fn u64(&self, row: usize, name: &str) -> u64 {
        self.rows[row][self.column(name)].parse().expect("integer")
    }
}

/// The state columns shared by `simulate --csv` and `serve --record`.
pub const STATE_COLUMNS: [&str; 6] = ["x1_m", "x2_m", "x3_m", "v1_m_s", "v2_m_s", "v3_m_s"];

/// Env variable that runs a test executable as a child helper process.
pub const CHILD_ENV: &str = "VIBROPLANT_TEST_CHILD";

/// Starts this test executable running only `test` (a test that checks
/// [`CHILD_ENV`] and acts as a helper process), with `CHILD_ENV=value`.
pub fn spawn_child(test: &str, value: &str) -> Child {
    Command::new(std::env::current_exe().expect("current exe"))
        .args(["--exact", test, "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, value)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn child")
}

/// The value of [`CHILD_ENV`] if this process is a child helper.
pub fn child_role() -> Option<String> {
    std::env::var(CHILD_ENV).ok()
}

/// A deterministic sequence of forces in ±`amplitude_n` N, new every tick.
pub fn forces(n: usize, amplitude_n: f64) -> Vec<f64> {
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    (0..n)
        .map(|_| {
            x = x
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * amplitude_n
        })
        .collect()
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
