//! `[exciter]`: the electromagnetic exciter — two opposed magnet groups (the
//! paper's two-cycle scheme) driven by coil voltages — as an alternative to a
//! given force p(t).
//!
//! With `s = x3 − x2` (armature relative to frame), group A pulls the armature
//! towards +x across the gap `δ_A = δ0 − s`, group B towards −x across
//! `δ_B = δ0 + s`. Each group is one lumped magnet whose flux crosses two gaps:
//!
//! - `L(δ) = μ0·N²·A_p / (2δ) + L_σ`, `i = ψ / L(δ)`;
//! - `dψ/dt = u − R·i`, with an ideal series diode (`i ≥ 0`);
//! - `F = μ0·N²·A_p·i² / (4δ²)`, attractive; the net `p = F_A − F_B` enters
//!   eq. (7) as today's force: +p on the armature, −p on the frame.
//!
//! The motional back-EMF `i·dL/dδ·ṡ` is inside `dψ/dt = u − R·i` (ψ is the state,
//! not i). The equations are pinned: docs/exciter.md derives the defaults and the
//! stability condition.

use crate::params::{PlantParams, RangeError, non_negative, number, positive, within};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// μ0, H/m.
pub const MU0: f64 = 4.0e-7 * PI;

/// The least `exciter.min_gap_m`, m: a strike threshold of 0.1 µm.
pub const MIN_GAP_M: f64 = 1e-7;

/// What drives the plant: a force (eq. 7 as the paper has it) or coil voltages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExciterKind {
    /// `p(t)` is given (built-in `P sin ωt` and/or a controller's force).
    #[default]
    Force,
    /// `p(t)` comes from two magnet groups fed with coil voltages.
    Electromagnet,
}

/// The built-in voltage source of an electromagnet (`excitation.source = internal`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Supply {
    /// `u_A = U·max(sin ωt, 0)`, `u_B = U·max(−sin ωt, 0)`: each group through a
    /// diode on its own half-wave (the paper's two-cycle scheme).
    #[default]
    HalfWave,
}

/// `[exciter]`. The defaults are a plausible lumped equivalent of the paper's four
/// 120 N exciters at 50 Hz (docs/exciter.md derives each number).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExciterConfig {
    pub kind: ExciterKind,
    /// N, turns per group.
    pub turns: f64,
    /// A_p, area of one pole face, m².
    pub pole_area_m2: f64,
    /// δ0, each gap with the armature centred, m.
    pub air_gap_m: f64,
    /// R, coil resistance per group, Ω.
    pub resistance_ohm: f64,
    /// L_σ, leakage inductance per group, H.
    pub leakage_inductance_h: f64,
    /// A gap closing below this is the armature striking the core: the tick faults.
    pub min_gap_m: f64,
    /// The built-in source's waveform.
    pub supply: Supply,
    /// U, amplitude of the built-in supply, V (at `excitation.omega_rad_s`).
    pub voltage_amplitude_v: f64,
    /// |u| above this from a controller is saturated (and counted), V.
    pub max_voltage_v: f64,
}

impl Default for ExciterConfig {
    fn default() -> Self {
        Self {
            kind: ExciterKind::Force,
            turns: 400.0,
            pole_area_m2: 6.0e-4,
            air_gap_m: 1.5e-3,
            resistance_ohm: 10.0,
            leakage_inductance_h: 5.0e-3,
            min_gap_m: 0.1e-3,
            supply: Supply::HalfWave,
            voltage_amplitude_v: 86.0,
            max_voltage_v: 400.0,
        }
    }
}

/// The keys of `[exciter]`, in field order.
pub const EXCITER_KEYS: [&str; 10] = [
    "kind",
    "turns",
    "pole_area_m2",
    "air_gap_m",
    "resistance_ohm",
    "leakage_inductance_h",
    "min_gap_m",
    "supply",
    "voltage_amplitude_v",
    "max_voltage_v",
];

impl ExciterConfig {
    pub fn is_electromagnet(&self) -> bool {
        self.kind == ExciterKind::Electromagnet
    }

    /// Every key within its range:
    ///
    /// | key | range |
    /// |-----|-------|
    /// | `turns` | [1, 1e5] |
    /// | `pole_area_m2` | [1e-6, 1] m² |
    /// | `air_gap_m` | [1e-5, 0.1] m |
    /// | `resistance_ohm` | [1e-6, 1e6] Ω |
    /// | `leakage_inductance_h` | [0, 100] H |
    /// | `min_gap_m` | [1e-7 m, `air_gap_m`) |
    /// | `max_voltage_v` | (0, 1e5] V |
    /// | `voltage_amplitude_v` | [0, `max_voltage_v`] |
    pub fn validate(&self) -> Result<(), RangeError> {
        within("exciter.turns", self.turns, 1.0, 1e5, "turns")?;
        within("exciter.pole_area_m2", self.pole_area_m2, 1e-6, 1.0, "m^2")?;
        within("exciter.air_gap_m", self.air_gap_m, 1e-5, 0.1, "m")?;
        within(
            "exciter.resistance_ohm",
            self.resistance_ohm,
            1e-6,
            1e6,
            "ohm",
        )?;
        non_negative(
            "exciter.leakage_inductance_h",
            self.leakage_inductance_h,
            100.0,
            "H",
        )?;
        if !(self.min_gap_m.is_finite()
            && self.min_gap_m >= MIN_GAP_M
            && self.min_gap_m < self.air_gap_m)
        {
            return Err(RangeError::new(
                "exciter.min_gap_m",
                self.min_gap_m,
                format!(
                    "finite, >= {} and < exciter.air_gap_m = {} (m)",
                    number(MIN_GAP_M),
                    number(self.air_gap_m)
                ),
            ));
        }
        positive("exciter.max_voltage_v", self.max_voltage_v, 1e5, "V")?;
        if !(self.voltage_amplitude_v.is_finite()
            && (0.0..=self.max_voltage_v).contains(&self.voltage_amplitude_v))
        {
            return Err(RangeError::new(
                "exciter.voltage_amplitude_v",
                self.voltage_amplitude_v,
                format!(
                    "finite and >= 0 and <= exciter.max_voltage_v = {} (V)",
                    number(self.max_voltage_v)
                ),
            ));
        }
        Ok(())
    }

    /// The lumped magnet these parameters describe.
    pub fn magnet(&self) -> Magnet {
        Magnet {
            k: MU0 * self.turns * self.turns * self.pole_area_m2,
            leakage_h: self.leakage_inductance_h,
            resistance_ohm: self.resistance_ohm,
        }
    }

    /// The built-in supply's voltages `(u_A, u_B)` at phase `ωt`.
    #[inline]
    pub fn supply_at(&self, omega_t: f64) -> [f64; 2] {
        let u = self.voltage_amplitude_v * omega_t.sin();
        [u.max(0.0), (-u).max(0.0)]
    }
}

/// One lumped magnet group: `k = μ0·N²·A_p`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Magnet {
    pub k: f64,
    pub leakage_h: f64,
    pub resistance_ohm: f64,
}

impl Magnet {
    /// `L(δ) = k/(2δ) + L_σ`, H.
    #[inline]
    pub fn inductance_h(&self, gap_m: f64) -> f64 {
        self.k / (2.0 * gap_m) + self.leakage_h
    }

    /// `i = ψ/L(δ)`, A (0 for ψ ≤ 0: the diode).
    #[inline]
    pub fn current_a(&self, flux_wb: f64, gap_m: f64) -> f64 {
        flux_wb.max(0.0) / self.inductance_h(gap_m)
    }

    /// `F = k·i²/(4δ²)`, N, attractive.
    #[inline]
    pub fn force_n(&self, current_a: f64, gap_m: f64) -> f64 {
        self.k * current_a * current_a / (4.0 * gap_m * gap_m)
    }
}

/// The exciter's linearised operating point under its built-in supply with the gap
/// held at δ0 (the RL circuit is then linear; its periodic current follows from the
/// half-wave's Fourier series), and what it implies for the armature's stability.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OperatingPoint {
    /// Mean current per group, `U/(π·R)`, A.
    pub mean_current_a: f64,
    /// RMS current per group, A.
    pub rms_current_a: f64,
    /// Mean attraction of one group, N.
    pub mean_force_n: f64,
    /// Amplitude of the net force at ω with the gap held at δ0, N: 395.5 N at
    /// the defaults. The gap's swing raises it: the default plant (c2 = 1e6,
    /// damped) gives 476 N ≈ the paper's P = 480 N in simulation (docs/exciter.md,
    /// test `exciter_stability`).
    pub force_amplitude_n: f64,
    /// Electrical time constant `L(δ0)/R`, s.
    pub time_constant_s: f64,
    /// The magnets' negative stiffness on `s` at fixed mean-square current,
    /// `2·(2F̄/δ0)`, N/m.
    pub negative_stiffness_n_m: f64,
    /// `plant.c2 / negative_stiffness`: > 1 is statically stable.
    pub stiffness_margin: f64,
}

/// Harmonics of the half-wave `max(sin θ, 0)` kept in [`operating_point`].
const HARMONICS: usize = 40;

/// The operating point of `exciter` at `omega_rad_s` on `plant` (see [`OperatingPoint`]).
pub fn operating_point(
    exciter: &ExciterConfig,
    plant: &PlantParams,
    omega_rad_s: f64,
) -> OperatingPoint {
    let m = exciter.magnet();
    let (u, r) = (exciter.voltage_amplitude_v, exciter.resistance_ohm);
    let delta0 = exciter.air_gap_m;
    let l = m.inductance_h(delta0);
    // max(sin θ, 0) = 1/π + ½ sin θ − (2/π) Σ_{n even} cos(nθ)/(n² − 1).
    let i0 = u / (PI * r);
    let phasor = |amp: f64, n: f64| {
        let z = r.hypot(n * omega_rad_s * l);
        let phase = (n * omega_rad_s * l).atan2(r);
        (amp / z, phase)
    };
    let (i1, phi1) = phasor(0.5 * u, 1.0);
    let mut mean_sq = i0 * i0 + 0.5 * i1 * i1;
    // The net force p = F_A − F_B at ω: group B's current is group A's shifted by
    // π, so the odd harmonics of i² add and the even ones cancel. The ω component
    // of i² comes from 2·I0·I1 and the products of neighbouring harmonics.
    // i(θ) = i0 + Σ h_n·cos(nθ − α_n); i1·sin(θ − φ1) = i1·cos(θ − (φ1 + π/2)).
    let mut harmonics = vec![(i1, phi1 + PI / 2.0, 1usize)];
    for n in (2..=HARMONICS).step_by(2) {
        let nf = n as f64;
        let (a, phi) = phasor(2.0 * u / (PI * (nf * nf - 1.0)), nf);
        mean_sq += 0.5 * a * a;
        harmonics.push((a, phi + PI, n)); // −cos(nθ − φ) = cos(nθ − (φ + π))
    }
    // ω component of i² as c·cos θ + s·sin θ: 2·i0·h1 and the products of
    // neighbouring harmonics.
    let (mut c, mut s) = (0.0, 0.0);
    let (a1, p1, _) = harmonics[0];
    c += 2.0 * i0 * a1 * p1.cos();
    s += 2.0 * i0 * a1 * p1.sin();
    for (ai, pi, ni) in &harmonics {
        for (aj, pj, nj) in &harmonics {
            if *nj == ni + 1 {
                // cos(nθ − α)·cos((n+1)θ − β) ∋ ½ cos(θ − (β − α)); the pair
                // appears twice in the square (i·j and j·i).
                c += ai * aj * (pj - pi).cos();
                s += ai * aj * (pj - pi).sin();
            }
        }
    }
    let scale = m.k / (4.0 * delta0 * delta0);
    let force_amplitude_n = 2.0 * scale * c.hypot(s);
    let mean_force_n = scale * mean_sq;
    let negative_stiffness_n_m = 4.0 * mean_force_n / delta0;
    OperatingPoint {
        mean_current_a: i0,
        rms_current_a: mean_sq.sqrt(),
        mean_force_n,
        force_amplitude_n,
        time_constant_s: l / r,
        negative_stiffness_n_m,
        stiffness_margin: plant.c2 / negative_stiffness_n_m,
    }
}

/// `vibroplant design --exciter`: the magnet's parameters and the fixed-gap
/// operating point of the built-in half-wave supply at `omega_rad_s`, each row with
/// the keys it comes from (docs/exciter.md derives the defaults).
pub fn render_operating_point(
    exciter: &ExciterConfig,
    plant: &PlantParams,
    omega_rad_s: f64,
) -> String {
    use std::fmt::Write;
    let m = exciter.magnet();
    let op = operating_point(exciter, plant, omega_rad_s);
    let (r, delta0) = (exciter.resistance_ohm, exciter.air_gap_m);
    let l = m.inductance_h(delta0);
    let rows: [(&str, String, &str, String); 12] = [
        (
            "k = mu0 N^2 A_p",
            format!("{:.4e}", m.k),
            "H m",
            format!(
                "exciter.turns {}, exciter.pole_area_m2 {:e}",
                exciter.turns, exciter.pole_area_m2
            ),
        ),
        (
            "L(d0) = k/(2 d0) + L_s",
            format!("{l:.4}"),
            "H",
            format!(
                "exciter.air_gap_m {delta0:e}, exciter.leakage_inductance_h {:e}",
                exciter.leakage_inductance_h
            ),
        ),
        (
            "tau = L(d0)/R",
            format!("{:.3}", op.time_constant_s * 1e3),
            "ms",
            format!("exciter.resistance_ohm {r}"),
        ),
        (
            "omega L(d0) (vs R)",
            format!("{:.2}", omega_rad_s * l),
            "ohm",
            format!("excitation.omega_rad_s {omega_rad_s}"),
        ),
        (
            "mean current U/(pi R)",
            format!("{:.4}", op.mean_current_a),
            "A",
            format!(
                "exciter.voltage_amplitude_v {}",
                exciter.voltage_amplitude_v
            ),
        ),
        (
            "rms current",
            format!("{:.4}", op.rms_current_a),
            "A",
            "per group".into(),
        ),
        (
            "copper loss R i_rms^2",
            format!("{:.1}", r * op.rms_current_a * op.rms_current_a),
            "W",
            "per group".into(),
        ),
        (
            "mean pull of a group",
            format!("{:.2}", op.mean_force_n),
            "N",
            "k i^2/(4 d0^2), mean of i^2".into(),
        ),
        (
            "net force p at omega",
            format!("{:.2}", op.force_amplitude_n),
            "N",
            "gap held at d0; the gap's swing raises it (paper P = 480 N)".into(),
        ),
        (
            "negative stiffness 4F/d0",
            format!("{:.4e}", op.negative_stiffness_n_m),
            "N/m",
            "of the magnets on s = x3 - x2".into(),
        ),
        (
            "springs c2",
            format!("{:.4e}", plant.c2),
            "N/m",
            "plant.c2".into(),
        ),
        (
            "margin c2 / stiffness",
            format!("{:.3}", op.stiffness_margin),
            "",
            format!(">= {MIN_STIFFNESS_MARGIN} is accepted"),
        ),
    ];
    let mut s = String::new();
    // Writing into a String cannot fail.
    let _ = writeln!(
        s,
        "Electromagnet exciter, built-in half-wave supply at {omega_rad_s} rad/s ({:.3} Hz), gap held at d0 (docs/exciter.md)",
        omega_rad_s / (2.0 * PI)
    );
    let _ = writeln!(s, "{:<26} {:>12} {:<4}  from", "quantity", "value", "unit");
    for (quantity, value, unit, from) in rows {
        let line = format!("{quantity:<26} {value:>12} {unit:<4}  {from}");
        let _ = writeln!(s, "{}", line.trim_end());
    }
    s
}

/// Refuses an electromagnet whose armature the magnets would pull onto the core:
/// `plant.c2` must outweigh their negative stiffness at the built-in supply's
/// operating point, with a margin of at least [`MIN_STIFFNESS_MARGIN`].
pub fn check_stability(
    exciter: &ExciterConfig,
    plant: &PlantParams,
    omega_rad_s: f64,
) -> Result<OperatingPoint, RangeError> {
    let op = operating_point(exciter, plant, omega_rad_s);
    if exciter.is_electromagnet() && op.stiffness_margin < MIN_STIFFNESS_MARGIN {
        return Err(RangeError::new(
            "plant.c2",
            plant.c2,
            format!(
                ">= {:.3e} N/m with exciter.kind = electromagnet: the magnets' negative stiffness at \
                 exciter.voltage_amplitude_v = {} V is {:.3e} N/m and c2 must outweigh it {MIN_STIFFNESS_MARGIN}-fold \
                 (docs/exciter.md; e.g. --set plant.c2=1e6)",
                MIN_STIFFNESS_MARGIN * op.negative_stiffness_n_m,
                exciter.voltage_amplitude_v,
                op.negative_stiffness_n_m,
            ),
        ));
    }
    Ok(op)
}

/// The least `c2 / negative stiffness` an electromagnet plant is accepted with.
/// The fixed-gap estimate leaves out the gap's own motion, which changes the
/// magnets' mean pull: the simulated mean of F_A is ×1.35 the fixed-gap value at
/// the defaults (193.8 N vs 144.0 N, c2 = 1e6, damped), between ×0.84 and ×1.35
/// for c2 from 4e5 to 2e6 (test `exciter_stability`): 1.5 covers it.
///
/// The check is static: a plant switched on at rest at full voltage overshoots,
/// and at the defaults (damped) strikes the core for c2 ≤ 8e5 (margin ≤ 2.1),
/// while with the voltage ramped up over 0.5 s every c2 tested from 4e5
/// (margin 1.04) up runs (docs/exciter.md, "Stability").
pub const MIN_STIFFNESS_MARGIN: f64 = 1.5;

/// `plant.c2` of the default electromagnet plant (the textolite springs), N/m.
pub const DEFAULT_C2_N_M: f64 = 1.0e6;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_operating_point_is_stable_with_margin_at_the_default_c2() {
        let e = ExciterConfig {
            kind: ExciterKind::Electromagnet,
            ..Default::default()
        };
        let plant = PlantParams {
            c2: DEFAULT_C2_N_M,
            ..Default::default()
        };
        let op = check_stability(&e, &plant, 314.0).unwrap();
        assert!((op.mean_current_a - 86.0 / (PI * 10.0)).abs() < 1e-12);
        assert!(op.stiffness_margin > MIN_STIFFNESS_MARGIN, "{op:?}");
        // The paper's c2 ≈ 0 is refused, naming the key and the bound.
        let e2 = check_stability(&e, &PlantParams::default(), 314.0).unwrap_err();
        assert_eq!(e2.field, "plant.c2");
    }

    #[test]
    fn operating_point_matches_a_brute_force_periodic_solution() {
        // The RL circuit at fixed gap, integrated to its periodic state by small
        // explicit steps (a different route than the Fourier series).
        let e = ExciterConfig::default();
        let m = e.magnet();
        let l = m.inductance_h(e.air_gap_m);
        let omega = 314.0;
        let n = 20_000;
        let h = std::f64::consts::TAU / omega / n as f64;
        let mut i = 0.0f64;
        let (mut sum, mut sum_sq, mut pc, mut ps) = (0.0, 0.0, 0.0, 0.0);
        for period in 0..200 {
            for k in 0..n {
                let t = (k as f64 + 0.5) * h;
                let u = e.supply_at(omega * t)[0];
                // midpoint on di/dt = (u − R i)/L
                let mid = i + 0.5 * h * (u - e.resistance_ohm * i) / l;
                i += h * (u - e.resistance_ohm * mid) / l;
                if period == 199 {
                    let f = m.force_n(mid, e.air_gap_m);
                    // p(t) = F_A(t) − F_A(t − T/2): its ω component is twice F_A's.
                    sum += mid;
                    sum_sq += mid * mid;
                    pc += 2.0 * f * (omega * t).cos();
                    ps += 2.0 * f * (omega * t).sin();
                }
            }
        }
        let op = operating_point(&e, &PlantParams::default(), omega);
        let nf = n as f64;
        assert!((sum / nf / op.mean_current_a - 1.0).abs() < 1e-3);
        assert!(((sum_sq / nf).sqrt() / op.rms_current_a - 1.0).abs() < 1e-3);
        let p1 = 2.0 / nf * pc.hypot(ps);
        assert!(
            (p1 / op.force_amplitude_n - 1.0).abs() < 1e-3,
            "{p1} vs {op:?}"
        );
    }

    #[test]
    fn bad_exciter_values_name_the_key_and_range() {
        let e = ExciterConfig {
            min_gap_m: 2e-3,
            ..Default::default()
        };
        let err = e.validate().unwrap_err().to_string();
        assert!(
            err.starts_with(
                "exciter.min_gap_m = 0.002 is invalid: must be finite, >= 1e-7 and < exciter.air_gap_m"
            ),
            "{err}"
        );
        let e = ExciterConfig {
            resistance_ohm: f64::NAN,
            ..Default::default()
        };
        assert_eq!(e.validate().unwrap_err().field, "exciter.resistance_ohm");
    }
}
