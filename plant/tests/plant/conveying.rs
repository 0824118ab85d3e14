//! The conveying particle against analytical solutions: the tray's quintic is exact on
//! quintics, the ideal throw's closed form (landing `stick`), the speed does not depend
//! on the tick, runs are bit-identical, and every bad `[conveying]` value is refused
//! naming its key and range. (The event-driven reference in Python compares the
//! command's speeds: python/tests/test_conveying_reference.py.)

use std::f64::consts::{PI, TAU};
use vibroplant_plant::conveying::{
    Contact, ConveyingConfig, KinematicRun, Landing, MAX_FRICTION, Particle, Poly, Regime, Surface,
    TrayPoint, TrayTick, throw_number,
};

fn run(config: &ConveyingConfig, amplitude_m: f64, hz: f64, dt_s: f64) -> (f64, Regime) {
    let point = KinematicRun {
        amplitude_m,
        frequency_hz: hz,
        dt_s,
        settle_periods: 20,
        periods: 40,
    }
    .run(config);
    (point.mean_speed_m_s, point.regime)
}

#[test]
fn tray_quintic_reproduces_a_quintic_exactly() {
    let x = Poly([1e-3, -0.2, 30.0, -4e4, 2e8, -3e11]);
    let dt = 1e-4;
    let point = |t: f64| {
        let v = x.derivative();
        TrayPoint {
            x_m: x.at(t),
            v_m_s: v.at(t),
            a_m_s2: v.derivative().at(t),
        }
    };
    let tick = TrayTick::between(point(0.0), point(dt), dt);
    for k in 0..6 {
        let scale = x.0[k].abs() * dt.powi(k as i32);
        let got = tick.x.0[k] * dt.powi(k as i32);
        assert!(
            (got - x.0[k] * dt.powi(k as i32)).abs() <= 1e-9 * scale + 1e-18,
            "c{k}: {got}"
        );
    }
}

/// Θ of the ideal throw: sin(φ0 + Θ) = sin φ0 + Θ cos φ0 − Θ²/(2Γ), sin φ0 = 1/Γ,
/// the first root after lift-off, by bisection to the last bit.
fn flight_angle(gamma: f64) -> f64 {
    let phi0 = (1.0 / gamma).asin();
    let f = |t: f64| (phi0 + t).sin() - phi0.sin() - t * phi0.cos() + t * t / (2.0 * gamma);
    // f < 0 just after lift-off (−cos φ0 Θ³/6, above rounding from Θ = 0.01 on),
    // > 0 after landing.
    let (mut lo, mut hi) = (1e-2, 1e-2);
    while f(hi) < 0.0 {
        lo = hi;
        hi += 1e-3;
    }
    while hi - lo > 0.0 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if f(mid) < 0.0 { lo = mid } else { hi = mid }
    }
    hi
}

#[test]
fn ideal_throw_matches_the_closed_form() {
    // Landing `stick` and friction high enough that the particle sticks whenever it
    // is pressed: the textbook ideal throw. Γ up to √(1+π²) (landing within a period).
    let cases = [
        // (β deg, α deg, A m, F Hz)
        (25.0, 0.0, 0.5e-3, 50.0),
        (25.0, 0.0, 0.7e-3, 50.0),
        (30.0, 0.0, 1.0e-3, 40.0),
        (20.0, 5.0, 0.8e-3, 50.0),
        (35.0, -4.0, 0.3e-3, 60.0),
        (25.0, 0.0, 0.26e-3, 50.0), // Γ ≈ 1.1
    ];
    for (beta, alpha, a, hz) in cases {
        let config = ConveyingConfig {
            throw_angle_deg: beta,
            incline_deg: alpha,
            friction: MAX_FRICTION,
            landing: Landing::Stick,
        };
        let gamma = throw_number(&config, a, hz);
        assert!(
            gamma > 1.0 && gamma <= (1.0 + PI * PI).sqrt(),
            "Γ = {gamma}"
        );
        let theta = flight_angle(gamma);
        let (b, al) = (beta.to_radians(), alpha.to_radians());
        let omega = TAU * hz;
        let exact = a * omega * theta * theta * (b.cos() - b.sin() * al.tan()) / (4.0 * PI * gamma);
        let (speed, regime) = run(&config, a, hz, 1e-4);
        println!(
            "β {beta} α {alpha} A {a} F {hz}: Γ {gamma:.4} Θ {theta:.6} v {speed:.9} exact {exact:.9} rel {:.2e}",
            speed / exact - 1.0
        );
        assert_eq!(regime, Regime::Throw);
        assert!(
            (speed / exact - 1.0).abs() < 1e-6,
            "v {speed} vs closed form {exact}"
        );
    }
}

#[test]
fn speed_does_not_depend_on_the_tick() {
    let cases = [
        (ConveyingConfig::default(), 0.5e-3, 50.0), // throw with slide
        (ConveyingConfig::default(), 0.2e-3, 50.0), // sliding
        (
            ConveyingConfig {
                incline_deg: 8.0,
                friction: 0.3,
                ..Default::default()
            },
            0.9e-3,
            45.0,
        ),
    ];
    for (config, a, hz) in cases {
        let (coarse, _) = run(&config, a, hz, 1e-4);
        let (fine, _) = run(&config, a, hz, 2.5e-5);
        println!("A {a} F {hz}: dt 1e-4 {coarse:.12} dt 2.5e-5 {fine:.12}");
        let tolerance = 1e-6 * fine.abs().max(1e-3);
        assert!((coarse - fine).abs() <= tolerance, "{coarse} vs {fine}");
    }
}

#[test]
fn runs_are_bit_identical() {
    let config = ConveyingConfig {
        incline_deg: 3.0,
        ..Default::default()
    };
    let a = KinematicRun {
        amplitude_m: 0.6e-3,
        frequency_hz: 50.0,
        dt_s: 1e-4,
        settle_periods: 5,
        periods: 10,
    };
    let (p, q) = (a.run(&config), a.run(&config));
    assert_eq!(p.mean_speed_m_s.to_bits(), q.mean_speed_m_s.to_bits());
    assert_eq!(p.flight_fraction.to_bits(), q.flight_fraction.to_bits());
}

#[test]
fn a_particle_on_a_still_tray_sticks_or_slides_down() {
    let still = TrayPoint::default();
    let tick = TrayTick::between(still, still, 1e-4);
    // tan 10° < 0.5: it sticks.
    let holds = Surface::new(&ConveyingConfig {
        incline_deg: 10.0,
        ..Default::default()
    });
    let mut p = Particle::on_tray(&holds, still);
    assert_eq!(p.contact, Contact::Stick);
    p.step(&holds, &tick);
    assert_eq!(p.slip_m, 0.0);
    // tan 40° > 0.5: it slides back at g (sin α − μ cos α), exactly.
    let config = ConveyingConfig {
        incline_deg: 40.0,
        ..Default::default()
    };
    let slides = Surface::new(&config);
    let mut p = Particle::on_tray(&slides, still);
    assert_eq!(p.contact, Contact::SlideBack);
    for _ in 0..10_000 {
        p.step(&slides, &tick);
    }
    let (sa, ca) = 40f64.to_radians().sin_cos();
    let accel = -9.80665 * (sa - 0.5 * ca);
    assert!((p.slip_m_s / accel - 1.0).abs() < 1e-12);
    assert!((p.slip_m / (0.5 * accel) - 1.0).abs() < 1e-9);
}

#[test]
fn bad_conveying_values_name_the_key_and_range() {
    let cases = [
        (
            "conveying.throw_angle_deg=0",
            "conveying.throw_angle_deg = 0 is invalid: must be finite and > 0 and < 90 (degrees)",
        ),
        (
            "conveying.throw_angle_deg=90",
            "conveying.throw_angle_deg = 90 is invalid",
        ),
        (
            "conveying.incline_deg=45",
            "conveying.incline_deg = 45 is invalid: must be finite and > -45 and < 45",
        ),
        (
            "conveying.incline_deg=-50",
            "conveying.incline_deg = -50 is invalid",
        ),
        (
            "conveying.friction=-0.1",
            "conveying.friction = -0.1 is invalid: must be finite and >= 0 and <= 1e9",
        ),
        (
            "conveying.friction=nan",
            "conveying.friction = NaN is invalid",
        ),
        (
            "conveying.landing=bounce",
            "conveying.landing: unknown variant `bounce`, expected `coulomb` or `stick`",
        ),
        (
            "conveying.frictoin=1",
            "unknown key `conveying.frictoin` (did you mean `conveying.friction`?)",
        ),
    ];
    for (set, expected) in cases {
        let e = ConveyingConfig::with_plant_from_toml("--set", "", &[set.to_owned()]).unwrap_err();
        let message = e.to_string();
        assert!(message.contains(expected), "{set}: {message}");
        assert!(!message.contains('\n'));
    }
    let (plant, conveying) = ConveyingConfig::with_plant_from_toml(
        "f.toml",
        "[conveying]\nlanding = \"stick\"\n[integration]\ndt_s = 2.5e-5\n",
        &["conveying.friction=0.8".to_owned()],
    )
    .unwrap();
    assert_eq!(plant.integration.dt_s, 2.5e-5);
    assert_eq!(conveying.landing, Landing::Stick);
    assert_eq!(conveying.friction, 0.8);
}

#[test]
fn regimes_follow_the_flight_against_the_drive_period() {
    let ideal = ConveyingConfig {
        friction: MAX_FRICTION,
        landing: Landing::Stick,
        ..Default::default()
    };
    // Γ ≈ 0.85: never lifts off.
    assert_eq!(run(&ideal, 0.2e-3, 50.0, 1e-4).1, Regime::Sliding);
    // Γ ≈ 4.25 (> √(1+π²)): the ideal throw's flight lasts longer than a period, it
    // lands before the next-but-one lift-off and sticks: one flight every two periods.
    let (speed, regime) = run(&ideal, 1.0e-3, 50.0, 1e-4);
    assert_eq!(regime, Regime::PeriodDoubled, "v {speed}");
    // Γ ≈ 85: flights of many periods — irregular, and the run ends.
    let point = KinematicRun {
        amplitude_m: 20e-3,
        frequency_hz: 50.0,
        dt_s: 1e-4,
        settle_periods: 4,
        periods: 20,
    }
    .run(&ConveyingConfig::default());
    assert_eq!(point.regime, Regime::Irregular);
    assert!(point.flight_fraction > 0.9);
}

#[test]
fn frictionless_flat_tray_keeps_the_start_speed() {
    // μ = 0, α = 0, Γ < 1: nothing acts along the surface, so the particle keeps the
    // tray's speed at t = 0, A ω cos β.
    let config = ConveyingConfig {
        friction: 0.0,
        ..Default::default()
    };
    let (speed, regime) = run(&config, 0.2e-3, 50.0, 1e-4);
    let exact = 0.2e-3 * TAU * 50.0 * 25f64.to_radians().cos();
    assert_eq!(regime, Regime::Sliding);
    assert!((speed / exact - 1.0).abs() < 1e-9, "{speed} vs {exact}");
}
