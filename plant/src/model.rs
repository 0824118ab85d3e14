//! The linear model of eq. (7), generalized to viscous damping:
//! `M ẍ + D ẋ + K x = b·p(t)` with `b = (0, −1, +1)` (eqs. 4, 5), and its
//! first-order state-space form `ż = A z + B p`, `z = (x1, x2, x3, v1, v2, v3)`.

use crate::params::PlantParams;
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

/// Mass, damping and stiffness matrices of the three-mass system, in the
/// generalized coordinates x1 (tray), x2 (frame), x3 (armature).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    /// Diagonal mass matrix, kg.
    pub m: Matrix3<f64>,
    /// Damping matrix, N·s/m (`mu1` tray–frame, `mu2` frame–armature, `mu_i3` frame–ground).
    pub d: Matrix3<f64>,
    /// Stiffness matrix, N/m: the matrix of eq. (9) at ω = 0.
    pub k: Matrix3<f64>,
    /// Force input direction: −p on the frame, +p on the armature (eqs. 4, 5).
    pub b: Vector3<f64>,
}

/// The coupling matrix of three springs (or dampers) with coefficients
/// `s1` (x1–x2), `s2` (x2–x3), `s3` (x2–ground): the derivative of eq. (3).
fn coupling(s1: f64, s2: f64, s3: f64) -> Matrix3<f64> {
    Matrix3::new(
        s1,
        -s1,
        0.0, //
        -s1,
        s1 + s2 + s3,
        -s2, //
        0.0,
        -s2,
        s2,
    )
}

impl Model {
    pub fn new(p: &PlantParams) -> Self {
        Self {
            m: Matrix3::from_diagonal(&Vector3::new(p.m_a, p.m_n, p.m_p)),
            d: coupling(p.mu1, p.mu2, p.mu_i3),
            k: coupling(p.c1, p.c2, p.c_i3),
            b: Vector3::new(0.0, -1.0, 1.0),
        }
    }

    fn m_inv(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&self.m.diagonal().map(|m| 1.0 / m))
    }

    /// State matrix `A = [[0, I], [−M⁻¹K, −M⁻¹D]]`.
    pub fn a(&self) -> Matrix6<f64> {
        let mi = self.m_inv();
        let mut a = Matrix6::zeros();
        a.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&Matrix3::identity());
        a.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-mi * self.k));
        a.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-mi * self.d));
        a
    }

    /// Input matrix `B = [0; M⁻¹ b]`.
    pub fn b_input(&self) -> Vector6<f64> {
        let mut b = Vector6::zeros();
        b.fixed_rows_mut::<3>(3).copy_from(&(self.m_inv() * self.b));
        b
    }

    /// Accelerations `ẍ = M⁻¹ (b p − D ẋ − K x)`, m/s².
    pub fn acceleration(&self, x: &Vector3<f64>, v: &Vector3<f64>, force_n: f64) -> Vector3<f64> {
        self.m_inv() * (self.b * force_n - self.d * v - self.k * x)
    }

    /// Mechanical energy `½ vᵀM v + ½ xᵀK x`, J.
    pub fn energy(&self, x: &Vector3<f64>, v: &Vector3<f64>) -> f64 {
        0.5 * (v.dot(&(self.m * v)) + x.dot(&(self.k * x)))
    }
}

/// Positions and velocities of the three masses at a tick: the integrator's
/// state vector (the wire sample is `vibroplant_schemas::PlantState`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassState {
    /// Step index since the last reset; `t = tick · dt`.
    pub tick: u64,
    /// `z = (x1, x2, x3, v1, v2, v3)`: displacements in m, velocities in m/s.
    pub z: Vector6<f64>,
    /// The rounding residual of `z`: the exact integrator carries the state as
    /// `z + z_lo` so its rounding errors do not accumulate (see `stepper`).
    pub z_lo: Vector6<f64>,
    /// Flux linkages of the magnet groups A, B, Wb (an electromagnet plant; zero
    /// for a force-driven one).
    pub flux_wb: [f64; 2],
}

impl Default for MassState {
    /// At rest at tick 0: the paper's initial conditions.
    fn default() -> Self {
        Self {
            tick: 0,
            z: Vector6::zeros(),
            z_lo: Vector6::zeros(),
            flux_wb: [0.0; 2],
        }
    }
}

impl MassState {
    /// The state `z` at `tick` (with no rounding residual).
    pub fn new(tick: u64, z: Vector6<f64>) -> Self {
        Self {
            tick,
            z,
            z_lo: Vector6::zeros(),
            flux_wb: [0.0; 2],
        }
    }

    /// Displacements (tray, frame, armature), m.
    pub fn x(&self) -> Vector3<f64> {
        self.z.fixed_rows::<3>(0).into_owned()
    }

    /// Velocities (tray, frame, armature), m/s.
    pub fn v(&self) -> Vector3<f64> {
        self.z.fixed_rows::<3>(3).into_owned()
    }

    pub fn is_finite(&self) -> bool {
        self.z.iter().all(|s| s.is_finite()) && self.flux_wb.iter().all(|f| f.is_finite())
    }
}
