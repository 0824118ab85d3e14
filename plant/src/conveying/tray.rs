//! The tray's motion within one tick: the quintic through its position, velocity and
//! acceleration at both ends.
//!
//! Any source can give those six numbers (the plant's state at two ticks, or a
//! kinematic sine), and the quintic reproduces a smooth motion to O((ω dt)⁶): for a
//! sine, the relative error is below (ω dt)⁶ / 46080, 2e-14 at 50 Hz and 10 kHz.

use super::poly::Poly;

/// The tray's motion along the line of the masses at one instant (x1, ẋ1, ẍ1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrayPoint {
    pub x_m: f64,
    pub v_m_s: f64,
    pub a_m_s2: f64,
}

impl TrayPoint {
    /// `x1 = A sin θ` at phase θ of a drive at ω.
    pub fn sine(amplitude_m: f64, omega_rad_s: f64, phase_rad: f64) -> Self {
        let (s, c) = phase_rad.sin_cos();
        Self {
            x_m: amplitude_m * s,
            v_m_s: amplitude_m * omega_rad_s * c,
            a_m_s2: -amplitude_m * omega_rad_s * omega_rad_s * s,
        }
    }
}

/// The tray over one tick of length `dt_s`: x1(τ) for τ in [0, dt_s].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrayTick {
    pub dt_s: f64,
    /// x1(τ), m.
    pub x: Poly,
}

impl TrayTick {
    /// The quintic Hermite interpolant from `start` (τ = 0) to `end` (τ = `dt_s`).
    pub fn between(start: TrayPoint, end: TrayPoint, dt_s: f64) -> Self {
        let h = dt_s;
        let (p0, v0, a0) = (start.x_m, start.v_m_s, start.a_m_s2);
        let (p1, v1, a1) = (end.x_m, end.v_m_s, end.a_m_s2);
        let dp = p1 - p0;
        let c3 =
            (20.0 * dp - (8.0 * v1 + 12.0 * v0) * h - (3.0 * a0 - a1) * h * h) / (2.0 * h * h * h);
        let c4 = (-30.0 * dp + (14.0 * v1 + 16.0 * v0) * h + (3.0 * a0 - 2.0 * a1) * h * h)
            / (2.0 * h * h * h * h);
        let c5 = (12.0 * dp - 6.0 * (v1 + v0) * h - (a0 - a1) * h * h) / (2.0 * h * h * h * h * h);
        Self {
            dt_s,
            x: Poly([p0, v0, 0.5 * a0, c3, c4, c5]),
        }
    }

    /// ẍ1(τ), a cubic.
    pub fn acceleration(&self) -> Poly {
        self.x.derivative().derivative()
    }

    /// x1, ẋ1, ẍ1 at τ.
    pub fn at(&self, tau: f64) -> TrayPoint {
        let v = self.x.derivative();
        TrayPoint {
            x_m: self.x.at(tau),
            v_m_s: v.at(tau),
            a_m_s2: v.derivative().at(tau),
        }
    }
}
