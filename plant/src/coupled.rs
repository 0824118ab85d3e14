//! The electro-mechanical plant: eq. (7) with the force of the two magnet groups
//! of [`crate::exciter`], their flux linkages as two more states.
//!
//! # Why RK4 substeps, split at the supply's kinks
//! The magnets make the system nonlinear (`F ∝ ψ²/…`, `L(δ)`), so the exact
//! zero-order hold of the force plant no longer applies. Classic RK4 with fixed
//! substeps keeps the tick-boundary error at 1e-7 of the peak and below when each
//! substep turns the fastest mode by at most [`SUBSTEP_TURN`] rad (the plant's
//! modes and the coils' `R/L` are all ≲ 10³ 1/s, so 5–8 substeps at 10 kHz). Its
//! order (4) needs a smooth right-hand side inside each substep, so the substeps
//! are split where the smoothness breaks:
//! - the built-in half-wave `U·max(±sin ωt, 0)` has kinks at `ωt = mπ`: a tick is
//!   cut at each one;
//! - the series diode blocks when a coil's flux reaches 0 under a negative voltage
//!   (a controller's): the substep is cut at that instant (found by regula falsi
//!   on the RK4 step itself) and the coil is held at ψ = 0 from there.
//!
//! Fixed substeps, no adaptivity: the work per tick is bounded and the same inputs
//! give the same bits. Nothing allocates.

use crate::exciter::{ExciterConfig, Magnet};
use crate::model::{MassState, Model};
use nalgebra::{Matrix3, SVector, Vector3};

/// The largest rotation of the fastest mode within one RK4 substep, rad.
pub const SUBSTEP_TURN: f64 = 0.01;

/// The most substeps a tick is ever cut into (a very stiff plant is refused).
pub const MAX_SUBSTEPS: u32 = 4096;

type Y = SVector<f64, 8>;

/// Which magnet group struck the core, and how close its gap came.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Strike {
    /// 0 for group A, 1 for group B.
    pub group: usize,
    pub gap_m: f64,
}

/// What one coupled tick applied and saw at its start, t_k.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CoilSample {
    /// Coil voltages applied from t_k (group A, B), V.
    pub voltage_v: [f64; 2],
    /// Coil currents, A.
    pub current_a: [f64; 2],
    /// Flux linkages, Wb.
    pub flux_wb: [f64; 2],
    /// Gaps `δ0 ∓ s`, m.
    pub gap_m: [f64; 2],
    /// Net magnet force `F_A − F_B`, N.
    pub force_n: f64,
}

/// The coupled step: mechanics of `model`, magnets of `exciter`.
#[derive(Debug, Clone)]
pub struct Coupled {
    /// `M⁻¹K`, `M⁻¹D`, `M⁻¹b`.
    mk: Matrix3<f64>,
    md: Matrix3<f64>,
    mb: Vector3<f64>,
    magnet: Magnet,
    exciter: ExciterConfig,
    /// ω of the built-in supply, when it runs.
    omega_rad_s: Option<f64>,
    dt_s: f64,
    substeps: u32,
}

impl Coupled {
    /// The fastest rate of the linearised plant, 1/s: its mechanical modes and
    /// the coils' `R/L` at the widest gap they are run at (2·δ0).
    pub fn fastest_rate(model: &Model, exciter: &ExciterConfig) -> f64 {
        let mech = model
            .a()
            .complex_eigenvalues()
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max);
        let m = exciter.magnet();
        mech.max(exciter.resistance_ohm / m.inductance_h(2.0 * exciter.air_gap_m))
    }

    /// The substeps per tick [`Coupled::new`] chooses.
    pub fn auto_substeps(model: &Model, exciter: &ExciterConfig, dt_s: f64) -> u32 {
        let n = (Self::fastest_rate(model, exciter) * dt_s / SUBSTEP_TURN).ceil();
        if n.is_finite() {
            n.clamp(1.0, MAX_SUBSTEPS as f64) as u32
        } else {
            MAX_SUBSTEPS
        }
    }

    pub fn new(model: &Model, exciter: ExciterConfig, omega_rad_s: Option<f64>, dt_s: f64) -> Self {
        let substeps = Self::auto_substeps(model, &exciter, dt_s);
        Self::with_substeps(model, exciter, omega_rad_s, dt_s, substeps)
    }

    /// [`Coupled::new`] with a given number of substeps per tick (convergence tests).
    pub fn with_substeps(
        model: &Model,
        exciter: ExciterConfig,
        omega_rad_s: Option<f64>,
        dt_s: f64,
        substeps: u32,
    ) -> Self {
        let m_inv = Matrix3::from_diagonal(&model.m.diagonal().map(|m| 1.0 / m));
        Self {
            mk: m_inv * model.k,
            md: m_inv * model.d,
            mb: m_inv * model.b,
            magnet: exciter.magnet(),
            exciter,
            omega_rad_s,
            dt_s,
            substeps: substeps.max(1),
        }
    }

    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    pub fn exciter(&self) -> &ExciterConfig {
        &self.exciter
    }

    /// The gaps `(δ0 − s, δ0 + s)` of a state, m.
    #[inline]
    fn gaps(&self, z: &Y) -> [f64; 2] {
        let s = z[2] - z[1];
        [self.exciter.air_gap_m - s, self.exciter.air_gap_m + s]
    }

    /// Currents and net force of a state.
    #[inline]
    fn magnets(&self, y: &Y) -> ([f64; 2], [f64; 2], f64) {
        let gaps = self.gaps(y);
        let i = [
            self.magnet.current_a(y[6], gaps[0]),
            self.magnet.current_a(y[7], gaps[1]),
        ];
        let p = self.magnet.force_n(i[0], gaps[0]) - self.magnet.force_n(i[1], gaps[1]);
        (i, gaps, p)
    }

    /// The supply's voltages at time `t_s` plus the held `external` ones.
    #[inline]
    fn voltage(&self, t_s: f64, external: [f64; 2]) -> [f64; 2] {
        match self.omega_rad_s {
            Some(w) => {
                let u = self.exciter.supply_at(w * t_s);
                [u[0] + external[0], u[1] + external[1]]
            }
            None => external,
        }
    }

    /// `ẏ` with the coils in `blocked` held at ψ = 0 (their diodes block). The
    /// others use the smooth continuation `i = ψ/L` (even where a stage dips below
    /// ψ = 0), so RK4 keeps its order up to the cut at the blocking instant.
    #[inline]
    fn rhs(&self, y: &Y, u: [f64; 2], blocked: [bool; 2]) -> Y {
        let gaps = self.gaps(y);
        let m = &self.magnet;
        let i = [
            y[6] / m.inductance_h(gaps[0]),
            y[7] / m.inductance_h(gaps[1]),
        ];
        let p = m.force_n(i[0], gaps[0]) - m.force_n(i[1], gaps[1]);
        let x = Vector3::new(y[0], y[1], y[2]);
        let v = Vector3::new(y[3], y[4], y[5]);
        let a = self.mb * p - self.mk * x - self.md * v;
        let r = self.exciter.resistance_ohm;
        let coil = |j: usize| if blocked[j] { 0.0 } else { u[j] - r * i[j] };
        Y::from_column_slice(&[v[0], v[1], v[2], a[0], a[1], a[2], coil(0), coil(1)])
    }

    /// One RK4 step of length `h` from `t_s`.
    #[inline]
    fn rk4(&self, y: &Y, t_s: f64, h: f64, external: [f64; 2], blocked: [bool; 2]) -> Y {
        let u0 = self.voltage(t_s, external);
        let uh = self.voltage(t_s + 0.5 * h, external);
        let u1 = self.voltage(t_s + h, external);
        let k1 = self.rhs(y, u0, blocked);
        let k2 = self.rhs(&(y + k1 * (0.5 * h)), uh, blocked);
        let k3 = self.rhs(&(y + k2 * (0.5 * h)), uh, blocked);
        let k4 = self.rhs(&(y + k3 * h), u1, blocked);
        y + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
    }

    /// One substep, cut where a coil's flux reaches zero (the diode blocks).
    fn substep(&self, y: &mut Y, t_s: f64, h: f64, external: [f64; 2]) {
        let (mut t, mut left) = (t_s, h);
        // A coil at ψ = 0 whose drive is not positive stays blocked. Within a
        // substep the drive keeps its sign (a held voltage, or one half-wave), so
        // the midpoint's sign is the substep's.
        let u_mid = self.voltage(t_s + 0.5 * h, external);
        let mut blocked = [
            y[6] <= 0.0 && u_mid[0] <= 0.0,
            y[7] <= 0.0 && u_mid[1] <= 0.0,
        ];
        // Each cut blocks one coil for the rest of the substep: at most two cuts.
        for _ in 0..3 {
            let next = self.rk4(y, t, left, external, blocked);
            let Some(j) = (0..2).find(|&j| next[6 + j] < 0.0 && y[6 + j] > 0.0) else {
                *y = next;
                break;
            };
            // Regula falsi (Illinois) for the fraction θ of `left` where ψ_j = 0.
            let (mut a, mut fa) = (0.0, y[6 + j]);
            let (mut b, mut fb) = (1.0, next[6 + j]);
            let tolerance = 1e-15 * fa;
            let mut theta = a;
            let mut side = 0;
            for _ in 0..100 {
                theta = (a * fb - b * fa) / (fb - fa);
                let f = self.rk4(y, t, theta * left, external, blocked)[6 + j];
                if f.abs() <= tolerance || b - a <= f64::EPSILON {
                    break;
                }
                if f > 0.0 {
                    (a, fa) = (theta, f);
                    if side == 1 {
                        fb *= 0.5;
                    }
                    side = 1;
                } else {
                    (b, fb) = (theta, f);
                    if side == -1 {
                        fa *= 0.5;
                    }
                    side = -1;
                }
            }
            let cut = theta * left;
            *y = self.rk4(y, t, cut, external, blocked);
            y[6 + j] = 0.0;
            blocked[j] = true;
            t += cut;
            left -= cut;
        }
        for j in 6..8 {
            if y[j] < 0.0 {
                y[j] = 0.0;
            }
        }
    }

    /// What the tick from `state` applies and sees at its start.
    #[inline]
    pub fn sample(&self, state: &MassState, external: [f64; 2]) -> CoilSample {
        let y = pack(state);
        let (current_a, gap_m, force_n) = self.magnets(&y);
        CoilSample {
            voltage_v: self.voltage(state.tick as f64 * self.dt_s, external),
            current_a,
            flux_wb: state.flux_wb,
            gap_m,
            force_n,
        }
    }

    /// Advances `state` by one tick with the `external` coil voltages held over it.
    /// Returns the strike when a gap closed below `exciter.min_gap_m` (the state is
    /// then left where the strike was seen).
    pub fn step(&self, state: &mut MassState, external: [f64; 2]) -> Result<(), Strike> {
        let t0 = state.tick as f64 * self.dt_s;
        let mut y = pack(state);
        let h = self.dt_s / self.substeps as f64;
        // The pieces of the tick between the supply's kinks (ωt = mπ).
        let mut from = 0.0;
        let mut kinks = KinkIter::new(self.omega_rad_s, t0, self.dt_s);
        loop {
            let to = kinks.next().unwrap_or(self.dt_s);
            let len = to - from;
            if len > 0.0 {
                let n = (len / h).ceil().max(1.0);
                let hp = len / n;
                for k in 0..n as u32 {
                    self.substep(&mut y, t0 + from + k as f64 * hp, hp, external);
                    let gaps = self.gaps(&y);
                    if let Some(group) =
                        (0..2).find(|&g| gaps[g] < self.exciter.min_gap_m || gaps[g].is_nan())
                    {
                        unpack(&y, state);
                        return Err(Strike {
                            group,
                            gap_m: gaps[group],
                        });
                    }
                }
            }
            if to >= self.dt_s {
                break;
            }
            from = to;
        }
        unpack(&y, state);
        Ok(())
    }
}

/// The offsets within a tick `[t0, t0 + dt)` where `sin ωt` changes sign.
struct KinkIter {
    next_m: f64,
    omega: f64,
    t0: f64,
    dt: f64,
}

impl KinkIter {
    fn new(omega: Option<f64>, t0: f64, dt: f64) -> Self {
        let omega = omega.unwrap_or(0.0);
        let next_m = if omega > 0.0 {
            (omega * t0 / std::f64::consts::PI).floor() + 1.0
        } else {
            f64::INFINITY
        };
        Self {
            next_m,
            omega,
            t0,
            dt,
        }
    }
}

impl Iterator for KinkIter {
    type Item = f64;
    fn next(&mut self) -> Option<f64> {
        let offset = self.next_m * std::f64::consts::PI / self.omega - self.t0;
        if offset.is_finite() && offset > 0.0 && offset < self.dt {
            self.next_m += 1.0;
            Some(offset)
        } else {
            None
        }
    }
}

#[inline]
fn pack(s: &MassState) -> Y {
    let z = &s.z;
    Y::from_column_slice(&[
        z[0],
        z[1],
        z[2],
        z[3],
        z[4],
        z[5],
        s.flux_wb[0],
        s.flux_wb[1],
    ])
}

#[inline]
fn unpack(y: &Y, s: &mut MassState) {
    for k in 0..6 {
        s.z[k] = y[k];
    }
    s.flux_wb = [y[6], y[7]];
}

#[cfg(test)]
mod tests_support {
    pub use super::*;
    pub use crate::exciter::{DEFAULT_C2_N_M, ExciterKind};
    pub use crate::params::PlantParams;

    pub fn plant() -> (Model, ExciterConfig) {
        let p = PlantParams {
            c2: DEFAULT_C2_N_M,
            mu1: 290.0,
            mu_i3: 500.0,
            ..Default::default()
        };
        let e = ExciterConfig {
            kind: ExciterKind::Electromagnet,
            ..Default::default()
        };
        (Model::new(&p), e)
    }

    pub fn run(
        substeps: u32,
        ticks: u64,
        external: impl Fn(u64) -> [f64; 2],
        omega: Option<f64>,
    ) -> MassState {
        let (model, e) = plant();
        let c = Coupled::with_substeps(&model, e, omega, 1e-4, substeps);
        let mut s = MassState::default();
        for k in 0..ticks {
            c.step(&mut s, external(k)).unwrap();
            s.tick += 1;
        }
        s
    }

    pub fn distance(a: &MassState, b: &MassState) -> f64 {
        (a.z - b.z).amax() / b.z.amax()
    }
}

#[cfg(test)]
mod tests {
    use super::tests_support::*;

    #[test]
    fn convergence_is_fourth_order_under_the_half_wave_and_a_bipolar_drive() {
        // A bipolar external drive makes the diode block each period: the cut
        // substeps must keep the order.
        let bipolar = |k: u64| {
            let u = 60.0 * (314.0 * k as f64 * 1e-4).sin();
            [u, -u]
        };
        for (name, omega, ext) in [
            (
                "half-wave",
                Some(314.0),
                &(|_| [0.0; 2]) as &dyn Fn(u64) -> [f64; 2],
            ),
            ("bipolar", None, &bipolar),
        ] {
            let reference = run(64, 2000, ext, omega);
            let e1 = distance(&run(1, 2000, ext, omega), &reference);
            let e2 = distance(&run(2, 2000, ext, omega), &reference);
            let e4 = distance(&run(4, 2000, ext, omega), &reference);
            let (o1, o2) = ((e1 / e2).log2(), (e2 / e4).log2());
            assert!(o1 > 3.7 && o2 > 3.7, "{name}: errors {e1:e} {e2:e} {e4:e}");
        }
    }

    #[test]
    fn auto_substeps_for_the_default_plant() {
        let (model, e) = plant();
        let n = Coupled::auto_substeps(&model, &e, 1e-4);
        assert!((3..=10).contains(&n), "{n}");
    }
}
