//! `sine`: the paper's drive `p = P sin ωt` (eqs. 4, 5) from outside the server,
//! open loop.

use vibroplant_schemas::PlantState;

use crate::controller::{Controller, Report};
use crate::estimator::{DriveSync, Phasors};

/// Open-loop `P sin(ω k dt)`: the force of tick k is a pure function of k, so a
/// lockstep run is reproducible bit for bit (`vibroplant simulate --force-from`
/// of the server's recording gives the same states).
///
/// The expression is the one of the server's built-in source
/// (`Sine::force_at`), sampled and held: with source `external` the server
/// reproduces its internal source to the limit of zero-order hold.
#[derive(Debug, Clone)]
pub struct SineDrive {
    amplitude_n: f64,
    omega_rad_s: f64,
    dt_s: f64,
    /// For status lines only: the tray amplitude at ω.
    meter: DriveSync,
    last: Option<Phasors>,
}

impl SineDrive {
    pub fn new(amplitude_n: f64, omega_rad_s: f64, dt_s: f64) -> Self {
        Self {
            amplitude_n,
            omega_rad_s,
            dt_s,
            meter: DriveSync::new(omega_rad_s, omega_rad_s, dt_s),
            last: None,
        }
    }

    /// `P sin(ω · k · dt)`, N.
    pub fn force_at(&self, tick: u64) -> f64 {
        self.amplitude_n * (self.omega_rad_s * (tick as f64 * self.dt_s)).sin()
    }
}

impl Controller for SineDrive {
    fn start(&mut self, tick: u64) -> f64 {
        self.force_at(tick)
    }

    fn update(&mut self, state: &PlantState) -> f64 {
        let observed = self.meter.observe(state);
        if observed.restarted {
            self.last = None;
        }
        if let Some(p) = observed.phasors {
            self.last = Some(p);
        }
        self.force_at(state.tick + 1)
    }

    fn report(&self) -> Report {
        Report {
            tray_amplitude_m: self.last.map(|p| p.tray_amplitude_m),
            tray_phase_rad: self
                .last
                .map(|p| p.tray_phase_rad + 0.5 * self.omega_rad_s * self.dt_s),
            drive_amplitude_n: self.amplitude_n,
            omega_rad_s: self.omega_rad_s,
            natural_omega_rad_s: None,
            saturated: false,
            coil: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_is_the_servers_sine_expression_bit_for_bit() {
        let sine = vibroplant_plant::Sine {
            amplitude_n: 480.0,
            omega_rad_s: 314.0,
        };
        let drive = SineDrive::new(480.0, 314.0, 1e-4);
        for tick in [0, 1, 2, 999, 10_007, 123_456_789] {
            assert_eq!(
                drive.force_at(tick).to_bits(),
                sine.force_at(tick, 1e-4).to_bits(),
                "tick {tick}"
            );
        }
    }

    #[test]
    fn update_returns_the_force_of_the_next_tick() {
        let mut drive = SineDrive::new(480.0, 314.0, 1e-4);
        assert_eq!(drive.start(0), 0.0);
        let state = PlantState {
            tick: 41,
            ..PlantState::default()
        };
        assert_eq!(drive.update(&state).to_bits(), drive.force_at(42).to_bits());
    }
}
