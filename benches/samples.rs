//! ns per sample encode/decode: writing a `PlantState` / `ForceCommand` into uninitialized
//! memory and reading it back (what loan–write and receive do to the payload), and the full
//! iceoryx2 loan → write → send → receive of one sample in one process.
//! Run: `cargo bench --bench samples`.

use std::hint::black_box;
use std::mem::MaybeUninit;

use criterion::{Criterion, criterion_group, criterion_main};
use iceoryx2::prelude::*;
use vibroplant::schemas::{ForceCommand, PlantState, SCHEMA_VERSION, flags};

/// A state as the server writes it each tick.
fn state(tick: u64) -> PlantState {
    let t = tick as f64 * 1e-4;
    PlantState {
        schema_version: SCHEMA_VERSION,
        flags: flags::INPUT_STALE,
        tick,
        sim_time_s: t,
        x_m: [1e-3 * t.sin(), 2e-3 * t.cos(), 3e-4],
        v_m_s: [0.1, -0.2, 0.3],
        a_m_s2: [10.0, -20.0, 30.0],
        force_applied_n: 480.0,
        applied_seq: tick,
        applied_sent_at_ns: 1_000 + tick,
        published_at_ns: 2_000 + tick,
        coil_voltage_v: [86.0 * t.sin().max(0.0), 0.0],
        coil_current_a: [2.7, 2.6],
        flux_linkage_wb: [0.12, 0.11],
        gap_m: [1.4e-3, 1.6e-3],
        accel_sensor_v: 0.25,
        coil_current_sensed_a: [2.7, 2.6],
    }
}

fn bench_encode_decode(c: &mut Criterion) {
    let mut slot = MaybeUninit::<PlantState>::uninit();
    let mut tick = 0;
    c.bench_function("plant_state/write_maybe_uninit", |b| {
        b.iter(|| {
            tick += 1;
            black_box(&mut slot).write(state(black_box(tick)));
        })
    });
    let written = slot.write(state(7));
    let written = &*written;
    c.bench_function("plant_state/read", |b| {
        b.iter(|| {
            let s: PlantState = *black_box(written);
            black_box(s.x_m[0] + s.v_m_s[0] + s.published_at_ns as f64)
        })
    });

    let mut slot = MaybeUninit::<ForceCommand>::uninit();
    let mut seq = 0;
    c.bench_function("force_command/write_maybe_uninit", |b| {
        b.iter(|| {
            seq += 1;
            let command = ForceCommand::new(black_box(seq), black_box(seq * 3), 12.5).for_tick(seq);
            black_box(&mut slot).write(command);
        })
    });
    let command = ForceCommand::new(1, 2, 3.0).for_tick(4);
    c.bench_function("force_command/read_and_validate", |b| {
        b.iter(|| {
            let cmd: ForceCommand = *black_box(&command);
            black_box(
                cmd.schema_version == SCHEMA_VERSION
                    && cmd.force_n.is_finite()
                    && cmd.is_lockstep(),
            )
        })
    });
}

/// A service name no other process uses.
fn unique_name(leaf: &str) -> ServiceName {
    format!("vibroplant-bench/samples-{}/{leaf}", std::process::id())
        .as_str()
        .try_into()
        .expect("service name")
}

/// loan_uninit → write_payload → send → receive → read of one `PlantState`, publisher and
/// subscriber in one process (no wake-up: the cost of the calls themselves), for the
/// process-local and the inter-process (`ipc`, shared memory) service.
///
/// `ipc_server_config` sizes the service like the server's `state` service (16 subscribers
/// × 1024 samples, history 1) and the subscriber like `PlantClient`'s (the largest buffer);
/// the others use one subscriber with a 1-sample buffer, like the raw ping-pong rows of
/// `benches/latency.rs`.
fn bench_loan_send_receive(c: &mut Criterion) {
    loan_send_receive::<local::Service>(c, "local", Sizing::PingPong);
    loan_send_receive::<ipc::Service>(c, "ipc", Sizing::PingPong);
    loan_send_receive::<ipc::Service>(c, "ipc_server_config", Sizing::Server);
}

#[derive(Clone, Copy)]
enum Sizing {
    PingPong,
    Server,
}

fn loan_send_receive<S: Service>(c: &mut Criterion, kind: &str, sizing: Sizing) {
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .expect("node");
    let name = unique_name(&format!("state-{kind}"));
    let (max_subscribers, buffer, history) = match sizing {
        Sizing::PingPong => (1, 1, 0),
        Sizing::Server => (16, 1024, 1),
    };
    let service = node
        .service_builder(&name)
        .publish_subscribe::<PlantState>()
        .max_publishers(1)
        .max_subscribers(max_subscribers)
        .subscriber_max_buffer_size(buffer)
        .history_size(history)
        .enable_safe_overflow(true)
        .create()
        .expect("service");
    let publisher = service
        .publisher_builder()
        .max_loaned_samples(1)
        .create()
        .expect("publisher");
    let subscriber = service
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .expect("subscriber");
    let mut tick = 0;
    c.bench_function(
        &format!("plant_state/loan_write_send_receive_{kind}"),
        |b| {
            b.iter(|| {
                tick += 1;
                let sample = publisher.loan_uninit().expect("loan");
                sample.write_payload(state(tick)).send().expect("send");
                let received = subscriber.receive().expect("receive").expect("a sample");
                black_box(received.payload().tick)
            })
        },
    );
}

/// `Notifier::notify` on an `ipc` event service with one listener in the same process:
/// drained after every notification (each one sends a datagram to the listener's socket)
/// and never drained (the listener's counting bit set is already set), the two cases of the
/// server's `state_event` with an event-waiting and a spinning controller. And the clock
/// read every tick makes several of.
fn bench_notify_and_clock(c: &mut Criterion) {
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("node");
    let event = node
        .service_builder(&unique_name("event"))
        .event()
        .create()
        .expect("event service");
    let notifier = event.notifier_builder().create().expect("notifier");
    let listener = event.listener_builder().create().expect("listener");
    c.bench_function("event/notify_then_drain", |b| {
        b.iter(|| {
            notifier.notify().expect("notify");
            listener.try_wait(|_| {}).expect("try_wait")
        })
    });
    c.bench_function("event/notify_undrained_listener", |b| {
        b.iter(|| notifier.notify().expect("notify"))
    });
    c.bench_function("clock/now_ns", |b| b.iter(vibroplant::server::rt::now_ns));
}

criterion_group!(
    benches,
    bench_encode_decode,
    bench_loan_send_receive,
    bench_notify_and_clock
);
criterion_main!(benches);
