//! The exciter alone, its gap held at δ0: a DC voltage U on group A. The RL
//! circuit is then linear with the constant inductance L(δ0), so the current is
//! `i(t) = (U/R)·(1 − e^{−t/τ})` with `τ = L(δ0)/R`, and the force settles to
//! `μ0·N²·A_p·(U/R)²/(4·δ0²)`. The gap is held by masses so heavy (1e15 kg) that
//! the armature moves less than 1e-14 m over the run.

use std::f64::consts::PI;
use vibroplant_plant::exciter::ExciterKind;
use vibroplant_plant::{ExciterConfig, PlantParams, Rig, Stepper};

const MU0: f64 = 4.0e-7 * PI;

fn held_gap_rig(exciter: ExciterConfig) -> Rig {
    let heavy = PlantParams {
        m_a: 1e15,
        m_n: 1e15,
        m_p: 1e15,
        ..Default::default()
    };
    // c2 = 0: no stability check is wanted here, the gap cannot move anyway.
    Rig::with_stepper(Stepper::electromagnet(&heavy, 1e-4, exciter, None).unwrap())
}

#[test]
fn dc_voltage_on_group_a_settles_to_u_over_r_with_time_constant_l_over_r() {
    for (turns, area, gap, r, leak, u) in [
        (400.0, 6e-4, 1.5e-3, 10.0, 5e-3, 50.0),
        (250.0, 9e-4, 2.2e-3, 4.0, 0.0, 20.0),
        (600.0, 3e-4, 1.0e-3, 25.0, 20e-3, 150.0),
    ] {
        let exciter = ExciterConfig {
            kind: ExciterKind::Electromagnet,
            turns,
            pole_area_m2: area,
            air_gap_m: gap,
            resistance_ohm: r,
            leakage_inductance_h: leak,
            ..Default::default()
        };
        let mut rig = held_gap_rig(exciter);
        // The pinned L(δ0) = μ0·N²·A_p/(2δ0) + L_σ, written out here.
        let k = MU0 * turns * turns * area;
        let l = k / (2.0 * gap) + leak;
        let tau = l / r;
        let i_inf = u / r;
        let f_inf = k * i_inf * i_inf / (4.0 * gap * gap);
        let dt = rig.dt_s();
        let ticks = (25.0 * tau / dt).ceil() as u64;
        let mut worst = 0.0f64;
        let mut tau_fit = f64::NAN;
        let mut last = None;
        // Group B gets a negative voltage: its diode keeps it at exactly zero.
        for _ in 0..=ticks {
            let s = rig.step_coil([u, -20.0]);
            let c = s.coil.unwrap();
            let t = s.t_s;
            let exact = i_inf * (1.0 - (-t / tau).exp());
            worst = worst.max((c.current_a[0] - exact).abs() / i_inf);
            assert_eq!((c.flux_wb[1], c.current_a[1]), (0.0, 0.0));
            // The time constant from the run itself, at t ≈ τ.
            if tau_fit.is_nan() && t >= tau {
                tau_fit = -t / (1.0 - c.current_a[0] / i_inf).ln();
            }
            last = Some((s, c));
        }
        let (s, c) = last.unwrap();
        eprintln!(
            "N={turns} A_p={area:e} δ0={gap:e} R={r} L_σ={leak}: L(δ0) = {l:.5e} H, τ = {tau:.5e} s \
             (fitted {tau_fit:.5e}); max |i − (U/R)(1 − e^(−t/τ))| = {worst:.2e} of U/R; \
             F at {:.1} τ = {:.6} N vs {f_inf:.6} N",
            s.t_s / tau,
            c.force_n
        );
        assert!(worst < 1e-9, "{worst:e}");
        assert!((tau_fit / tau - 1.0).abs() < 1e-7, "{tau_fit} vs {tau}");
        assert!((c.current_a[0] / i_inf - 1.0).abs() < 1e-9);
        assert!(
            (c.force_n / f_inf - 1.0).abs() < 1e-8,
            "{} vs {f_inf}",
            c.force_n
        );
        assert!(
            c.gap_m.iter().all(|g| (g - gap).abs() < 1e-14),
            "{:?}",
            c.gap_m
        );
    }
}
