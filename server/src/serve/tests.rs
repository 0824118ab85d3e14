//! The loop over real iceoryx2 `ipc` services: every test uses its own prefix and
//! drops every port before it returns, so nothing is left in /dev/shm.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use crossbeam_channel::bounded;
use iceoryx2::prelude::*;
use vibroplant_plant::MassState;
use vibroplant_schemas::{ForceCommand, PlantState, ServiceNames, flags, run_state};

use super::channels::{LoopLinks, PeerLinks};
use super::input::Input;
use super::tick_loop::{LoopEnd, LoopSetup, run_loop};
use super::transport::{Departure, LoopPorts, SupervisorPorts};
use super::{ServeError, Server, ServerBuilder};
use crate::config::{Config, Mode, OverloadPolicy, Source};
use crate::rt::now_ns;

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

/// A fast-mode server with an external force and no start-up grace.
fn fast_external(prefix: &str) -> ServerBuilder {
    let mut config = Config::default();
    config.excitation.source = Source::External;
    config.server.mode = Mode::Fast;
    config.server.grace_ticks = 0;
    Server::builder().config(config).prefix(prefix)
}

/// The loop's parts of a built server, with `max_slots` ticks to run.
type LoopParts = (
    LoopSetup,
    vibroplant_plant::Rig,
    Input,
    LoopLinks,
    PeerLinks,
);

fn loop_parts(builder: ServerBuilder) -> LoopParts {
    builder.create().unwrap().into_loop_parts()
}

struct Peer {
    states: iceoryx2::port::subscriber::Subscriber<ipc::Service, PlantState, ()>,
    forces: iceoryx2::port::publisher::Publisher<ipc::Service, ForceCommand, ()>,
    _node: Node<ipc::Service>,
}

impl Peer {
    fn open(prefix: &str) -> Self {
        Self::try_open(prefix).unwrap()
    }

    fn try_open(prefix: &str) -> Result<Self, Box<dyn std::error::Error>> {
        let services = vibroplant_ipc::PlantServices::new(prefix)?;
        let node = peer_node();
        let states = services
            .state(&node)
            .open()?
            .subscriber_builder()
            .create()?;
        let forces = services.force(&node).open()?.publisher_builder().create()?;
        Ok(Self {
            states,
            forces,
            _node: node,
        })
    }

    fn drain(&self, into: &mut Vec<PlantState>) {
        while let Some(s) = self.states.receive().unwrap() {
            into.push(*s);
        }
    }

    /// Lockstep over ticks `0..ticks`: the force `tick` N (seq `tick + 1`) for each,
    /// sent once the state before it arrived; the states seen.
    fn drive_lockstep(&self, ticks: u64) -> Vec<PlantState> {
        let mut seen = Vec::new();
        for tick in 0..ticks {
            let force = ForceCommand::new(tick + 1, now_ns(), tick as f64).for_tick(tick);
            self.forces.send_copy(force).unwrap();
            while seen.len() as u64 <= tick {
                self.drain(&mut seen);
                std::hint::spin_loop();
            }
        }
        seen
    }
}

/// A node of the test's own peer in the domain of `$VIBROPLANT_DOMAIN`, leaving its
/// signals to the test.
fn peer_node() -> Node<ipc::Service> {
    vibroplant_ipc::Domain::from_env()
        .unwrap()
        .node_builder()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap()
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
        let ports =
            LoopPorts::open(&vibroplant_ipc::Domain::from_env().unwrap(), &prefix, false).unwrap();
        ready_tx.send(()).unwrap();
        go_rx.recv().unwrap();
        body(&ports)
    });
    ready_rx.recv().unwrap();
    (thread, go_tx)
}

#[test]
fn loop_iterations_do_not_allocate_while_commands_and_states_flow() {
    let prefix = unique_prefix("alloc");
    let (mut setup, mut plant, mut input, links, _peers) = loop_parts(fast_external(&prefix));
    let (thread, go) = on_loop_thread(&prefix, move |ports| {
        // Warm-up: connections to the test's ports are set up on first use.
        setup.max_slots = Some(2_000);
        let end = run_loop(ports, &mut plant, &mut input, &setup, &[], &links);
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
        setup.max_slots = Some(20_000);
        run_loop(ports, &mut plant, &mut input, &setup, &[], &links);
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
    // A finite state whose next step overflows.
    let overflowing = MassState::new(1, [1e308; 6].into());
    let builder = fast_external(&prefix).initial_state(overflowing);
    let (mut setup, mut plant, mut input, links, _peers) = loop_parts(builder);
    setup.max_slots = Some(50);
    let (thread, go) = on_loop_thread(&prefix, move |ports| {
        run_loop(ports, &mut plant, &mut input, &setup, &[], &links);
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

#[test]
fn the_builder_refuses_a_bad_setup_before_anything_runs() {
    let prefix = unique_prefix("refuse");
    let err = Server::builder()
        .prefix(&prefix)
        .duration_s(-1.0)
        .create()
        .unwrap_err();
    assert!(matches!(err, ServeError::Duration(_)), "{err}");
    assert_eq!(err.exit_code(), 2);
    let mut config = Config::default();
    config.server.rate_hz = 5000.0;
    let err = Server::builder()
        .config(config)
        .prefix(&prefix)
        .create()
        .unwrap_err();
    assert!(
        err.to_string().starts_with("server.rate_hz = 5000"),
        "{err}"
    );
    let err = Server::builder()
        .prefix("p".repeat(300))
        .create()
        .unwrap_err();
    assert!(matches!(err, ServeError::Transport(_)), "{err}");
    let err = Server::builder()
        .prefix(&prefix)
        .schedule(std::env::temp_dir().join("vp-no-such-schedule.toml"))
        .create()
        .unwrap_err();
    assert!(matches!(err, ServeError::Schedule(_)), "{err}");
    assert_eq!(err.exit_code(), 2);
}

#[test]
fn a_lockstep_server_from_the_builder_runs_every_tick_it_is_sent_and_reports_them() {
    let prefix = unique_prefix("builder");
    let mut config = Config::default();
    config.excitation.source = Source::External;
    config.server.mode = Mode::Lockstep;
    let server = Server::builder()
        .config(config)
        .prefix(&prefix)
        .duration_s(0.01) // 100 ticks
        .create()
        .unwrap();
    let runner = std::thread::spawn(move || server.run());
    let peer = loop {
        // The services exist once the loop thread has opened its ports.
        match Peer::try_open(&prefix) {
            Ok(peer) => break peer,
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    };
    let seen = peer.drive_lockstep(100);
    let report = runner.join().unwrap().unwrap();
    assert_eq!(report.ticks, 100);
    assert_eq!(report.rejected_inputs, 0);
    assert!(report.end.contains("--duration"), "{}", report.end);
    let ticks: Vec<u64> = seen.iter().map(|s| s.tick).collect();
    assert_eq!(ticks, (0..100).collect::<Vec<_>>());
    assert!(seen.iter().all(|s| s.force_applied_n == s.tick as f64));
}

/// A 1 kHz real-time server with an external force, no grace, and the overload check
/// at more than 3 overruns within 1 s; `policy` applies.
fn overloaded(prefix: &str, policy: OverloadPolicy) -> LoopParts {
    let mut config = Config::default();
    config.excitation.source = Source::External;
    config.server.mode = Mode::Realtime;
    config.server.rate_hz = 1000.0;
    config.integration.dt_s = 1e-3;
    config.server.grace_ticks = 0;
    config.server.max_overruns = 3;
    config.server.overrun_window_s = 1.0;
    config.server.on_overload = policy;
    let (mut setup, plant, input, links, peers) =
        loop_parts(Server::builder().config(config).prefix(prefix));
    setup.late_slots = Some(six_late_slots);
    (setup, plant, input, links, peers)
}

/// Runs the [`overloaded`] loop of `policy` for `max_slots` slots on its own thread,
/// on a prefix of `name`; the thread returns how the loop ended and its links.
fn start_overloaded(
    name: &str,
    policy: OverloadPolicy,
    max_slots: u64,
) -> (std::thread::JoinHandle<(LoopEnd, LoopLinks)>, PeerLinks) {
    let prefix = unique_prefix(name);
    let (mut setup, mut plant, mut input, links, peers) = overloaded(&prefix, policy);
    setup.max_slots = Some(max_slots);
    let (thread, go) = on_loop_thread(&prefix, move |ports| {
        let end = run_loop(ports, &mut plant, &mut input, &setup, &[], &links);
        (end, links)
    });
    go.send(()).unwrap();
    (thread, peers)
}

/// The injected clock: slots 50..=55 wake 2.5 periods late (overruns), the rest on time.
fn six_late_slots(slot: u64) -> u64 {
    if (50..56).contains(&slot) {
        2_500_000
    } else {
        0
    }
}

fn overload_events(peers: &PeerLinks) -> Vec<super::overload::Overload> {
    peers
        .events
        .try_iter()
        .filter_map(|e| match e {
            super::events::LoopEvent::Overload { overload, .. } => Some(overload),
            _ => None,
        })
        .collect()
}

#[test]
fn on_overload_continue_logs_the_overload_and_runs_to_the_end() {
    let (thread, peers) = start_overloaded("overload-continue", OverloadPolicy::Continue, 100);
    let (end, links) = thread.join().unwrap();
    let overruns = links.counters.overruns.load(Ordering::Relaxed);
    assert_eq!(end, LoopEnd::DurationReached);
    assert!(overruns >= 6, "{overruns} overruns");
    let overloads = overload_events(&peers);
    assert!(!overloads.is_empty());
    // The first overload is the fourth injected overrun (slot 53) or earlier (a real one).
    assert_eq!(overloads[0].overruns, 4);
    assert!(overloads[0].tick <= 53, "{:?}", overloads[0]);
    assert_eq!(
        links.counters.run_state.load(Ordering::Relaxed),
        run_state::RUNNING
    );
    assert!(peers.ticks.try_iter().all(|s| s.flags & flags::PAUSED == 0));
}

#[test]
fn on_overload_stop_ends_the_loop_at_the_overload() {
    let (thread, peers) = start_overloaded("overload-stop", OverloadPolicy::Stop, 1_000);
    let (end, links) = thread.join().unwrap();
    let ticks = links.counters.ticks.load(Ordering::Relaxed);
    let LoopEnd::Overload(overload) = end else {
        panic!("{end:?}")
    };
    assert_eq!(overload.overruns, 4);
    assert!(overload.tick <= 53, "{overload:?}");
    assert!(
        ticks <= 54,
        "{ticks} ticks: the loop went on after the overload"
    );
    assert_eq!(overload_events(&peers), [overload]);
    let err = ServeError::Overload {
        tick: overload.tick,
        overruns: overload.overruns,
        window_s: 1.0,
        max_overruns: 3,
    };
    assert_eq!(err.exit_code(), 3);
    assert!(
        err.to_string()
            .starts_with("overload: 4 overruns within 1 s"),
        "{err}"
    );
}

#[test]
fn on_overload_freeze_holds_the_state_flagged_until_resume() {
    use super::channels::{Action, Command};
    let (thread, peers) = start_overloaded("overload-freeze", OverloadPolicy::Freeze, 400);
    // Wait for the frozen samples, then resume from the "control plane".
    let mut seen = Vec::new();
    while !seen
        .iter()
        .any(|s: &super::channels::TickSample| s.flags & flags::PAUSED != 0)
    {
        seen.extend(peers.ticks.recv_timeout(Duration::from_secs(10)));
        assert!(!thread.is_finished(), "the loop ended before it froze");
    }
    // A few frozen ticks before the resume.
    while seen.iter().filter(|s| s.flags & flags::PAUSED != 0).count() < 5 {
        seen.extend(peers.ticks.recv_timeout(Duration::from_secs(10)));
    }
    peers
        .commands
        .send(Command {
            id: 7,
            action: Action::Resume,
        })
        .unwrap();
    let ack = peers.acks.recv_timeout(Duration::from_secs(10)).unwrap();
    assert_eq!(ack.id, 7);
    let (end, links) = thread.join().unwrap();
    let ticks = links.counters.ticks.load(Ordering::Relaxed);
    seen.extend(peers.ticks.try_iter());
    assert_eq!(end, LoopEnd::DurationReached);
    assert!(!overload_events(&peers).is_empty());
    let frozen: Vec<_> = seen
        .iter()
        .filter(|s| s.flags & flags::PAUSED != 0)
        .collect();
    assert!(frozen.len() >= 5);
    // Held: the same tick and state in every frozen sample of the first freeze.
    let first = frozen[0];
    let held = frozen.iter().take_while(|s| s.tick == first.tick).count();
    assert!(held >= 5, "{held} samples held tick {}", first.tick);
    assert!(frozen[..held].iter().all(|s| s.x_m == first.x_m));
    // Stepping again after the resume.
    let after = seen
        .iter()
        .skip_while(|s| s.flags & flags::PAUSED == 0)
        .skip_while(|s| s.flags & flags::PAUSED != 0)
        .count();
    assert!(after > 0, "no tick stepped after the resume");
    assert!(ticks < 400, "frozen ticks were not stepped: {ticks}");
}

/// Opens a listener on `<prefix>/state_event`.
fn state_listener(
    prefix: &str,
) -> (
    iceoryx2::port::listener::Listener<ipc::Service>,
    Node<ipc::Service>,
) {
    let names = ServiceNames::new(prefix);
    let node = peer_node();
    let listener = node
        .service_builder(&names.state_event.as_str().try_into().unwrap())
        .event()
        .open()
        .unwrap()
        .listener_builder()
        .create()
        .unwrap();
    (listener, node)
}

#[test]
fn state_notify_off_publishes_every_sample_without_a_notification() {
    for notify in [true, false] {
        let prefix = unique_prefix("notify");
        let (mut setup, mut plant, mut input, links, peers) = loop_parts(fast_external(&prefix));
        setup.max_slots = Some(200);
        setup.notify_state = notify;
        let (thread, go) = on_loop_thread(&prefix, move |ports| {
            run_loop(ports, &mut plant, &mut input, &setup, &[], &links)
        });
        let peer = Peer::open(&prefix);
        let (listener, _node) = state_listener(&prefix);
        go.send(()).unwrap();
        assert_eq!(thread.join().unwrap(), LoopEnd::DurationReached);
        let mut seen = Vec::new();
        peer.drain(&mut seen);
        assert!(!seen.is_empty(), "notify {notify}: no samples");
        let mut woken = false;
        listener.try_wait(|_| woken = true).unwrap();
        assert_eq!(woken, notify, "notify {notify}");
        assert_eq!(peers.ticks.try_iter().count(), 200);
    }
}

/// An electromagnet plant (stable c2, damped) whose coil voltages come from a
/// controller, in lockstep.
fn electromagnet_lockstep(prefix: &str, ticks: u64) -> (Config, ServerBuilder) {
    let mut config = Config::default();
    config.exciter.kind = vibroplant_plant::ExciterKind::Electromagnet;
    config.plant.c2 = vibroplant_plant::exciter::DEFAULT_C2_N_M;
    config.plant.mu1 = 290.0;
    config.plant.mu_i3 = 500.0;
    config.excitation.source = Source::External;
    config.server.mode = Mode::Lockstep;
    let builder = Server::builder()
        .config(config.clone())
        .prefix(prefix)
        .duration_s(ticks as f64 * config.integration.dt_s);
    (config, builder)
}

/// Runs `builder`'s server and sends `voltage(k)` for every tick k in lockstep;
/// returns the report and the states seen.
fn run_voltage_controller(
    prefix: &str,
    builder: ServerBuilder,
    ticks: u64,
    voltage: impl Fn(u64) -> [f64; 2],
) -> (super::Report, Vec<PlantState>) {
    let server = builder.create().unwrap();
    let runner = std::thread::spawn(move || server.run());
    let names = ServiceNames::new(prefix);
    let node = peer_node();
    let (states, voltages) = loop {
        let opened = (|| -> Result<_, Box<dyn std::error::Error>> {
            let states = node
                .service_builder(&names.state.as_str().try_into()?)
                .publish_subscribe::<PlantState>()
                .open()?
                .subscriber_builder()
                .create()?;
            let voltages = vibroplant_ipc::PlantServices::new(prefix)?
                .voltage(&node)
                .open()?
                .publisher_builder()
                .create()?;
            Ok((states, voltages))
        })();
        match opened {
            Ok(ports) => break ports,
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    };
    let mut seen = Vec::new();
    for tick in 0..ticks {
        let command = vibroplant_schemas::VoltageCommand::new(tick + 1, now_ns(), voltage(tick))
            .for_tick(tick);
        voltages.send_copy(command).unwrap();
        while seen.len() as u64 <= tick {
            while let Some(s) = states.receive().unwrap() {
                seen.push(*s);
            }
            if runner.is_finished() {
                break;
            }
            std::hint::spin_loop();
        }
    }
    let report = runner.join().unwrap().unwrap();
    (report, seen)
}

#[test]
fn lockstep_coil_voltages_equal_an_offline_rig_bit_for_bit_with_nan_and_over_range_counted() {
    let prefix = unique_prefix("coil");
    let ticks = 600;
    let (config, builder) = electromagnet_lockstep(&prefix, ticks);
    let sent = |k: u64| {
        let u = 90.0 * (314.0 * k as f64 * 1e-4).sin();
        match k {
            100 => [f64::NAN, 0.0],   // rejected: the last valid voltages are held
            200 => [1000.0, -1000.0], // saturated to ±exciter.max_voltage_v
            _ => [u.max(0.0), (-u).max(0.0)],
        }
    };
    let (report, seen) = run_voltage_controller(&prefix, builder, ticks, sent);
    assert_eq!(report.ticks, ticks);
    assert_eq!((report.rejected_inputs, report.saturated_inputs), (1, 1));
    // What the server must have applied, from the rules alone.
    let max = config.exciter.max_voltage_v;
    let applied = |k: u64| match k {
        100 => sent(99),
        200 => [max, -max],
        _ => sent(k),
    };
    let mut rig = vibroplant_plant::Rig::new(&config.physics()).unwrap();
    assert_eq!(seen.len() as u64, ticks);
    for state in &seen {
        let k = state.tick;
        let offline = rig.step_coil(applied(k));
        assert_eq!(state.coil_voltage_v, applied(k), "tick {k}");
        assert_eq!(
            state.x_m.map(f64::to_bits),
            offline.x_m.map(f64::to_bits),
            "tick {k}"
        );
        assert_eq!(
            state.v_m_s.map(f64::to_bits),
            offline.v_m_s.map(f64::to_bits)
        );
        let coil = offline.coil.unwrap();
        assert_eq!(state.flux_linkage_wb, coil.flux_wb);
        assert_eq!(state.coil_current_a, coil.current_a);
        assert_eq!(state.gap_m, coil.gap_m);
        assert_eq!(state.force_applied_n.to_bits(), offline.force_n.to_bits());
        assert_eq!(
            state.accel_sensor_v.to_bits(),
            offline.sensed.accel_v.to_bits()
        );
        let expect = match k {
            100 => flags::INPUT_REJECTED,
            200 => flags::INPUT_SATURATED,
            _ => 0,
        };
        assert_eq!(
            state.flags & (flags::INPUT_REJECTED | flags::INPUT_SATURATED),
            expect,
            "tick {k}"
        );
    }
    assert!(
        seen.last().unwrap().coil_current_a[0] > 0.0,
        "the coils carry current"
    );
}

#[test]
fn a_struck_armature_faults_and_freezes_the_plant_at_the_closed_gap() {
    let prefix = unique_prefix("strike");
    let ticks = 400;
    let (_, builder) = electromagnet_lockstep(&prefix, ticks);
    // 400 V DC on group A pulls the armature onto A's core.
    let (report, seen) = run_voltage_controller(&prefix, builder, ticks, |_| [400.0, 0.0]);
    let first = seen
        .iter()
        .position(|s| s.flags & flags::FAULTED != 0)
        .expect("the armature strikes the core within 40 ms at 400 V");
    let struck = &seen[first];
    assert!(
        struck.gap_m[0] < 1e-3,
        "group A's gap closed: {:?}",
        struck.gap_m
    );
    // Frozen from there on.
    assert!(
        seen[first..]
            .iter()
            .all(|s| s.x_m == struck.x_m && s.flags & flags::FAULTED != 0)
    );
    assert!(
        report.ticks < ticks,
        "a faulted lockstep plant stops stepping"
    );
}

/// iceoryx2 0.10 connects a new subscriber inside `Publisher::send` unless
/// `update_connections` ran first. The loop calls `LoopPorts::update_connections` in its
/// wait (the hybrid clock's margin, the lockstep wait), so a peer that joins while the
/// loop waits is connected there and the tick's send keeps to its one allocation (the
/// loan's `Arc`). Pinned both ways: if iceoryx2 stops building connections in `send`,
/// or `update_connections` stops building them, this test says so.
#[test]
fn a_new_subscriber_is_connected_by_update_connections_not_by_the_send() {
    let prefix = unique_prefix("connect");
    let (joined_tx, joined_rx) = bounded::<()>(1);
    let (next_tx, next_rx) = bounded::<()>(1);
    let (thread, go) = on_loop_thread(&prefix, move |ports| {
        let probe = |tick| PlantState {
            tick,
            ..PlantState::default()
        };
        // Warm-up: no subscriber yet.
        ports.send(probe(0)).unwrap();
        let before = allocations();
        ports.send(probe(1)).unwrap();
        let per_send = allocations() - before;

        // A subscriber joins; the send connects it.
        next_tx.send(()).unwrap();
        joined_rx.recv().unwrap();
        let before = allocations();
        ports.send(probe(2)).unwrap();
        let send_after_join = allocations() - before;

        // A second subscriber joins; `update_connections` connects it, the send does not.
        next_tx.send(()).unwrap();
        joined_rx.recv().unwrap();
        let before = allocations();
        ports.update_connections();
        let update = allocations() - before;
        let before = allocations();
        ports.send(probe(3)).unwrap();
        let send_after_update = allocations() - before;
        (per_send, send_after_join, update, send_after_update)
    });
    go.send(()).unwrap();
    next_rx.recv().unwrap();
    let first = Peer::open(&prefix);
    joined_tx.send(()).unwrap();
    next_rx.recv().unwrap();
    let second = Peer::open(&prefix);
    joined_tx.send(()).unwrap();
    let (per_send, send_after_join, update, send_after_update) = thread.join().unwrap();
    assert!(per_send <= 1, "a send allocated {per_send} times");
    assert!(
        send_after_join > per_send,
        "iceoryx2 no longer connects a new subscriber inside send \
         ({send_after_join} allocations): the loop's update_connections may be unneeded"
    );
    assert!(update > 0, "update_connections connected nothing");
    assert_eq!(
        send_after_update, per_send,
        "after update_connections the send should only loan"
    );
    let (mut a, mut b) = (Vec::new(), Vec::new());
    first.drain(&mut a);
    second.drain(&mut b);
    assert!(a.iter().any(|s| s.tick == 3) && b.iter().any(|s| s.tick == 3));
}

#[test]
fn the_supervisor_counts_and_watches_voltage_publishers_beside_force_publishers() {
    let prefix = unique_prefix("watch-voltage");
    let domain = vibroplant_ipc::Domain::from_env().unwrap();
    let mut electromagnet = SupervisorPorts::open(&domain, &prefix, true).unwrap();
    // A force plant's telemetry counts force publishers only (one control server per
    // prefix: the force plant's watch is not opened beside this one).
    let force_only = super::transport::StatusPorts::open(&domain, &prefix, false).unwrap();
    let (force_node, voltage_node) = (peer_node(), peer_node());
    let services = vibroplant_ipc::PlantServices::new(&prefix).unwrap();
    let force = services
        .force(&force_node)
        .open()
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let voltage_publisher = |node: &Node<ipc::Service>| {
        services
            .voltage(node)
            .open()
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap()
    };
    let voltage = voltage_publisher(&voltage_node);
    assert_eq!(electromagnet.connected_controllers(), 2);
    // One client with both publishers is one controller.
    let both = voltage_publisher(&force_node);
    assert_eq!(electromagnet.connected_controllers(), 2);
    drop(both);
    assert_eq!(force_only.connected_controllers(), 1);
    let mut left = Vec::new();
    electromagnet.watch(false, |origin, why| left.push((origin, why)));
    assert_eq!(left, [], "both publishers are alive");

    let voltage_origin = voltage.id().value();
    drop(voltage);
    electromagnet.watch(false, |origin, why| left.push((origin, why)));
    assert_eq!(left, [(voltage_origin, Departure::Gone)]);
    assert_eq!(electromagnet.connected_controllers(), 1);
    // The full scan (dead nodes) agrees: nothing else left.
    electromagnet.scan(|origin, why| left.push((origin, why)));
    assert_eq!(left.len(), 1, "{left:?}");

    let force_origin = force.id().value();
    drop(force);
    electromagnet.watch(false, |origin, why| left.push((origin, why)));
    assert_eq!(left[1..], [(force_origin, Departure::Gone)]);
    assert_eq!(electromagnet.connected_controllers(), 0);
    assert_eq!(force_only.connected_controllers(), 0);
}

/// A flood of 20 000 far-future commands while a lockstep server waits for tick 0:
/// every one is counted — rejected (too far ahead), or overwritten in the force buffer
/// before the loop read it (a gap in the flood's `seq`) — and the counts are current
/// while the loop still waits, not at its next tick. A lockstep controller on its own
/// publisher then runs every tick with its own commands.
#[test]
fn a_flood_while_a_lockstep_server_waits_is_counted_at_once_and_a_controller_still_runs() {
    const FLOOD: u64 = 20_000;
    const TICKS: u64 = 100;
    let prefix = unique_prefix("flood");
    let mut config = Config::default();
    config.excitation.source = Source::External;
    config.server.mode = Mode::Lockstep;
    let builder = Server::builder().config(config).prefix(&prefix);
    let (mut setup, mut plant, mut input, links, _peers) = loop_parts(builder);
    setup.max_slots = Some(TICKS);
    let counters = links.counters.clone();
    let (thread, go) = on_loop_thread(&prefix, move |ports| {
        let end = run_loop(ports, &mut plant, &mut input, &setup, &[], &links);
        (end, input.counts())
    });
    let flood = Peer::open(&prefix);
    let controller = Peer::open(&prefix);
    go.send(()).unwrap();
    let far = |seq: u64| ForceCommand::new(seq, now_ns(), 1.0).for_tick(1_000_000 + seq);
    let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
    let counted = || get(&counters.rejected_inputs) + get(&counters.overflowed_commands);
    let until_counted = |n: u64| {
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while counted() < n {
            assert!(
                std::time::Instant::now() < deadline,
                "after 30 s, {} of {n} flood commands counted while the loop waits",
                counted()
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    // The loop knows a publisher's numbering from the first command it reads of it
    // (a publisher may start anywhere: a client that reconnected numbers on).
    flood.forces.send_copy(far(1)).unwrap();
    until_counted(1);
    for seq in 2..=FLOOD {
        flood.forces.send_copy(far(seq)).unwrap();
    }
    until_counted(FLOOD);
    assert_eq!(counted(), FLOOD);
    assert_eq!(get(&counters.ticks), 0, "the loop still waits for tick 0");
    eprintln!(
        "flood of {FLOOD}: {} rejected, {} overflowed, counted while the loop waits",
        get(&counters.rejected_inputs),
        get(&counters.overflowed_commands)
    );
    let seen = controller.drive_lockstep(TICKS);
    let (end, counts) = thread.join().unwrap();
    assert_eq!(end, LoopEnd::DurationReached);
    assert_eq!(counts.rejected + counts.overflowed, FLOOD);
    let ticks: Vec<u64> = seen.iter().map(|s| s.tick).collect();
    assert_eq!(ticks, (0..TICKS).collect::<Vec<_>>());
    assert!(
        seen.iter()
            .all(|s| s.force_applied_n == s.tick as f64 && s.applied_seq == s.tick + 1)
    );
}
