//! The plant core checked against analytical solutions that share none of the
//! code paths they check: a real 6×6 solve of eq. (9), the paper's closed form
//! eq. (11), one matrix exponential `e^{At}` over the whole horizon, and energy.

use crate::analysis::{complex_amplitudes, modes, steady_state};
use crate::model::{MassState, Model};
use crate::params::PlantParams;
use crate::stepper::{Integrator, Sine, Stepper};
use nalgebra::{Complex, Matrix6, SMatrix, SVector, Vector3, Vector6};
use rand::{Rng, SeedableRng, rngs::StdRng};

fn random_plant(rng: &mut StdRng, damped: bool) -> PlantParams {
    let mut log_uniform = |lo: f64, hi: f64| (rng.random_range(lo.ln()..hi.ln())).exp();
    let mut p = PlantParams {
        m_a: log_uniform(5.0, 200.0),
        m_n: log_uniform(5.0, 200.0),
        m_p: log_uniform(0.5, 20.0),
        c1: log_uniform(1e4, 5e6),
        c2: log_uniform(1e2, 1e6),
        c_i3: log_uniform(1e3, 1e6),
        ..Default::default()
    };
    if damped {
        p.mu1 = log_uniform(5.0, 2000.0);
        p.mu2 = log_uniform(5.0, 500.0);
        p.mu_i3 = log_uniform(5.0, 500.0);
    }
    p
}

fn rel_err_vec<const N: usize>(a: &SVector<f64, N>, b: &SVector<f64, N>) -> f64 {
    (a - b).norm() / b.norm().max(f64::MIN_POSITIVE)
}

/// Steady state from the real form of eq. (9): with `X = Xr + i Xi`,
/// `[[K−ω²M, −ωD], [ωD, K−ω²M]] [Xr; Xi] = [bP; 0]`.
fn steady_state_real_solve(p: &PlantParams, amp: f64, w: f64) -> [Complex<f64>; 3] {
    let m = Model::new(p);
    let kd = m.k - m.m * (w * w);
    let mut big = Matrix6::zeros();
    big.fixed_view_mut::<3, 3>(0, 0).copy_from(&kd);
    big.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-m.d * w));
    big.fixed_view_mut::<3, 3>(3, 0).copy_from(&(m.d * w));
    big.fixed_view_mut::<3, 3>(3, 3).copy_from(&kd);
    let mut rhs = Vector6::zeros();
    rhs.fixed_rows_mut::<3>(0).copy_from(&(m.b * amp));
    let s = big.lu().solve(&rhs).expect("non-singular");
    std::array::from_fn(|i| Complex::new(s[i], s[i + 3]))
}

#[test]
fn steady_state_matches_a_direct_real_solve_of_eq_9_on_random_damped_plants() {
    let mut rng = StdRng::seed_from_u64(9);
    for _ in 0..500 {
        let damped = rng.random_bool(0.8);
        let p = random_plant(&mut rng, damped);
        let amp = rng.random_range(1.0..1000.0);
        let w = rng.random_range(10.0..2000.0);
        let Ok(ss) = steady_state(&p, amp, w) else {
            panic!("damped/random plant resonant at {w}: {p:?}")
        };
        let x = steady_state_real_solve(&p, amp, w);
        for (i, xi) in x.iter().enumerate() {
            let a = xi.norm();
            assert!(
                (ss.amplitude_m[i] - a).abs() <= 1e-9 * a,
                "A{i}: {} vs {a}",
                ss.amplitude_m[i]
            );
            // Compare phases through the complex amplitude, robust to the ±π cut.
            let ours = Complex::from_polar(ss.amplitude_m[i], ss.phase_rad[i]);
            assert!((ours - xi).norm() <= 1e-9 * a, "phase {i}: {ours} vs {xi}");
            assert!(
                ss.phase_rad[i] > -std::f64::consts::PI && ss.phase_rad[i] <= std::f64::consts::PI
            );
        }
    }
}

/// Eq. (11) as printed, with the notation of eq. (10).
fn eq_11(p: &PlantParams, amp: f64, w: f64) -> [f64; 3] {
    let k11 = p.c1 - p.m_a * w * w;
    let k12 = -p.c1;
    let k21 = k12;
    let k22 = p.c1 + p.c2 + p.c_i3 - p.m_n * w * w;
    let k23 = -p.c2;
    let k32 = k23;
    let k33 = p.c2 - p.m_p * w * w;
    let den = k12 * k21 * k33 - k11 * k22 * k33 + k11 * k23 * k32;
    [
        -amp * k12 * (k23 + k33) / den,
        amp * k11 * (k23 + k33) / den,
        -amp * (k11 * k32 - k12 * k21 + k22 * k11) / den,
    ]
}

#[test]
fn undamped_steady_state_matches_eq_11_on_random_plants() {
    let mut rng = StdRng::seed_from_u64(11);
    for _ in 0..500 {
        let mut p = random_plant(&mut rng, false);
        if rng.random_bool(0.3) {
            p.c2 = 0.0;
        }
        let amp = rng.random_range(1.0..1000.0);
        let w = rng.random_range(10.0..2000.0);
        let x = complex_amplitudes(&p, amp, w).unwrap();
        let printed = eq_11(&p, amp, w);
        for i in 0..3 {
            // Undamped: X is real; x(t) = X sin ωt.
            assert!(x[i].im.abs() <= 1e-12 * x[i].norm());
            assert!(
                (x[i].re - printed[i]).abs() <= 1e-9 * printed[i].abs(),
                "X{i}"
            );
        }
    }
}

/// `z(t)` for `P sin ωt` from rest at t = 0, in closed form: the steady-state
/// particular solution plus `e^{At}` applied to the initial mismatch.
fn closed_form_sine(p: &PlantParams, sine: Sine, t: f64) -> Vector6<f64> {
    let x = complex_amplitudes(p, sine.amplitude_n, sine.omega_rad_s).unwrap();
    let w = sine.omega_rad_s;
    let particular = |t: f64| {
        let e = Complex::from_polar(1.0, w * t);
        let mut z = Vector6::zeros();
        for i in 0..3 {
            z[i] = (x[i] * e).im;
            z[i + 3] = (x[i] * Complex::new(0.0, w) * e).im;
        }
        z
    };
    let a = Model::new(p).a();
    particular(t) + (a * t).exp() * (Vector6::zeros() - particular(0.0))
}

#[test]
fn exact_matches_closed_form_sine_response_of_random_damped_plants() {
    let mut rng = StdRng::seed_from_u64(7);
    let dt = 1e-4;
    for _ in 0..20 {
        let p = random_plant(&mut rng, true);
        let sine = Sine {
            amplitude_n: rng.random_range(10.0..1000.0),
            omega_rad_s: rng.random_range(50.0..1500.0),
        };
        let mut stepper = Stepper::new(&p, dt, Integrator::Exact, Some(sine)).unwrap();
        let mut state = MassState::default();
        let checkpoints: Vec<u64> = (0..4).map(|_| rng.random_range(1..6000)).collect();
        let last = *checkpoints.iter().max().unwrap();
        for k in 1..=last {
            stepper.step(&mut state, 0.0);
            if checkpoints.contains(&k) {
                let reference = closed_form_sine(&p, sine, k as f64 * dt);
                let e = rel_err_vec(&state.z, &reference);
                assert!(e < 1e-9, "tick {k}: rel err {e:e} for {p:?} {sine:?}");
            }
        }
    }
}

#[test]
fn exact_matches_closed_form_response_to_held_forces() {
    // A staircase force, each level held for a random number of ticks: on each
    // segment z(t) = z_eq + e^{A(t−t0)} (z(t0) − z_eq), z_eq = −A⁻¹ B F.
    let mut rng = StdRng::seed_from_u64(5);
    let dt = 1e-4;
    for _ in 0..20 {
        let p = random_plant(&mut rng, true);
        let m = Model::new(&p);
        let (a, b) = (m.a(), m.b_input());
        let a_inv = a.try_inverse().unwrap();
        let mut stepper = Stepper::new(&p, dt, Integrator::Exact, None).unwrap();
        let mut state = MassState::default();
        let mut reference = Vector6::zeros();
        for _ in 0..5 {
            let force = rng.random_range(-500.0..500.0);
            let ticks = rng.random_range(1..2000);
            for _ in 0..ticks {
                stepper.step(&mut state, force);
            }
            let z_eq = -(a_inv * b) * force;
            reference = z_eq + (a * (ticks as f64 * dt)).exp() * (reference - z_eq);
            let e = rel_err_vec(&state.z, &reference);
            assert!(e < 1e-9, "rel err {e:e}");
        }
    }
}

#[test]
fn exact_settles_onto_the_steady_state() {
    let mut rng = StdRng::seed_from_u64(3);
    let dt = 1e-4;
    for _ in 0..5 {
        let mut p = random_plant(&mut rng, true);
        // Strong damping so transients die within the run.
        p.mu1 *= 20.0;
        p.mu2 *= 20.0;
        p.mu_i3 *= 20.0;
        let sine = Sine {
            amplitude_n: 480.0,
            omega_rad_s: rng.random_range(100.0..800.0),
        };
        let a = Model::new(&p).a();
        let slowest = a
            .complex_eigenvalues()
            .iter()
            .map(|l| -l.re)
            .fold(f64::INFINITY, f64::min);
        let ticks = ((40.0 / slowest) / dt).ceil() as u64;
        if ticks > 2_000_000 {
            continue;
        }
        let mut stepper = Stepper::new(&p, dt, Integrator::Exact, Some(sine)).unwrap();
        let mut state = MassState::default();
        for _ in 0..ticks {
            stepper.step(&mut state, 0.0);
        }
        let x = complex_amplitudes(&p, sine.amplitude_n, sine.omega_rad_s).unwrap();
        let phase = Complex::from_polar(1.0, sine.omega_rad_s * ticks as f64 * dt);
        let steady = Vector3::from_fn(|i, _| (x[i] * phase).im);
        let e = rel_err_vec(&state.x(), &steady);
        assert!(e < 1e-9, "{e:e} after {ticks} ticks");
    }
}

#[test]
fn rk4_converges_at_fourth_order() {
    let p = PlantParams {
        mu1: 50.0,
        c2: 1500.0,
        ..Default::default()
    };
    let sine = None;
    let t_end = 0.2;
    let run = |dt: f64, integrator| {
        let mut s = Stepper::new(&p, dt, integrator, sine).unwrap();
        let mut state = MassState::new(0, Vector6::new(1e-3, -1e-3, 0.0, 0.0, 0.0, 0.0));
        for _ in 0..(t_end / dt).round() as u64 {
            s.step(&mut state, 0.0);
        }
        state.z
    };
    let exact = run(1e-4, Integrator::Exact);
    let e1 = (run(4e-4, Integrator::Rk4) - exact).norm();
    let e2 = (run(2e-4, Integrator::Rk4) - exact).norm();
    let e3 = (run(1e-4, Integrator::Rk4) - exact).norm();
    for (coarse, fine) in [(e1, e2), (e2, e3)] {
        let ratio = coarse / fine;
        assert!(
            (14.5..17.5).contains(&ratio),
            "error ratio {ratio} ({coarse:e} / {fine:e})"
        );
    }
}

#[test]
fn rk4_refuses_a_step_outside_its_stability_region() {
    let p = PlantParams::default();
    let w_max = modes(&p).last().unwrap().frequency_hz * 2.0 * std::f64::consts::PI;
    let bound = 2.0 * 2f64.sqrt() / w_max; // undamped: |R(iy)| ≤ 1 iff y ≤ 2√2
    assert!(Stepper::new(&p, 0.99 * bound, Integrator::Rk4, None).is_ok());
    let e = Stepper::new(&p, 1.01 * bound, Integrator::Rk4, None).unwrap_err();
    assert_eq!(e.field, "integration.dt_s");
    assert!(e.to_string().contains("stability region"), "{e}");
    // The exact integrator has no such limit.
    assert!(Stepper::new(&p, 100.0 * bound, Integrator::Exact, None).is_ok());
}

#[test]
fn exact_conserves_energy_of_the_undamped_unforced_plant_over_a_million_steps() {
    let p = PlantParams {
        c2: 1500.0,
        ..Default::default()
    };
    let model = Model::new(&p);
    let mut state = MassState::new(0, Vector6::new(1e-3, -2e-3, 0.5e-3, 0.1, -0.05, 0.2));
    let e0 = model.energy(&state.x(), &state.v());
    let mut stepper = Stepper::new(&p, 1e-4, Integrator::Exact, None).unwrap();
    let mut worst: f64 = 0.0;
    for k in 0..1_000_000u64 {
        stepper.step(&mut state, 0.0);
        if k % 1000 == 0 {
            let e = model.energy(&state.x(), &state.v());
            worst = worst.max((e - e0).abs() / e0);
        }
    }
    eprintln!("exact: worst relative energy drift over 1e6 steps {worst:e}");
    assert!(worst < 1e-12, "energy drift {worst:e}");
}

#[test]
fn same_inputs_by_tick_give_bit_identical_states() {
    let p = PlantParams::default();
    let sine = Some(Sine {
        amplitude_n: 480.0,
        omega_rad_s: 314.0,
    });
    let run = || {
        let mut s = Stepper::new(&p, 1e-4, Integrator::Exact, sine).unwrap();
        let mut state = MassState::default();
        let mut bits = Vec::new();
        for k in 0..5000u64 {
            s.step(&mut state, (k as f64 * 0.37).sin());
            bits.extend(state.z.iter().map(|v| v.to_bits()));
        }
        bits
    };
    assert_eq!(run(), run());
}

#[test]
fn free_armature_is_reported_as_a_rigid_body_mode() {
    let m = modes(&PlantParams::default());
    let rigid: Vec<_> = m.iter().filter(|m| m.rigid_body).collect();
    assert_eq!(rigid.len(), 1);
    assert_eq!(rigid[0].frequency_hz, 0.0);
    assert_eq!(rigid[0].shape, [0.0, 0.0, 1.0]);
    let c2 = PlantParams {
        c2: 1500.0,
        ..Default::default()
    };
    assert!(modes(&c2).iter().all(|m| !m.rigid_body));
}

#[test]
fn modes_solve_the_generalized_eigenproblem() {
    let mut rng = StdRng::seed_from_u64(13);
    for _ in 0..100 {
        let p = random_plant(&mut rng, false);
        let m = Model::new(&p);
        for mode in modes(&p) {
            let v = Vector3::from(mode.shape);
            let w2 = (2.0 * std::f64::consts::PI * mode.frequency_hz).powi(2);
            let residual = (m.k * v - m.m * v * w2).norm() / (m.k * v).norm().max(m.m.norm() * w2);
            assert!(residual < 1e-9, "residual {residual:e}");
        }
    }
}

#[test]
fn augmented_discretization_block_structure() {
    // Φ of the 9-state augmented system restricted to the plant equals e^{A dt}.
    let p = PlantParams::default();
    let a = Model::new(&p).a();
    let phi = (a * 1e-4).exp();
    let mut s = Stepper::new(&p, 1e-4, Integrator::Exact, None).unwrap();
    let mut st = MassState::new(0, Vector6::new(1e-3, 0.0, 0.0, 0.0, 0.0, 0.0));
    s.step(&mut st, 0.0);
    let expect: SMatrix<f64, 6, 1> = phi.column(0).into_owned();
    assert!(rel_err_vec(&(st.z / 1e-3), &expect) < 1e-13);
}
