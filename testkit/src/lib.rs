//! What the workspace's integration tests and benches share (a dev-dependency, never
//! published): the programs of this build profile, CSV files, one real-time server at
//! a time, iceoryx2 residue checks, helper processes and a deterministic force
//! sequence.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard, Once};
use std::time::{Duration, Instant};

use vibroplant_client::testing::{Resources, nodes_of_process_in, remove_stale_resources_in};
use vibroplant_client::{ClientError, Domain, GoneReason};

/// `target/<profile>/<name>`: a program of `vibroplant-cli` (`vibroplant`,
/// `vibroplant-drive`, `vibroplant-monitor`) in the build profile of this test or
/// bench executable, brought up to date once per process.
///
/// Cargo builds another package's binaries for no test, so the first call runs
/// `cargo build --workspace --bin vibroplant --bin vibroplant-drive --bin
/// vibroplant-monitor --example=serve_peer` (`--release` in a release profile). The
/// whole workspace and an example: cargo then resolves features as for `cargo test
/// --workspace` (every member, dev-dependencies included), so the programs share
/// every dependency build with the tests and only their own crate is compiled. A
/// narrower `cargo build -p vibroplant-cli` resolves other features (zenoh's and the
/// dev-dependencies' drop out) and builds every dependency, iceoryx2 included, again.
pub fn cli_bin(name: &str) -> PathBuf {
    static BUILT: Once = Once::new();
    let dir = profile_dir();
    BUILT.call_once(|| {
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(BUILD_BINS).arg("-q");
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        assert!(
            cmd.status().expect("run cargo").success(),
            "building the programs of vibroplant-cli failed: {BUILD_BINS:?}"
        );
    });
    dir.join(name)
}

/// What [`cli_bin`] runs (and `python/ci.sh`, with the bridge): the programs, and an
/// example, which brings the dev-dependencies into the feature resolution.
const BUILD_BINS: [&str; 9] = [
    "build",
    "--workspace",
    "--bin",
    "vibroplant",
    "--bin",
    "vibroplant-drive",
    "--bin",
    "vibroplant-monitor",
    "--example=serve_peer",
];

/// `target/<profile>/`, from this executable's `target/<profile>/deps/<name>`.
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<executable>")
        .to_path_buf()
}

/// One real-time server at a time: each spins on a CPU for part of every tick, and
/// the machine may have only two. Hold the guard for the test.
pub fn serial() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Fails if anything captured in `resources` (the prefix's services, and every node
/// and port that used them) is still in `/dev/shm` or the iceoryx2 root of `domain`,
/// or if a process of `pids` still has a node there. Removes the stale nodes of
/// `pids` first: processes the test killed on purpose, whose resources the next
/// server or client would otherwise clean.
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

/// [`assert_no_residue_in`] the domain of this process (`VIBROPLANT_DOMAIN`).
pub fn assert_no_residue(resources: &Resources, pids: &[u32]) {
    assert_no_residue_in(&Domain::from_env().unwrap_or_default(), resources, pids);
}

/// One CSV file (a recording, a `simulate --csv` output): its header and rows of
/// fields. Reading fails on a cut last line or a row of another width.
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
        self.f64(row, name).to_bits()
    }

    pub fn f64(&self, row: usize, name: &str) -> f64 {
        let text = &self.rows[row][self.column(name)];
        text.parse()
            .unwrap_or_else(|e| panic!("row {row} {name} = {text:?}: {e}"))
    }

    pub fn u64(&self, row: usize, name: &str) -> u64 {
        let text = &self.rows[row][self.column(name)];
        text.parse()
            .unwrap_or_else(|e| panic!("row {row} {name} = {text:?}: {e}"))
    }
}

/// The state columns shared by `simulate --csv` and `serve --record`.
pub const STATE_COLUMNS: [&str; 6] = ["x1_m", "x2_m", "x3_m", "v1_m_s", "v2_m_s", "v3_m_s"];

/// Fails unless `replayed` has the rows of `recorded`, tick for tick, with the same
/// bits in every state column and the force.
pub fn assert_bit_identical(recorded: &Path, replayed: &Path) {
    let (a, b) = (Csv::read(recorded), Csv::read(replayed));
    assert_eq!(a.rows.len(), b.rows.len(), "row counts");
    for k in 0..a.rows.len() {
        assert_eq!(a.u64(k, "tick"), b.u64(k, "tick"));
        for c in STATE_COLUMNS.iter().chain(&["force_n"]) {
            assert_eq!(a.bits(k, c), b.bits(k, c), "row {k} {c}");
        }
    }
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

/// A free TCP port on 127.0.0.1 (free when asked; the caller binds it next).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("bind 127.0.0.1:0")
        .port()
}

/// A child process, killed (SIGKILL) and reaped on drop, so a failing test leaves no
/// helper behind.
#[derive(Debug)]
pub struct ChildGuard(pub Child);

impl ChildGuard {
    /// SIGKILL and reap; returns the pid.
    pub fn kill(&mut self) -> u32 {
        let _ = self.0.kill();
        let _ = self.0.wait();
        self.0.id()
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Starts this test executable running only `test` (a test that reads `env` and
/// acts as a helper process, returning at once without it), with `env=value`.
pub fn spawn_self(test: &str, env: &str, value: &str) -> ChildGuard {
    let child = Command::new(std::env::current_exe().expect("current exe"))
        .args(["--exact", test, "--nocapture", "--test-threads=1"])
        .env(env, value)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("spawn {test}: {e}"));
    ChildGuard(child)
}

/// Asserts that `err` is [`ClientError::ServerGone`] for one of `reasons`.
#[track_caller]
pub fn assert_gone(err: &ClientError, reasons: &[GoneReason]) {
    assert!(
        matches!(err, ClientError::ServerGone { reason, .. } if reasons.contains(reason)),
        "{err:?}"
    );
}
