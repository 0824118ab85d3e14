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
        sample(&self.0.step(force_n))
    }
}

/// The sample of `tick`, as the server publishes it: the masses and the force.
fn sample(tick: &vibroplant_plant::Tick) -> PlantState {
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

/// One tick of a closed-loop run, as the tests look at it.
#[derive(Debug, Clone, Copy)]
pub struct Step {
    pub state: PlantState,
    pub report: Report,
}

/// A plant stepped in-process, driven by what a controller commands.
pub trait Simulated {
    /// Runs the current tick on `controller`'s command: `force_n`, the force it just
    /// returned, or (an electromagnet plant) its coil voltages.
    fn drive<C: Controller>(&mut self, controller: &C, force_n: f64) -> PlantState;
}

impl Simulated for Rig {
    fn drive<C: Controller>(&mut self, _: &C, force_n: f64) -> PlantState {
        self.tick(force_n)
    }
}

/// Runs `controller` against `rig` for `ticks` ticks, lockstep style (the
/// command of tick k + 1 comes from the state of tick k); `each` sees every tick.
/// `change` is called before every tick to let the test change the plant.
pub fn close_loop<R: Simulated>(
    controller: &mut impl Controller,
    rig: &mut R,
    ticks: u64,
    mut change: impl FnMut(u64, &mut R),
    mut each: impl FnMut(&Step),
) {
    let mut force = controller.start(0);
    for k in 0..ticks {
        change(k, rig);
        let state = rig.drive(&*controller, force);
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

/// The acceptance electromagnet plant (`vibroplant serve --set exciter.kind=electromagnet
/// --set plant.c2=1e6 --set plant.mu1=290 --set plant.mu_i3=500 --set
/// excitation.source=external`), with tray mass `m_a`.
pub fn electromagnet(m_a: f64) -> vibroplant_plant::PlantConfig {
    let mut config = vibroplant_plant::PlantConfig::default();
    config.exciter.kind = vibroplant_plant::ExciterKind::Electromagnet;
    config.plant.c2 = vibroplant_plant::exciter::DEFAULT_C2_N_M;
    config.plant.mu1 = 290.0;
    config.plant.mu_i3 = 500.0;
    config.plant.m_a = m_a;
    config.excitation.source = vibroplant_plant::Source::External;
    config.integration.dt_s = DT_S;
    config
}

/// An electromagnet plant stepped in-process, with the server's sample convention.
#[derive(Debug, Clone)]
pub struct CoilRig(vibroplant_plant::Rig);

impl CoilRig {
    pub fn new(config: &vibroplant_plant::PlantConfig) -> Self {
        Self(vibroplant_plant::Rig::new(config).expect("valid electromagnet plant"))
    }

    /// A `set` of the control plane: new discretization, same state.
    pub fn set_config(&mut self, config: &vibroplant_plant::PlantConfig) {
        self.0
            .retune(vibroplant_plant::Stepper::from_config(config).expect("valid plant"));
    }

    /// Runs the current tick with the coil voltages; returns its sample.
    pub fn tick(&mut self, voltage_v: [f64; 2]) -> PlantState {
        let tick = self.0.step_coil(voltage_v);
        assert!(!self.0.is_faulted(), "struck: {:?}", self.0.strike());
        let coil = tick.coil.expect("an electromagnet plant");
        PlantState {
            coil_voltage_v: coil.voltage_v,
            coil_current_a: coil.current_a,
            flux_linkage_wb: coil.flux_wb,
            gap_m: coil.gap_m,
            accel_sensor_v: tick.sensed.accel_v,
            coil_current_sensed_a: tick.sensed.current_a,
            ..sample(&tick)
        }
    }
}

impl Simulated for CoilRig {
    fn drive<C: Controller>(&mut self, controller: &C, _: f64) -> PlantState {
        self.tick(controller.voltages_v().expect("a voltage controller"))
    }
}

/// Amplitude at `omega` of `values[k]` sampled at `t0 + k·dt` over whole periods.
pub fn lock_in(values: &[f64], t0: f64, omega: f64) -> f64 {
    let (mut s, mut c) = (0.0, 0.0);
    for (k, v) in values.iter().enumerate() {
        let (sn, cs) = (omega * (t0 + k as f64 * DT_S)).sin_cos();
        s += v * sn;
        c += v * cs;
    }
    2.0 * s.hypot(c) / values.len() as f64
}

/// Independent reference of the resonance search: the steady state of the
/// electromagnet plant under the half-wave `U max(±sin 2πft, 0)` (held per tick at
/// the tick's start), reached from rest by a 0.3 s ramp and 1.2 s of running; over
/// the last 20 whole periods, the true tray acceleration's amplitude at f (no sensor)
/// per RMS true coil current (per group). Unit: (m/s²)/A.
pub fn accel_per_ampere(config: &vibroplant_plant::PlantConfig, u_v: f64, hz: f64) -> f64 {
    let mut rig = CoilRig::new(config);
    let omega = std::f64::consts::TAU * hz;
    let period_ticks = 1.0 / (hz * DT_S);
    let total = (1.5 / DT_S) as u64;
    let from = total - (20.0 * period_ticks).round() as u64;
    let (mut accel, mut square) = (Vec::new(), 0.0);
    for k in 0..total {
        let t = k as f64 * DT_S;
        let u = u_v * (t / 0.3).min(1.0);
        let s = (omega * t).sin();
        let state = rig.tick([u * s.max(0.0), u * (-s).max(0.0)]);
        if k >= from {
            accel.push(state.a_m_s2[0]);
            let i = state.coil_current_a;
            square += 0.5 * (i[0] * i[0] + i[1] * i[1]);
        }
    }
    let rms = (square / accel.len() as f64).sqrt();
    lock_in(&accel, from as f64 * DT_S, omega) / rms
}

/// The frequency of the largest [`accel_per_ampere`] in `band` at `u_v`: a 0.25 Hz
/// grid, then golden-section search to 0.005 Hz around its best point. Unit: Hz.
pub fn best_frequency_hz(
    config: &vibroplant_plant::PlantConfig,
    u_v: f64,
    band: (f64, f64),
) -> f64 {
    let grid: Vec<f64> = (0..)
        .map(|i| band.0 + 0.25 * i as f64)
        .take_while(|f| *f <= band.1 + 1e-9)
        .collect();
    let values: Vec<f64> = grid
        .iter()
        .map(|f| accel_per_ampere(config, u_v, *f))
        .collect();
    let best = (0..values.len())
        .max_by(|a, b| values[*a].total_cmp(&values[*b]))
        .unwrap();
    let (mut a, mut b) = (
        grid[best.saturating_sub(1)],
        grid[(best + 1).min(grid.len() - 1)],
    );
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (
        accel_per_ampere(config, u_v, c),
        accel_per_ampere(config, u_v, d),
    );
    while b - a > 0.005 {
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = accel_per_ampere(config, u_v, c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = accel_per_ampere(config, u_v, d);
        }
    }
    0.5 * (a + b)
}
