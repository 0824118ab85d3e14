//! `[conveying]`: the tray surface and the product's friction, with their ranges.
//!
//! Its own section, read through the same machinery as the physics sections
//! ([`crate::config::parse_sections`]): unknown keys refused, one-line errors naming
//! the key and its range.

use crate::config::{
    ConfigError, PHYSICS_SECTIONS, PlantConfig, deserialize_section, parse_sections,
};
use crate::params::RangeError;
use serde::{Deserialize, Serialize};

/// What a landing does to the particle's tangential velocity relative to the tray.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Landing {
    /// The impact's friction impulse: the relative tangential speed drops by at most
    /// μ times the normal impact speed, to 0 at most.
    #[default]
    Coulomb,
    /// The relative tangential speed drops to 0 (the textbook ideal-throw model).
    Stick,
}

impl Landing {
    /// The name in the configuration: `coulomb`, `stick`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Coulomb => "coulomb",
            Self::Stick => "stick",
        }
    }
}

/// `[conveying]`: the geometry of the tray surface and the product on it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConveyingConfig {
    /// β, degrees: the angle between the masses' line of motion and the tray surface.
    pub throw_angle_deg: f64,
    /// α, degrees: the tray surface against the horizontal (> 0 conveys uphill).
    pub incline_deg: f64,
    /// μ: Coulomb friction between product and tray, one coefficient for stick and slide.
    pub friction: f64,
    pub landing: Landing,
}

impl Default for ConveyingConfig {
    fn default() -> Self {
        Self {
            throw_angle_deg: 25.0,
            incline_deg: 0.0,
            friction: 0.5,
            landing: Landing::Coulomb,
        }
    }
}

/// The keys of `[conveying]`, in the order of [`ConveyingConfig`]'s fields.
pub const CONVEYING_KEYS: [&str; 4] = ["throw_angle_deg", "incline_deg", "friction", "landing"];

/// The largest `|conveying.incline_deg|` (exclusive), degrees.
pub const MAX_INCLINE_DEG: f64 = 45.0;
/// The largest `conveying.friction`: far beyond any product, large enough to stand
/// for "sticks whenever pressed" (the ideal-throw model).
pub const MAX_FRICTION: f64 = 1e9;

impl ConveyingConfig {
    /// β in (0, 90) degrees, α in (−45, 45) degrees, μ in [0, [`MAX_FRICTION`]].
    pub fn validate(&self) -> Result<(), RangeError> {
        let b = self.throw_angle_deg;
        if !(b.is_finite() && b > 0.0 && b < 90.0) {
            return Err(RangeError::new(
                "conveying.throw_angle_deg",
                b,
                "finite and > 0 and < 90 (degrees)",
            ));
        }
        let a = self.incline_deg;
        if !(a.is_finite() && a.abs() < MAX_INCLINE_DEG) {
            return Err(RangeError::new(
                "conveying.incline_deg",
                a,
                "finite and > -45 and < 45 (degrees; > 0 conveys uphill)",
            ));
        }
        let mu = self.friction;
        if !(mu.is_finite() && (0.0..=MAX_FRICTION).contains(&mu)) {
            return Err(RangeError::new(
                "conveying.friction",
                mu,
                "finite and >= 0 and <= 1e9 (Coulomb coefficient)",
            ));
        }
        Ok(())
    }

    /// Parses TOML text with the physics sections and `[conveying]`, applies the
    /// `--set` overrides in order and validates both: the configuration of an
    /// offline conveying run.
    pub fn with_plant_from_toml(
        origin: &str,
        text: &str,
        sets: &[String],
    ) -> Result<(PlantConfig, Self), ConfigError> {
        let mut sections: Vec<(&str, &[&str])> = PHYSICS_SECTIONS.to_vec();
        sections.push(CONVEYING_SECTION);
        let mut defaults = toml::Table::try_from(PlantConfig::default()).unwrap_or_default();
        if let Ok(conveying) = toml::Value::try_from(Self::default()) {
            defaults.insert("conveying".to_owned(), conveying);
        }
        let (mut plant, mut conveying) = (PlantConfig::default(), Self::default());
        for (section, value) in parse_sections(origin, text, sets, &sections, &defaults)? {
            if section == "conveying" {
                conveying = deserialize_section(origin, &section, value)?;
            } else {
                plant.set_section(origin, &section, value)?;
            }
        }
        plant.validate()?;
        conveying.validate()?;
        Ok((plant, conveying))
    }
}

/// `[conveying]` and its keys, for "unknown key" errors.
pub const CONVEYING_SECTION: (&str, &[&str]) = ("conveying", &CONVEYING_KEYS);
