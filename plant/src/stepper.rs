//! Fixed-step integration of the model: the exact zero-order-hold discretization
//! (default) and classic RK4 (the paper's MathCAD method), both with the built-in
//! sinusoidal source `p(t) = P sin ωt` of eqs. (4), (5).
//!
//! # Why the sine is integrated exactly
//! A controller's force is piecewise constant between samples, so
//! `x[k+1] = Φ x[k] + Γ p[k]` with `Φ = e^{A dt}` is exact for it. Sampling the built-in sine and
//! holding it would add an O(dt) phase lag. Instead the sine is the output of the
//! oscillator `ȯ = W o`, `o = (P sin ωt, P cos ωt)`, and the 6 + 2 (+1 for the
//! held external force) augmented system is discretized as one matrix exponential.
//! The oscillator state is a pure function of the tick: it is re-anchored from
//! `sin(ω k dt)` every [`ANCHOR_TICKS`] ticks, so rounding drift stays bounded and
//! identical inputs by tick give bit-identical states.

use crate::coupled::{CoilSample, Coupled, Strike};
use crate::exciter::ExciterConfig;
use crate::expm::{MAX_NORM, expm_dd, one_norm};
use crate::model::{MassState, Model};
use crate::params::{PlantParams, RangeError, finite_non_negative, finite_positive};
use nalgebra::{Complex, Matrix2, Matrix6, Matrix6x2, SMatrix, Vector2, Vector6};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The oscillator of the built-in source is recomputed from the tick this often.
pub const ANCHOR_TICKS: u64 = 1024;

/// Which fixed-step method advances the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// Zero-order-hold discretization from the matrix exponential.
    #[default]
    Exact,
    /// Classic fourth-order Runge–Kutta.
    Rk4,
}

impl FromStr for Integrator {
    type Err = RangeError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "exact" => Ok(Self::Exact),
            "rk4" => Ok(Self::Rk4),
            _ => Err(RangeError::new(
                "integration.integrator",
                s,
                "one of exact, rk4",
            )),
        }
    }
}

impl fmt::Display for Integrator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Exact => "exact",
            Self::Rk4 => "rk4",
        })
    }
}

/// The built-in excitation `p(t) = P sin ωt`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sine {
    /// P, N.
    pub amplitude_n: f64,
    /// ω, rad/s.
    pub omega_rad_s: f64,
}

impl Sine {
    /// `P sin(ω t)` at `t = tick · dt`.
    pub fn force_at(&self, tick: u64, dt_s: f64) -> f64 {
        self.force_at_s(tick as f64 * dt_s)
    }

    /// `P sin(ω t)`, N.
    pub fn force_at_s(&self, t_s: f64) -> f64 {
        self.amplitude_n * (self.omega_rad_s * t_s).sin()
    }

    fn oscillator_at(&self, tick: u64, dt_s: f64) -> Vector2<f64> {
        let (s, c) = (self.omega_rad_s * (tick as f64 * dt_s)).sin_cos();
        Vector2::new(self.amplitude_n * s, self.amplitude_n * c)
    }
}

/// Advances a [`MassState`] by one fixed step. Holds only the discretized
/// system and a cache of the source phase; `step` never allocates.
#[derive(Debug, Clone)]
pub struct Stepper {
    dt_s: f64,
    sine: Option<Sine>,
    model: Model,
    kernel: Kernel,
}

// One stepper per plant, built once: boxing `Exact` would only add a pointer hop
// to the 10 kHz path.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
enum Kernel {
    Exact(Exact),
    Rk4(Rk4),
    /// The electromagnet plant (`exciter.kind = electromagnet`).
    Coupled(Coupled),
}

#[derive(Debug, Clone)]
struct Exact {
    /// `Φ − I = phi_minus_i + phi_minus_i_lo` to double-double precision
    /// (see [`crate::expm`]).
    phi_minus_i: Matrix6<f64>,
    phi_minus_i_lo: Matrix6<f64>,
    gamma: Vector6<f64>,
    /// Response of the plant to the oscillator state over one step.
    phi_osc: Matrix6x2<f64>,
    /// One-step rotation of the oscillator.
    rot: Matrix2<f64>,
    osc: Vector2<f64>,
    /// The tick `osc` belongs to; `u64::MAX` when unknown.
    osc_tick: u64,
}

#[derive(Debug, Clone)]
struct Rk4 {
    a: Matrix6<f64>,
    b: Vector6<f64>,
}

impl Stepper {
    /// Discretizes `params` with step `dt_s`. `sine` is the built-in source, if any.
    /// RK4 refuses a `dt_s` outside its stability region for the stiffest mode.
    pub fn new(
        params: &PlantParams,
        dt_s: f64,
        integrator: Integrator,
        sine: Option<Sine>,
    ) -> Result<Self, RangeError> {
        params.check_physical()?;
        finite_positive("integration.dt_s", dt_s, "s")?;
        if let Some(s) = sine {
            if !s.amplitude_n.is_finite() {
                let e = RangeError::new("excitation.amplitude_n", s.amplitude_n, "finite (N)");
                return Err(e);
            }
            finite_non_negative("excitation.omega_rad_s", s.omega_rad_s, "rad/s")?;
        }
        let model = Model::new(params);
        check_discretizable(params, &model, dt_s, sine)?;
        let kernel = match integrator {
            Integrator::Exact => Kernel::Exact(Exact::new(&model, dt_s, sine)?),
            Integrator::Rk4 => {
                let a = model.a();
                let dt_max = rk4_max_dt(&a);
                if dt_s > dt_max {
                    return Err(RangeError::new(
                        "integration.dt_s",
                        dt_s,
                        format!(
                            "<= {dt_max:.6e} s for rk4: larger steps leave RK4's stability \
                             region for the stiffest mode (|lambda| = {:.1} rad/s)",
                            stiffest(&a)
                        ),
                    ));
                }
                Kernel::Rk4(Rk4 {
                    a,
                    b: model.b_input(),
                })
            }
        };
        Ok(Self {
            dt_s,
            sine,
            model,
            kernel,
        })
    }

    /// The electromagnet plant: `params`' mechanics driven by `exciter`'s magnets,
    /// fed by its built-in supply at `supply_omega_rad_s` (if any) plus a
    /// controller's voltages. Integrated by [`Coupled`] (RK4 substeps).
    pub fn electromagnet(
        params: &PlantParams,
        dt_s: f64,
        exciter: ExciterConfig,
        supply_omega_rad_s: Option<f64>,
    ) -> Result<Self, RangeError> {
        params.check_physical()?;
        exciter.validate()?;
        finite_positive("integration.dt_s", dt_s, "s")?;
        let model = Model::new(params);
        check_discretizable(params, &model, dt_s, None)?;
        if let Some(w) = supply_omega_rad_s {
            finite_non_negative("excitation.omega_rad_s", w, "rad/s")?;
        }
        let coupled = Coupled::new(&model, exciter, supply_omega_rad_s, dt_s);
        if Coupled::fastest_rate(&model, &exciter) * dt_s / crate::coupled::SUBSTEP_TURN
            > crate::coupled::MAX_SUBSTEPS as f64
        {
            return Err(RangeError::new(
                "integration.dt_s",
                dt_s,
                format!(
                    "short enough for {} RK4 substeps per tick to resolve the electromagnet plant's fastest rate ({:.3e} 1/s)",
                    crate::coupled::MAX_SUBSTEPS,
                    Coupled::fastest_rate(&model, &exciter)
                ),
            ));
        }
        Ok(Self {
            dt_s,
            sine: None,
            model,
            kernel: Kernel::Coupled(coupled),
        })
    }

    /// The electromagnet's integrator, for an electromagnet plant.
    pub fn coupled(&self) -> Option<&Coupled> {
        match &self.kernel {
            Kernel::Coupled(c) => Some(c),
            _ => None,
        }
    }

    /// What the next [`Stepper::step_coil`] from `state` applies and sees at t_k.
    pub fn coil_sample(&self, state: &MassState, voltage_v: [f64; 2]) -> Option<CoilSample> {
        self.coupled().map(|c| c.sample(state, voltage_v))
    }

    /// Advances an electromagnet plant by one tick with the controller's coil
    /// voltages `voltage_v` held over it (plus the built-in supply, if any).
    /// `Err` when the armature struck the core. A force-driven stepper takes no
    /// voltages: it steps with no external force.
    #[inline]
    pub fn step_coil(&mut self, state: &mut MassState, voltage_v: [f64; 2]) -> Result<(), Strike> {
        if let Kernel::Coupled(c) = &self.kernel {
            c.step(state, voltage_v)?;
            state.tick += 1;
        } else {
            self.step(state, 0.0);
        }
        Ok(())
    }

    /// The model this stepper discretizes.
    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    pub fn sine(&self) -> Option<Sine> {
        self.sine
    }

    /// The built-in source's force at `t_k`, exactly as the next `step` from
    /// `tick` applies it (0 without a built-in source), N.
    pub fn internal_force_n(&mut self, tick: u64) -> f64 {
        let Some(sine) = self.sine else {
            return 0.0;
        };
        match &mut self.kernel {
            Kernel::Exact(e) => e.oscillator(tick, sine, self.dt_s)[0],
            Kernel::Rk4(_) => sine.force_at(tick, self.dt_s),
            Kernel::Coupled(_) => 0.0,
        }
    }

    /// Advances `state` from tick k to k + 1 with the external force `force_n`
    /// held over the step (zero-order hold), plus the built-in source if any.
    /// Returns the total force applied at `t_k`, N.
    #[inline]
    pub fn step(&mut self, state: &mut MassState, force_n: f64) -> f64 {
        let tick = state.tick;
        let applied = match &mut self.kernel {
            Kernel::Exact(e) => e.step(state, force_n, self.sine, self.dt_s),
            Kernel::Rk4(r) => r.step(state, force_n, self.sine, self.dt_s),
            Kernel::Coupled(c) => {
                // A force into an electromagnet plant: not its input (see `step_coil`).
                let p = c.sample(state, [0.0; 2]).force_n;
                if c.step(state, [0.0; 2]).is_err() {
                    return f64::NAN;
                }
                p
            }
        };
        state.tick = tick + 1;
        applied
    }
}

impl Exact {
    /// The oscillator state at `tick`: the cached one, re-anchored on anchor
    /// ticks and whenever the state jumped.
    fn oscillator(&mut self, tick: u64, sine: Sine, dt_s: f64) -> Vector2<f64> {
        if tick != self.osc_tick || tick.is_multiple_of(ANCHOR_TICKS) {
            self.osc = sine.oscillator_at(tick, dt_s);
            self.osc_tick = tick;
        }
        self.osc
    }

    fn new(model: &Model, dt_s: f64, sine: Option<Sine>) -> Result<Self, RangeError> {
        // Augmented state (z, o, p): ż = A z + B (o₁ + p), ȯ = W o, ṗ = 0.
        let omega = sine.map_or(0.0, |s| s.omega_rad_s);
        let mut f = SMatrix::<f64, 9, 9>::zeros();
        let b = model.b_input();
        f.fixed_view_mut::<6, 6>(0, 0).copy_from(&model.a());
        f.fixed_view_mut::<6, 1>(0, 6).copy_from(&b);
        f.fixed_view_mut::<6, 1>(0, 8).copy_from(&b);
        f[(6, 7)] = omega;
        f[(7, 6)] = -omega;
        let (e, lo) = expm_dd(&f, dt_s).map_err(|norm| {
            RangeError::new(
                "plant",
                format!("‖F·dt‖₁ = {norm:e} (augmented with the sine)"),
                format!("<= {MAX_NORM:e}"),
            )
        })?;
        if !(e.iter().all(|v| v.is_finite()) && lo.iter().all(|v| v.is_finite())) {
            return Err(RangeError::new(
                "plant",
                "a non-finite Φ or Γ",
                "a plant whose step matrix e^{A·dt} is finite (reduce stiffness/mass ratios or integration.dt_s)",
            ));
        }
        // Φ − I in double-double: (hi − I) by TwoSum, its error folded into lo.
        let hi = e.fixed_view::<6, 6>(0, 0);
        let d = hi - Matrix6::identity();
        let bp = d - hi;
        let d_err = (hi - (d - bp)) + (-Matrix6::identity() - bp);
        let d_lo = lo.fixed_view::<6, 6>(0, 0) + d_err;
        let phi_minus_i = d + d_lo;
        let phi_minus_i_lo = d_lo - (phi_minus_i - d);
        Ok(Self {
            phi_minus_i,
            phi_minus_i_lo,
            phi_osc: e.fixed_view::<6, 2>(0, 6).into_owned(),
            gamma: e.fixed_view::<6, 1>(0, 8).into_owned(),
            rot: e.fixed_view::<2, 2>(6, 6).into_owned(),
            osc: Vector2::zeros(),
            osc_tick: u64::MAX,
        })
    }

    #[inline]
    fn step(&mut self, state: &mut MassState, force_n: f64, sine: Option<Sine>, dt_s: f64) -> f64 {
        let tick = state.tick;
        let (osc, internal) = match sine {
            Some(sine) => {
                let osc = self.oscillator(tick, sine, dt_s);
                self.osc = self.rot * osc;
                self.osc_tick = tick + 1;
                (osc, osc[0])
            }
            None => (Vector2::zeros(), 0.0),
        };
        // z' = z + Δ with Δ = (Φ − I)(z + z_lo) + z_lo + Γ p + Φ_osc o. Δ is small
        // (~ω dt of z), so its rounding is tiny relative to z, and the rounding of
        // z + Δ is carried exactly (TwoSum) in z_lo: errors do not accumulate.
        let delta = self.phi_minus_i * state.z
            + self.gamma * force_n
            + self.phi_osc * osc
            + (self.phi_minus_i_lo * state.z + self.phi_minus_i * state.z_lo + state.z_lo);
        let z = state.z;
        let hi = z + delta;
        let bp = hi - z;
        state.z_lo = (z - (hi - bp)) + (delta - bp);
        state.z = hi;
        internal + force_n
    }
}

impl Rk4 {
    #[inline]
    fn f(&self, z: &Vector6<f64>, p: f64) -> Vector6<f64> {
        self.a * z + self.b * p
    }

    #[inline]
    fn step(&self, state: &mut MassState, force_n: f64, sine: Option<Sine>, dt_s: f64) -> f64 {
        let k = state.tick;
        // The built-in sine is evaluated exactly at the stage times t, t + dt/2, t + dt.
        let p = |half_steps: u64| {
            force_n
                + sine.map_or(0.0, |s| {
                    s.force_at_s((2 * k + half_steps) as f64 * 0.5 * dt_s)
                })
        };
        let (p0, p_half, p1) = (p(0), p(1), p(2));
        let z = state.z;
        let k1 = self.f(&z, p0);
        let k2 = self.f(&(z + k1 * (0.5 * dt_s)), p_half);
        let k3 = self.f(&(z + k2 * (0.5 * dt_s)), p_half);
        let k4 = self.f(&(z + k3 * dt_s), p1);
        state.z = z + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt_s / 6.0);
        p0
    }
}

/// How long the start check of [`Stepper::from_config`] runs the built-in supply from rest, s.
pub const START_CHECK_S: f64 = 0.3;

/// Refuses plants no fixed step can discretize, before any matrix exponential runs:
/// a mass whose inverse overflows (a subnormal), a state matrix with non-finite
/// entries, or `‖A·dt‖₁` / `ω·dt` beyond [`MAX_NORM`] (the stiffest mode, or the
/// built-in sine, would turn by more than 10⁶ rad per step). Each refusal names the
/// key to change.
fn check_discretizable(
    params: &PlantParams,
    model: &Model,
    dt_s: f64,
    sine: Option<Sine>,
) -> Result<(), RangeError> {
    for (key, m) in [
        ("plant.m_a", params.m_a),
        ("plant.m_n", params.m_n),
        ("plant.m_p", params.m_p),
    ] {
        if !(1.0 / m).is_finite() {
            return Err(RangeError::new(
                key,
                m,
                "finite and > 0 with a finite inverse (kg; a subnormal mass has none)",
            ));
        }
    }
    let a = model.a();
    let norm = one_norm(&a, dt_s);
    let inputs_finite = model.b_input().iter().all(|v| v.is_finite());
    if !(norm.is_finite() && norm <= MAX_NORM && inputs_finite) {
        let ratio = |c: f64, m: f64| c / m;
        let p = params;
        let stiffest = [
            ratio(p.c1, p.m_a.min(p.m_n)),
            ratio(p.c2 + p.c_i3, p.m_n.min(p.m_p)),
        ]
        .into_iter()
        .fold(0.0, f64::max);
        return Err(RangeError::new(
            "plant",
            format!("‖A·dt‖₁ = {norm:.3e} at integration.dt_s = {dt_s}"),
            format!(
                "<= {MAX_NORM:e}: a stiffness or damping far too large for its mass \
                 (largest c/m = {stiffest:.3e} 1/s²) or a step far too long"
            ),
        ));
    }
    if let Some(s) = sine
        && let turn = s.omega_rad_s * dt_s
        && (turn.is_nan() || turn > MAX_NORM)
    {
        return Err(RangeError::new(
            "excitation.omega_rad_s",
            s.omega_rad_s,
            format!(
                "<= {:e} rad/s at integration.dt_s = {dt_s} (the sine would turn more than {MAX_NORM:e} rad per step)",
                MAX_NORM / dt_s
            ),
        ));
    }
    Ok(())
}

/// RK4's stability polynomial `R(h) = 1 + h + h²/2 + h³/6 + h⁴/24`.
fn rk4_growth(h: Complex<f64>) -> f64 {
    let one = Complex::new(1.0, 0.0);
    (one + h * (one + h * (one / 2.0 + h * (one / 6.0 + h / 24.0)))).norm()
}

/// The eigenvalue of largest modulus of `a`, rad/s.
fn stiffest(a: &Matrix6<f64>) -> f64 {
    a.complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max)
}

/// The largest `dt` for which every eigenvalue λ of `a` keeps `|R(λ dt)| ≤ 1`
/// on the whole segment `(0, dt]`.
pub fn rk4_max_dt(a: &Matrix6<f64>) -> f64 {
    const TOL: f64 = 1e-12;
    let mut dt_max = f64::INFINITY;
    for lambda in a.complex_eigenvalues().iter() {
        let r = lambda.norm();
        if r < 1e-9 {
            continue; // rigid-body mode: R(0) = 1
        }
        let dir = lambda / r;
        let unstable = |s: f64| rk4_growth(dir * s) > 1.0 + TOL;
        // Scan |h| up to 4 (the region's extent is < 2.8 along any ray), then bisect.
        let n = 4000;
        let Some(j) = (1..=n).find(|&j| unstable(4.0 * j as f64 / n as f64)) else {
            continue;
        };
        let (mut lo, mut hi) = (4.0 * (j - 1) as f64 / n as f64, 4.0 * j as f64 / n as f64);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if unstable(mid) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        dt_max = dt_max.min(lo / r);
    }
    dt_max
}
