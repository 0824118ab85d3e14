//! The stability analysis of docs/exciter.md, as runs of the default exciter
//! under its built-in half-wave supply at 314 rad/s:
//! - the paper's c2 = 0 (the static check bypassed by building
//!   `Stepper::electromagnet` directly) strikes the core within a few electrical
//!   time constants;
//! - the default c2 = 1e6 N/m runs without a strike, and its net force at ω, its
//!   amplitudes and its mean magnet force are measured against the fixed-gap
//!   operating point and the paper's force-driven plant.
//!
//! Run with `-- --nocapture` to see the measured numbers docs/exciter.md quotes.

use std::f64::consts::TAU;
use vibroplant_plant::exciter::{
    DEFAULT_C2_N_M, ExciterKind, MIN_STIFFNESS_MARGIN, check_stability, operating_point,
};
use vibroplant_plant::{ExciterConfig, PlantConfig, PlantParams, Rig, Stepper, analysis};

const OMEGA: f64 = 314.0;
const DT: f64 = 1e-4;

fn exciter() -> ExciterConfig {
    ExciterConfig {
        kind: ExciterKind::Electromagnet,
        ..Default::default()
    }
}

/// The paper's plant with the damping of the README's examples.
fn damped(c2: f64) -> PlantParams {
    PlantParams {
        c2,
        mu1: 290.0,
        mu_i3: 500.0,
        ..Default::default()
    }
}

/// What a run shows over its last `window_periods` whole periods of ω.
#[derive(Debug, Default)]
struct Measured {
    /// Amplitude at ω of the net force p = F_A − F_B, N (lock-in).
    p1_n: f64,
    /// Amplitudes at ω of x1, x2, x3 and of s = x3 − x2, m.
    x_m: [f64; 3],
    s_m: f64,
    /// Mean of F_A, N, and of i_A, A.
    mean_fa_n: f64,
    mean_ia_a: f64,
    /// The narrowest gap seen over the whole run, m.
    min_gap_m: f64,
}

/// Lock-in amplitude at ω of a sampled signal over whole periods.
#[derive(Default)]
struct LockIn {
    c: f64,
    s: f64,
    n: usize,
}

impl LockIn {
    fn add(&mut self, t: f64, v: f64) {
        self.c += v * (OMEGA * t).cos();
        self.s += v * (OMEGA * t).sin();
        self.n += 1;
    }
    fn amplitude(&self) -> f64 {
        2.0 / self.n as f64 * self.c.hypot(self.s)
    }
}

/// Runs the built-in half-wave for `seconds`; `Err((t_s, group, gap))` at a strike.
fn run(
    plant: &PlantParams,
    seconds: f64,
    window_periods: f64,
) -> Result<Measured, (f64, usize, f64)> {
    let e = exciter();
    let stepper = Stepper::electromagnet(plant, DT, e, Some(OMEGA)).unwrap();
    let mut rig = Rig::with_stepper(stepper);
    let ticks = (seconds / DT).round() as u64;
    let window = (window_periods * TAU / OMEGA / DT).round() as u64;
    let k = e.magnet().k;
    let (mut p, mut x1, mut x2, mut x3, mut s) = Default::default();
    let (mut sum_f, mut sum_i) = (0.0, 0.0);
    let mut min_gap = f64::INFINITY;
    for n in 0..ticks {
        let tick = rig.step_coil([0.0; 2]);
        if rig.is_faulted() {
            let strike = rig.strike().unwrap();
            return Err((n as f64 * DT, strike.group, strike.gap_m));
        }
        let c = tick.coil.unwrap();
        min_gap = min_gap.min(c.gap_m[0]).min(c.gap_m[1]);
        if n >= ticks - window {
            let t = tick.t_s;
            let fa = k * c.current_a[0].powi(2) / (4.0 * c.gap_m[0].powi(2));
            LockIn::add(&mut p, t, c.force_n);
            LockIn::add(&mut x1, t, tick.x_m[0]);
            LockIn::add(&mut x2, t, tick.x_m[1]);
            LockIn::add(&mut x3, t, tick.x_m[2]);
            LockIn::add(&mut s, t, tick.x_m[2] - tick.x_m[1]);
            sum_f += fa;
            sum_i += c.current_a[0];
        }
    }
    let w = window as f64;
    Ok(Measured {
        p1_n: p.amplitude(),
        x_m: [x1.amplitude(), x2.amplitude(), x3.amplitude()],
        s_m: s.amplitude(),
        mean_fa_n: sum_f / w,
        mean_ia_a: sum_i / w,
        min_gap_m: min_gap,
    })
}

#[test]
fn the_papers_c2_zero_strikes_within_a_few_electrical_time_constants() {
    let e = exciter();
    let op = operating_point(&e, &PlantParams::default(), OMEGA);
    let tau = op.time_constant_s;
    // The static check refuses it, naming plant.c2 …
    let config = PlantConfig {
        exciter: e,
        ..Default::default()
    };
    assert_eq!(Rig::new(&config).unwrap_err().field, "plant.c2");
    // … and bypassed, the armature strikes the core.
    for (name, plant) in [
        ("undamped", PlantParams::default()),
        ("damped", damped(0.0)),
    ] {
        let (t, group, gap) = run(&plant, 1.0, 1.0).expect_err("c2 = 0 must strike");
        eprintln!(
            "c2 = 0, {name}: struck group {} at t = {:.2} ms = {:.2} τ (τ = L(δ0)/R = {:.3} ms), gap {:.3e} m",
            ["A", "B"][group],
            t * 1e3,
            t / tau,
            tau * 1e3,
            gap
        );
        assert!(t < 6.0 * tau, "{name}: {t} s = {} τ", t / tau);
    }
}

#[test]
fn the_default_c2_runs_without_a_strike_near_the_papers_force_and_amplitude() {
    let e = exciter();
    let plant = damped(DEFAULT_C2_N_M);
    let op = check_stability(&e, &plant, OMEGA).expect("the default is accepted");
    let m = run(&plant, 4.0, 100.0).expect("no strike at the default c2");
    // The paper's force-driven plant (c2 = 0, P = 480 N) at the same damping, and
    // the force plant with the textolite springs under the measured p1.
    let paper = analysis::steady_state(&damped(0.0), 480.0, OMEGA).unwrap();
    let springs_480 = analysis::steady_state(&plant, 480.0, OMEGA).unwrap();
    let springs_p1 = analysis::steady_state(&plant, m.p1_n, OMEGA).unwrap();
    let mm = |a: [f64; 3]| {
        format!(
            "{:.4} / {:.4} / {:.4} mm",
            a[0] * 1e3,
            a[1] * 1e3,
            a[2] * 1e3
        )
    };
    eprintln!(
        "default exciter, c2 = {DEFAULT_C2_N_M:e}, mu1 = 290, mu_i3 = 500, 314 rad/s, last 100 periods of 4 s:\n\
         \x20 net force at ω: {:.1} N simulated, {:.1} N operating_point (fixed gap), paper 480 N\n\
         \x20 tray / frame / armature at ω: {} (electromagnet)\n\
         \x20   force plant c2 = 0, P = 480 N (the paper's): {}\n\
         \x20   force plant c2 = 1e6, P = 480 N: {}\n\
         \x20   force plant c2 = 1e6, P = {:.1} N (the measured p1): {}\n\
         \x20 s = x3 − x2 at ω: {:.4} mm; narrowest gap {:.4} mm of δ0 = {} mm\n\
         \x20 mean i_A: {:.5} A vs U/(πR) = {:.5} A; mean F_A: {:.2} N vs {:.2} N fixed-gap (×{:.4})\n\
         \x20 stiffness margin c2/(4F̄/δ0): {:.3} (fixed gap), {:.3} with the simulated mean force",
        m.p1_n,
        op.force_amplitude_n,
        mm(m.x_m),
        mm(paper.amplitude_m),
        mm(springs_480.amplitude_m),
        m.p1_n,
        mm(springs_p1.amplitude_m),
        m.s_m * 1e3,
        m.min_gap_m * 1e3,
        e.air_gap_m * 1e3,
        m.mean_ia_a,
        op.mean_current_a,
        m.mean_fa_n,
        op.mean_force_n,
        m.mean_fa_n / op.mean_force_n,
        op.stiffness_margin,
        DEFAULT_C2_N_M / (4.0 * m.mean_fa_n / e.air_gap_m),
    );
    // The mean current is held by R whatever the gap does: over whole periods
    // ∮dψ = 0, so mean(u) = R·mean(i) and mean(i) = U/(πR).
    assert!(
        (m.mean_ia_a / op.mean_current_a - 1.0).abs() < 2e-3,
        "{m:?}"
    );
    // The default U is sized for the paper's P = 480 N at ω (within 3 %); the
    // fixed-gap estimate is lower, the gap's swing raises the force.
    assert!((m.p1_n / 480.0 - 1.0).abs() < 0.03, "{m:?}");
    assert!(m.p1_n > op.force_amplitude_n, "{m:?} vs {op:?}");
    // The mechanics are linear: the ω component of x is the force plant's steady
    // state (eq. 9–11 with damping) under the ω component of p.
    for j in 0..3 {
        let r = m.x_m[j] / springs_p1.amplitude_m[j];
        assert!((r - 1.0).abs() < 5e-3, "mass {j}: {r}");
    }
    // The gap's own motion deepens the mean pull, by less than the margin the
    // static check asks for.
    let deepening = m.mean_fa_n / op.mean_force_n;
    assert!(
        deepening > 1.2 && deepening < MIN_STIFFNESS_MARGIN,
        "{deepening}"
    );
    assert!(m.min_gap_m > e.min_gap_m);
}

/// Runs the default exciter on `plant` from rest for `seconds` with its half-wave
/// voltage ramped up over `ramp_s` (0: switched on at full voltage at t = 0),
/// held per tick at the tick's midpoint. Returns the strike time, the narrowest
/// gap and the mean F_A over the last half of the run.
fn ramped(plant: &PlantParams, seconds: f64, ramp_s: f64) -> (Option<f64>, f64, f64) {
    let e = exciter();
    let mut rig = Rig::with_stepper(Stepper::electromagnet(plant, DT, e, None).unwrap());
    let magnet = e.magnet();
    let ticks = (seconds / DT).round() as u64;
    let (mut min_gap, mut sum_fa, mut n) = (f64::INFINITY, 0.0, 0);
    for k in 0..ticks {
        let t = (k as f64 + 0.5) * DT;
        let r = if ramp_s > 0.0 {
            (t / ramp_s).min(1.0)
        } else {
            1.0
        };
        let u = r * e.voltage_amplitude_v * (OMEGA * t).sin();
        let tick = rig.step_coil([u.max(0.0), (-u).max(0.0)]);
        if rig.is_faulted() {
            return (Some(k as f64 * DT), min_gap, f64::NAN);
        }
        let c = tick.coil.unwrap();
        min_gap = min_gap.min(c.gap_m[0]).min(c.gap_m[1]);
        if k >= ticks / 2 {
            sum_fa += magnet.force_n(c.current_a[0], c.gap_m[0]);
            n += 1;
        }
    }
    (None, min_gap, sum_fa / n as f64)
}

#[test]
fn the_static_margin_holds_in_steady_operation_but_a_hard_start_needs_more() {
    let e = exciter();
    eprintln!(
        "| c2 (N/m) | margin c2/k_neg | hard start (full U at t = 0) | 0.5 s soft start: narrowest gap | mean F_A / fixed-gap |"
    );
    let mut hard_threshold = f64::NAN;
    for c2 in [4e5, 5e5, 6e5, 7e5, 8e5, 9e5, 1e6, 1.2e6, 1.5e6, 2e6] {
        let plant = damped(c2);
        let op = operating_point(&e, &plant, OMEGA);
        let (hard, hard_gap, _) = ramped(&plant, 2.0, 0.0);
        let (soft, soft_gap, soft_fa) = ramped(&plant, 2.0, 0.5);
        eprintln!(
            "| {c2:.1e} | {:.2} | {} | {:.3} mm | ×{:.3} |",
            op.stiffness_margin,
            match hard {
                Some(t) => format!("strikes at {:.1} ms", t * 1e3),
                None => format!("runs, narrowest gap {:.3} mm", hard_gap * 1e3),
            },
            soft_gap * 1e3,
            soft_fa / op.mean_force_n,
        );
        // Softly started, every c2 here above the fixed-gap negative stiffness
        // runs, and the deepened mean pull stays below c2 (statically stable).
        assert!(soft.is_none(), "c2 = {c2}: soft start struck at {soft:?}");
        assert!(soft_fa / op.mean_force_n < op.stiffness_margin);
        if hard.is_none() && hard_threshold.is_nan() {
            hard_threshold = c2;
        }
        if hard.is_some() {
            assert!(
                hard_threshold.is_nan(),
                "a hard start struck above a surviving c2"
            );
        }
    }
    // Accepted by the static check (margin ≥ 1.5) yet struck at a hard start:
    // c2 = 6e5 (margin 1.56). The default c2 = 1e6 survives one.
    let accepted = damped(6e5);
    assert!(check_stability(&e, &accepted, OMEGA).is_ok());
    assert!(ramped(&accepted, 0.1, 0.0).0.is_some());
    assert!(
        hard_threshold <= DEFAULT_C2_N_M && hard_threshold > 6e5,
        "{hard_threshold}"
    );
}

#[test]
fn a_plant_that_strikes_on_a_hard_start_is_refused_at_configuration() {
    // c2 = 7e5: statically stable (margin ≥ MIN_STIFFNESS_MARGIN) but the built-in
    // supply switched on at full voltage swings the armature onto the core.
    let config = PlantConfig {
        plant: damped(7.0e5),
        exciter: exciter(),
        ..Default::default()
    };
    let op = check_stability(&config.exciter, &config.plant, OMEGA).unwrap();
    assert!(op.stiffness_margin >= MIN_STIFFNESS_MARGIN);
    let err = Rig::new(&config).unwrap_err();
    assert_eq!(err.field, "plant.c2");
    assert!(err.to_string().contains("strike the core"), "{err}");
    // The default c2 passes both checks, damped and undamped.
    for plant in [
        damped(DEFAULT_C2_N_M),
        PlantParams {
            c2: DEFAULT_C2_N_M,
            ..Default::default()
        },
    ] {
        let ok = PlantConfig {
            plant,
            exciter: exciter(),
            ..Default::default()
        };
        Rig::new(&ok).unwrap();
    }
}
