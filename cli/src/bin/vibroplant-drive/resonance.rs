//! `resonance`: tracks the drive frequency to hold the tray at a ratio z below
//! its working-mode (tray–frame) resonance while the load changes.

use crate::controller::CycleDrive;
use crate::estimator::{DriveSync, Phasors, wrap_pi};

/// Settings of a [`ResonanceTracker`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResonanceConfig {
    /// Frequency ratio to hold, ω = z · ω_n (the paper designs for 0.97).
    /// Unit: none.
    pub z: f64,
    /// Damping ratio assumed for the working mode. Unit: none.
    pub zeta: f64,
    /// Drive amplitude P. Unit: N.
    pub amplitude_n: f64,
    /// Drive frequency at the start. Unit: rad/s.
    pub omega_rad_s: f64,
    /// Lowest drive frequency the tracker commands. Unit: rad/s.
    pub omega_min_rad_s: f64,
    /// Highest drive frequency the tracker commands. Unit: rad/s.
    pub omega_max_rad_s: f64,
    /// Step of the server. Unit: s.
    pub dt_s: f64,
    /// Fraction of the way to the new estimate taken per drive cycle. Unit: none.
    pub gain_per_cycle: f64,
    /// Largest relative frequency change per drive cycle. Unit: none.
    pub max_step_per_cycle: f64,
    /// The drive amplitude ramps from 0 to P over this time. Unit: s.
    pub ramp_s: f64,
    /// The frequency is held until the response has settled this long after
    /// the start. Unit: s.
    pub hold_s: f64,
}

impl ResonanceConfig {
    /// Defaults: z, P and the start frequency as given; ζ = 0.02, ω within
    /// [0.5, 2] × the start, gain 0.05 per cycle, steps ≤ 1 % per cycle,
    /// 0.1 s ramp, 0.3 s hold, dt 1e-4 s.
    pub fn new(z: f64, amplitude_n: f64, omega_rad_s: f64) -> Self {
        Self {
            z,
            zeta: 0.02,
            amplitude_n,
            omega_rad_s,
            omega_min_rad_s: 0.5 * omega_rad_s,
            omega_max_rad_s: 2.0 * omega_rad_s,
            dt_s: 1e-4,
            gain_per_cycle: 0.05,
            max_step_per_cycle: 0.01,
            ramp_s: 0.1,
            hold_s: 0.3,
        }
    }
}

/// The ratio r = ω/ω_n of a single lightly damped mode whose response lags
/// its force by `lag_rad` (0 < lag < π): the root in (0, ∞) of
/// `tan lag = 2ζr / (1 − r²)`, i.e. `r² sin lag + 2ζ r cos lag − sin lag = 0`.
pub fn ratio_from_lag(lag_rad: f64, zeta: f64) -> f64 {
    let (s, c) = lag_rad.sin_cos();
    (-zeta * c + (zeta * zeta * c * c + s * s).sqrt()) / s
}

/// The lag of a single mode at ratio `r`, rad in (0, π).
#[cfg(test)]
pub fn lag_from_ratio(r: f64, zeta: f64) -> f64 {
    (2.0 * zeta * r).atan2(1.0 - r * r)
}

/// Tracks ω = z · ω_n from the phase between force and tray.
///
/// Once per drive cycle the lock-in ([`crate::estimator`]) gives the phase φ
/// of the tray displacement relative to the applied force over the last three
/// cycles. Corrected for the zero-order hold (a held force lags its samples by
/// ω·dt/2), the lag `−φ` of a lightly damped mode is
/// `atan(2ζr / (1 − r²))` with r = ω/ω_n: with the assumed ζ this gives r, so
/// ω_n ≈ ω / r, and the tracker moves ω a fraction `gain_per_cycle` of the
/// way to z·ω_n each cycle (at most `max_step_per_cycle`). With the right ζ
/// the estimate does not depend on ω, so the iteration converges in a few
/// time constants of the filter; a wrong ζ biases ω_n by about
/// `(1 − z²)/(2z) · Δζ/ζ` (0.03 Δζ/ζ at z = 0.97). The drive's phase stays
/// continuous through every frequency change.
#[derive(Debug, Clone)]
pub struct ResonanceTracker {
    config: ResonanceConfig,
    sync: DriveSync,
    natural_rad_s: Option<f64>,
    last: Option<Phasors>,
}

impl ResonanceTracker {
    pub fn new(config: ResonanceConfig) -> Self {
        Self {
            config,
            sync: DriveSync::new(config.omega_rad_s, config.omega_min_rad_s, config.dt_s),
            natural_rad_s: None,
            last: None,
        }
    }

    /// The drive frequency now, rad/s.
    pub fn omega_rad_s(&self) -> f64 {
        self.sync.oscillator().omega_rad_s()
    }

    fn elapsed_s(&self) -> f64 {
        self.sync.elapsed_ticks() as f64 * self.config.dt_s
    }
}

impl CycleDrive for ResonanceTracker {
    fn sync(&self) -> &DriveSync {
        &self.sync
    }

    fn sync_mut(&mut self) -> &mut DriveSync {
        &mut self.sync
    }

    /// Ramps from 0 to P over `ramp_s` after the start.
    fn drive_amplitude_n(&self) -> f64 {
        let c = &self.config;
        let ramp = if c.ramp_s > 0.0 {
            (self.elapsed_s() / c.ramp_s).min(1.0)
        } else {
            1.0
        };
        c.amplitude_n * ramp
    }

    /// Moves ω a step towards z · ω_n estimated from the tray's lag.
    fn on_cycle(&mut self, phasors: Phasors) {
        self.last = Some(phasors);
        let c = self.config;
        if self.elapsed_s() < c.hold_s.max(c.ramp_s) {
            return;
        }
        let omega = self.omega_rad_s();
        // A force held over each tick lags its samples by half a step.
        let lag = wrap_pi(-(phasors.tray_phase_rad + 0.5 * omega * c.dt_s));
        let lag = lag.clamp(1e-3, std::f64::consts::PI - 1e-3);
        let natural = omega / ratio_from_lag(lag, c.zeta);
        self.natural_rad_s = Some(natural);
        let wanted = c.z * natural;
        let max_step = c.max_step_per_cycle * omega;
        let step = (c.gain_per_cycle * (wanted - omega)).clamp(-max_step, max_step);
        let next = (omega + step).clamp(c.omega_min_rad_s, c.omega_max_rad_s);
        self.sync.set_omega(next);
    }

    /// Back to the start frequency.
    fn restart(&mut self) {
        self.natural_rad_s = None;
        self.last = None;
        self.sync.set_omega(self.config.omega_rad_s);
    }

    fn last(&self) -> Option<Phasors> {
        self.last
    }

    fn natural_omega_rad_s(&self) -> Option<f64> {
        self.natural_rad_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Controller;
    use crate::sim::{self, DT_S, Rig};

    const CHANGE_TICK: u64 = 20_000;

    #[test]
    fn ratio_from_lag_inverts_lag_from_ratio() {
        for r in [0.5, 0.9, 0.97, 1.0, 1.03, 1.5] {
            let lag = lag_from_ratio(r, 0.02);
            assert!((ratio_from_lag(lag, 0.02) - r).abs() < 1e-12, "r {r}");
        }
    }

    /// Runs the tracker from `omega_start` for 6 s with the load change at 2 s;
    /// returns the per-cycle drive frequencies (t, rad/s) and the tracker.
    fn run(omega_start: f64) -> (Vec<(f64, f64)>, ResonanceTracker) {
        let mut tracker = ResonanceTracker::new(ResonanceConfig::new(0.97, 480.0, omega_start));
        let mut rig = Rig::new(&sim::damped(56.742));
        let mut omegas = Vec::new();
        let mut last = None;
        sim::close_loop(
            &mut tracker,
            &mut rig,
            (6.0 / DT_S) as u64,
            |k, rig| {
                if k == CHANGE_TICK {
                    rig.set_params(&sim::damped(70.0));
                }
            },
            |step| {
                let a = step.report.tray_amplitude_m;
                if a.is_some() && a != last {
                    omegas.push((step.state.sim_time_s, step.report.omega_rad_s));
                    last = a;
                }
            },
        );
        (omegas, tracker)
    }

    #[test]
    fn tracks_z_below_the_working_mode_through_a_load_change() {
        let z = 0.97;
        let want_before = z * sim::working_mode_rad_s(&sim::damped(56.742));
        let want_after = z * sim::working_mode_rad_s(&sim::damped(70.0));
        let (omegas, tracker) = run(314.0);
        let settle_before = sim::settling_time_s(&omegas, want_before, 0.01, 0.0, 2.0);
        let w_before = omegas.iter().rfind(|(t, _)| *t < 2.0).unwrap().1;
        let settle_after = sim::settling_time_s(&omegas, want_after, 0.01, 2.0, 6.0);
        let w_final = tracker.omega_rad_s();
        let natural = tracker.report().natural_omega_rad_s.unwrap();
        eprintln!(
            "resonance z 0.97, mu1 290: within 1 % of z*w_n after {settle_before:?} s, at 2 s \
             {w_before:.3} rad/s vs {want_before:.3} ({:+.3} %); after the load change within \
             1 % after {settle_after:?} s, final {w_final:.3} vs {want_after:.3} ({:+.3} %), \
             estimated w_n {natural:.3} vs {:.3} rad/s",
            (w_before / want_before - 1.0) * 100.0,
            (w_final / want_after - 1.0) * 100.0,
            want_after / z
        );
        assert!((w_before / want_before - 1.0).abs() < 0.01);
        assert!((w_final / want_after - 1.0).abs() < 0.01);
        assert!(settle_after.is_some_and(|s| s < 2.0), "{settle_after:?}");
    }

    #[test]
    fn converges_from_a_start_far_below() {
        let want_after = 0.97 * sim::working_mode_rad_s(&sim::damped(70.0));
        let want_before = 0.97 * sim::working_mode_rad_s(&sim::damped(56.742));
        let (omegas, tracker) = run(250.0);
        let settle = sim::settling_time_s(&omegas, want_before, 0.01, 0.0, 2.0);
        eprintln!("from 250 rad/s: within 1 % of z*w_n after {settle:?} s");
        assert!(settle.is_some_and(|s| s < 1.7), "{settle:?}");
        let w = tracker.omega_rad_s();
        assert!((w / want_after - 1.0).abs() < 0.01, "{w} vs {want_after}");
    }
}
