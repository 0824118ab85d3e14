//! Lockstep round trips across the zenoh bridge, with zenoh's own floor, in
//! one run:
//!
//! ```sh
//! cargo bench -p vibroplant-bridge            # 20000 round trips per row
//! cargo bench -p vibroplant-bridge -- --quick # 2000
//! ```
//!
//! | row | path |
//! |---|---|
//! | `zenoh ping-pong` | 40 bytes put → a pong process's callback puts them back (two sessions, TCP 127.0.0.1), polled: the floor |
//! | `local lockstep` | `vibroplant-drive sine --lockstep --wait spin` on the plant host: iceoryx2 only, no bridge |
//! | `bridged lockstep` | the same drive on a second iceoryx2 domain, through `attach` → zenoh → `expose` → server and back |
//! | `zenoh controller` | [`ZenohPlant`] (zenoh only, polling) → `expose` → server and back |
//!
//! Round trip = command sent → state of its tick received, by the
//! controller's clock. The bench is its own pong process (re-executed with
//! `VIBROPLANT_BENCH_PONG=<port>`).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use vibroplant_bridge::session::{self, SessionOptions};
use vibroplant_bridge::zenoh_plant::ZenohPlant;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

const PONG_ENV: &str = "VIBROPLANT_BENCH_PONG";
static COUNTER: AtomicU64 = AtomicU64::new(0);

fn main() {
    if let Ok(port) = std::env::var(PONG_ENV) {
        pong(&port);
        return;
    }
    let quick = std::env::args().any(|a| a == "--quick");
    let rounds: usize = if quick { 2_000 } else { 20_000 };
    let bins = Bins::build();
    println!(
        "vibroplant-bridge bench: {rounds} lockstep round trips per row (round trip = command sent → its state received)"
    );

    let raw = ping_pong(rounds);
    let local = lockstep_drive(&bins, rounds, false);
    let bridged = lockstep_drive(&bins, rounds, true);
    let zenoh_only = zenoh_controller(&bins, rounds);

    println!();
    println!("| path | p50 µs | p99 µs | p50 / zenoh ping-pong p50 |");
    println!("|---|---:|---:|---:|");
    for (name, (p50, p99)) in [
        ("zenoh ping-pong (floor)", raw),
        ("local lockstep (iceoryx2, no bridge)", local),
        ("bridged lockstep (attach + expose)", bridged),
        ("zenoh controller (expose only)", zenoh_only),
    ] {
        println!(
            "| {name} | {:.1} | {:.1} | {:.2}× |",
            p50 / 1e3,
            p99 / 1e3,
            p50 / raw.0
        );
    }
    let ratio = bridged.0 / raw.0;
    println!();
    println!(
        "bridged / raw p50 = {ratio:.2}× (goal ≤ 1.3×: {})",
        if ratio <= 1.3 { "met" } else { "missed" }
    );
}

/// p50 and p99 of `values`, ns.
fn percentiles(values: &mut [f64]) -> (f64, f64) {
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

fn ping_pong(rounds: usize) -> (f64, f64) {
    let port = free_port();
    let exe = std::env::current_exe().expect("current exe");
    let mut pong = Proc::spawn(Command::new(exe).env(PONG_ENV, port.to_string()));
    let options = SessionOptions {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        ..SessionOptions::default()
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    let session = loop {
        match session::open(&options, "client") {
            Ok(session) => break session,
            Err(e) if Instant::now() < deadline => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => panic!("pong not reachable: {e}"),
        }
    };
    let (tx, rx) = crossbeam_channel::bounded::<()>(16);
    let _sub = session
        .declare_subscriber("vibroplant-bench/pong")
        .callback(move |_| {
            let _ = tx.try_send(());
        })
        .wait()
        .expect("subscriber");
    let ping = session
        .declare_publisher("vibroplant-bench/ping")
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .expect("publisher");
    let payload = vec![0_u8; 40];
    // Until the pong side's subscriber is matched, pings are lost: warm up.
    loop {
        ping.put(payload.clone()).wait().expect("put");
        if rx.recv_timeout(Duration::from_millis(100)).is_ok() {
            break;
        }
    }
    while rx.try_recv().is_ok() {}
    let mut rtt = Vec::with_capacity(rounds);
    for _ in 0..rounds + rounds / 10 {
        let start = Instant::now();
        ping.put(payload.clone()).wait().expect("put");
        // Polled, as the controllers of the other rows poll (`--wait spin`).
        while rx.try_recv().is_err() {
            assert!(start.elapsed() < Duration::from_secs(5), "no pong");
            core::hint::spin_loop();
        }
        rtt.push(start.elapsed().as_nanos() as f64);
    }
    let _ = session.close().wait();
    pong.stop();
    percentiles(&mut rtt[rounds / 10..])
}

/// The pong process: every ping back at once, from zenoh's callback.
fn pong(port: &str) {
    let options = SessionOptions {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..SessionOptions::default()
    };
    let session = session::open(&options, "peer").expect("pong session");
    let publisher = session
        .declare_publisher("vibroplant-bench/pong")
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .expect("publisher");
    let _sub = session
        .declare_subscriber("vibroplant-bench/ping")
        .callback(move |sample| {
            let _ = publisher.put(sample.payload().clone()).wait();
        })
        .wait()
        .expect("subscriber");
    // Until the parent kills it.
    loop {
        std::thread::sleep(Duration::from_secs(1));
    }
}

/// A lockstep server and its expose bridge on a fresh prefix.
struct Plant {
    prefix: String,
    port: u16,
    _server: Proc,
    _expose: Option<Proc>,
}

impl Plant {
    fn start(bins: &Bins, expose: bool) -> Self {
        let prefix = format!(
            "vibroplant-bench/bridge-{}-{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        );
        let mut server = Proc::spawn(Command::new(&bins.server).args([
            "serve",
            "--prefix",
            &prefix,
            "--set",
            "server.mode=lockstep",
            "--set",
            "excitation.source=external",
        ]));
        server.wait_for_stderr("Ctrl-C to stop");
        let port = free_port();
        let expose = expose.then(|| {
            let mut proc = Proc::spawn(Command::new(&bins.bridge).args([
                "expose",
                "--quiet",
                "--prefix",
                &prefix,
                "--listen",
                &format!("tcp/127.0.0.1:{port}"),
            ]));
            proc.wait_for_stderr("Ctrl-C to stop");
            proc
        });
        Self {
            prefix,
            port,
            _server: server,
            _expose: expose,
        }
    }
}

fn lockstep_drive(bins: &Bins, rounds: usize, bridged: bool) -> (f64, f64) {
    let plant = Plant::start(bins, bridged);
    let remote = bridged.then(RemoteDomain::new);
    let _attach = remote.as_ref().map(|remote| {
        let mut command = Command::new(&bins.bridge);
        remote.env(&mut command).args([
            "attach",
            "--quiet",
            "--prefix",
            &plant.prefix,
            "--connect",
            &format!("tcp/127.0.0.1:{}", plant.port),
        ]);
        let mut proc = Proc::spawn(&mut command);
        proc.wait_for_stderr("Ctrl-C to stop");
        proc
    });
    let duration_s = rounds as f64 * 1e-4;
    let mut command = Command::new(&bins.drive);
    if let Some(remote) = &remote {
        remote.env(&mut command);
    }
    let out = command
        .args([
            "sine",
            "--lockstep",
            "--wait",
            "spin",
            "--quiet",
            "--json",
            "--prefix",
        ])
        .arg(&plant.prefix)
        .arg("--duration")
        .arg(duration_s.to_string())
        .output()
        .expect("run vibroplant-drive");
    assert!(
        out.status.success(),
        "drive: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("drive --json summary");
    let latency = &summary["latency"];
    let get = |k: &str| latency[k].as_f64().expect("latency field");
    (get("p50_ns"), get("p99_ns"))
}

fn zenoh_controller(bins: &Bins, rounds: usize) -> (f64, f64) {
    let plant = Plant::start(bins, true);
    let mut client = ZenohPlant::connect(&plant.prefix, &[format!("tcp/127.0.0.1:{}", plant.port)])
        .expect("zenoh controller");
    client.set_spin(true);
    // Until the expose side matched our publisher, commands may be lost:
    // resend tick 0 until its state comes back.
    loop {
        client.send_force_for_tick(0, 0.0).expect("send");
        if client.state_of_tick(0, Duration::from_millis(200)).is_ok() {
            break;
        }
    }
    let mut rtt = Vec::with_capacity(rounds);
    for tick in 1..=(rounds + rounds / 10) as u64 {
        let start = Instant::now();
        client
            .send_force_for_tick(tick, (tick as f64 * 0.0314).sin() * 480.0)
            .expect("send");
        client
            .state_of_tick(tick, Duration::from_secs(5))
            .expect("state");
        rtt.push(start.elapsed().as_nanos() as f64);
    }
    client.close();
    percentiles(&mut rtt[rounds / 10..])
}

/// The binaries of this profile.
struct Bins {
    server: PathBuf,
    drive: PathBuf,
    bridge: PathBuf,
}

impl Bins {
    fn build() -> Self {
        let exe = std::env::current_exe().expect("current exe");
        let dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>/deps")
            .to_path_buf();
        let release = dir.file_name().is_some_and(|n| n == "release");
        for (package, bin) in [
            ("vibroplant-server", "vibroplant"),
            ("vibroplant-client", "vibroplant-drive"),
        ] {
            let mut cmd = Command::new(env!("CARGO"));
            cmd.args(["build", "-q", "-p", package, "--bin", bin]);
            if release {
                cmd.arg("--release");
            }
            assert!(cmd.status().expect("cargo").success(), "building {bin}");
        }
        Self {
            server: dir.join("vibroplant"),
            drive: dir.join("vibroplant-drive"),
            bridge: PathBuf::from(env!("CARGO_BIN_EXE_vibroplant-bridge")),
        }
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("bind")
        .port()
}

/// A second iceoryx2 domain: processes started in `dir` read its `config/iceoryx2.toml`.
struct RemoteDomain {
    dir: PathBuf,
    root: PathBuf,
    file_prefix: String,
    name: String,
}

impl RemoteDomain {
    /// A second iceoryx2 domain (`VIBROPLANT_DOMAIN` and `VIBROPLANT_DOMAIN_ROOT`
    /// for the processes started with [`RemoteDomain::env`]), as the tests use.
    fn new() -> Self {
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
    fn env<'a>(&self, command: &'a mut Command) -> &'a mut Command {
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
struct Proc {
    child: Child,
    stderr: PathBuf,
}

impl Proc {
    fn spawn(command: &mut Command) -> Self {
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

    fn wait_for_stderr(&mut self, text: &str) {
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

    fn stop(&mut self) {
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
