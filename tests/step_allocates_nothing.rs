//! `Stepper::step`, `Rig::step` and the conveying particle's `Particle::step` allocate
//! nothing: counted by a global allocator, for both integrators, with and without the
//! built-in source, and for the particle through stick, slide and flight.
//!
//! The count is the test thread's own: the test harness's main thread allocates
//! while the test runs (it once added 4 to a process-wide counter on CI).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use vibroplant::{Config, Integrator, MassState, Rig, Stepper};

struct Counting;

thread_local! {
    // Const-initialized without a destructor: reading it never allocates.
    static THIS_THREAD: Cell<usize> = const { Cell::new(0) };
}

/// Allocations made so far by the calling thread.
fn allocations() -> usize {
    THIS_THREAD.with(Cell::get)
}

// SAFETY: forwards to the system allocator; the counter is a const thread-local.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        THIS_THREAD.with(|n| n.set(n.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        THIS_THREAD.with(|n| n.set(n.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_allocates_nothing() {
    let config = Config::default();
    for integrator in [Integrator::Exact, Integrator::Rk4] {
        for sine in [None, config.excitation.sine()] {
            let mut stepper = Stepper::new(&config.plant, 1e-4, integrator, sine).unwrap();
            let mut state = MassState::default();
            let before = allocations();
            for k in 0..10_000u32 {
                stepper.step(&mut state, f64::from(k % 7));
            }
            let after = allocations();
            assert_eq!(
                after - before,
                0,
                "{integrator} with sine {sine:?} allocated"
            );
            assert!(state.is_finite());
            let mut rig = Rig::with_stepper(stepper);
            let before = allocations();
            for k in 0..10_000u32 {
                std::hint::black_box(rig.step(f64::from(k % 7)));
            }
            let after = allocations();
            assert_eq!(after - before, 0, "Rig::step, {integrator}, sine {sine:?}");
            assert!(!rig.is_faulted());
        }
    }
    // The counter works: a Vec allocates.
    let before = allocations();
    let v: Vec<u8> = Vec::with_capacity(std::hint::black_box(16));
    assert!(allocations() > before);
    drop(v);
}

#[test]
fn particle_step_allocates_nothing() {
    use vibroplant::plant::conveying::{ConveyingConfig, Particle, Surface, TrayPoint, TrayTick};
    let surface = Surface::new(&ConveyingConfig::default());
    let (a, omega, n) = (0.5e-3, std::f64::consts::TAU * 50.0, 200u32);
    let tray = |k: u32| {
        TrayPoint::sine(
            a,
            omega,
            std::f64::consts::TAU * f64::from(k % n) / f64::from(n),
        )
    };
    let mut particle = Particle::on_tray(&surface, tray(0));
    let (mut events, mut flight_s) = (0, 0.0);
    let before = allocations();
    for k in 0..20_000u32 {
        let tick = TrayTick::between(tray(k), tray(k + 1), 1e-4);
        let phases = particle.step(&surface, &tick);
        events += phases.events;
        flight_s += phases.flight_s;
    }
    let after = allocations();
    assert_eq!(after - before, 0, "Particle::step allocated");
    // It went through its phases (Γ ≈ 2.1: thrown once a period, sliding after landing).
    assert!(
        events >= 200 && flight_s > 1.0,
        "{events} events, {flight_s} s in flight"
    );
}
