//! Offline simulation (`vibroplant simulate`): the paper's runs (cases a–d),
//! CSV output and replay of recorded forces by tick.

use crate::config::PlantConfig;
use crate::rig::{Rig, Tick};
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

/// Per-mass peak |x| over a window, m.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Peaks(pub [f64; 3]);

impl Peaks {
    fn update(&mut self, x_m: &[f64; 3]) {
        for (peak, x) in self.0.iter_mut().zip(x_m) {
            *peak = peak.max(x.abs());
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

/// Why a run stopped before its last tick.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Config(#[from] crate::params::RangeError),
    #[error("writing a row: {0}")]
    Write(#[from] io::Error),
    #[error(
        "tick {tick}: the step would leave the finite range (|x| or |v| overflows); nothing after tick {tick} was written"
    )]
    NonFinite { tick: u64 },
}

/// Runs `ticks` steps from rest. Rows go to `rows` (tick 0 … ticks) when given;
/// row k is the [`Tick`] of tick k, the last row the state after the last step
/// with the force the next step would apply.
pub fn run(
    config: &PlantConfig,
    ticks: u64,
    forces: &mut dyn ForceSource,
    mut rows: Option<&mut dyn Write>,
    history_points: usize,
) -> Result<Run, RunError> {
    let dt = config.integration.dt_s;
    let mut rig = Rig::new(config)?;
    let mut run = Run::default();
    let last_window_from = ticks.saturating_sub((0.1 / dt).round() as u64);
    let every = (ticks / history_points.max(1) as u64).max(1);
    let record = |run: &mut Run, tick: u64, x_m: &[f64; 3]| {
        run.peak_m.update(x_m);
        if tick >= last_window_from {
            run.peak_last_0_1_s_m.update(x_m);
        }
        if history_points > 0 && tick.is_multiple_of(every) {
            run.history.push((tick as f64 * dt, *x_m));
        }
    };
    let at_rest = rig.hold();
    record(&mut run, at_rest.tick, &at_rest.x_m);
    for _ in 0..ticks {
        let Some(external) = forces.force(rig.tick()) else {
            break;
        };
        let row: Tick = rig.step(external);
        if rig.is_faulted() {
            return Err(RunError::NonFinite { tick: rig.tick() });
        }
        if let Some(out) = rows.as_deref_mut() {
            row.write_csv(out, None)?;
        }
        run.steps += 1;
        let x = rig.state().x();
        record(&mut run, rig.tick(), &[x[0], x[1], x[2]]);
    }
    if let Some(out) = rows {
        let external = forces.force(rig.tick()).unwrap_or(0.0);
        rig.peek(external).write_csv(out, None)?;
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
pub fn armature_drift_m_s(config: &PlantConfig) -> f64 {
    config.excitation.amplitude_n / (config.plant.m_p * config.excitation.omega_rad_s)
}
