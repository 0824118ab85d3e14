//! Plant parameters of eq. (7) in SI units, with the paper's values as defaults.

use serde::{Deserialize, Serialize};
use std::fmt;

/// Inertial, stiffness and damping parameters of the three-mass system (Fig. 4).
///
/// Masses in kg, stiffnesses in N/m, viscous damping in N·s/m. Each damper acts in
/// parallel with the spring of the same index. The defaults are the paper's plant:
/// `c2 ≈ 0` ("zero stiffness") and `μ = 0` (the paper neglects viscous friction).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantParams {
    /// Active mass: the loaded tray (x1), kg.
    pub m_a: f64,
    /// Intermediate mass: the frame (x2), kg.
    pub m_n: f64,
    /// Reactive mass: the electromagnet armatures (x3), kg. Eq. (12).
    pub m_p: f64,
    /// Flat-spring set between tray and frame, N/m. Eq. (14).
    pub c1: f64,
    /// Springs between frame and armature, N/m (≈ 0 in the paper).
    pub c2: f64,
    /// Vibration isolators between frame and ground, N/m. Eq. (19).
    pub c_i3: f64,
    /// Damping in parallel with `c1`, N·s/m.
    pub mu1: f64,
    /// Damping in parallel with `c2`, N·s/m.
    pub mu2: f64,
    /// Damping in parallel with `c_i3`, N·s/m.
    pub mu_i3: f64,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            m_a: 56.742,
            m_n: 36.055,
            m_p: 3.858,
            c1: 2.313e6,
            c2: 0.0,
            c_i3: 77_000.0,
            mu1: 0.0,
            mu2: 0.0,
            mu_i3: 0.0,
        }
    }
}

/// The parameter names, in the order of [`PlantParams`]'s fields.
pub const PLANT_KEYS: [&str; 9] = [
    "m_a", "m_n", "m_p", "c1", "c2", "c_i3", "mu1", "mu2", "mu_i3",
];

/// A value outside its valid range. Displays as one line naming the field, the
/// value and the range, e.g. `plant.m_a = -1 is invalid: must be finite and > 0 (kg)`.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeError {
    /// Dotted config key, e.g. `plant.m_a`.
    pub field: String,
    /// The offending value, as given.
    pub value: String,
    /// The valid range in words, with its unit.
    pub range: String,
}

impl fmt::Display for RangeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} = {} is invalid: must be {}",
            self.field, self.value, self.range
        )
    }
}

impl std::error::Error for RangeError {}

impl RangeError {
    pub fn new(field: &str, value: impl fmt::Display, range: impl Into<String>) -> Self {
        Self {
            field: field.to_owned(),
            value: value.to_string(),
            range: range.into(),
        }
    }
}

/// Checks `value` is finite and > 0.
pub fn positive(field: &str, value: f64, unit: &str) -> Result<(), RangeError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(RangeError::new(
            field,
            value,
            format!("finite and > 0 ({unit})"),
        ))
    }
}

/// Checks `value` is finite and ≥ 0.
pub fn non_negative(field: &str, value: f64, unit: &str) -> Result<(), RangeError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(RangeError::new(
            field,
            value,
            format!("finite and >= 0 ({unit})"),
        ))
    }
}

impl PlantParams {
    /// Masses finite and > 0; stiffness and damping finite and ≥ 0.
    pub fn validate(&self) -> Result<(), RangeError> {
        positive("plant.m_a", self.m_a, "kg")?;
        positive("plant.m_n", self.m_n, "kg")?;
        positive("plant.m_p", self.m_p, "kg")?;
        non_negative("plant.c1", self.c1, "N/m")?;
        non_negative("plant.c2", self.c2, "N/m")?;
        non_negative("plant.c_i3", self.c_i3, "N/m")?;
        non_negative("plant.mu1", self.mu1, "N*s/m")?;
        non_negative("plant.mu2", self.mu2, "N*s/m")?;
        non_negative("plant.mu_i3", self.mu_i3, "N*s/m")?;
        Ok(())
    }

    /// True when no damper is present.
    pub fn is_undamped(&self) -> bool {
        self.mu1 == 0.0 && self.mu2 == 0.0 && self.mu_i3 == 0.0
    }

    /// The armature has no restoring force (`c2 = 0`): a rigid-body mode.
    pub fn armature_is_free(&self) -> bool {
        self.c2 == 0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_plant() {
        let p = PlantParams::default();
        assert_eq!((p.m_a, p.m_n, p.m_p), (56.742, 36.055, 3.858));
        assert_eq!((p.c1, p.c2, p.c_i3), (2.313e6, 0.0, 77_000.0));
        assert!(p.is_undamped());
        p.validate().unwrap();
    }

    #[test]
    fn negative_and_nan_mass_are_refused_naming_field_and_range() {
        let mut p = PlantParams {
            m_a: -1.0,
            ..Default::default()
        };
        let e = p.validate().unwrap_err().to_string();
        assert_eq!(e, "plant.m_a = -1 is invalid: must be finite and > 0 (kg)");
        p.m_a = 1.0;
        p.m_p = f64::NAN;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.starts_with("plant.m_p = NaN"), "{e}");
    }

    #[test]
    fn negative_damping_is_refused() {
        let p = PlantParams {
            mu2: -0.5,
            ..Default::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "plant.mu2");
    }
}
