//! `[sensors]`: what a drive controller measures — a tray accelerometer and the
//! coil-current sensors — with optional white noise from a counter-based
//! generator keyed by (`seed`, tick, channel), so runs and replays stay
//! bit-identical whatever order ticks are computed in.

use crate::params::{RangeError, non_negative, within};
use serde::{Deserialize, Serialize};

/// Standard gravity, m/s².
pub const G: f64 = 9.806_65;

/// `[sensors]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Accelerometer sensitivity, V per g (0.3 V/g: a typical industrial sensor).
    pub accel_v_per_g: f64,
    /// The accelerometer's output clamps at ±this, V.
    pub accel_range_v: f64,
    /// Standard deviation of the accelerometer's white noise, V.
    pub accel_noise_v: f64,
    /// Standard deviation of each current sensor's white noise, A.
    pub current_noise_a: f64,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            accel_v_per_g: 0.3,
            accel_range_v: 10.0,
            accel_noise_v: 0.0,
            current_noise_a: 0.0,
            seed: 0,
        }
    }
}

/// The keys of `[sensors]`, in field order.
pub const SENSOR_KEYS: [&str; 5] = [
    "accel_v_per_g",
    "accel_range_v",
    "accel_noise_v",
    "current_noise_a",
    "seed",
];

/// What the sensors read at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sensed {
    /// Tray accelerometer output, V.
    pub accel_v: f64,
    /// Coil currents as sensed (groups A, B), A.
    pub current_a: [f64; 2],
}

impl SensorConfig {
    /// `accel_v_per_g` in [1e-6, 1e3] V/g, `accel_range_v` in [1e-3, 1e3] V,
    /// `accel_noise_v` in [0, 1e3] V, `current_noise_a` in [0, 1e4] A; `seed` any.
    pub fn validate(&self) -> Result<(), RangeError> {
        within(
            "sensors.accel_v_per_g",
            self.accel_v_per_g,
            1e-6,
            1e3,
            "V/g",
        )?;
        within("sensors.accel_range_v", self.accel_range_v, 1e-3, 1e3, "V")?;
        non_negative("sensors.accel_noise_v", self.accel_noise_v, 1e3, "V")?;
        non_negative("sensors.current_noise_a", self.current_noise_a, 1e4, "A")
    }

    /// The readings at `tick` of a tray acceleration and two coil currents.
    #[inline]
    pub fn read(&self, tick: u64, tray_accel_m_s2: f64, current_a: [f64; 2]) -> Sensed {
        let noise = |channel: u64, sigma: f64| {
            if sigma == 0.0 {
                0.0
            } else {
                sigma * gaussian(self.seed, tick, channel)
            }
        };
        let accel = tray_accel_m_s2 / G * self.accel_v_per_g + noise(0, self.accel_noise_v);
        Sensed {
            accel_v: accel.clamp(-self.accel_range_v, self.accel_range_v),
            current_a: [
                current_a[0] + noise(1, self.current_noise_a),
                current_a[1] + noise(2, self.current_noise_a),
            ],
        }
    }
}

/// SplitMix64's finaliser: a bijective mix of a 64-bit counter.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A uniform in (0, 1) from the top 53 bits.
#[inline]
fn unit(bits: u64) -> f64 {
    ((bits >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal variate that depends only on (`seed`, `tick`, `channel`):
/// Box–Muller on two counter-hashed uniforms.
pub fn gaussian(seed: u64, tick: u64, channel: u64) -> f64 {
    let key = mix(seed ^ mix(tick.wrapping_mul(4).wrapping_add(channel)));
    let (u1, u2) = (unit(mix(key)), unit(mix(key ^ 0x9e37_79b9_7f4a_7c15)));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_a_function_of_seed_tick_and_channel_with_unit_variance() {
        assert_eq!(gaussian(7, 123, 1).to_bits(), gaussian(7, 123, 1).to_bits());
        assert_ne!(gaussian(7, 123, 1), gaussian(7, 124, 1));
        assert_ne!(gaussian(7, 123, 1), gaussian(8, 123, 1));
        let n = 200_000;
        let (mut sum, mut sq) = (0.0, 0.0);
        for t in 0..n {
            let g = gaussian(3, t, 0);
            sum += g;
            sq += g * g;
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
    }

    #[test]
    fn accelerometer_reads_volts_per_g_and_clamps_at_its_range() {
        let s = SensorConfig::default();
        assert_eq!(s.read(0, G, [0.0; 2]).accel_v, 0.3);
        assert_eq!(s.read(0, -1000.0 * G, [0.0; 2]).accel_v, -10.0);
        assert_eq!(s.read(0, 0.0, [1.5, 2.0]).current_a, [1.5, 2.0]);
    }
}
