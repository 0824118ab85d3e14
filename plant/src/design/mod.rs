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
//!
//! The steps: `equations` (each formula, eq. (12)–(20), on its own), `evaluate`
//! ([`design`]: the chain of equations and the comparison with the printed values),
//! `render` ([`render_text`]).

mod equations;
mod evaluate;
mod render;
#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt;

pub use equations::{
    coil_spring_stiffness_n_m, flat_spring_length_m, flat_spring_thickness_m,
    isolation_frequency_rad_s, isolation_target_rad_s, reactive_mass_kg, reduced_mass_kg,
    tuned_stiffness_n_m,
};
pub use evaluate::design;
pub use render::render_text;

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
