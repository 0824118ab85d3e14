//! [`design`]: eq. (12)–(20) in the paper's order, each result feeding the next, set
//! beside the value the paper prints.

use std::f64::consts::PI;

use super::equations::{
    coil_spring_stiffness_n_m, flat_spring_length_m, flat_spring_thickness_m,
    isolation_frequency_rad_s, isolation_target_rad_s, reactive_mass_kg, reduced_mass_kg,
    tuned_stiffness_n_m,
};
use super::{DesignInputs, DesignReport, DesignRow, Verdict};

/// Evaluates eq. (12)–(20) and compares each result with the paper's printed value.
pub fn design(inputs: &DesignInputs) -> DesignReport {
    let i = inputs;
    let n = f64::from(i.n_springs);
    let mut rows = Vec::with_capacity(10);

    // eq. (12)
    let m_p = reactive_mass_kg(i.m_a_kg, i.m_n_kg, i.z);
    rows.push(row(
        "12",
        "m_p",
        "kg",
        format!(
            "m_a = {} kg, m_n = {} kg, z = {}",
            num(i.m_a_kg),
            num(i.m_n_kg),
            num(i.z)
        ),
        m_p,
        "3.858",
        String::new(),
    ));

    // eq. (13)
    let m_36 = reduced_mass_kg(i.m_a_kg, i.m_n_kg);
    rows.push(row(
        "13",
        "m_36",
        "kg",
        format!("m_a = {} kg, m_n = {} kg", num(i.m_a_kg), num(i.m_n_kg)),
        m_36,
        "22.048",
        format!(
            "The printed 22.048 does not follow from the formula: 56.742·36.055 / \
             (56.742 + 36.055) = {} kg. The paper carries 22.048 into eq. (14); \
             there the slip is below c1's printed rounding.",
            num(m_36)
        ),
    ));

    // text after eq. (13), unnumbered
    let m_361 = m_36 / n;
    rows.push(row(
        "13",
        "m_361",
        "kg",
        format!("m_36 = {} kg, n = {}", num(m_36), i.n_springs),
        m_361,
        "2.756",
        "Unnumbered, in the text after eq. (13): m_361 = m_36 / n, the reduced mass \
         per spring."
            .to_owned(),
    ));

    // eq. (14): the spring set between tray and frame
    let c_1 = tuned_stiffness_n_m(m_36, i.omega_rad_s, i.z);
    rows.push(row(
        "14",
        "c_1",
        "N/m",
        format!(
            "m_36 = {} kg, ω = {} rad/s, z = {}",
            num(m_36),
            num(i.omega_rad_s),
            num(i.z)
        ),
        c_1,
        "2.313e6",
        format!(
            "The formula is written c1 = m_361·(ω/z)², but the paper substitutes \
             m_36 = 22.048, and only m_36 gives the printed 2.313e6 (m_361 gives {} \
             N/m, which is c11). c1 is the whole set of {} springs: the tray–frame \
             partial frequency √(c1/m_36) must be ω/z. We use m_36. With the \
             paper's m_36 = 22.048 the result is {} N/m.",
            num(tuned_stiffness_n_m(m_361, i.omega_rad_s, i.z)),
            i.n_springs,
            num(tuned_stiffness_n_m(22.048, i.omega_rad_s, i.z)),
        ),
    ));

    // eq. (15): one spring
    let c_11 = c_1 / n;
    rows.push(row(
        "15",
        "c_11",
        "N/m",
        format!("c_1 = {} N/m, n = {}", num(c_1), i.n_springs),
        c_11,
        "2.891e5",
        format!(
            "Self-consistent: m_361·(ω/z)² = {} N/m equals c1/n.",
            num(tuned_stiffness_n_m(m_361, i.omega_rad_s, i.z))
        ),
    ));

    // eq. (16)
    let l_c = flat_spring_length_m(i, c_1);
    rows.push(row(
        "16",
        "l_c",
        "m",
        format!(
            "δx = {} m, k_con = {}, c_1 = {} N/m, E = {} Pa, h = {} m, n = {}, \
             k = {}, [σ] = {} Pa",
            num(i.delta_x_m),
            num(i.k_con),
            num(c_1),
            num(i.e_pa),
            num(i.h_m),
            i.n_springs,
            num(i.k_fix),
            num(i.sigma_allow_pa)
        ),
        l_c,
        "0.077",
        format!(
            "The printed result does not follow from the printed formula and \
             inputs: they give {} m (with the paper's c1 = 2.313e6: {} m), not \
             0.077 m, and eq. (17) substitutes an unprinted l_c = 0.07714 m. No \
             slip in a single printed input explains the gap (only a value such \
             as δx ≈ 1.45 mm instead of 1.64 mm would give 0.07714 m). The \
             paper calls E = 2.1e11 Pa the \"shearing (rigidity) modulus\"; it \
             is steel's Young's modulus, the right one for bending flat springs \
             (the shear modulus is the G of eq. 19).",
            num(l_c),
            num(flat_spring_length_m(i, 2.313e6)),
        ),
    ));

    // eq. (17)
    let b = flat_spring_thickness_m(i, c_1, l_c);
    rows.push(row(
        "17",
        "b",
        "m",
        format!(
            "c_1 = {} N/m, l_c = {} m, E = {} Pa, h = {} m, n = {}, k = {}",
            num(c_1),
            num(l_c),
            num(i.e_pa),
            num(i.h_m),
            i.n_springs,
            num(i.k_fix)
        ),
        b,
        "0.00215",
        format!(
            "Computed from our l_c of eq. (16). With the paper's substituted \
             c1 = 2.313e6 N/m and l_c = 0.07714 m the same formula gives {} m, \
             which matches the printed 0.00215 m: the arithmetic of eq. (17) is \
             right, the difference is inherited from eq. (16).",
            num(flat_spring_thickness_m(i, 2.313e6, 0.07714)),
        ),
    ));

    // eq. (18)
    let omega_is_required = isolation_target_rad_s(i.omega_rad_s, i.z_iso);
    rows.push(row(
        "18",
        "Omega_is",
        "rad/s",
        format!("ω = {} rad/s, z_iso = {}", num(i.omega_rad_s), num(i.z_iso)),
        omega_is_required,
        "62.8",
        format!(
            "{} rad/s, printed rounded to 62.8 (ν = {} Hz). The paper calls it \
             the \"minimal necessary\" isolation frequency; for isolation it is \
             an upper bound: the isolators' natural frequency must not exceed \
             ω/z_iso.",
            num(omega_is_required),
            num(omega_is_required / (2.0 * PI)),
        ),
    ));

    // eq. (19)
    let c_is = coil_spring_stiffness_n_m(i.g_pa, i.wire_d_m, i.coil_d_m, i.i_coils);
    rows.push(row(
        "19",
        "c_is",
        "N/m",
        format!(
            "G = {} Pa, d = {} m, D = {} m, i = {}",
            num(i.g_pa),
            num(i.wire_d_m),
            num(i.coil_d_m),
            i.i_coils
        ),
        c_is,
        "77000",
        format!(
            "The formula is printed as G·d/(8·D³·i), which is dimensionally wrong \
             (it would give {} \"N/m\"); the substitution uses d⁴, the standard \
             coil-spring rate G·d⁴/(8·D³·i), which we use.",
            num(i.g_pa * i.wire_d_m / (8.0 * i.coil_d_m.powi(3) * f64::from(i.i_coils))),
        ),
    ));

    // eq. (20)
    let omega_is = isolation_frequency_rad_s(c_is, i.n_isolators, i.m_supported_kg);
    let isolation_relative_difference = (omega_is - omega_is_required) / omega_is_required;
    rows.push(row(
        "20",
        "Omega_is_computed",
        "rad/s",
        format!(
            "c_is = {} N/m, springs = {}, M = {} kg",
            num(c_is),
            i.n_isolators,
            num(i.m_supported_kg)
        ),
        omega_is,
        "61.85",
        format!(
            "Uses {} isolator springs. Eq. (20) multiplies by 6, as Fig. 5 b \
             (\"six coil cylindrical springs\") does, while the text before \
             eq. (18) says four coil springs are used; with four, Ω_is = {} rad/s. \
             The result is {} % off the eq. (18) value, which the paper accepts \
             as \"≈\".",
            i.n_isolators,
            num(isolation_frequency_rad_s(c_is, 4, i.m_supported_kg)),
            num(100.0 * isolation_relative_difference),
        ),
    ));

    let ratio = i.omega_rad_s / omega_is;
    DesignReport {
        inputs: i.clone(),
        paper_inputs: *i == DesignInputs::default(),
        rows,
        isolation_required_rad_s: omega_is_required,
        isolation_computed_rad_s: omega_is,
        isolation_relative_difference,
        isolation_frequency_ratio: ratio,
        isolation_transmissibility: 1.0 / (ratio * ratio - 1.0).abs(),
        isolation_well_below_forced: ratio >= i.z_iso,
    }
}

/// Builds a row, deriving the paper's value and rounding from its printed text.
fn row(
    equation: &str,
    quantity: &str,
    unit: &str,
    inputs: String,
    ours: f64,
    paper_printed: &str,
    note: String,
) -> DesignRow {
    let (paper, paper_rounding) = printed(paper_printed);
    let agrees = (ours - paper).abs() <= paper_rounding * (1.0 + 1e-9);
    DesignRow {
        equation: equation.to_owned(),
        quantity: quantity.to_owned(),
        unit: unit.to_owned(),
        inputs,
        ours,
        paper,
        paper_printed: paper_printed.to_owned(),
        paper_rounding,
        relative_difference: (ours - paper) / paper,
        verdict: if agrees {
            Verdict::Agrees
        } else {
            Verdict::Differs
        },
        note,
    }
}

/// Value and half a unit of the last printed digit of a number printed as
/// "3.858", "2.313e6" or "77000" (trailing zeros of an integer count as digits).
pub(super) fn printed(text: &str) -> (f64, f64) {
    let (mantissa, exponent) = match text.split_once(['e', 'E']) {
        Some((m, e)) => (m, e.parse::<i32>().unwrap_or(0)),
        None => (text, 0),
    };
    let decimals = mantissa
        .split_once('.')
        .map_or(0, |(_, frac)| frac.len() as i32);
    let value = text.parse::<f64>().unwrap_or(f64::NAN);
    (value, 0.5 * 10f64.powi(exponent - decimals))
}

/// A number rounded to five significant digits, in scientific notation when
/// it is large or small.
pub(super) fn num(x: f64) -> String {
    if !x.is_finite() || x == 0.0 {
        return format!("{x}");
    }
    let rounded: f64 = format!("{x:.4e}").parse().unwrap_or(x);
    if (1e-3..1e5).contains(&rounded.abs()) {
        format!("{rounded}")
    } else {
        format!("{rounded:e}")
    }
}
