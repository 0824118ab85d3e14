//! Identification stimuli — chirp, step, multisine — and the frequency response
//! estimated from a simulated stimulus run.
//!
//! # How a stimulus is integrated
//! A stimulus is a force `p(t)` sampled at the tick times `t_k = k · dt` and held over
//! `[t_k, t_{k+1})`: the exact (ZOH) integrator integrates that staircase exactly, so a
//! stimulus run is exact for the force it applies; the staircase differs from the
//! continuous `p(t)` by the sampling (at 10 kHz a 50 Hz component is delayed by half a
//! tick, 0.016 rad, and attenuated by 4·10⁻⁵). The force of tick k is a function of k
//! alone (`t_k` computed as `k as f64 · dt`), so every run of a stimulus is
//! bit-identical, and its recording replays (`simulate --force-from`).
//!
//! # How the response is estimated
//! [`estimate_response`] runs the stimulus from rest on the plant (external force only),
//! then a quiet tail with zero force so the response rings down, and divides the
//! single-bin discrete Fourier transforms of each displacement and of the force at every
//! requested ω: `H(ω) = X(ω) / F(ω)` (the empirical transfer function estimate; exact for
//! the sampled system when the run starts and ends at rest), corrected for the hold's half
//! tick, scaled to the amplitude `P` that `vibroplant response` uses. With `c2 = 0` the
//! armature is free: its displacement drifts and has no finite transform, so its estimate
//! is `None`.

use std::f64::consts::{PI, TAU};

use crate::config::{PlantConfig, Source};
use crate::params::RangeError;
use crate::rig::Rig;

/// How a chirp's frequency moves from `from_hz` to `to_hz`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sweep {
    /// `f(t) = f0 + (f1 − f0) t / T`.
    Linear,
    /// `f(t) = f0 (f1 / f0)^(t / T)`: the same time per octave.
    Log,
}

/// A force stimulus, N over s.
#[derive(Debug, Clone, PartialEq)]
pub enum Stimulus {
    /// `P sin θ(t)` for `0 ≤ t < duration_s`, then 0; θ the integral of `2π f(t)`.
    Chirp {
        amplitude_n: f64,
        from_hz: f64,
        to_hz: f64,
        duration_s: f64,
        sweep: Sweep,
    },
    /// `level_n` from `at_s` on, 0 before.
    Step { level_n: f64, at_s: f64 },
    /// `Σ (P / √n) sin(2π f_i t + φ_i)` with Schroeder phases `φ_i = −π i (i − 1) / n`
    /// (a low crest factor), for `0 ≤ t < duration_s`, then 0.
    Multisine {
        amplitude_n: f64,
        frequencies_hz: Vec<f64>,
        duration_s: f64,
    },
}

impl Stimulus {
    /// Refuses non-finite or meaningless parameters, naming them.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} = {v}: must be finite"))
            }
        };
        match self {
            Self::Chirp {
                amplitude_n,
                from_hz,
                to_hz,
                duration_s,
                sweep,
            } => {
                finite("amplitude_n", *amplitude_n)?;
                if !(from_hz.is_finite() && to_hz.is_finite() && *from_hz >= 0.0 && to_hz > from_hz)
                {
                    return Err(format!(
                        "chirp from {from_hz} Hz to {to_hz} Hz: need 0 <= from < to, finite"
                    ));
                }
                if *sweep == Sweep::Log && *from_hz <= 0.0 {
                    return Err("a log chirp needs from_hz > 0".to_owned());
                }
                if !(duration_s.is_finite() && *duration_s > 0.0) {
                    return Err(format!("chirp duration {duration_s} s: must be > 0"));
                }
                Ok(())
            }
            Self::Step { level_n, at_s } => {
                finite("level_n", *level_n)?;
                finite("at_s", *at_s)
            }
            Self::Multisine {
                amplitude_n,
                frequencies_hz,
                duration_s,
            } => {
                finite("amplitude_n", *amplitude_n)?;
                if frequencies_hz.is_empty()
                    || frequencies_hz.iter().any(|f| !(f.is_finite() && *f > 0.0))
                {
                    return Err("multisine: need at least one frequency, each > 0 Hz".to_owned());
                }
                if !(duration_s.is_finite() && *duration_s > 0.0) {
                    return Err(format!("multisine duration {duration_s} s: must be > 0"));
                }
                Ok(())
            }
        }
    }

    /// How long the stimulus is non-zero, s (a step: from `at_s` on, for ever).
    pub fn duration_s(&self) -> f64 {
        match self {
            Self::Chirp { duration_s, .. } | Self::Multisine { duration_s, .. } => *duration_s,
            Self::Step { .. } => f64::INFINITY,
        }
    }

    /// The force at `t_s`, N.
    pub fn force_n(&self, t_s: f64) -> f64 {
        match *self {
            Self::Chirp {
                amplitude_n,
                from_hz,
                to_hz,
                duration_s,
                sweep,
            } => {
                if !(0.0..duration_s).contains(&t_s) {
                    return 0.0;
                }
                let theta = match sweep {
                    Sweep::Linear => {
                        TAU * (from_hz * t_s + (to_hz - from_hz) * t_s * t_s / (2.0 * duration_s))
                    }
                    Sweep::Log => {
                        let k = (to_hz / from_hz).ln() / duration_s;
                        TAU * from_hz * (k * t_s).exp_m1() / k
                    }
                };
                amplitude_n * theta.sin()
            }
            Self::Step { level_n, at_s } => {
                if t_s >= at_s {
                    level_n
                } else {
                    0.0
                }
            }
            Self::Multisine {
                amplitude_n,
                ref frequencies_hz,
                duration_s,
            } => {
                if !(0.0..duration_s).contains(&t_s) {
                    return 0.0;
                }
                let n = frequencies_hz.len() as f64;
                let each = amplitude_n / n.sqrt();
                frequencies_hz
                    .iter()
                    .enumerate()
                    .map(|(i, f)| {
                        let i = i as f64 + 1.0;
                        each * (TAU * f * t_s - PI * i * (i - 1.0) / n).sin()
                    })
                    .sum()
            }
        }
    }

    /// The force of tick `k`: `force_n(k · dt)`, held over `[t_k, t_{k+1})`.
    pub fn force_of_tick(&self, tick: u64, dt_s: f64) -> f64 {
        self.force_n(tick as f64 * dt_s)
    }
}

/// A stimulus as the force of an offline run (`vibroplant simulate --stimulus`).
#[derive(Debug, Clone)]
pub struct StimulusForce {
    pub stimulus: Stimulus,
    pub dt_s: f64,
}

impl crate::simulate::ForceSource for StimulusForce {
    fn force(&mut self, tick: u64) -> Option<f64> {
        Some(self.stimulus.force_of_tick(tick, self.dt_s))
    }
}

/// One frequency of an estimated response, in the terms of [`crate::analysis::SteadyState`]:
/// the amplitudes and phases a steady `P sin ωt` would give.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EstimatedPoint {
    pub omega_rad_s: f64,
    pub frequency_hz: f64,
    /// Tray, frame, armature (the armature `None` when it is free, `c2 = 0`), m.
    pub amplitude_m: [Option<f64>; 3],
    /// `x_i = A_i sin(ωt + φ_i)`, rad in (−π, π].
    pub phase_rad: [Option<f64>; 3],
}

/// Runs `stimulus` from rest on `config`'s plant (external force only) for
/// `run_s` seconds — the stimulus and a quiet tail — and estimates the response to
/// `P sin ωt` (`P = config.excitation.amplitude_n`) at each of `omegas_rad_s`.
pub fn estimate_response(
    config: &PlantConfig,
    stimulus: &Stimulus,
    run_s: f64,
    omegas_rad_s: &[f64],
) -> Result<Vec<EstimatedPoint>, RangeError> {
    let mut config = *config;
    config.excitation.source = Source::External;
    let mut rig = Rig::new(&config)?;
    let dt = rig.dt_s();
    let ticks = (run_s / dt).round() as u64;
    // Σ x_k e^{-iωt_k} (three masses) and Σ p_k e^{-iωt_k}, per ω.
    let mut sums = vec![[(0.0_f64, 0.0_f64); 4]; omegas_rad_s.len()];
    // Phasors advanced by rotation, re-anchored every 1024 ticks (no drift).
    let mut phasor: Vec<(f64, f64)> = vec![(1.0, 0.0); omegas_rad_s.len()];
    let step: Vec<(f64, f64)> = omegas_rad_s
        .iter()
        .map(|w| {
            let (s, c) = (w * dt).sin_cos();
            (c, -s)
        })
        .collect();
    for k in 0..ticks {
        let tick = rig.step(stimulus.force_of_tick(k, dt));
        let values = [tick.x_m[0], tick.x_m[1], tick.x_m[2], tick.force_n];
        for (j, sum) in sums.iter_mut().enumerate() {
            if k % 1024 == 0 {
                let (s, c) = (omegas_rad_s[j] * tick.t_s).sin_cos();
                phasor[j] = (c, -s);
            }
            let (re, im) = phasor[j];
            for (acc, v) in sum.iter_mut().zip(values) {
                acc.0 += v * re;
                acc.1 += v * im;
            }
            let (sr, si) = step[j];
            phasor[j] = (re * sr - im * si, re * si + im * sr);
        }
    }
    let amplitude_n = config.excitation.amplitude_n;
    let free = config.plant.armature_is_free();
    Ok(omegas_rad_s
        .iter()
        .zip(&sums)
        .map(|(&w, sum)| {
            let (fr, fi) = sum[3];
            let f_norm = fr * fr + fi * fi;
            // The force of tick k acts over [t_k, t_k + dt): centred half a tick later.
            let (hs, hc) = (w * dt / 2.0).sin_cos();
            let mut amplitude_m = [None; 3];
            let mut phase_rad = [None; 3];
            for i in 0..3 {
                if i == 2 && free {
                    continue;
                }
                let (xr, xi) = sum[i];
                // H = X / F, times e^{iω dt/2}.
                let (hr, hi) = ((xr * fr + xi * fi) / f_norm, (xi * fr - xr * fi) / f_norm);
                let (hr, hi) = (hr * hc - hi * hs, hr * hs + hi * hc);
                amplitude_m[i] = Some(amplitude_n * hr.hypot(hi));
                phase_rad[i] = Some(hi.atan2(hr));
            }
            EstimatedPoint {
                omega_rad_s: w,
                frequency_hz: w / TAU,
                amplitude_m,
                phase_rad,
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis;

    fn damped() -> PlantConfig {
        let mut c = PlantConfig::default();
        c.plant.mu1 = 290.0;
        c.plant.mu_i3 = 500.0;
        c
    }

    fn chirp() -> Stimulus {
        Stimulus::Chirp {
            amplitude_n: 480.0,
            from_hz: 30.0,
            to_hz: 70.0,
            duration_s: 8.0,
            sweep: Sweep::Log,
        }
    }

    #[test]
    fn a_chirp_estimates_the_analytic_afc_within_2_percent_near_resonance() {
        // The damped paper plant's working resonance is near 51.9 Hz.
        let config = damped();
        let omegas: Vec<f64> = (0..=12).map(|i| TAU * (46.0 + i as f64)).collect();
        let est = estimate_response(&config, &chirp(), 12.0, &omegas).unwrap();
        let mut worst: f64 = 0.0;
        for p in &est {
            let exact = analysis::steady_state(&config.plant, 480.0, p.omega_rad_s).unwrap();
            for i in 0..2 {
                let e = p.amplitude_m[i].unwrap() / exact.amplitude_m[i] - 1.0;
                worst = worst.max(e.abs());
                let dphi = (p.phase_rad[i].unwrap() - exact.phase_rad[i] + PI).rem_euclid(TAU) - PI;
                assert!(dphi.abs() < 0.02, "{p:?} vs {exact:?}");
            }
            assert_eq!(p.amplitude_m[2], None, "the armature is free");
        }
        assert!(worst < 0.02, "worst amplitude error {worst}");
    }

    #[test]
    fn stimuli_are_functions_of_the_tick_and_replay_bit_identically() {
        let run = |s: &Stimulus| {
            let mut config = damped();
            config.excitation.source = Source::External;
            let mut rig = Rig::new(&config).unwrap();
            (0..20_000u64)
                .map(|k| rig.step(s.force_of_tick(k, 1e-4)).x_m[0].to_bits())
                .collect::<Vec<_>>()
        };
        for s in [
            chirp(),
            Stimulus::Step {
                level_n: 100.0,
                at_s: 0.5,
            },
            Stimulus::Multisine {
                amplitude_n: 480.0,
                frequencies_hz: vec![40.0, 45.0, 50.0, 55.0],
                duration_s: 1.5,
            },
        ] {
            s.validate().unwrap();
            assert_eq!(run(&s), run(&s), "{s:?}");
        }
    }

    #[test]
    fn step_and_chirp_are_what_they_say() {
        let step = Stimulus::Step {
            level_n: 100.0,
            at_s: 0.5,
        };
        assert_eq!(step.force_n(0.4999), 0.0);
        assert_eq!(step.force_n(0.5), 100.0);
        let c = chirp();
        assert_eq!(c.force_n(-1e-9), 0.0);
        assert_eq!(c.force_n(8.0), 0.0);
        assert_eq!(c.force_n(0.0), 0.0);
        // Log chirp: the instantaneous frequency at t is f0 (f1/f0)^(t/T); over a
        // short stretch the zero crossings are 1/(2f) apart.
        let t = 4.0;
        let f = 30.0 * (70.0_f64 / 30.0).powf(t / 8.0);
        let mut crossings = Vec::new();
        let dt = 1e-6;
        for k in 0..200_000 {
            let (a, b) = (t + k as f64 * dt, t + (k + 1) as f64 * dt);
            if c.force_n(a).signum() != c.force_n(b).signum() {
                crossings.push(a);
            }
        }
        let measured =
            (crossings.len() - 1) as f64 / 2.0 / (crossings.last().unwrap() - crossings[0]);
        assert!((measured / f - 1.0).abs() < 0.05, "{measured} vs {f}");
        assert!(
            Stimulus::Chirp {
                amplitude_n: 1.0,
                from_hz: 0.0,
                to_hz: 10.0,
                duration_s: 1.0,
                sweep: Sweep::Log
            }
            .validate()
            .is_err()
        );
    }
}
