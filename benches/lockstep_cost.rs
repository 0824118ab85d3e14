//! Instructions per lockstep tick on the controller's side, for callgrind: `PlantClient`
//! against a controller on bare iceoryx2 ports, both talking to a stand-in server in the
//! same thread (so nothing spins and every count is repeatable on a loaded machine).
//!
//! ```sh
//! cargo bench --bench lockstep_cost --no-run   # prints the executable's path
//! valgrind --tool=callgrind --toggle-collect='lockstep_cost::client_*' \
//!     target/release/deps/lockstep_cost-<hash> 20000
//! callgrind_annotate --inclusive=yes callgrind.out.<pid> | head -40
//! ```
//!
//! Each tick: the controller sends the command for tick k (`client_send` / `client_bare_send`),
//! the stand-in server takes it and publishes state k (and notifies `state_event`), the
//! controller receives state k (`client_wait` / `client_bare_wait`). The state is already
//! there when the controller looks, so the counts are the controller's fixed cost per tick,
//! without the spinning that depends on timing. Run alone (`cargo bench --bench
//! lockstep_cost`), it prints ns per tick of each variant (same process, same run).

use std::hint::black_box;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use vibroplant::client::{PlantClient, PlantServices, WaitMode};
use vibroplant::schemas::{ForceCommand, PlantState, ServerStatus, monotonic_ns};

const TIMEOUT: Duration = Duration::from_secs(1);

/// A node of the bench's own process, leaving its signals alone.
fn bench_node() -> Node<ipc::Service> {
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("node")
}

/// The server's ports, as `vibroplant serve` opens them.
struct StandIn {
    state: Publisher<ipc::Service, PlantState, ()>,
    state_event: Notifier<ipc::Service>,
    force: Subscriber<ipc::Service, ForceCommand, ()>,
    _force_event: Listener<ipc::Service>,
    _status: Publisher<ipc::Service, ServerStatus, ()>,
    _node: Node<ipc::Service>,
}

impl StandIn {
    fn open(services: &PlantServices) -> Self {
        let node = bench_node();
        let force = services
            .force(&node)
            .open_or_create()
            .expect("force service")
            .subscriber_builder()
            .buffer_size(vibroplant::client::FORCE_BUFFER)
            .create()
            .expect("force subscriber");
        let force_event = services
            .force_event(&node)
            .open_or_create()
            .expect("force_event")
            .listener_builder()
            .create()
            .expect("listener");
        let state = services
            .state(&node)
            .open_or_create()
            .expect("state service")
            .publisher_builder()
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .expect("state publisher");
        let state_event = services
            .state_event(&node)
            .open_or_create()
            .expect("state_event")
            .notifier_builder()
            .create()
            .expect("notifier");
        let status = services
            .status(&node)
            .open_or_create()
            .expect("status")
            .publisher_builder()
            .create()
            .expect("status publisher");
        Self {
            state,
            state_event,
            force,
            _force_event: force_event,
            _status: status,
            _node: node,
        }
    }

    /// Takes the command of `tick` and publishes the state of `tick`.
    #[inline(never)]
    fn answer(&self, tick: u64) {
        let command = loop {
            if let Some(sample) = self.force.receive().expect("receive") {
                break *sample;
            }
        };
        assert_eq!(command.target_tick, tick);
        let state = PlantState {
            tick,
            force_applied_n: command.force_n,
            applied_seq: command.seq,
            published_at_ns: monotonic_ns(),
            ..PlantState::default()
        };
        self.state
            .loan_uninit()
            .expect("loan")
            .write_payload(state)
            .send()
            .expect("send");
        self.state_event.notify().expect("notify");
    }
}

/// A controller on bare ports: the lockstep bench's `bare_ports_round_trips`.
struct Bare {
    force: Publisher<ipc::Service, ForceCommand, ()>,
    force_event: Notifier<ipc::Service>,
    state: Subscriber<ipc::Service, PlantState, ()>,
    _node: Node<ipc::Service>,
}

impl Bare {
    fn open(services: &PlantServices) -> Self {
        let node = bench_node();
        Self {
            force: services
                .force(&node)
                .open()
                .expect("force")
                .publisher_builder()
                .create()
                .expect("publisher"),
            force_event: services
                .force_event(&node)
                .open()
                .expect("force_event")
                .notifier_builder()
                .create()
                .expect("notifier"),
            state: services
                .state(&node)
                .open()
                .expect("state")
                .subscriber_builder()
                .buffer_size(2)
                .create()
                .expect("subscriber"),
            _node: node,
        }
    }
}

#[inline(never)]
fn client_send(client: &mut PlantClient, tick: u64, force_n: f64) {
    client.send_force_for_tick(tick, force_n).expect("send");
}

#[inline(never)]
fn client_wait(client: &mut PlantClient) -> PlantState {
    client.wait_state(TIMEOUT).expect("state")
}

#[inline(never)]
fn client_bare_send(bare: &Bare, seq: u64, tick: u64, force_n: f64) {
    let command = ForceCommand::new(seq, monotonic_ns(), force_n).for_tick(tick);
    bare.force
        .loan_uninit()
        .expect("loan")
        .write_payload(command)
        .send()
        .expect("send");
    bare.force_event.notify().expect("notify");
}

#[inline(never)]
fn client_bare_wait(bare: &Bare, tick: u64) -> PlantState {
    loop {
        if let Some(sample) = bare.state.receive().expect("receive")
            && sample.tick == tick
        {
            return *sample;
        }
    }
}

fn main() {
    // `cargo bench` passes `--bench`; a number is the tick count.
    let ticks: u64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(200_000);
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let prefix = format!("bench-lockstep-cost/{}", std::process::id());
    let services = PlantServices::new(&prefix).expect("prefix");
    let server = StandIn::open(&services);
    let mut client = PlantClient::builder()
        .prefix(prefix.as_str())
        .wait(WaitMode::Spin)
        .create()
        .expect("PlantClient");
    let bare = Bare::open(&services);

    let mut tick = 0;
    let mut force_n = 0.0;
    let started = Instant::now();
    for _ in 0..ticks {
        client_send(&mut client, tick, force_n);
        server.answer(tick);
        let state = client_wait(&mut client);
        // The bare subscriber sees the same state; drop it.
        while bare.state.receive().expect("receive").is_some() {}
        assert_eq!(state.tick, tick);
        force_n = black_box(state.v_m_s[0]);
        tick += 1;
    }
    let plant_client_ns = started.elapsed().as_nanos() as f64 / ticks as f64;
    drop(client);

    let started = Instant::now();
    for i in 0..ticks {
        client_bare_send(&bare, i + 1, tick, force_n);
        server.answer(tick);
        let state = client_bare_wait(&bare, tick);
        force_n = black_box(state.v_m_s[0]);
        tick += 1;
    }
    let bare_ns = started.elapsed().as_nanos() as f64 / ticks as f64;
    println!(
        "lockstep_cost: {ticks} ticks, one thread: PlantClient {plant_client_ns:.0} ns/tick, \
         bare ports {bare_ns:.0} ns/tick (both include the stand-in server's work)"
    );
}
