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

/// The largest mass, kg (1000 t).
pub const MAX_MASS_KG: f64 = 1e6;
/// The largest stiffness, N/m.
pub const MAX_STIFFNESS_N_M: f64 = 1e10;
/// The largest viscous damping, N·s/m.
pub const MAX_DAMPING_N_S_M: f64 = 1e8;

/// A value outside its valid range. Displays as one line naming the field, the
/// value and the range, e.g.
/// `plant.m_a = -1 is invalid: must be finite and > 0 and <= 1e6 (kg)`.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeError {
    /// Dotted config key, e.g. `plant.m_a`.
    pub field: String,
    /// The offending value, as echoed (see [`Echo`]).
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
    pub fn new(field: &str, value: impl Echo, range: impl Into<String>) -> Self {
        Self {
            field: clip(field),
            value: value.echo(),
            range: range.into(),
        }
    }
}

/// The most characters of a user's value an error line echoes; longer ones are cut
/// and end in `…`.
pub const MAX_ECHO_CHARS: usize = 64;

/// `text` cut to [`MAX_ECHO_CHARS`] characters, ending in `…` when it was longer.
pub fn clip(text: &str) -> String {
    match text.char_indices().nth(MAX_ECHO_CHARS) {
        None => text.to_owned(),
        Some((end, _)) => format!("{}…", &text[..end]),
    }
}

/// A float as an error line shows it: the shortest decimal that reads back to it,
/// in `{:e}` form (`1e308`, `5e-324`, `2.5e6`) when it is huge or tiny, so that no
/// value prints as hundreds of digits.
pub fn number(value: f64) -> String {
    if value != 0.0 && value.is_finite() && !(1e-4..1e6).contains(&value.abs()) {
        format!("{value:e}")
    } else {
        format!("{value}")
    }
}

/// Like [`number`], rounded to `digits` after the point: `0.3959`, `1.2346e9`.
pub fn number_with(value: f64, digits: usize) -> String {
    if value != 0.0 && value.is_finite() && !(1e-4..1e6).contains(&value.abs()) {
        format!("{value:.digits$e}")
    } else {
        format!("{value:.digits$}")
    }
}

/// How a value appears in an error line: floats through [`number`], text through
/// [`clip`], integers whole.
pub trait Echo {
    fn echo(&self) -> String;
}

impl Echo for f64 {
    fn echo(&self) -> String {
        number(*self)
    }
}

impl Echo for i64 {
    fn echo(&self) -> String {
        self.to_string()
    }
}

impl Echo for u64 {
    fn echo(&self) -> String {
        self.to_string()
    }
}

impl Echo for str {
    fn echo(&self) -> String {
        clip(self)
    }
}

impl Echo for String {
    fn echo(&self) -> String {
        clip(self)
    }
}

impl<T: Echo + ?Sized> Echo for &T {
    fn echo(&self) -> String {
        (**self).echo()
    }
}

/// Checks `value` is finite and > 0, with no upper bound (the stepper's own
/// precondition; configuration keys use [`positive`]).
pub(crate) fn finite_positive(field: &str, value: f64, unit: &str) -> Result<(), RangeError> {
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

/// Checks `value` is finite and >= 0, with no upper bound (see [`finite_positive`]).
pub(crate) fn finite_non_negative(field: &str, value: f64, unit: &str) -> Result<(), RangeError> {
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

/// Checks `value` is finite, > 0 and <= `max`.
pub fn positive(field: &str, value: f64, max: f64, unit: &str) -> Result<(), RangeError> {
    if value.is_finite() && value > 0.0 && value <= max {
        Ok(())
    } else {
        Err(RangeError::new(
            field,
            value,
            format!("finite and > 0 and <= {} ({unit})", number(max)),
        ))
    }
}

/// Checks `value` is finite, >= 0 and <= `max`.
pub fn non_negative(field: &str, value: f64, max: f64, unit: &str) -> Result<(), RangeError> {
    within(field, value, 0.0, max, unit)
}

/// Checks `value` is finite, >= `min` and <= `max`.
pub fn within(field: &str, value: f64, min: f64, max: f64, unit: &str) -> Result<(), RangeError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(RangeError::new(
            field,
            value,
            format!(
                "finite and >= {} and <= {} ({unit})",
                number(min),
                number(max)
            ),
        ))
    }
}

/// Checks the integer `value` is >= `min` and <= `max`.
pub fn int_within<T>(field: &str, value: T, min: T, max: T, unit: &str) -> Result<(), RangeError>
where
    T: PartialOrd + Echo + fmt::Display,
{
    if min <= value && value <= max {
        Ok(())
    } else {
        Err(RangeError::new(
            field,
            value,
            format!(">= {min} and <= {max} ({unit})"),
        ))
    }
}

impl PlantParams {
    /// The configuration's ranges: masses in (0, [`MAX_MASS_KG`]], stiffness in
    /// [0, [`MAX_STIFFNESS_N_M`]], damping in [0, [`MAX_DAMPING_N_S_M`]].
    pub fn validate(&self) -> Result<(), RangeError> {
        for (key, m) in [
            ("plant.m_a", self.m_a),
            ("plant.m_n", self.m_n),
            ("plant.m_p", self.m_p),
        ] {
            positive(key, m, MAX_MASS_KG, "kg")?;
        }
        for (key, c) in [
            ("plant.c1", self.c1),
            ("plant.c2", self.c2),
            ("plant.c_i3", self.c_i3),
        ] {
            non_negative(key, c, MAX_STIFFNESS_N_M, "N/m")?;
        }
        for (key, mu) in [
            ("plant.mu1", self.mu1),
            ("plant.mu2", self.mu2),
            ("plant.mu_i3", self.mu_i3),
        ] {
            non_negative(key, mu, MAX_DAMPING_N_S_M, "N*s/m")?;
        }
        Ok(())
    }

    /// What any discretization needs, whatever the configuration's ranges: masses
    /// finite and > 0, stiffness and damping finite and >= 0.
    pub fn check_physical(&self) -> Result<(), RangeError> {
        finite_positive("plant.m_a", self.m_a, "kg")?;
        finite_positive("plant.m_n", self.m_n, "kg")?;
        finite_positive("plant.m_p", self.m_p, "kg")?;
        finite_non_negative("plant.c1", self.c1, "N/m")?;
        finite_non_negative("plant.c2", self.c2, "N/m")?;
        finite_non_negative("plant.c_i3", self.c_i3, "N/m")?;
        finite_non_negative("plant.mu1", self.mu1, "N*s/m")?;
        finite_non_negative("plant.mu2", self.mu2, "N*s/m")?;
        finite_non_negative("plant.mu_i3", self.mu_i3, "N*s/m")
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
        assert_eq!(
            e,
            "plant.m_a = -1 is invalid: must be finite and > 0 and <= 1e6 (kg)"
        );
        p.m_a = 1.0;
        p.m_p = f64::NAN;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.starts_with("plant.m_p = NaN"), "{e}");
    }

    #[test]
    fn huge_and_tiny_floats_are_echoed_in_e_notation_and_long_text_is_cut() {
        assert_eq!(number(1e308), "1e308");
        assert_eq!(number(5e-324), "5e-324");
        assert_eq!(number(-2.5e6), "-2.5e6");
        assert_eq!(
            (number(56.742), number(0.0), number(-1.0)),
            ("56.742".into(), "0".into(), "-1".into())
        );
        assert_eq!(number(f64::NAN), "NaN");
        assert_eq!(number_with(0.0, 4), "0.0000");
        assert_eq!(number_with(1234567.0, 2), "1.23e6");
        let e = RangeError::new("plant.c1", 1e308, "finite");
        assert_eq!(e.to_string(), "plant.c1 = 1e308 is invalid: must be finite");
        let long = "é".repeat(3 << 20);
        let cut = clip(&long);
        assert_eq!(cut.chars().count(), MAX_ECHO_CHARS + 1);
        assert!(cut.ends_with('…'));
        assert_eq!(clip("short"), "short");
        assert_eq!(RangeError::new("k", long.as_str(), "x").value, cut);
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
