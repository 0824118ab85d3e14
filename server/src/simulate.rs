//! Offline simulation (`vibroplant simulate`): the paper's runs (cases a–d),
//! CSV output and replay of recorded forces by tick.

use crate::config::Config;
use crate::model::PlantState;
use crate::stepper::Stepper;
use std::io::{self, BufRead, Write};
use std::path::Path;

/// The paper's Table: excitation cases (P, ω).
pub fn case(name: &str) -> Option<(f64, f64)> {
    match name {
        "nominal" => Some((480.0, 314.0)),
        "a" => Some((240.0, 314.0)),
        "b" => Some((720.0, 314.0)),
        "c" => Some((480.0, 157.0)),
        "d" => Some((480.0, 628.0)),
        _ => None,
    }
}

/// The CSV header of `simulate --csv` (the recording adds `flags`).
pub const CSV_HEADER: &str = "tick,t_s,x1_m,x2_m,x3_m,v1_m_s,v2_m_s,v3_m_s,force_n";

/// One row per tick: the state at tick k and the force applied from t_k.
pub fn write_row(
    out: &mut (impl Write + ?Sized),
    state: &PlantState,
    dt_s: f64,
    force_n: f64,
) -> io::Result<()> {
    let z = &state.z;
    writeln!(
        out,
        "{},{},{},{},{},{},{},{},{}",
        state.tick,
        state.tick as f64 * dt_s,
        z[0],
        z[1],
        z[2],
        z[3],
        z[4],
        z[5],
        force_n
    )
}

/// Per-mass peak |x| over a window, m.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Peaks(pub [f64; 3]);

impl Peaks {
    fn update(&mut self, state: &PlantState) {
        for i in 0..3 {
            self.0[i] = self.0[i].max(state.z[i].abs());
        }
    }
}

/// What a run produced, besides its rows.
#[derive(Debug, Clone, Default)]
pub struct Run {
    pub steps: u64,
    pub peak_m: Peaks,
    pub peak_last_0_1_s_m: Peaks,
    /// Decimated time history for plots: (t, x).
    pub history: Vec<(f64, [f64; 3])>,
}

/// The external force of each tick, by tick index.
pub trait ForceSource {
    /// Force held over [t_k, t_{k+1}), N; `None` ends the run early.
    fn force(&mut self, tick: u64) -> Option<f64>;
}

/// No external force.
#[derive(Debug)]
pub struct NoForce;

impl ForceSource for NoForce {
    fn force(&mut self, _tick: u64) -> Option<f64> {
        Some(0.0)
    }
}

/// Runs `ticks` steps from rest. Rows go to `rows` (tick 0 … ticks) when given.
pub fn run(
    config: &Config,
    ticks: u64,
    forces: &mut dyn ForceSource,
    mut rows: Option<&mut dyn Write>,
    history_points: usize,
) -> Result<Run, Box<dyn std::error::Error>> {
    let dt = config.integration.dt_s;
    let mut stepper = Stepper::new(
        &config.plant,
        dt,
        config.integration.integrator,
        config.excitation.sine(),
    )?;
    let mut state = PlantState::default();
    let mut run = Run::default();
    let last_window_from = ticks.saturating_sub((0.1 / dt).round() as u64);
    let every = (ticks / history_points.max(1) as u64).max(1);
    let record = |run: &mut Run, state: &PlantState| {
        run.peak_m.update(state);
        if state.tick >= last_window_from {
            run.peak_last_0_1_s_m.update(state);
        }
        if history_points > 0 && state.tick.is_multiple_of(every) {
            run.history
                .push((state.tick as f64 * dt, [state.z[0], state.z[1], state.z[2]]));
        }
    };
    record(&mut run, &state);
    for _ in 0..ticks {
        let Some(external) = forces.force(state.tick) else {
            break;
        };
        let before = state;
        let applied = stepper.step(&mut state, external);
        if let Some(out) = rows.as_deref_mut() {
            write_row(out, &before, dt, applied)?;
        }
        run.steps += 1;
        record(&mut run, &state);
    }
    if let Some(out) = rows {
        // The last row's force is the one the next step would apply.
        let external = forces.force(state.tick).unwrap_or(0.0);
        let last = stepper.internal_force_n(state.tick) + external;
        write_row(out, &state, dt, last)?;
    }
    Ok(run)
}

/// Forces replayed from a CSV with a `force_n` column (a `simulate --csv` or a
/// `serve --record` file), by tick.
#[derive(Debug)]
pub struct Replay {
    forces: Vec<f64>,
}

impl Replay {
    pub fn read(path: &Path) -> Result<Self, String> {
        let f = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut lines = io::BufReader::new(f).lines();
        let header = lines
            .next()
            .ok_or_else(|| format!("{}: empty file", path.display()))?
            .map_err(|e| e.to_string())?;
        let cols: Vec<&str> = header.split(',').collect();
        let (Some(tick_col), Some(force_col)) = (
            cols.iter().position(|c| *c == "tick"),
            cols.iter().position(|c| *c == "force_n"),
        ) else {
            return Err(format!(
                "{}: header needs `tick` and `force_n` columns",
                path.display()
            ));
        };
        let mut forces = Vec::new();
        for (n, line) in lines.enumerate() {
            let line = line.map_err(|e| e.to_string())?;
            let fields: Vec<&str> = line.split(',').collect();
            let bad = |what: &str| format!("{}: line {}: {what}", path.display(), n + 2);
            let tick: u64 = fields
                .get(tick_col)
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| bad("bad tick"))?;
            if tick != forces.len() as u64 {
                return Err(bad(&format!(
                    "tick {tick} out of sequence (expected {})",
                    forces.len()
                )));
            }
            let force: f64 = fields
                .get(force_col)
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| bad("bad force_n"))?;
            forces.push(force);
        }
        Ok(Self { forces })
    }

    /// Ticks with a force that can be stepped over (the last row has none after it).
    pub fn steps(&self) -> u64 {
        self.forces.len().saturating_sub(1) as u64
    }
}

impl ForceSource for Replay {
    fn force(&mut self, tick: u64) -> Option<f64> {
        self.forces.get(tick as usize).copied()
    }
}

/// The free-armature drift velocity `P/(m_p ω)` for sine forcing from rest, m/s.
pub fn armature_drift_m_s(config: &Config) -> f64 {
    config.excitation.amplitude_n / (config.plant.m_p * config.excitation.omega_rad_s)
}
