//! Frequency analysis: steady-state amplitudes (eqs. 9–11, generalized to
//! damping), the amplitude–frequency characteristic (Fig. 6) and the natural
//! frequencies and mode shapes of `K v = ω² M v`.

use crate::model::Model;
use crate::params::PlantParams;
use nalgebra::{Complex, Matrix3, SymmetricEigen, Vector3};
use serde::Serialize;
use std::f64::consts::PI;

/// Steady-state response to `P sin ωt`: `x_i(t) = A_i sin(ωt + φ_i)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SteadyState {
    pub omega_rad_s: f64,
    pub frequency_hz: f64,
    /// `A_i ≥ 0` (tray, frame, armature), m.
    pub amplitude_m: [f64; 3],
    /// `φ_i ∈ (−π, π]`, rad.
    pub phase_rad: [f64; 3],
}

/// The forcing frequency coincides with a natural frequency of an undamped plant.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "omega = {omega_rad_s} rad/s is a resonance of the undamped plant: the steady-state amplitude is unbounded"
)]
pub struct Resonance {
    pub omega_rad_s: f64,
}

/// Complex amplitudes `X` of `(K − ω²M + iωD) X = b P` (eq. 9 with damping):
/// `x(t) = Im(X e^{iωt})` for the force `P sin ωt`.
pub fn complex_amplitudes(
    params: &PlantParams,
    amplitude_n: f64,
    omega_rad_s: f64,
) -> Result<Vector3<Complex<f64>>, Resonance> {
    let model = Model::new(params);
    let w = omega_rad_s;
    let dynamic: Matrix3<Complex<f64>> = Matrix3::from_fn(|i, j| {
        Complex::new(
            model.k[(i, j)] - w * w * model.m[(i, j)],
            w * model.d[(i, j)],
        )
    });
    let rhs = model.b.map(|b| Complex::new(b * amplitude_n, 0.0));
    dynamic
        .lu()
        .solve(&rhs)
        .filter(|x| x.iter().all(|c| c.re.is_finite() && c.im.is_finite()))
        .ok_or(Resonance { omega_rad_s })
}

/// `φ` normalized into `(−π, π]`.
fn principal(phi: f64) -> f64 {
    if phi <= -PI { phi + 2.0 * PI } else { phi }
}

/// Amplitudes and phases of every mass in steady state under `P sin ωt`.
pub fn steady_state(
    params: &PlantParams,
    amplitude_n: f64,
    omega_rad_s: f64,
) -> Result<SteadyState, Resonance> {
    let x = complex_amplitudes(params, amplitude_n, omega_rad_s)?;
    Ok(SteadyState {
        omega_rad_s,
        frequency_hz: omega_rad_s / (2.0 * PI),
        amplitude_m: [x[0].norm(), x[1].norm(), x[2].norm()],
        phase_rad: [
            principal(x[0].arg()),
            principal(x[1].arg()),
            principal(x[2].arg()),
        ],
    })
}

/// The amplitude–frequency characteristic (Fig. 6) at `points ≥ 2` frequencies
/// evenly spaced over `[from_hz, to_hz]`. A point that lands exactly on a
/// resonance of an undamped plant reports infinite amplitude and zero phase.
pub fn afc(
    params: &PlantParams,
    amplitude_n: f64,
    from_hz: f64,
    to_hz: f64,
    points: usize,
) -> Vec<SteadyState> {
    let step = (to_hz - from_hz) / (points.max(2) - 1) as f64;
    (0..points)
        .map(|i| {
            let omega = 2.0 * PI * (from_hz + step * i as f64);
            steady_state(params, amplitude_n, omega).unwrap_or(SteadyState {
                omega_rad_s: omega,
                frequency_hz: omega / (2.0 * PI),
                amplitude_m: [f64::INFINITY; 3],
                phase_rad: [0.0; 3],
            })
        })
        .collect()
}

/// A natural mode of the undamped plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mode {
    pub frequency_hz: f64,
    /// Mode shape (tray, frame, armature), scaled so the largest |s_i| is 1 and positive.
    pub shape: [f64; 3],
    /// ω² ≈ 0: the mode moves without deforming any spring (e.g. a free armature
    /// when `c2 = 0`).
    #[serde(skip)]
    pub rigid_body: bool,
}

/// Natural frequencies (ascending) and mode shapes from `K v = ω² M v`, solved as
/// the symmetric problem `M^{-1/2} K M^{-1/2} u = ω² u`, `v = M^{-1/2} u`.
pub fn modes(params: &PlantParams) -> Vec<Mode> {
    let model = Model::new(params);
    let m_inv_sqrt = Matrix3::from_diagonal(&model.m.diagonal().map(|m| 1.0 / m.sqrt()));
    let s = m_inv_sqrt * model.k * m_inv_sqrt;
    let eig = SymmetricEigen::new(s);
    let scale = eig.eigenvalues.amax().max(f64::MIN_POSITIVE);
    let mut modes: Vec<Mode> = (0..3)
        .map(|i| {
            let lambda = eig.eigenvalues[i];
            let v = m_inv_sqrt * eig.eigenvectors.column(i);
            let peak = v[v.iamax()];
            let rigid_body = lambda.abs() <= 1e-12 * scale;
            Mode {
                frequency_hz: if rigid_body {
                    0.0
                } else {
                    lambda.max(0.0).sqrt() / (2.0 * PI)
                },
                shape: [v[0] / peak, v[1] / peak, v[2] / peak],
                rigid_body,
            }
        })
        .collect();
    modes.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
    modes
}

/// Natural frequencies of the undamped plant, Hz, ascending.
pub fn natural_frequencies_hz(params: &PlantParams) -> Vec<f64> {
    modes(params).iter().map(|m| m.frequency_hz).collect()
}

/// The warning printed for a plant with a free armature.
pub const FREE_ARMATURE_WARNING: &str = "c2 = 0: the armature is free (a rigid-body mode at 0 Hz); \
     sine forcing from a zero initial state makes it drift at the mean velocity P/(m_p*omega)";
