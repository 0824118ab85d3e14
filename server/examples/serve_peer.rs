//! A throwaway controller/monitor for trying `vibroplant serve` by hand.
//!
//! ```sh
//! cargo run --release -p vibroplant-server --example serve_peer -- listen --prefix P --seconds 3
//! cargo run --release -p vibroplant-server --example serve_peer -- publish --prefix P --rate-hz 1000 --force 10 --nan-every 500
//! cargo run --release -p vibroplant-server --example serve_peer -- lockstep --prefix P --ticks 20000 --csv forces.csv
//! ```

use std::io::Write;
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use vibroplant_ipc::{PlantServices, PubSub, PubSubBuilder};
use vibroplant_schemas::{ControlRequest, ForceCommand, SCHEMA_VERSION, flags, op as ops};
use vibroplant_server::rt::{Timing, now_ns};

#[derive(Parser, Debug)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Count state samples and report rate, gaps, flags, status.
    Listen {
        #[arg(long)]
        prefix: String,
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
    },
    /// Publish free-running commands.
    Publish {
        #[arg(long)]
        prefix: String,
        #[arg(long, default_value_t = 1000.0)]
        rate_hz: f64,
        /// Constant force, N (or a sine with --omega-rad-s).
        #[arg(long, default_value_t = 0.0)]
        force: f64,
        #[arg(long)]
        omega_rad_s: Option<f64>,
        /// Every Nth command: NaN / +inf / 1e12 N / wrong schema version.
        #[arg(long)]
        nan_every: Option<u64>,
        #[arg(long)]
        inf_every: Option<u64>,
        #[arg(long)]
        huge_every: Option<u64>,
        #[arg(long)]
        bad_schema_every: Option<u64>,
        #[arg(long)]
        seconds: Option<f64>,
    },
    /// One control-plane request: pause, resume, reset, status, or set KEY VALUE.
    Ctl {
        #[arg(long)]
        prefix: String,
        op: String,
        key: Option<String>,
        value: Option<String>,
    },
    /// Lockstep controller: one command per tick, waits for its state.
    Lockstep {
        #[arg(long)]
        prefix: String,
        #[arg(long, default_value_t = 10_000)]
        ticks: u64,
        /// Writes tick,force_n of every command sent.
        #[arg(long)]
        csv: Option<std::path::PathBuf>,
        /// Writes the received states (tick,x1,x2,x3,v1,v2,v3,force,flags).
        #[arg(long)]
        states: Option<std::path::PathBuf>,
        /// Do not notify force_event (the server then polls every 1 ms).
        #[arg(long)]
        no_notify: bool,
    },
}

/// The server's publish–subscribe service `what`, opened (a panic says which).
fn opened<T: core::fmt::Debug + ZeroCopySend + 'static>(
    service: PubSubBuilder<T>,
    what: &str,
) -> PubSub<T> {
    service
        .open()
        .unwrap_or_else(|e| panic!("open {what}: {e:?}"))
}

/// A subscriber of the server's service `what`.
fn subscriber<T: core::fmt::Debug + ZeroCopySend + 'static>(
    service: PubSubBuilder<T>,
    what: &str,
) -> Subscriber<ipc::Service, T, ()> {
    opened(service, what).subscriber_builder().create().unwrap()
}

/// A publisher on the server's service `what`.
fn publisher<T: core::fmt::Debug + ZeroCopySend + 'static>(
    service: PubSubBuilder<T>,
    what: &str,
) -> Publisher<ipc::Service, T, ()> {
    opened(service, what).publisher_builder().create().unwrap()
}

/// The server's event service `what`, opened (a panic says which).
fn opened_event(
    service: iceoryx2::service::builder::event::Builder<ipc::Service>,
    what: &str,
) -> iceoryx2::service::port_factory::event::PortFactory<ipc::Service> {
    service
        .open()
        .unwrap_or_else(|e| panic!("open {what}: {e:?}"))
}

fn node() -> Node<ipc::Service> {
    vibroplant_ipc::Domain::from_env()
        .unwrap()
        .node_builder()
        .name(&NodeName::new("serve_peer").unwrap())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap()
}

fn main() {
    match Cli::parse().command {
        Cmd::Listen { prefix, seconds } => listen(&prefix, seconds),
        Cmd::Publish {
            prefix,
            rate_hz,
            force,
            omega_rad_s,
            nan_every,
            inf_every,
            huge_every,
            bad_schema_every,
            seconds,
        } => {
            let node = node();
            let services = PlantServices::new(&prefix).expect("valid prefix");
            let publisher = publisher(services.force(&node), "force (is the server running?)");
            let period = (1e9 / rate_hz) as u64;
            let start = now_ns();
            let every = |n: Option<u64>, seq: u64| n.is_some_and(|n| seq.is_multiple_of(n));
            for seq in 1.. {
                let deadline = start + seq * period;
                Timing::Sleep.wait_until(deadline);
                let t = (deadline - start) as f64 * 1e-9;
                if seconds.is_some_and(|s| t > s) {
                    break;
                }
                let f = match omega_rad_s {
                    Some(w) => force * (w * t).sin(),
                    None => force,
                };
                let mut cmd = ForceCommand::new(seq, now_ns(), f);
                if every(nan_every, seq) {
                    cmd.force_n = f64::NAN;
                }
                if every(inf_every, seq) {
                    cmd.force_n = f64::INFINITY;
                }
                if every(huge_every, seq) {
                    cmd.force_n = 1e12;
                }
                if every(bad_schema_every, seq) {
                    cmd.schema_version = SCHEMA_VERSION + 1;
                }
                publisher.send_copy(cmd).unwrap();
            }
        }
        Cmd::Ctl {
            prefix,
            op,
            key,
            value,
        } => ctl(&prefix, &op, key, value),
        Cmd::Lockstep {
            prefix,
            ticks,
            csv,
            states,
            no_notify,
        } => lockstep(&prefix, ticks, csv, states, no_notify),
    }
}

fn listen(prefix: &str, seconds: f64) {
    let node = node();
    let services = PlantServices::new(prefix).expect("valid prefix");
    let state = subscriber(services.state(&node), "state");
    let status = subscriber(services.status(&node), "status");
    let t0 = Instant::now();
    let (mut n, mut gaps, mut flags_seen, mut last_tick) = (0u64, 0u64, 0u32, None::<u64>);
    let mut last_status = None;
    let mut first_tick = None;
    let mut latency = Vec::new();
    while t0.elapsed().as_secs_f64() < seconds {
        while let Some(s) = state.receive().unwrap() {
            n += 1;
            flags_seen |= s.flags;
            if let Some(last) = last_tick
                && s.tick != last + 1
            {
                gaps += 1;
            }
            first_tick.get_or_insert(s.tick);
            last_tick = Some(s.tick);
            latency.push(now_ns() - s.published_at_ns);
        }
        while let Some(s) = status.receive().unwrap() {
            last_status = Some(*s);
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    latency.sort_unstable();
    let p = |q: f64| {
        latency
            .get(((latency.len() as f64 * q) as usize).min(latency.len().saturating_sub(1)))
            .copied()
            .unwrap_or(0)
    };
    println!(
        "received {n} states in {seconds} s ({:.0}/s), ticks {first_tick:?}..{last_tick:?}, {gaps} gaps, flags seen {flags_seen:#x} (stale {} rejected {} saturated {} overrun {} faulted {} lost {}), publish->receive p50 {} µs (polling every 0.5 ms)",
        n as f64 / seconds,
        flags_seen & flags::INPUT_STALE != 0,
        flags_seen & flags::INPUT_REJECTED != 0,
        flags_seen & flags::INPUT_SATURATED != 0,
        flags_seen & flags::OVERRUN != 0,
        flags_seen & flags::FAULTED != 0,
        flags_seen & flags::INPUT_LOST != 0,
        p(0.5) / 1000,
    );
    println!("last status: {last_status:?}");
}

fn lockstep(
    prefix: &str,
    ticks: u64,
    csv: Option<std::path::PathBuf>,
    states: Option<std::path::PathBuf>,
    no_notify: bool,
) {
    let node = node();
    let services = PlantServices::new(prefix).expect("valid prefix");
    let force = publisher(services.force(&node), "force");
    let notifier = opened_event(services.force_event(&node), "force_event")
        .notifier_builder()
        .create()
        .unwrap();
    let state = subscriber(services.state(&node), "state");
    let listener = opened_event(services.state_event(&node), "state_event")
        .listener_builder()
        .create()
        .unwrap();
    let mut csv = csv.map(|p| {
        let mut w = std::io::BufWriter::new(std::fs::File::create(p).unwrap());
        writeln!(w, "tick,force_n").unwrap();
        w
    });
    let mut states = states.map(|p| std::io::BufWriter::new(std::fs::File::create(p).unwrap()));
    let t0 = Instant::now();
    // A deterministic, non-trivial force: a sine plus a little of the tray velocity.
    let mut v1 = 0.0;
    for k in 0..ticks {
        let f = 480.0 * (314.0 * k as f64 * 1e-4).sin() - 50.0 * v1;
        force
            .send_copy(ForceCommand::new(k + 1, now_ns(), f).for_tick(k))
            .unwrap();
        if !no_notify {
            notifier.notify().unwrap();
        }
        if let Some(w) = &mut csv {
            writeln!(w, "{k},{f}").unwrap();
        }
        let s = loop {
            if let Some(s) = state.receive().unwrap() {
                break *s;
            }
            let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
        };
        assert_eq!(s.tick, k, "state for tick {k}");
        assert_eq!(s.applied_seq, k + 1);
        v1 = s.v_m_s[0];
        if let Some(w) = &mut states {
            writeln!(
                w,
                "{},{},{},{},{},{},{},{},{}",
                s.tick,
                s.x_m[0],
                s.x_m[1],
                s.x_m[2],
                s.v_m_s[0],
                s.v_m_s[1],
                s.v_m_s[2],
                s.force_applied_n,
                s.flags
            )
            .unwrap();
        }
    }
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "lockstep: {ticks} ticks in {dt:.3} s ({:.0} ticks/s)",
        ticks as f64 / dt
    );
}

fn ctl(prefix: &str, op: &str, key: Option<String>, value: Option<String>) {
    let node = node();
    let services = PlantServices::new(prefix).expect("valid prefix");
    let client = services
        .control(&node)
        .open()
        .expect("open control")
        .client_builder()
        .create()
        .unwrap();
    let request = match op {
        "pause" => ControlRequest::new(ops::PAUSE),
        "resume" => ControlRequest::new(ops::RESUME),
        "reset" => ControlRequest::new(ops::RESET),
        "status" => ControlRequest::new(ops::STATUS),
        "set" => ControlRequest::set_config(&key.unwrap(), &value.unwrap()).unwrap(),
        other => panic!("unknown op {other}"),
    };
    let pending = client.send_copy(request).unwrap();
    let t0 = Instant::now();
    loop {
        if let Some(response) = pending.receive().unwrap() {
            println!(
                "{} {}",
                if response.is_ok() { "ok:" } else { "refused:" },
                response.message().unwrap()
            );
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(3), "no response");
        std::thread::sleep(Duration::from_millis(1));
    }
}
