//! What every drive controller offers the run loop (its [`Report`], with the
//! coil drive's [`CoilReport`]), and the shape the
//! closed-loop sine drives (`amplitude`, `resonance`) share.

use serde::Serialize;
use vibroplant_schemas::PlantState;

use crate::estimator::{DriveSync, Phasors};

/// A drive controller: one force per tick, from the states it has seen.
///
/// Tick k's sample carries the state at t_k and the force applied over
/// [t_k, t_{k+1}) (the server's convention), so the state of tick k decides
/// the force of tick k + 1: in lockstep the controller sends the command for
/// tick k, waits for the state of tick k, and computes the command for k + 1.
pub trait Controller {
    /// The force for `tick` before any state was seen (lockstep's first
    /// command, for the tick the server waits for). Unit: N.
    fn start(&mut self, tick: u64) -> f64;

    /// Takes the state of tick k and returns the force for tick k + 1. Unit: N.
    fn update(&mut self, state: &PlantState) -> f64;

    /// What the controller currently does and sees.
    fn report(&self) -> Report;

    /// An electromagnet drive: the coil voltages (groups A, B) for the tick whose
    /// force `start` or `update` just returned (that force is then unused); the run
    /// loop sends these instead. `None` (the default): a force drive. Unit: V.
    fn voltages_v(&self) -> Option<[f64; 2]> {
        None
    }

    /// Real time: how many ticks ahead of the one [`Controller::voltages_v`] is for
    /// this voltage drive sends its voltages (0: none, each command applies on
    /// arrival). The server holds a late controller's last voltage; sent ahead, the
    /// waveform keeps going through the controller's own scheduling delays.
    fn lead_ticks(&self) -> u64 {
        0
    }

    /// The voltages for a later `tick`, from what the drive knows now (used with
    /// [`Controller::lead_ticks`]). Unit: V.
    fn voltages_at_v(&self, _tick: u64) -> [f64; 2] {
        self.voltages_v().unwrap_or([0.0; 2])
    }
}

/// A controller's view for status lines and the summary (inline in its `--json`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Report {
    /// Tray amplitude at the drive frequency, newest per-cycle estimate;
    /// `None` before the first three drive cycles. Unit: m.
    pub tray_amplitude_m: Option<f64>,
    /// Tray phase relative to the applied force (zero-order hold corrected),
    /// negative = lag. Unit: rad.
    pub tray_phase_rad: Option<f64>,
    /// Amplitude P of the commanded drive `P sin θ`. Unit: N.
    pub drive_amplitude_n: f64,
    /// Drive frequency ω. Unit: rad/s.
    pub omega_rad_s: f64,
    /// Resonance tracking only: the estimated working-mode natural frequency.
    /// Unit: rad/s.
    pub natural_omega_rad_s: Option<f64>,
    /// The drive amplitude is at `max_force_n` (amplitude control). Unit: bool.
    pub saturated: bool,
    /// The coil drive's own view (electromagnet plants only).
    pub coil: Option<CoilReport>,
}

/// What the drive is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CoilPhase {
    SoftStart,
    Search,
    Hold,
}

/// The coil drive's view, for status lines and the JSON summary.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CoilReport {
    pub phase: CoilPhase,
    /// Drive frequency now. Unit: Hz.
    pub frequency_hz: f64,
    /// Half-wave amplitude U now. Unit: V.
    pub voltage_amplitude_v: f64,
    /// Tray acceleration amplitude at f, newest window. Unit: m/s².
    pub accel_amplitude_m_s2: Option<f64>,
    /// The target acceleration amplitude `(2π f)²·x`. Unit: m/s².
    pub accel_target_m_s2: f64,
    /// RMS of the sensed coil current (per group), newest window. Unit: A.
    pub current_rms_a: Option<f64>,
    /// Accelerometer amplitude per ampere, newest window. Unit: (m/s²)/A.
    pub accel_per_ampere: Option<f64>,
    /// Searches started (the first one and every re-search). Unit: count.
    pub searches: u32,
    /// U held during the last search. Unit: V.
    pub search_voltage_v: Option<f64>,
    /// The frequency the last search found. Unit: Hz.
    pub best_frequency_hz: Option<f64>,
    /// Simulated time at which the last search ended. Unit: s.
    pub searched_at_s: Option<f64>,
    /// U is at `max_voltage_v`. Unit: bool.
    pub saturated: bool,
}

/// A closed-loop drive `P sin θ` whose phase θ is a [`DriveSync`]: it changes P or ω
/// once per drive cycle, on the lock-in's newest estimate. Every `CycleDrive` is a
/// [`Controller`]: θ = 0 at the first command, a plant reset restarts it, and the
/// force of tick k is `P_k sin θ_k`.
pub trait CycleDrive {
    /// The drive's phase and lock-in.
    fn sync(&self) -> &DriveSync;

    fn sync_mut(&mut self) -> &mut DriveSync;

    /// The drive amplitude P at the oscillator's current tick. Unit: N.
    fn drive_amplitude_n(&self) -> f64;

    /// Takes the lock-in's estimate of the cycle just completed.
    fn on_cycle(&mut self, phasors: Phasors);

    /// Starts over (the first command, a plant reset); the phase is anchored already.
    fn restart(&mut self);

    /// The newest estimate taken by [`CycleDrive::on_cycle`] since the last restart.
    fn last(&self) -> Option<Phasors>;

    /// Resonance tracking only: the estimated working-mode natural frequency. Unit: rad/s.
    fn natural_omega_rad_s(&self) -> Option<f64> {
        None
    }

    /// P is pinned at its limit. Unit: bool.
    fn saturated(&self) -> bool {
        false
    }

    /// `P sin θ` at the oscillator's current tick. Unit: N.
    fn force(&self) -> f64 {
        self.drive_amplitude_n() * self.sync().oscillator().theta_rad().sin()
    }
}

impl<D: CycleDrive> Controller for D {
    fn start(&mut self, tick: u64) -> f64 {
        self.sync_mut().anchor(tick);
        self.restart();
        self.force()
    }

    fn update(&mut self, state: &PlantState) -> f64 {
        let observed = self.sync_mut().observe(state);
        if observed.restarted {
            self.restart();
        }
        if let Some(phasors) = observed.phasors {
            self.on_cycle(phasors);
        }
        self.force()
    }

    fn report(&self) -> Report {
        let oscillator = self.sync().oscillator();
        let omega_rad_s = oscillator.omega_rad_s();
        let dt_s = oscillator.dt_s();
        Report {
            tray_amplitude_m: self.last().map(|p| p.tray_amplitude_m),
            // A force held over each tick lags its samples by half a step.
            tray_phase_rad: self
                .last()
                .map(|p| p.tray_phase_rad + 0.5 * omega_rad_s * dt_s),
            drive_amplitude_n: self.drive_amplitude_n(),
            omega_rad_s,
            natural_omega_rad_s: self.natural_omega_rad_s(),
            saturated: self.saturated(),
            coil: None,
        }
    }
}
