//! ns per plant step: `exact` (held external force, and with the built-in sine)
//! and `rk4`, one `Rig` tick (step, accelerations, fault check) as the server
//! runs it, and one tick of the electromagnet plant (`exciter.kind =
//! electromagnet`: RK4 substeps of the coupled system) under its built-in
//! half-wave supply and under held external voltages. Run: `cargo bench --bench step`.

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
    bench_electromagnet(c);
}

/// The damped paper plant with the default exciter and its stable c2.
fn electromagnet(source: vibroplant::Source) -> vibroplant::PlantConfig {
    let mut config = Config::default().physics();
    config.exciter.kind = vibroplant::ExciterKind::Electromagnet;
    config.plant.c2 = vibroplant::plant::exciter::DEFAULT_C2_N_M;
    config.plant.mu1 = 290.0;
    config.plant.mu_i3 = 500.0;
    config.excitation.source = source;
    config
}

fn bench_electromagnet(c: &mut Criterion) {
    let mut rig = Rig::new(&electromagnet(vibroplant::Source::Internal)).unwrap();
    c.bench_function("electromagnet/tick_half_wave", |b| {
        b.iter(|| black_box(rig.step_coil(black_box([0.0; 2]))))
    });
    // One period of a sampled half-wave at 50 Hz, held per tick.
    let period: Vec<[f64; 2]> = (0..200)
        .map(|k| {
            let u = 86.0 * (std::f64::consts::TAU * k as f64 / 200.0).sin();
            [u.max(0.0), (-u).max(0.0)]
        })
        .collect();
    let mut rig = Rig::new(&electromagnet(vibroplant::Source::External)).unwrap();
    let mut k = 0;
    c.bench_function("electromagnet/tick_external_voltage", |b| {
        b.iter(|| {
            k = (k + 1) % period.len();
            black_box(rig.step_coil(black_box(period[k])))
        })
    });
    assert!(!rig.is_faulted(), "the benchmarked plant struck the core");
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
