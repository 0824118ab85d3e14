//! `amplitude`: regulates the tray's displacement amplitude by the drive
//! amplitude P of `p = P sin ωt`, at a fixed drive frequency.

use std::f64::consts::TAU;

use crate::controller::CycleDrive;
use crate::estimator::{DriveSync, Phasors};

/// Settings of an [`AmplitudeController`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AmplitudeConfig {
    /// Tray amplitude to hold (drive-frequency component of x1). Unit: m.
    pub target_m: f64,
    /// Drive frequency ω. Unit: rad/s.
    pub omega_rad_s: f64,
    /// Step of the server. Unit: s.
    pub dt_s: f64,
    /// Largest drive amplitude P; the PI saturates here. Unit: N.
    pub max_force_n: f64,
    /// Proportional gain on the amplitude error. Unit: N/m.
    pub kp_n_per_m: f64,
    /// Integral gain on the amplitude error. Unit: N/(m·s).
    pub ki_n_per_m_s: f64,
}

impl AmplitudeConfig {
    /// Default proportional gain: 500 N per mm of amplitude error.
    pub const DEFAULT_KP_N_PER_M: f64 = 5.0e5;
    /// Default integral gain: 4000 N/s per mm of amplitude error.
    pub const DEFAULT_KI_N_PER_M_S: f64 = 4.0e6;
    /// Default saturation of the drive amplitude.
    pub const DEFAULT_MAX_FORCE_N: f64 = 5000.0;

    /// `target_m` at `omega_rad_s`, dt 1e-4 s, the default gains and limit.
    pub fn new(target_m: f64, omega_rad_s: f64) -> Self {
        Self {
            target_m,
            omega_rad_s,
            dt_s: 1e-4,
            max_force_n: Self::DEFAULT_MAX_FORCE_N,
            kp_n_per_m: Self::DEFAULT_KP_N_PER_M,
            ki_n_per_m_s: Self::DEFAULT_KI_N_PER_M_S,
        }
    }
}

/// PI control of the tray amplitude.
///
/// Once per drive cycle the lock-in ([`crate::estimator`]) gives the tray
/// amplitude Â over the last three cycles; the PI computes the new drive
/// amplitude
///
/// `P = clamp(kp · e + I, 0, max_force_n)`, `e = target − Â`, `I += ki · e · T`
///
/// with conditional integration as anti-windup: `I` does not grow while P is
/// pinned at `max_force_n` and `e > 0`, nor shrink while P is pinned at 0 and
/// `e < 0`. P moves to its new value linearly over the next drive cycle, so the
/// force stays continuous and kicks the undamped bounce mode as little as
/// possible. The force of tick k is `P_k sin θ_k`, θ the drive phase (θ = 0 at
/// the first command).
#[derive(Debug, Clone)]
pub struct AmplitudeController {
    config: AmplitudeConfig,
    sync: DriveSync,
    integral_n: f64,
    ramp_from_n: f64,
    ramp_to_n: f64,
    /// Unwrapped drive phase where the current ramp began, rad.
    ramp_start_rad: f64,
    last: Option<Phasors>,
    saturated: bool,
}

impl AmplitudeController {
    pub fn new(config: AmplitudeConfig) -> Self {
        Self {
            config,
            sync: DriveSync::new(config.omega_rad_s, config.omega_rad_s, config.dt_s),
            integral_n: 0.0,
            ramp_from_n: 0.0,
            ramp_to_n: 0.0,
            ramp_start_rad: 0.0,
            last: None,
            saturated: false,
        }
    }
}

impl CycleDrive for AmplitudeController {
    fn sync(&self) -> &DriveSync {
        &self.sync
    }

    fn sync_mut(&mut self) -> &mut DriveSync {
        &mut self.sync
    }

    /// Ramps linearly from the old P to the new one over the drive cycle after
    /// each estimate.
    fn drive_amplitude_n(&self) -> f64 {
        let progress =
            ((self.sync.oscillator().unwrapped_rad() - self.ramp_start_rad) / TAU).clamp(0.0, 1.0);
        self.ramp_from_n + (self.ramp_to_n - self.ramp_from_n) * progress
    }

    /// One PI step on a new estimate; starts the ramp to the new P.
    fn on_cycle(&mut self, phasors: Phasors) {
        let c = &self.config;
        let period_s = TAU / c.omega_rad_s;
        let error_m = c.target_m - phasors.tray_amplitude_m;
        let integral = self.integral_n + c.ki_n_per_m_s * error_m * period_s;
        let unclamped = c.kp_n_per_m * error_m + integral;
        let winding_up = unclamped > c.max_force_n && error_m > 0.0;
        let winding_down = unclamped < 0.0 && error_m < 0.0;
        if !(winding_up || winding_down) {
            self.integral_n = integral;
        }
        let p = (c.kp_n_per_m * error_m + self.integral_n).clamp(0.0, c.max_force_n);
        self.saturated = p >= c.max_force_n;
        self.ramp_from_n = self.drive_amplitude_n();
        self.ramp_to_n = p;
        self.ramp_start_rad = self.sync.oscillator().unwrapped_rad();
        self.last = Some(phasors);
    }

    fn restart(&mut self) {
        self.integral_n = 0.0;
        self.ramp_from_n = 0.0;
        self.ramp_to_n = 0.0;
        self.ramp_start_rad = self.sync.oscillator().unwrapped_rad();
        self.last = None;
        self.saturated = false;
    }

    fn last(&self) -> Option<Phasors> {
        self.last
    }

    fn saturated(&self) -> bool {
        self.saturated
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Controller;
    use crate::sim::{self, DT_S, Rig};

    const TARGET_M: f64 = 0.7e-3;
    const OMEGA: f64 = 314.0;
    /// The scripted load change: m_a 56.742 → 70 kg at 2 s.
    const CHANGE_TICK: u64 = 20_000;

    /// `(t, value)` once per drive cycle.
    type Series = Vec<(f64, f64)>;

    /// A run of `seconds` with the load change at 2 s: the per-cycle amplitude
    /// estimates (t, m), the drive amplitudes (t, N) and the controller.
    fn run_with_load_change(
        config: AmplitudeConfig,
        seconds: f64,
    ) -> (Series, Series, AmplitudeController) {
        let mut controller = AmplitudeController::new(config);
        let mut rig = Rig::new(&sim::damped(56.742));
        let mut estimates = Vec::new();
        let mut drive = Vec::new();
        let mut last = None;
        sim::close_loop(
            &mut controller,
            &mut rig,
            (seconds / DT_S) as u64,
            |k, rig| {
                if k == CHANGE_TICK {
                    rig.set_params(&sim::damped(70.0));
                }
            },
            |step| {
                let a = step.report.tray_amplitude_m;
                if let Some(value) = a
                    && a != last
                {
                    let t = step.state.sim_time_s;
                    estimates.push((t, value));
                    drive.push((t, step.report.drive_amplitude_n));
                    last = a;
                }
            },
        );
        (estimates, drive, controller)
    }

    #[test]
    fn settles_within_2_percent_and_holds_through_a_load_change() {
        let (est, _, controller) = run_with_load_change(AmplitudeConfig::new(TARGET_M, OMEGA), 6.0);
        let settle = sim::settling_time_s(&est, TARGET_M, 0.02, 0.0, 2.0);
        let before = sim::worst_error(&est, TARGET_M, 1.5, 2.0);
        let recover = sim::settling_time_s(&est, TARGET_M, 0.02, 2.0, 6.0);
        let peak_after = sim::worst_error(&est, TARGET_M, 2.0, 6.0);
        let steady = sim::worst_error(&est, TARGET_M, 5.0, 6.0);
        let p_final = controller.report().drive_amplitude_n;
        // The model's steady state under the final drive: an estimate-free check.
        let model = sim::steady_tray_amplitude_m(&sim::damped(70.0), p_final, OMEGA);
        eprintln!(
            "amplitude 0.7 mm at 314 rad/s, mu1 290: settled within 2 % after {settle:?} s \
             (worst in 1.5..2 s {:.2} %); load change at 2 s: peak error {:.1} %, back within \
             2 % after {recover:?} s; steady error (5..6 s, worst per-cycle estimate) {:.3} %; \
             final P {p_final:.1} N, model steady amplitude at that P {:.4} mm ({:+.3} %)",
            before * 100.0,
            peak_after * 100.0,
            steady * 100.0,
            model * 1e3,
            (model / TARGET_M - 1.0) * 100.0
        );
        assert!(settle.is_some_and(|s| s < 1.5), "settling {settle:?}");
        assert!(recover.is_some_and(|s| s < 1.5), "recovery {recover:?}");
        assert!(steady < 0.005, "steady error {steady}");
        assert!((model / TARGET_M - 1.0).abs() < 0.005, "{model}");
    }

    #[test]
    fn anti_windup_leaves_saturation_as_soon_as_the_target_is_reachable() {
        // 56.742 kg needs ≈ 525 N for 0.7 mm, more than the 400 N allowed; at
        // 70 kg 286 N suffice. A wound-up integrator would keep P pinned for
        // seconds after the load change.
        let config = AmplitudeConfig {
            max_force_n: 400.0,
            ..AmplitudeConfig::new(TARGET_M, OMEGA)
        };
        let (est, drive, _) = run_with_load_change(config, 5.0);
        let pinned = drive
            .iter()
            .filter(|(t, _)| (1.0..2.0).contains(t))
            .all(|(_, p)| *p >= 400.0 - 1e-9);
        assert!(pinned, "P should sit at the limit before the load change");
        let recover = sim::settling_time_s(&est, TARGET_M, 0.02, 2.0, 5.0);
        eprintln!("saturated at 400 N until 2 s, back within 2 % after {recover:?} s");
        assert!(recover.is_some_and(|s| s < 1.5), "recovery {recover:?}");
        assert!(drive.last().is_some_and(|(_, p)| *p < 400.0));
    }

    #[test]
    fn drive_starts_from_zero_and_never_exceeds_the_limit() {
        let config = AmplitudeConfig {
            max_force_n: 300.0,
            ..AmplitudeConfig::new(2e-3, OMEGA)
        };
        let mut controller = AmplitudeController::new(config);
        let mut rig = Rig::new(&sim::damped(56.742));
        let mut worst: f64 = 0.0;
        sim::close_loop(
            &mut controller,
            &mut rig,
            10_000,
            |_, _| {},
            |step| {
                worst = worst.max(step.state.force_applied_n.abs());
                assert!(step.report.drive_amplitude_n <= 300.0);
            },
        );
        assert!(worst <= 300.0, "{worst}");
        assert!(controller.report().saturated);
        assert_eq!(AmplitudeController::new(config).start(0), 0.0);
    }
}
