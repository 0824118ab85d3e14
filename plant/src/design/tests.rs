//! Every equation against the paper's printed value, and the report's shape.

use super::evaluate::printed;
use super::*;
use nalgebra::{Matrix2, Matrix3, SymmetricEigen};

fn paper() -> DesignReport {
    design(&DesignInputs::default())
}

fn ours(quantity: &str) -> f64 {
    paper().row(quantity).unwrap().ours
}

fn verdict(quantity: &str) -> Verdict {
    paper().row(quantity).unwrap().verdict
}

/// Our value of `quantity` is within `tolerance` of `value`, with `verdict` against
/// the paper's printed one.
#[track_caller]
fn assert_row(quantity: &str, value: f64, tolerance: f64, expected: Verdict) {
    let ours = ours(quantity);
    assert!(
        (ours - value).abs() < tolerance,
        "{quantity} = {ours}, not {value} ± {tolerance}"
    );
    assert_eq!(verdict(quantity), expected, "{quantity}");
}

/// The equations whose value is all there is to check: the paper's printed value
/// (within the printed digits) and the verdict against it.
#[test]
fn eqs_12_to_20_give_the_printed_values_with_their_verdicts() {
    for (quantity, value, tolerance, verdict) in [
        // eq. (12): the reactive mass, 3.858 kg
        ("m_p", 3.858, 0.0005, Verdict::Agrees),
        // The reduced mass per spring, 2.756 kg
        ("m_361", 2.756, 0.0005, Verdict::Agrees),
        // eq. (14): the spring set, 2.313e6 N/m
        ("c_1", 2.313e6, 500.0, Verdict::Agrees),
        // eq. (15): a single spring, 2.891e5 N/m
        ("c_11", 2.891e5, 50.0, Verdict::Agrees),
        // eq. (17) inherits the eq. (16) difference
        ("b", 0.0024214, 0.00000005, Verdict::Differs),
        // eq. (20): the isolation frequency, 61.85 rad/s
        ("Omega_is_computed", 61.85, 0.005, Verdict::Agrees),
    ] {
        assert_row(quantity, value, tolerance, verdict);
    }
}

#[test]
fn eq13_printed_22_048_is_an_arithmetic_slip() {
    // 56.742·36.055 / 92.797 = 22.0463…, not 22.048.
    assert!((ours("m_36") - 22.048).abs() > 0.001);
    assert_row("m_36", 22.046, 0.0005, Verdict::Differs);
}

#[test]
fn eq14_with_m_361_as_written_would_give_c11_not_c1() {
    let i = DesignInputs::default();
    let as_written = tuned_stiffness_n_m(ours("m_361"), i.omega_rad_s, i.z);
    assert!((as_written - 2.313e6).abs() > 1e6);
    assert!((as_written - 2.891e5).abs() < 50.0);
}

#[test]
fn eq16_printed_0_077_m_does_not_follow_from_its_formula() {
    assert_row("l_c", 0.08707, 0.000005, Verdict::Differs);
    let with_paper_c1 = flat_spring_length_m(&DesignInputs::default(), 2.313e6);
    assert!((with_paper_c1 - 0.077).abs() > 0.01);
}

#[test]
fn eq17_reproduces_2_15_mm_from_the_paper_substituted_l_c() {
    let b = flat_spring_thickness_m(&DesignInputs::default(), 2.313e6, 0.07714);
    assert!((b - 0.00215).abs() < 0.000005);
}

#[test]
fn eq18_isolation_target_is_62_8_rad_per_s() {
    assert!((ours("Omega_is") - 62.832).abs() < 0.0005);
    assert_row("Omega_is", 62.8, 0.05, Verdict::Agrees);
}

#[test]
fn eq19_coil_spring_is_77000_n_per_m_with_d_to_the_fourth() {
    assert_row("c_is", 77000.0, 0.5, Verdict::Agrees);
    // The rate scales with d⁴: doubling the wire multiplies it by 16.
    let thick = coil_spring_stiffness_n_m(7.7e10, 0.012, 0.030, 6);
    assert!((thick / ours("c_is") - 16.0).abs() < 1e-9);
}

#[test]
fn eq20_with_the_four_springs_of_the_text_is_50_5_rad_per_s() {
    let four = DesignInputs {
        n_isolators: 4,
        ..DesignInputs::default()
    };
    let report = design(&four);
    assert!((report.isolation_computed_rad_s - 50.50).abs() < 0.005);
    assert_eq!(
        report.row("Omega_is_computed").unwrap().verdict,
        Verdict::Differs
    );
    assert!(!report.paper_inputs);
}

#[test]
fn isolation_check_holds_for_the_paper_and_fails_for_a_stricter_z_iso() {
    let r = paper();
    assert!(r.paper_inputs);
    assert!((r.isolation_frequency_ratio - 5.079).abs() < 0.0005);
    assert!((r.isolation_relative_difference + 0.0156).abs() < 0.0005);
    assert!((r.isolation_transmissibility - 0.0403).abs() < 0.00005);
    assert!(r.isolation_well_below_forced);
    let strict = design(&DesignInputs {
        z_iso: 6.0,
        ..DesignInputs::default()
    });
    assert!(!strict.isolation_well_below_forced);
}

/// Natural frequencies (rad/s, ascending) of masses `m` with stiffness `k`.
fn natural_frequencies_3(m: [f64; 3], k: Matrix3<f64>) -> Vec<f64> {
    let a = Matrix3::from_fn(|r, c| k[(r, c)] / (m[r] * m[c]).sqrt());
    let mut w: Vec<f64> = SymmetricEigen::new(a)
        .eigenvalues
        .iter()
        .map(|l| l.max(0.0).sqrt())
        .collect();
    w.sort_by(f64::total_cmp);
    w
}

#[test]
fn eq12_m_p_makes_z_the_ratio_of_in_phase_to_tray_frame_frequency() {
    let i = DesignInputs::default();
    let (m_p, c_1) = (ours("m_p"), ours("c_1"));
    // Eq. (9) stiffness with c2 = 0 and no isolators: the tray–frame mode.
    let k = Matrix3::new(c_1, -c_1, 0.0, -c_1, c_1, 0.0, 0.0, 0.0, 0.0);
    let tray_frame = natural_frequencies_3([i.m_a_kg, i.m_n_kg, m_p], k)[2];
    // Frame and reactive mass moving in phase: one body m_n + m_p against the tray.
    let m = [i.m_a_kg, i.m_n_kg + m_p];
    let a = Matrix2::from_fn(|r, c| {
        let k = if r == c { c_1 } else { -c_1 };
        k / (m[r] * m[c]).sqrt()
    });
    let in_phase = SymmetricEigen::new(a).eigenvalues.max().sqrt();
    assert!((in_phase / tray_frame - i.z).abs() < 1e-9);
}

#[test]
fn eq14_puts_the_tray_frame_partial_frequency_at_omega_over_z() {
    let i = DesignInputs::default();
    let c_1 = ours("c_1");
    let k = Matrix3::new(c_1, -c_1, 0.0, -c_1, c_1, 0.0, 0.0, 0.0, 0.0);
    let w = natural_frequencies_3([i.m_a_kg, i.m_n_kg, ours("m_p")], k);
    assert!(w[0].abs() < 1e-3 && w[1].abs() < 1e-3);
    assert!((w[2] - i.omega_rad_s / i.z).abs() < 1e-6);
}

#[test]
fn printed_rounding_is_half_a_unit_of_the_last_digit() {
    assert_eq!(printed("3.858"), (3.858, 0.5 * 10f64.powi(-3)));
    assert_eq!(printed("2.313e6"), (2.313e6, 500.0));
    assert_eq!(printed("62.8"), (62.8, 0.5 * 10f64.powi(-1)));
    assert_eq!(printed("77000"), (77000.0, 0.5));
    let (b, half) = printed("0.00215");
    assert_eq!(b, 0.00215);
    assert!((half - 5e-6).abs() < 1e-18);
}

#[test]
fn rows_follow_the_paper_order() {
    let eqs: Vec<_> = paper().rows.iter().map(|r| r.equation.clone()).collect();
    assert_eq!(
        eqs,
        ["12", "13", "13", "14", "15", "16", "17", "18", "19", "20"]
    );
}

#[test]
fn render_text_shows_every_equation_with_ours_and_paper() {
    let text = render_text(&paper());
    for eq in [
        "(12)", "(13)", "(14)", "(15)", "(16)", "(17)", "(18)", "(19)", "(20)",
    ] {
        assert!(text.contains(eq), "missing {eq} in\n{text}");
    }
    assert!(text.contains("0.087071") && text.contains("0.077"));
    assert!(text.contains("differs") && text.contains("d⁴"));
    assert!(!text.contains("inputs differ from the paper's"));
}

#[test]
fn report_serialises_with_lowercase_verdicts() {
    let json = serde_json::to_value(paper()).unwrap();
    assert_eq!(json["rows"][0]["quantity"], "m_p");
    assert_eq!(json["rows"][0]["verdict"], "agrees");
    assert_eq!(json["rows"][5]["verdict"], "differs");
    assert_eq!(json["inputs"]["omega_rad_s"], 2.0 * PI * 50.0);
    assert_eq!(json["isolation_well_below_forced"], true);
}
