//! `Stepper::step` and `Rig::step` allocate nothing: counted by a global
//! allocator, for both integrators, with and without the built-in source.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use vibroplant::{Config, Integrator, MassState, Rig, Stepper};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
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
            let before = ALLOCATIONS.load(Ordering::Relaxed);
            for k in 0..10_000u32 {
                stepper.step(&mut state, f64::from(k % 7));
            }
            let after = ALLOCATIONS.load(Ordering::Relaxed);
            assert_eq!(
                after - before,
                0,
                "{integrator} with sine {sine:?} allocated"
            );
            assert!(state.is_finite());
            let mut rig = Rig::with_stepper(stepper);
            let before = ALLOCATIONS.load(Ordering::Relaxed);
            for k in 0..10_000u32 {
                std::hint::black_box(rig.step(f64::from(k % 7)));
            }
            let after = ALLOCATIONS.load(Ordering::Relaxed);
            assert_eq!(after - before, 0, "Rig::step, {integrator}, sine {sine:?}");
            assert!(!rig.is_faulted());
        }
    }
    // The counter works: a Vec allocates.
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let v: Vec<u8> = Vec::with_capacity(std::hint::black_box(16));
    assert!(ALLOCATIONS.load(Ordering::Relaxed) > before);
    drop(v);
}
