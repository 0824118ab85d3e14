//! ns per plant step: `exact` (held external force, and with the built-in sine)
//! and `rk4`, and one `Rig` tick (step, accelerations, fault check) as the server
//! runs it. Run: `cargo bench --bench step`.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use vibroplant::{Config, Integrator, MassState, Model, Rig, Stepper};

fn bench_step(c: &mut Criterion) {
    let config = Config::default();
    let p = &config.plant;
    let dt = config.integration.dt_s;
    let sine = config.excitation.sine();
    let cases = [
        ("exact/external_force", Integrator::Exact, None),
        ("exact/internal_sine", Integrator::Exact, sine),
        ("rk4/external_force", Integrator::Rk4, None),
        ("rk4/internal_sine", Integrator::Rk4, sine),
    ];
    for (name, integrator, sine) in cases {
        let mut stepper = Stepper::new(p, dt, integrator, sine).unwrap();
        let mut state = MassState::default();
        c.bench_function(name, |b| {
            b.iter(|| {
                let f = stepper.step(&mut state, black_box(1.0));
                black_box(f)
            })
        });
    }
    let mut rig = Rig::new(&config.physics()).unwrap();
    c.bench_function("rig/tick_internal_sine", |b| {
        b.iter(|| black_box(rig.step(black_box(1.0))))
    });
}

/// Baseline in the same run: the plain `Φ z + Γ p` product (nalgebra, f64, no
/// compensation) that the exact stepper refines.
fn bench_plain_product(c: &mut Criterion) {
    let config = Config::default();
    let a = Model::new(&config.plant);
    let dt = config.integration.dt_s;
    let phi = (a.a() * dt).exp();
    let gamma = phi * a.b_input() * dt; // any vector: the cost is what is measured
    let mut z = nalgebra::Vector6::zeros();
    c.bench_function("baseline/plain_phi_z_plus_gamma_p", |b| {
        b.iter(|| {
            z = phi * z + gamma * black_box(1.0);
            black_box(z[0])
        })
    });
}

criterion_group!(benches, bench_step, bench_plain_product);
criterion_main!(benches);
