//! Offline closed loops for the tests: a controller against the server's own
//! plant ([`vibroplant_plant::Rig`]) in-process, with the server's sample
//! convention (tick k carries the state at t_k and the force applied over
//! [t_k, t_{k+1})).

use vibroplant_plant::{Integrator, PlantParams, Stepper, analysis};
use vibroplant_schemas::{PlantState, SCHEMA_VERSION};

use crate::controller::{Controller, Report};

/// The tests' step, s.
pub const DT_S: f64 = 1e-4;

/// The acceptance plant: the paper's, with `mu1` = 290 N·s/m (≈ 2 % damping of
/// the working mode).
pub fn damped(m_a: f64) -> PlantParams {
    PlantParams {
        m_a,
        mu1: 290.0,
        ..PlantParams::default()
    }
}

/// The working (tray–frame) mode's natural frequency: the highest mode, rad/s.
pub fn working_mode_rad_s(params: &PlantParams) -> f64 {
    let modes = analysis::modes(params);
    modes.last().expect("three modes").frequency_hz * std::f64::consts::TAU
}

/// Steady-state tray amplitude under `P sin ωt`, m (the model's exact answer).
pub fn steady_tray_amplitude_m(params: &PlantParams, amplitude_n: f64, omega_rad_s: f64) -> f64 {
    analysis::complex_amplitudes(params, amplitude_n, omega_rad_s).expect("off resonance")[0].norm()
}

/// A plant stepped in-process.
#[derive(Debug, Clone)]
pub struct Rig(vibroplant_plant::Rig);

fn stepper(params: &PlantParams) -> Stepper {
    Stepper::new(params, DT_S, Integrator::Exact, None).expect("valid plant")
}

impl Rig {
    pub fn new(params: &PlantParams) -> Self {
        Self(vibroplant_plant::Rig::with_stepper(stepper(params)))
    }

    /// A `set` of the control plane: new discretization, same state.
    pub fn set_params(&mut self, params: &PlantParams) {
        self.0.retune(stepper(params));
    }

    /// Runs the current tick with `force_n`; returns its sample.
    pub fn tick(&mut self, force_n: f64) -> PlantState {
        let tick = self.0.step(force_n);
        PlantState {
            schema_version: SCHEMA_VERSION,
            tick: tick.tick,
            sim_time_s: tick.t_s,
            x_m: tick.x_m,
            v_m_s: tick.v_m_s,
            a_m_s2: tick.a_m_s2,
            force_applied_n: tick.force_n,
            ..PlantState::default()
        }
    }
}

/// One tick of a closed-loop run, as the tests look at it.
#[derive(Debug, Clone, Copy)]
pub struct Step {
    pub state: PlantState,
    pub report: Report,
}

/// Runs `controller` against `rig` for `ticks` ticks, lockstep style (the
/// force of tick k + 1 comes from the state of tick k); `each` sees every tick.
/// `change` is called before every tick to let the test change the plant.
pub fn close_loop(
    controller: &mut impl Controller,
    rig: &mut Rig,
    ticks: u64,
    mut change: impl FnMut(u64, &mut Rig),
    mut each: impl FnMut(&Step),
) {
    let mut force = controller.start(0);
    for k in 0..ticks {
        change(k, rig);
        let state = rig.tick(force);
        force = controller.update(&state);
        each(&Step {
            state,
            report: controller.report(),
        });
    }
}

/// The first time from which every `(t, value)` in `[from_s, to_s)` stays
/// within `tolerance` (relative) of `target`, measured from `from_s`; `None`
/// when the last value is outside.
pub fn settling_time_s(
    series: &[(f64, f64)],
    target: f64,
    tolerance: f64,
    from_s: f64,
    to_s: f64,
) -> Option<f64> {
    let window: Vec<_> = series
        .iter()
        .filter(|(t, _)| *t >= from_s && *t < to_s)
        .collect();
    let inside = |v: f64| (v / target - 1.0).abs() <= tolerance;
    if !window.last().is_some_and(|(_, v)| inside(*v)) {
        return None;
    }
    let last_out = window.iter().rposition(|(_, v)| !inside(*v));
    Some(match last_out {
        None => 0.0,
        Some(i) => window[i + 1].0 - from_s,
    })
}

/// The largest relative deviation from `target` in `[from_s, to_s)`.
pub fn worst_error(series: &[(f64, f64)], target: f64, from_s: f64, to_s: f64) -> f64 {
    series
        .iter()
        .filter(|(t, _)| *t >= from_s && *t < to_s)
        .map(|(_, v)| (v / target - 1.0).abs())
        .fold(0.0, f64::max)
}
