//! The receive path of a connected `PlantClient` never allocates, and the
//! send path makes only the one allocation iceoryx2 0.10 itself makes per
//! loaned sample (`Publisher::loan_uninit` boxes a 48-byte `Rc` of shared
//! chunk state; `send_copy` loans too). A counting global allocator watches
//! `send_force`, `send_force_for_tick`, `latest_state`, `wait_state`,
//! `next_state`, `status` and `RoundTrip::record` for a thousand cycles in
//! both wait modes.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use common::{FakeServer, TestResult};
use vibroplant_client::testing::unique_prefix;
use vibroplant_client::{PlantClient, RoundTrip, WaitMode};

struct CountingAllocator;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the thread-locals are const
// initialized and never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Runs `f` and returns how many allocations it made on this thread.
fn allocations<T>(f: impl FnOnce() -> T) -> (T, u64) {
    ALLOCATIONS.with(|n| n.set(0));
    COUNTING.with(|c| c.set(true));
    let out = f();
    COUNTING.with(|c| c.set(false));
    (out, ALLOCATIONS.with(Cell::get))
}

fn no_allocations_in_steady_state(mode: WaitMode) -> TestResult {
    let prefix = unique_prefix("alloc");
    let mut server = FakeServer::new(&prefix)?;
    let mut client = PlantClient::builder().prefix(&prefix).wait(mode).create()?;
    let mut latency = RoundTrip::new();
    server.status.send_copy(Default::default())?;
    // Warm up: the first receive connects the ports.
    server.publish(None)?;
    client.wait_state(Duration::from_secs(5))?;
    client.status()?;

    let mut receive_allocations = 0;
    let mut send_allocations = 0;
    for i in 0..1000u64 {
        let (seq, n) = allocations(|| client.send_force(i as f64));
        send_allocations += n;
        let cmd = server.latest_force()?.ok_or("no force")?;
        assert_eq!(cmd.seq, seq?);
        server.publish(Some(cmd))?;
        let (state, n) = allocations(|| {
            let state = client.wait_state(Duration::from_secs(5));
            if let Ok(state) = &state {
                latency.record(state);
            }
            state
        });
        receive_allocations += n;
        state?;
        server.publish(None)?;
        let (state, n) = allocations(|| client.next_state(Duration::from_secs(5)));
        receive_allocations += n;
        state?;
        let (sent, n) = allocations(|| client.send_force_for_tick(i, 1.0));
        sent?;
        send_allocations += n;
        let (status, n) = allocations(|| client.status());
        status?;
        receive_allocations += n;
        let (state, n) = allocations(|| client.latest_state());
        receive_allocations += n;
        assert!(state?.is_none());
        server.latest_force()?;
    }
    assert_eq!(
        receive_allocations, 0,
        "allocations on the receive path ({mode:?})"
    );
    assert!(
        send_allocations <= 2000,
        "{send_allocations} allocations in 2000 sends ({mode:?}): more than iceoryx2's one per loan"
    );
    assert_eq!(latency.summary().count, 1000);
    Ok(())
}

#[test]
fn receive_does_not_allocate_and_send_only_in_the_iceoryx2_loan_event() -> TestResult {
    no_allocations_in_steady_state(WaitMode::Event)
}

#[test]
fn receive_does_not_allocate_and_send_only_in_the_iceoryx2_loan_spin() -> TestResult {
    no_allocations_in_steady_state(WaitMode::Spin)
}
