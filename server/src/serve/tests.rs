//! The loop over real iceoryx2 `ipc` services: every test uses its own prefix and
//! drops every port before it returns, so nothing is left in /dev/shm.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use crossbeam_channel::bounded;
use iceoryx2::prelude::*;
use vibroplant_schemas::{ForceCommand, PlantState, ServiceNames, flags, run_state};

use super::input::{Input, InputLimits};
use super::stats::Counters;
use super::tick_loop::{Links, LoopEnd, LoopSetup, run_loop};
use super::transport::LoopPorts;
use crate::config::{Config, Mode, OverrunPolicy};
use crate::rt::{Timing, now_ns};
use vibroplant_plant::{MassState, Rig};

/// Counts the allocations of each thread.
struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count_allocation() {
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

fn allocations() -> u64 {
    ALLOCATIONS.with(|n| n.get())
}

// SAFETY: forwards to `System`; the counter is a const-initialized thread local without a
// destructor, so touching it never allocates or recurses.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        // SAFETY: the caller's obligations are forwarded unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn unique_prefix(name: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "vp-unit-{}-{}-{name}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

fn fast_setup(max_slots: u64) -> LoopSetup {
    LoopSetup {
        mode: Mode::Fast,
        timing: Timing::Sleep,
        rate_hz: 10_000.0,
        overrun_policy: OverrunPolicy::CatchUp,
        max_catch_up_ticks: 100,
        grace_ticks: 0,
        lockstep_timeout_ns: 1_000_000_000,
        max_slots: Some(max_slots),
    }
}

fn external_config() -> Config {
    let mut config = Config::default();
    config.excitation.source = crate::config::Source::External;
    config
}

struct Peer {
    states: iceoryx2::port::subscriber::Subscriber<ipc::Service, PlantState, ()>,
    forces: iceoryx2::port::publisher::Publisher<ipc::Service, ForceCommand, ()>,
    _node: Node<ipc::Service>,
}

impl Peer {
    fn open(prefix: &str) -> Self {
        let names = ServiceNames::new(prefix);
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap();
        let states = node
            .service_builder(&names.state.as_str().try_into().unwrap())
            .publish_subscribe::<PlantState>()
            .open()
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let forces = node
            .service_builder(&names.force.as_str().try_into().unwrap())
            .publish_subscribe::<ForceCommand>()
            .open()
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        Self {
            states,
            forces,
            _node: node,
        }
    }

    fn drain(&self, into: &mut Vec<PlantState>) {
        while let Some(s) = self.states.receive().unwrap() {
            into.push(*s);
        }
    }
}

/// Opens the loop's ports on a new thread, waits for the test to connect, then runs
/// `body` there with the ports.
fn on_loop_thread<T: Send + 'static>(
    prefix: &str,
    body: impl FnOnce(&LoopPorts) -> T + Send + 'static,
) -> (std::thread::JoinHandle<T>, crossbeam_channel::Sender<()>) {
    let (ready_tx, ready_rx) = bounded(1);
    let (go_tx, go_rx) = bounded::<()>(1);
    let prefix = prefix.to_owned();
    let thread = std::thread::spawn(move || {
        let ports = LoopPorts::open(&prefix).unwrap();
        ready_tx.send(()).unwrap();
        go_rx.recv().unwrap();
        body(&ports)
    });
    ready_rx.recv().unwrap();
    (thread, go_tx)
}

/// The loop's channels, and their other ends (kept alive by the caller).
fn links() -> (Links, Vec<Box<dyn std::any::Any>>) {
    let (ticks, ticks_rx) = bounded(1 << 16);
    let (events, events_rx) = bounded(1024);
    let (rows, rows_rx) = bounded(1 << 16);
    let (departures_tx, departures) = bounded(64);
    let (commands_tx, commands) = bounded(8);
    let (acks, acks_rx) = bounded(8);
    let links = Links {
        counters: Arc::new(Counters::new()),
        ticks,
        events,
        rows: Some(rows),
        departures,
        commands,
        acks,
    };
    let keep: Vec<Box<dyn std::any::Any>> = vec![
        Box::new(ticks_rx),
        Box::new(events_rx),
        Box::new(rows_rx),
        Box::new(departures_tx),
        Box::new(commands_tx),
        Box::new(acks_rx),
    ];
    (links, keep)
}

#[test]
fn loop_iterations_do_not_allocate_while_commands_and_states_flow() {
    let prefix = unique_prefix("alloc");
    let config = external_config();
    let (thread, go) = on_loop_thread(&prefix, move |ports| {
        let mut plant = Rig::new(&config.physics()).unwrap();
        let mut input = Input::new(InputLimits::new(&config.server, 1e-4, true));
        let (links, _keep) = links();
        // Warm-up: connections to the test's ports are set up on first use.
        let end = run_loop(
            ports,
            &mut plant,
            &mut input,
            &fast_setup(2_000),
            &[],
            &links,
        );
        assert_eq!(end, LoopEnd::DurationReached);
        // iceoryx2 0.10 allocates inside every `Publisher::loan_uninit` (a small `Arc`
        // for the sample's shared state); that is the only allocation allowed.
        let before = allocations();
        let probe = PlantState {
            tick: u64::MAX,
            ..PlantState::default()
        };
        ports.publish(probe).unwrap();
        let per_publish = allocations() - before;
        let before = allocations();
        run_loop(
            ports,
            &mut plant,
            &mut input,
            &fast_setup(20_000),
            &[],
            &links,
        );
        let allocated = allocations() - before;
        let ticks = links.counters.ticks.load(Ordering::Relaxed);
        (allocated, per_publish, ticks, input.counts())
    });
    let peer = Peer::open(&prefix);
    let mut seen = Vec::new();
    go.send(()).unwrap();
    let mut seq = 0;
    while !thread.is_finished() {
        seq += 1;
        peer.forces
            .send_copy(ForceCommand::new(seq, now_ns(), seq as f64))
            .unwrap();
        peer.drain(&mut seen);
        std::thread::sleep(Duration::from_micros(20));
    }
    let (allocated, per_publish, ticks, counts) = thread.join().unwrap();
    peer.drain(&mut seen);
    seen.retain(|s| s.tick != u64::MAX);
    assert!(
        per_publish <= 1,
        "iceoryx2 publish allocated {per_publish} times"
    );
    assert_eq!(
        allocated,
        20_000 * per_publish,
        "20 000 ticks allocated {allocated} times, {per_publish} per publish expected"
    );
    assert_eq!(ticks, 20_000, "counted by the second run");
    assert_eq!(counts.rejected, 0);
    assert!(!seen.is_empty());
    assert!(
        seen.iter().any(|s| s.applied_seq > 0),
        "commands reached the plant"
    );
    assert!(seen.windows(2).all(|w| w[1].tick > w[0].tick));
}

#[test]
fn a_faulted_plant_is_frozen_flagged_and_keeps_publishing() {
    let prefix = unique_prefix("fault");
    let config = external_config();
    let (thread, go) = on_loop_thread(&prefix, move |ports| {
        let mut plant = Rig::new(&config.physics()).unwrap();
        plant.step(0.0);
        // A finite state whose next step overflows.
        let tick = plant.tick();
        plant.set_state(MassState::new(tick, [1e308; 6].into()));
        let mut input = Input::new(InputLimits::new(&config.server, 1e-4, true));
        let (links, _keep) = links();
        run_loop(ports, &mut plant, &mut input, &fast_setup(50), &[], &links);
        (
            links.counters.run_state.load(Ordering::Relaxed),
            links.counters.ticks.load(Ordering::Relaxed),
        )
    });
    let peer = Peer::open(&prefix);
    go.send(()).unwrap();
    let mut seen = Vec::new();
    while !thread.is_finished() {
        peer.drain(&mut seen);
        std::thread::sleep(Duration::from_micros(200));
    }
    let (state, ticks) = thread.join().unwrap();
    peer.drain(&mut seen);
    assert_eq!(state, run_state::FAULTED);
    assert_eq!(ticks, 0, "no tick was stepped");
    assert!(seen.len() >= 40, "{} samples", seen.len());
    for s in &seen {
        assert_ne!(s.flags & flags::FAULTED, 0);
        assert_eq!(s.tick, 1, "frozen at the tick that faulted");
        assert!(s.x_m.iter().chain(&s.v_m_s).all(|v| v.is_finite()));
        assert_eq!(s.force_applied_n, 0.0);
    }
}
