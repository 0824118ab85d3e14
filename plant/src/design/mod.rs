//! Design calculator, eq. (12)–(20) of Korendiy et al., "Defining inertial and
//! stiffness parameters of the conveyer's oscillatory system".
//!
//! [`design`] evaluates every design formula of the paper from [`DesignInputs`]
//! (whose [`Default`] is the paper's data) and sets each result beside the value
//! the paper prints, with a verdict and a note wherever the paper's printed
//! arithmetic does not follow from its own formula. [`render_text`] turns the
//! report into a table for people; the report itself serialises to JSON.
//!
//! ```
//! use vibroplant_plant::design::{design, render_text, DesignInputs};
//!
//! let report = design(&DesignInputs::default());
//! let m_p = report.row("m_p").unwrap();
//! assert!((m_p.ours - 3.858).abs() < 0.0005); // eq. (12)
//! println!("{}", render_text(&report));
//! ```
//!
//! # Conventions
//!
//! - Every formula is computed as the paper writes it, and each result feeds the
//!   next equation (our m_36 goes into eq. (14), our l_c into eq. (17), ...), so
//!   an error in a printed number shows up where it is made and where it spreads.
//! - Where the written formula is not self-consistent, the module uses the one
//!   the paper's own substitution and physics support and says so in the row's
//!   `note`: eq. (14) (written with m_361, substituted with m_36) and eq. (19)
//!   (written with d, substituted with d⁴).
//! - A verdict is [`Verdict::Agrees`] when our value rounds to the printed one,
//!   i.e. lies within half a unit of the printed value's last digit.
//!
//! # Limitations
//!
//! - The `paper` column holds the numbers printed for the paper's inputs; for any
//!   other inputs the comparison is meaningless ([`DesignReport::paper_inputs`]
//!   is `false` then, and [`render_text`] says so).
//! - Inputs are not validated and nothing panics: non-physical inputs give
//!   negative or non-finite results. Eq. (12) gives a positive m_p only for
//!   m_n/(m_a + m_n) < z² < 1.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt::{self, Write as _};

/// Inputs of the design calculation. `Default` is the paper's data set.
///
/// Dimensionless fields (`z`, `k_con`, `k_fix`, `z_iso`) and counts carry no unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DesignInputs {
    /// Active mass m_a: the loaded working element (tray), kg.
    pub m_a_kg: f64,
    /// Intermediate mass m_n: the conveyer's frame, kg.
    pub m_n_kg: f64,
    /// Resonance correction z = forced / natural frequency of the tray system (0.97).
    pub z: f64,
    /// Circular frequency of forced vibrations ω, rad/s (50 Hz mains: 2π·50).
    pub omega_rad_s: f64,
    /// Number n of flat springs (working zones) between tray and frame.
    pub n_springs: u32,
    /// Largest relative displacement of the spring ends δx = X1 + X2, m.
    pub delta_x_m: f64,
    /// Stress concentration coefficient k_кон.
    pub k_con: f64,
    /// Admissible normal stress \[σ\] of the spring steel, Pa.
    pub sigma_allow_pa: f64,
    /// Young's modulus E of the flat springs, Pa (the paper says "shearing modulus").
    pub e_pa: f64,
    /// Width h of one flat spring, m.
    pub h_m: f64,
    /// Fixity (constraint) coefficient k of the flat springs.
    pub k_fix: f64,
    /// Resonance correction of the vibration isolators: ω / Ω_is (5).
    pub z_iso: f64,
    /// Shear modulus G of the isolators' coil-spring wire, Pa.
    pub g_pa: f64,
    /// Wire diameter d of one isolator coil spring, m.
    pub wire_d_m: f64,
    /// Mean coil diameter D of one isolator coil spring, m.
    pub coil_d_m: f64,
    /// Number of active coils i of one isolator coil spring.
    pub i_coils: u32,
    /// Number of isolator coil springs. Eq. (20) and Fig. 5 b use six; the text
    /// before eq. (18) says four coil springs are used.
    pub n_isolators: u32,
    /// Total mass M supported by the vibration isolators, kg.
    pub m_supported_kg: f64,
}

impl Default for DesignInputs {
    fn default() -> Self {
        Self {
            m_a_kg: 56.742,
            m_n_kg: 36.055,
            z: 0.97,
            omega_rad_s: 2.0 * PI * 50.0,
            n_springs: 8,
            delta_x_m: 0.00164,
            k_con: 1.0,
            sigma_allow_pa: 330e6,
            e_pa: 2.1e11,
            h_m: 0.08,
            k_fix: 0.8,
            z_iso: 5.0,
            g_pa: 7.7e10,
            wire_d_m: 0.006,
            coil_d_m: 0.030,
            i_coils: 6,
            n_isolators: 6,
            m_supported_kg: 120.77,
        }
    }
}

/// Whether our value rounds to the paper's printed value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// Within half a unit of the printed value's last digit.
    Agrees,
    /// Outside the printed rounding.
    Differs,
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Verdict::Agrees => "agrees",
            Verdict::Differs => "differs",
        })
    }
}

/// One design quantity: our result beside the paper's printed value.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DesignRow {
    /// Equation number in the paper ("12" … "20").
    pub equation: String,
    /// Quantity in the paper's notation, e.g. "m_p", "c_11".
    pub quantity: String,
    /// Unit of `ours`, `paper` and `paper_rounding`.
    pub unit: String,
    /// The inputs of this equation with the values we used.
    pub inputs: String,
    /// Our result.
    pub ours: f64,
    /// The value printed in the paper.
    pub paper: f64,
    /// The paper's value as printed, e.g. "2.313e6".
    pub paper_printed: String,
    /// Half a unit of the printed value's last digit, in `unit`.
    pub paper_rounding: f64,
    /// (ours − paper) / paper.
    pub relative_difference: f64,
    /// Whether `ours` rounds to the printed value.
    pub verdict: Verdict,
    /// What a reader should know about this row; empty when there is nothing to say.
    pub note: String,
}

/// Result of [`design`]: one row per design quantity and the isolation check.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DesignReport {
    /// The inputs the report was computed from.
    pub inputs: DesignInputs,
    /// Whether `inputs` are the paper's; the `paper` column only applies then.
    pub paper_inputs: bool,
    /// Rows in the paper's order: eq. (12), (13), m_361, (14) … (20).
    pub rows: Vec<DesignRow>,
    /// Required isolation frequency ω / z_iso, eq. (18), rad/s.
    pub isolation_required_rad_s: f64,
    /// Natural frequency of the mass M on the isolators, eq. (20), rad/s.
    pub isolation_computed_rad_s: f64,
    /// (computed − required) / required; the paper accepts −1.6 % as "≈".
    pub isolation_relative_difference: f64,
    /// Frequency ratio ω / Ω_is(computed).
    pub isolation_frequency_ratio: f64,
    /// Undamped force transmissibility to the foundation, 1 / |r² − 1|, r = ω / Ω_is.
    pub isolation_transmissibility: f64,
    /// Whether Ω_is(computed) is well below ω, i.e. ω / Ω_is ≥ z_iso.
    pub isolation_well_below_forced: bool,
}

impl DesignReport {
    /// The first row for `quantity` (e.g. "c_1"), if any.
    pub fn row(&self, quantity: &str) -> Option<&DesignRow> {
        self.rows.iter().find(|r| r.quantity == quantity)
    }
}

/// Eq. (12): reactive mass m_p that sets the resonance correction z, kg.
///
/// Equivalent to z² = m_n·(m_a + m_n + m_p) / ((m_n + m_p)·(m_a + m_n)): with
/// c2 → 0, z is the ratio of the tray's partial frequency against frame and
/// reactive mass moving in phase, √(c1·(1/m_a + 1/(m_n + m_p))), to the one
/// against the frame alone, √(c1·(1/m_a + 1/m_n)).
pub fn reactive_mass_kg(m_a_kg: f64, m_n_kg: f64, z: f64) -> f64 {
    let z2 = z * z;
    m_n_kg * (1.0 - z2) * (m_a_kg + m_n_kg) / (z2 * (m_a_kg + m_n_kg) - m_n_kg)
}

/// Eq. (13): reduced mass m_36 of tray and frame, kg.
pub fn reduced_mass_kg(m_a_kg: f64, m_n_kg: f64) -> f64 {
    m_a_kg * m_n_kg / (m_a_kg + m_n_kg)
}

/// Eq. (14)/(15): stiffness m·(ω/z)² that puts the partial frequency √(c/m) at ω/z, N/m.
///
/// With m = m_36 this is the spring set c1 (eq. 14); with m = m_361 one spring c11 (eq. 15).
pub fn tuned_stiffness_n_m(mass_kg: f64, omega_rad_s: f64, z: f64) -> f64 {
    mass_kg * (omega_rad_s / z).powi(2)
}

/// Eq. (16): minimal length l_c of a flat spring's working zone for the spring set c1, m.
pub fn flat_spring_length_m(inputs: &DesignInputs, c1_n_m: f64) -> f64 {
    let n = f64::from(inputs.n_springs);
    let ratio = c1_n_m * inputs.e_pa.powi(2)
        / (inputs.h_m * n * inputs.k_fix * inputs.sigma_allow_pa.powi(3));
    3.0 * inputs.delta_x_m * inputs.k_con * ratio.cbrt()
}

/// Eq. (17): thickness b of a flat spring for the spring set c1 and length l_c, m.
pub fn flat_spring_thickness_m(inputs: &DesignInputs, c1_n_m: f64, l_c_m: f64) -> f64 {
    let n = f64::from(inputs.n_springs);
    (c1_n_m * l_c_m.powi(3) / (inputs.e_pa * inputs.h_m * n * inputs.k_fix)).cbrt()
}

/// Eq. (18): required natural frequency of the isolators ω / z_iso, rad/s.
pub fn isolation_target_rad_s(omega_rad_s: f64, z_iso: f64) -> f64 {
    omega_rad_s / z_iso
}

/// Eq. (19), as substituted: stiffness G·d⁴ / (8·D³·i) of one coil spring, N/m.
pub fn coil_spring_stiffness_n_m(g_pa: f64, wire_d_m: f64, coil_d_m: f64, i_coils: u32) -> f64 {
    g_pa * wire_d_m.powi(4) / (8.0 * coil_d_m.powi(3) * f64::from(i_coils))
}

/// Eq. (20): natural frequency √(c_is·count / M) of the mass M on the isolators, rad/s.
pub fn isolation_frequency_rad_s(c_is_n_m: f64, n_isolators: u32, m_supported_kg: f64) -> f64 {
    (c_is_n_m * f64::from(n_isolators) / m_supported_kg).sqrt()
}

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

/// A human-readable table of the report: equation, quantity, ours beside the
/// paper's printed value, the verdict, each row's inputs, the isolation check
/// and the notes.
pub fn render_text(report: &DesignReport) -> String {
    let mut s = String::new();
    // Writing into a String cannot fail.
    let _ = writeln!(s, "Design calculator, eq. (12)-(20) of Korendiy et al.");
    if !report.paper_inputs {
        let _ = writeln!(
            s,
            "NOTE: inputs differ from the paper's; the paper column and verdicts do not apply."
        );
    }
    let _ = writeln!(
        s,
        "{:<6} {:<18} {:<7} {:>14} {:>14} {:>10}  verdict",
        "eq.", "quantity", "unit", "ours", "paper", "rel. diff"
    );
    for r in &report.rows {
        let _ = writeln!(
            s,
            "({:<2})   {:<18} {:<7} {:>14} {:>14} {:>9.3}%  {}",
            r.equation,
            r.quantity,
            r.unit,
            num(r.ours),
            r.paper_printed,
            100.0 * r.relative_difference,
            r.verdict
        );
        let _ = writeln!(s, "       inputs: {}", r.inputs);
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Isolation: computed {} rad/s vs required (eq. 18) {} rad/s ({:+.2} %); \
         ω/Ω_is = {}, transmissibility {}; well below ω (ratio ≥ z_iso = {}): {}",
        num(report.isolation_computed_rad_s),
        num(report.isolation_required_rad_s),
        100.0 * report.isolation_relative_difference,
        num(report.isolation_frequency_ratio),
        num(report.isolation_transmissibility),
        num(report.inputs.z_iso),
        if report.isolation_well_below_forced {
            "yes"
        } else {
            "no"
        }
    );
    let _ = writeln!(s);
    let _ = writeln!(s, "Notes:");
    for r in report.rows.iter().filter(|r| !r.note.is_empty()) {
        let _ = writeln!(s, "({}) {}: {}", r.equation, r.quantity, r.note);
    }
    s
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
fn printed(text: &str) -> (f64, f64) {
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
fn num(x: f64) -> String {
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

#[cfg(test)]
mod tests {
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

    #[test]
    fn eq12_reactive_mass_is_3_858_kg() {
        assert!((ours("m_p") - 3.858).abs() < 0.0005);
        assert_eq!(verdict("m_p"), Verdict::Agrees);
    }

    #[test]
    fn eq13_printed_22_048_is_an_arithmetic_slip() {
        // 56.742·36.055 / 92.797 = 22.0463…, not 22.048.
        assert!((ours("m_36") - 22.046).abs() < 0.0005);
        assert!((ours("m_36") - 22.048).abs() > 0.001);
        assert_eq!(verdict("m_36"), Verdict::Differs);
    }

    #[test]
    fn reduced_mass_per_spring_is_2_756_kg() {
        assert!((ours("m_361") - 2.756).abs() < 0.0005);
        assert_eq!(verdict("m_361"), Verdict::Agrees);
    }

    #[test]
    fn eq14_spring_set_is_2_313e6_n_per_m() {
        assert!((ours("c_1") - 2.313e6).abs() < 500.0);
        assert_eq!(verdict("c_1"), Verdict::Agrees);
    }

    #[test]
    fn eq14_with_m_361_as_written_would_give_c11_not_c1() {
        let i = DesignInputs::default();
        let as_written = tuned_stiffness_n_m(ours("m_361"), i.omega_rad_s, i.z);
        assert!((as_written - 2.313e6).abs() > 1e6);
        assert!((as_written - 2.891e5).abs() < 50.0);
    }

    #[test]
    fn eq15_single_spring_is_2_891e5_n_per_m() {
        assert!((ours("c_11") - 2.891e5).abs() < 50.0);
        assert_eq!(verdict("c_11"), Verdict::Agrees);
    }

    #[test]
    fn eq16_printed_0_077_m_does_not_follow_from_its_formula() {
        assert!((ours("l_c") - 0.08707).abs() < 0.000005);
        assert_eq!(verdict("l_c"), Verdict::Differs);
        let with_paper_c1 = flat_spring_length_m(&DesignInputs::default(), 2.313e6);
        assert!((with_paper_c1 - 0.077).abs() > 0.01);
    }

    #[test]
    fn eq17_reproduces_2_15_mm_from_the_paper_substituted_l_c() {
        let b = flat_spring_thickness_m(&DesignInputs::default(), 2.313e6, 0.07714);
        assert!((b - 0.00215).abs() < 0.000005);
    }

    #[test]
    fn eq17_inherits_the_eq16_difference() {
        assert!((ours("b") - 0.0024214).abs() < 0.00000005);
        assert_eq!(verdict("b"), Verdict::Differs);
    }

    #[test]
    fn eq18_isolation_target_is_62_8_rad_per_s() {
        assert!((ours("Omega_is") - 62.8).abs() < 0.05);
        assert!((ours("Omega_is") - 62.832).abs() < 0.0005);
        assert_eq!(verdict("Omega_is"), Verdict::Agrees);
    }

    #[test]
    fn eq19_coil_spring_is_77000_n_per_m_with_d_to_the_fourth() {
        assert!((ours("c_is") - 77000.0).abs() < 0.5);
        assert_eq!(verdict("c_is"), Verdict::Agrees);
        // The rate scales with d⁴: doubling the wire multiplies it by 16.
        let thick = coil_spring_stiffness_n_m(7.7e10, 0.012, 0.030, 6);
        assert!((thick / ours("c_is") - 16.0).abs() < 1e-9);
    }

    #[test]
    fn eq20_isolation_frequency_is_61_85_rad_per_s() {
        assert!((ours("Omega_is_computed") - 61.85).abs() < 0.005);
        assert_eq!(verdict("Omega_is_computed"), Verdict::Agrees);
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
}
