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
//! | `zenoh ping-pong` | 40 bytes put → a pong process's callback puts them back (two sessions, TCP 127.0.0.1, authenticated with the rig's credentials as every zenoh row: the bridge's default), polled: the floor |
//! | `local lockstep` | `vibroplant-drive sine --lockstep --wait spin` on the plant host: iceoryx2 only, no bridge |
//! | `bridged lockstep` | the same drive on a second iceoryx2 domain, through `attach` → zenoh → `expose` → server and back |
//! | `bridged lockstep, bridge threads only` | the same with `--no-callback-answers` on both bridges: every sample through the bridge thread (how the bridge worked before lockstep answers from zenoh's callback) |
//! | `zenoh controller` | [`ZenohPlant`] (zenoh only, polling) → `expose` → server and back |
//! | `UDP ping-pong` | 40 bytes `send` → a pong process's blocking `recv_from` sends them back (`std::net::UdpSocket`, 127.0.0.1), polled: the kernel's floor under zenoh's TCP |
//!
//! Round trip = command sent → state of its tick received, by the
//! controller's clock. The floor and both bridged rows run in 5 alternating
//! blocks (their servers and bridges stay up, a drive per block); their p50 and
//! p99 are the medians over the blocks, and the ratio is printed block by block. The bench is its own pong process (re-executed with
//! `VIBROPLANT_BENCH_PONG=<port>`, or `VIBROPLANT_BENCH_UDP_PONG=<port>`).
//!
//! A second table runs a real-time 10 kHz server across the bridge:
//! `vibroplant-drive amplitude --target-mm 0.7` on the remote domain against the
//! damped plant (`plant.mu1 = 290`) for 4 s (`--quick`) or 30 s of simulated time,
//! attach + expose between them. It reports the share of the server's states the
//! drive received (from its first one on; what is missing is counted), the tray
//! amplitude the drive held (lock-in of x1 at the drive frequency over the last
//! 2 s or 5 s of the server's recording), the input age at the server (tick start −
//! `sent_at_ns` of the applied command, the server's `--stats-json`) and the
//! bridges' drops (`queue_drops`, `missing_ticks`, `send_failures` of both
//! `--stats-json`). Both depend on how the machine schedules the processes: they
//! are measured here, not asserted by a test (the two-host test holds the bridge to
//! what no load changes; `tests/controllers.rs` proves the regulator in lockstep).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use vibroplant_bridge::credentials::Credentials;
use vibroplant_bridge::session::{self, SessionOptions};
use vibroplant_bridge::zenoh_plant::ZenohPlant;
use vibroplant_client::testing::run_to_success;
use vibroplant_testkit::{cli_bin, free_port};
use zenoh::Wait;

const PONG_ENV: &str = "VIBROPLANT_BENCH_PONG";
/// The rig's credentials of this run (every zenoh row authenticated, the bridge's
/// default), for the pong process.
const CREDENTIALS_ENV: &str = "VIBROPLANT_BENCH_CREDENTIALS";
/// Alternating blocks of the floor and the bridged rows.
const BLOCKS: usize = 5;
const UDP_PONG_ENV: &str = "VIBROPLANT_BENCH_UDP_PONG";
static COUNTER: AtomicU64 = AtomicU64::new(0);

#[path = "bridge/procs.rs"]
mod procs;
use procs::{Proc, RemoteDomain, spawn_attach};

fn main() {
    if let Ok(port) = std::env::var(PONG_ENV) {
        pong(&port);
        return;
    }
    if let Ok(port) = std::env::var(UDP_PONG_ENV) {
        udp_pong(&port);
        return;
    }
    let quick = std::env::args().any(|a| a == "--quick");
    let rounds: usize = if quick { 2_000 } else { 20_000 };
    let bins = Bins::build();
    bins.credentials
        .make(true)
        .expect("the bench's credentials");
    println!(
        "vibroplant-bridge bench: {rounds} lockstep round trips per row (round trip = command sent → its state received)"
    );

    // The floor and the two bridged rows alternate in BLOCKS blocks, so a change of
    // the machine's pace (this 2-vCPU VM's ping-pong p50 moved from 100 to 160 µs
    // between two runs) falls on all three; each row's p50 and p99 are the medians
    // of its blocks'.
    let floor = PingPong::start(&bins.credentials);
    let bridged_rig = BridgedRig::start(&bins, &[]);
    let threads_rig = BridgedRig::start(&bins, &["--no-callback-answers"]);
    let (mut raw_blocks, mut bridged_blocks, mut threads_blocks) = (vec![], vec![], vec![]);
    for _ in 0..BLOCKS {
        raw_blocks.push(floor.run(rounds / BLOCKS));
        bridged_blocks.push(bridged_rig.drive(&bins, rounds / BLOCKS));
        threads_blocks.push(threads_rig.drive(&bins, rounds / BLOCKS));
    }
    drop((floor, bridged_rig, threads_rig));
    let (raw, bridged, threads_only) = (
        medians(&raw_blocks),
        medians(&bridged_blocks),
        medians(&threads_blocks),
    );
    let udp = udp_ping_pong(rounds);
    let local = lockstep_drive(&bins, rounds);
    let zenoh_only = zenoh_controller(&bins, rounds);
    let realtime = if quick {
        realtime_drive(&bins, 4.0, 2.0)
    } else {
        realtime_drive(&bins, 30.0, 5.0)
    };

    println!();
    println!("| path | p50 µs | p99 µs | p50 / zenoh ping-pong p50 |");
    println!("|---|---:|---:|---:|");
    for (name, (p50, p99)) in [
        ("zenoh ping-pong (floor)", raw),
        (
            "UDP ping-pong (std::net, no zenoh: the kernel's floor)",
            udp,
        ),
        ("local lockstep (iceoryx2, no bridge)", local),
        ("bridged lockstep (attach + expose)", bridged),
        (
            "bridged lockstep, bridge threads only (--no-callback-answers)",
            threads_only,
        ),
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
    let ratios: Vec<String> = raw_blocks
        .iter()
        .zip(&bridged_blocks)
        .map(|(r, b)| format!("{:.2}", b.0 / r.0))
        .collect();
    println!(
        "bridged / raw p50 = {ratio:.2}× (goal ≤ 1.3×: {}); block by block: {}×",
        if ratio <= 1.3 { "met" } else { "missed" },
        ratios.join(", ")
    );
    realtime.print();
    let _ = fs::remove_dir_all(bins.credentials.file.parent().expect("its directory"));
}

/// A client session to `tcp/127.0.0.1:port` with `credentials`.
fn client(port: u16, credentials: &Credentials) -> Result<zenoh::Session, session::SessionError> {
    let options = SessionOptions {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        credentials: Some(credentials.clone()),
        ..SessionOptions::default()
    };
    session::open(&options, "client")
}

/// p50 and p99 of `values`, ns.
fn percentiles(values: &mut [f64]) -> (f64, f64) {
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

/// The medians of the blocks' p50s and p99s.
fn medians(blocks: &[(f64, f64)]) -> (f64, f64) {
    let mut p50: Vec<f64> = blocks.iter().map(|b| b.0).collect();
    let mut p99: Vec<f64> = blocks.iter().map(|b| b.1).collect();
    (percentiles(&mut p50).0, percentiles(&mut p99).0)
}

/// zenoh's ping-pong: this process pings, a pong process answers from its callback.
struct PingPong {
    session: zenoh::Session,
    ping: zenoh::pubsub::Publisher<'static>,
    pongs: crossbeam_channel::Receiver<()>,
    _sub: zenoh::pubsub::Subscriber<()>,
    _pong: Proc,
}

impl PingPong {
    fn start(credentials: &Credentials) -> Self {
        let port = free_port();
        let exe = std::env::current_exe().expect("current exe");
        let pong = Proc::spawn(
            Command::new(exe)
                .env(PONG_ENV, port.to_string())
                .env(CREDENTIALS_ENV, &credentials.file),
        );
        let deadline = Instant::now() + Duration::from_secs(30);
        let session = loop {
            match client(port, credentials) {
                Ok(session) => break session,
                Err(e) if Instant::now() < deadline => {
                    let _ = e;
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(e) => panic!("pong not reachable: {e}"),
            }
        };
        let (tx, rx) = crossbeam_channel::bounded::<()>(16);
        let sub = session
            .declare_subscriber("vibroplant-bench/pong")
            .callback(move |_| {
                let _ = tx.try_send(());
            })
            .wait()
            .expect("subscriber");
        let ping =
            session::sample_publisher(&session, "vibroplant-bench/ping".into(), Default::default())
                .expect("publisher");
        // Until the pong side's subscriber is matched, pings are lost: warm up.
        loop {
            ping.put(vec![0_u8; 40]).wait().expect("put");
            if rx.recv_timeout(Duration::from_millis(100)).is_ok() {
                break;
            }
        }
        while rx.try_recv().is_ok() {}
        Self {
            session,
            ping,
            pongs: rx,
            _sub: sub,
            _pong: pong,
        }
    }

    /// `rounds` round trips after a tenth more to warm up: p50, p99.
    fn run(&self, rounds: usize) -> (f64, f64) {
        let payload = vec![0_u8; 40];
        let mut rtt = Vec::with_capacity(rounds);
        for _ in 0..rounds + rounds / 10 {
            let start = Instant::now();
            self.ping.put(payload.clone()).wait().expect("put");
            // Polled, as the controllers of the other rows poll (`--wait spin`).
            while self.pongs.try_recv().is_err() {
                assert!(start.elapsed() < Duration::from_secs(5), "no pong");
                core::hint::spin_loop();
            }
            rtt.push(start.elapsed().as_nanos() as f64);
        }
        percentiles(&mut rtt[rounds / 10..])
    }
}

impl Drop for PingPong {
    fn drop(&mut self) {
        let _ = self.session.close().wait();
    }
}

/// The pong process: every ping back at once, from zenoh's callback.
fn pong(port: &str) {
    let options = SessionOptions {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        credentials: std::env::var_os(CREDENTIALS_ENV).map(Credentials::new),
        ..SessionOptions::default()
    };
    let session = session::open(&options, "peer").expect("pong session");
    let publisher =
        session::sample_publisher(&session, "vibroplant-bench/pong".into(), Default::default())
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

fn udp_ping_pong(rounds: usize) -> (f64, f64) {
    use std::net::UdpSocket;
    let socket = UdpSocket::bind("127.0.0.1:0").expect("bind udp");
    let port = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free udp port")
        .port();
    let exe = std::env::current_exe().expect("current exe");
    let mut pong = Proc::spawn(Command::new(exe).env(UDP_PONG_ENV, port.to_string()));
    socket.connect(("127.0.0.1", port)).expect("connect udp");
    socket.set_nonblocking(true).expect("nonblocking");
    let payload = [0_u8; 40];
    let mut buf = [0_u8; 64];
    // Until the pong process is bound, pings are lost (or refused): warm up.
    let deadline = Instant::now() + Duration::from_secs(30);
    'warm: loop {
        let _ = socket.send(&payload);
        let sent = Instant::now();
        while sent.elapsed() < Duration::from_millis(100) {
            if socket.recv(&mut buf).is_ok() {
                break 'warm;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(Instant::now() < deadline, "udp pong not reachable");
    }
    while socket.recv(&mut buf).is_ok() {}
    let mut rtt = Vec::with_capacity(rounds);
    for _ in 0..rounds + rounds / 10 {
        let start = Instant::now();
        socket.send(&payload).expect("udp send");
        // Polled, as the controllers of the other rows poll.
        while socket.recv(&mut buf).is_err() {
            assert!(start.elapsed() < Duration::from_secs(5), "no udp pong");
            core::hint::spin_loop();
        }
        rtt.push(start.elapsed().as_nanos() as f64);
    }
    pong.stop();
    percentiles(&mut rtt[rounds / 10..])
}

/// The UDP pong process: every datagram back at once, from a blocking receive.
fn udp_pong(port: &str) {
    let socket = std::net::UdpSocket::bind(format!("127.0.0.1:{port}")).expect("udp pong bind");
    let mut buf = [0_u8; 1500];
    // Until the parent kills it.
    loop {
        if let Ok((n, from)) = socket.recv_from(&mut buf) {
            let _ = socket.send_to(&buf[..n], from);
        }
    }
}

/// What a real-time run across the bridge measured.
struct Realtime {
    duration_s: f64,
    states: u64,
    stepped: u64,
    /// The tray's amplitude at the drive frequency over the measured end, m.
    tray_m: Option<f64>,
    /// The end of the drive it was measured over, s.
    measured_s: f64,
    input_age_ns: serde_json::Value,
    expose: serde_json::Value,
    attach: serde_json::Value,
    drive_flags: serde_json::Value,
}

impl Realtime {
    fn print(&self) {
        let missing = self.stepped.saturating_sub(self.states);
        let age = |k: &str| self.input_age_ns[k].as_f64().unwrap_or(f64::NAN) / 1e3;
        let drops = |k: &str| {
            format!(
                "{}/{}",
                self.expose[k].as_u64().unwrap_or(0),
                self.attach[k].as_u64().unwrap_or(0)
            )
        };
        println!();
        println!(
            "real time 10 kHz across the bridge ({} s of `vibroplant-drive amplitude --target-mm 0.7`, plant.mu1 = 290, attach + expose; tray over the last {} s of the recording):",
            self.duration_s, self.measured_s
        );
        println!();
        println!(
            "| states delivered | missing | tray mm (target 0.7) | input age p50 µs | p99 µs | max µs | queue drops (expose/attach) | missing ticks | send failures |"
        );
        println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
        let tray = self.tray_m.map_or("-".into(), |a| {
            format!(
                "{:.4} ({:+.2} %)",
                a * 1e3,
                (a / REALTIME_TARGET_M - 1.0) * 100.0
            )
        });
        println!(
            "| {:.4} % ({} of {}) | {missing} | {tray} | {:.1} | {:.1} | {:.1} | {} | {} | {} |",
            self.states as f64 / self.stepped.max(1) as f64 * 100.0,
            self.states,
            self.stepped,
            age("p50"),
            age("p99"),
            age("max"),
            drops("queue_drops"),
            drops("missing_ticks"),
            drops("send_failures"),
        );
        println!();
        println!("drive flags: {}", self.drive_flags);
    }
}

/// The tray amplitude the real-time row's drive regulates to, m.
const REALTIME_TARGET_M: f64 = 0.7e-3;

/// `vibroplant-drive amplitude` in real time through attach → zenoh → expose → a
/// real-time server, for `duration_s` of simulated time; the tray measured over the
/// last `measure_s` of it.
fn realtime_drive(bins: &Bins, duration_s: f64, measure_s: f64) -> Realtime {
    let dir = std::env::temp_dir().join(format!(
        "vibroplant-bench-rt-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    fs::create_dir_all(&dir).expect("bench dir");
    let server_stats = dir.join("server.json");
    let expose_stats = dir.join("expose.json");
    let attach_stats = dir.join("attach.json");
    let record = dir.join("record.csv");
    // A short input timeout: after the drive stops, few held ticks add their growing
    // input age to the server's histogram.
    let plant = Plant::start_with(
        bins,
        Some(&[]),
        &[
            "server.mode=realtime",
            "excitation.source=external",
            "server.input_timeout_ms=5",
            "plant.mu1=290",
        ],
        &[
            "--stats-json".as_ref(),
            server_stats.as_os_str(),
            "--record".as_ref(),
            record.as_os_str(),
        ],
        Some(&expose_stats),
    );
    let remote = RemoteDomain::new();
    let mut attach = spawn_attach(
        bins,
        &plant,
        &remote,
        &["--stats-json".as_ref(), attach_stats.as_os_str()],
    );
    let mut command = Command::new(&bins.drive);
    remote.env(&mut command);
    command.args([
        "amplitude",
        "--target-mm",
        &(REALTIME_TARGET_M * 1e3).to_string(),
        "--omega-rad-s",
        &REALTIME_OMEGA_RAD_S.to_string(),
        "--quiet",
        "--json",
        "--prefix",
    ]);
    let summary = drive_summary(&mut command, &plant.prefix, duration_s);
    attach.stop();
    let Plant {
        mut server,
        mut expose,
        ..
    } = plant;
    if let Some(expose) = expose.as_mut() {
        expose.stop();
    }
    server.stop();
    let read = |path: &Path| -> serde_json::Value {
        let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        serde_json::from_str(&text).expect("stats json")
    };
    let get = |k: &str| summary[k].as_u64().expect("drive summary field");
    let last = get("last_tick");
    let result = Realtime {
        duration_s,
        states: get("states"),
        stepped: last - get("first_tick") + 1,
        tray_m: recorded_tray_m(&record, last, measure_s),
        measured_s: measure_s,
        input_age_ns: read(&server_stats)["input_age_ns"].clone(),
        expose: read(&expose_stats),
        attach: read(&attach_stats),
        drive_flags: summary["flags"].clone(),
    };
    let _ = fs::remove_dir_all(&dir);
    result
}

/// The drive frequency of the real-time row, rad/s.
const REALTIME_OMEGA_RAD_S: f64 = 314.0;

/// The tray's amplitude at the drive frequency in the server's recording over the
/// `measure_s` up to tick `last` (whole drive periods), m.
fn recorded_tray_m(record: &Path, last: u64, measure_s: f64) -> Option<f64> {
    let text = fs::read_to_string(record).unwrap_or_else(|e| panic!("{}: {e}", record.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next()?.split(',').collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|c| *c == name)
            .unwrap_or_else(|| panic!("no {name} column in {}", record.display()))
    };
    let (tick, t, x) = (
        column("tick"),
        column("t_s"),
        [column("x1_m"), column("x2_m"), column("x3_m")],
    );
    let from = last.saturating_sub((measure_s / 1e-4) as u64);
    let mut lockin = vibroplant_plant::lockin::DriveLockIn::new(REALTIME_OMEGA_RAD_S);
    for line in lines {
        let row: Vec<&str> = line.split(',').collect();
        let value = |k: usize| row[k].parse::<f64>().expect("a number");
        let k: u64 = row[tick].parse().expect("tick");
        if k > from && k <= last {
            lockin.push(value(t), x.map(value));
        }
    }
    lockin.components().map(|[tray, _, _]| tray.amplitude_m)
}

/// A lockstep server and its expose bridge on a fresh prefix.
struct Plant {
    prefix: String,
    port: u16,
    server: Proc,
    expose: Option<Proc>,
}

impl Plant {
    /// A lockstep server, and an expose bridge with `expose` arguments if given.
    fn start(bins: &Bins, expose: Option<&[&str]>) -> Self {
        Self::start_with(
            bins,
            expose,
            &[
                "server.mode=lockstep",
                "excitation.source=external",
                // Drives follow each other on one server, other rows between them.
                "server.lockstep_timeout_ms=600000",
            ],
            &[],
            None,
        )
    }

    /// A server with `sets` (`--set`) and `args`, and an expose bridge with `expose`
    /// arguments if given, writing `expose_stats` (`--stats-json`) if given.
    fn start_with(
        bins: &Bins,
        expose: Option<&[&str]>,
        sets: &[&str],
        args: &[&std::ffi::OsStr],
        expose_stats: Option<&Path>,
    ) -> Self {
        let prefix = format!(
            "vibroplant-bench/bridge-{}-{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        );
        let mut command = Command::new(&bins.server);
        command.args(["serve", "--prefix", &prefix]);
        for set in sets {
            command.args(["--set", set]);
        }
        command.args(args);
        let mut server = Proc::spawn(&mut command);
        server.wait_for_stderr("Ctrl-C to stop");
        let port = free_port();
        let expose = expose.map(|expose_args| {
            let mut command = Command::new(&bins.bridge);
            command.args([
                "expose",
                "--quiet",
                "--prefix",
                &prefix,
                "--listen",
                &format!("tcp/127.0.0.1:{port}"),
            ]);
            command.arg("--credentials").arg(&bins.credentials.file);
            command.args(expose_args);
            if let Some(path) = expose_stats {
                command.arg("--stats-json").arg(path);
            }
            let mut proc = Proc::spawn(&mut command);
            proc.wait_for_stderr("Ctrl-C to stop");
            proc
        });
        Self {
            prefix,
            port,
            server,
            expose,
        }
    }
}

/// A lockstep server with expose, and attach on a second domain, both bridges
/// started with the same extra arguments: drives run on it one after the other.
struct BridgedRig {
    plant: Plant,
    remote: RemoteDomain,
    _attach: Proc,
}

impl BridgedRig {
    fn start(bins: &Bins, bridge_args: &[&str]) -> Self {
        let plant = Plant::start(bins, Some(bridge_args));
        let remote = RemoteDomain::new();
        let attach = spawn_attach(bins, &plant, &remote, bridge_args);
        Self {
            plant,
            remote,
            _attach: attach,
        }
    }

    /// One `vibroplant-drive sine --lockstep --wait spin` of `rounds` ticks on the
    /// remote domain: its p50 and p99.
    fn drive(&self, bins: &Bins, rounds: usize) -> (f64, f64) {
        let mut command = Command::new(&bins.drive);
        self.remote.env(&mut command);
        spin_drive(&mut command, &self.plant.prefix, rounds)
    }
}

/// `vibroplant-drive sine --lockstep --wait spin` on the plant's own domain.
fn lockstep_drive(bins: &Bins, rounds: usize) -> (f64, f64) {
    let plant = Plant::start(bins, None);
    spin_drive(&mut Command::new(&bins.drive), &plant.prefix, rounds)
}

/// Runs `command` (the drive) as `sine --lockstep --wait spin` for `rounds` ticks:
/// the p50 and p99 of its round trips.
fn spin_drive(command: &mut Command, prefix: &str, rounds: usize) -> (f64, f64) {
    command.args([
        "sine",
        "--lockstep",
        "--wait",
        "spin",
        "--quiet",
        "--json",
        "--prefix",
    ]);
    let summary = drive_summary(command, prefix, rounds as f64 * 1e-4);
    let latency = &summary["latency"];
    let get = |k: &str| latency[k].as_f64().expect("latency field");
    (get("p50_ns"), get("p99_ns"))
}

fn zenoh_controller(bins: &Bins, rounds: usize) -> (f64, f64) {
    let plant = Plant::start(bins, Some(&[]));
    let session = client(plant.port, &bins.credentials).expect("zenoh controller's session");
    let mut client = ZenohPlant::with_session(&plant.prefix, session).expect("zenoh controller");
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

/// The binaries of this profile, and the credentials of this run.
struct Bins {
    server: PathBuf,
    drive: PathBuf,
    bridge: PathBuf,
    credentials: Credentials,
}

impl Bins {
    fn build() -> Self {
        Self {
            server: cli_bin("vibroplant"),
            drive: cli_bin("vibroplant-drive"),
            bridge: PathBuf::from(env!("CARGO_BIN_EXE_vibroplant-bridge")),
            credentials: Credentials::new(
                std::env::temp_dir()
                    .join(format!("vibroplant-bench-{}", std::process::id()))
                    .join("credentials"),
            ),
        }
    }
}

/// Runs `vibroplant-drive` (`command`, its arguments up to `--prefix`) on `prefix` for
/// `duration_s`; its `--json` summary.
fn drive_summary(command: &mut Command, prefix: &str, duration_s: f64) -> serde_json::Value {
    let out = run_to_success(
        command
            .arg(prefix)
            .arg("--duration")
            .arg(duration_s.to_string()),
        "vibroplant-drive",
    );
    serde_json::from_slice(&out.stdout).expect("drive --json summary")
}
