//! Offline simulation (`vibroplant simulate`): the paper's runs (cases a–d),
//! CSV output and replay of recorded forces by tick.

use crate::config::PlantConfig;
use crate::rig::{Rig, Tick};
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

    /// Coil voltages (groups A, B) held over [t_k, t_{k+1}) for an electromagnet
    /// plant, V; `None` ends the run early. By default none (zeros), for as long as
    /// [`ForceSource::force`] goes on.
    fn voltage(&mut self, tick: u64) -> Option<[f64; 2]> {
        self.force(tick).map(|_| [0.0; 2])
    }

    /// Checks a produced row against what the source expects (a replay: the recorded
    /// row of the same tick); an `Err` names what differs and ends the run.
    fn verify(&mut self, _row: &Tick) -> Result<(), String> {
        Ok(())
    }
}

/// A parameter change at a tick boundary (a `--schedule` entry or a control-plane
/// `set` of the recorded run), applied before that tick is stepped.
#[derive(Debug, Clone, PartialEq)]
pub struct Change {
    pub tick: u64,
    /// The whole physics configuration from `tick` on.
    pub config: PlantConfig,
    /// What changed, for messages (`plant.m_a=70`).
    pub text: String,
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
    #[error(
        "the replay diverges from the recording at tick {tick}: {detail}; rows before tick {tick} are bit-identical. \
         The recording's .meta.toml does not hold everything that changed the run (a config edited by hand, or a change it could not record)"
    )]
    Diverged { tick: u64, detail: String },
}

/// Runs `ticks` steps from rest. Rows go to `rows` (tick 0 … ticks) when given;
/// row k is the [`Tick`] of tick k, the last row the state after the last step
/// with the force the next step would apply.
pub fn run(
    config: &PlantConfig,
    ticks: u64,
    forces: &mut dyn ForceSource,
    rows: Option<&mut dyn Write>,
    history_points: usize,
) -> Result<Run, RunError> {
    run_with_changes(config, &[], ticks, forces, rows, history_points)
}

/// [`run`] with parameter `changes` (in tick order) applied before their ticks, as
/// the server applies a schedule or a control-plane `set`.
pub fn run_with_changes(
    config: &PlantConfig,
    changes: &[Change],
    ticks: u64,
    forces: &mut dyn ForceSource,
    mut rows: Option<&mut dyn Write>,
    history_points: usize,
) -> Result<Run, RunError> {
    let dt = config.integration.dt_s;
    let mut rig = Rig::new(config)?;
    let mut pending = changes.iter().peekable();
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
        while let Some(change) = pending.next_if(|c| c.tick <= rig.tick()) {
            rig.retune(Stepper::from_config(&change.config)?);
        }
        let row: Tick = if rig.is_electromagnet() {
            let Some(voltage) = forces.voltage(rig.tick()) else {
                break;
            };
            rig.step_coil(voltage)
        } else {
            let Some(external) = forces.force(rig.tick()) else {
                break;
            };
            rig.step(external)
        };
        if rig.is_faulted() {
            return Err(RunError::NonFinite { tick: rig.tick() });
        }
        forces.verify(&row).map_err(|detail| RunError::Diverged {
            tick: row.tick,
            detail,
        })?;
        if let Some(out) = rows.as_deref_mut() {
            row.write_csv(out, None)?;
        }
        run.steps += 1;
        let x = rig.state().x();
        record(&mut run, rig.tick(), &[x[0], x[1], x[2]]);
    }
    while let Some(change) = pending.next_if(|c| c.tick <= rig.tick()) {
        rig.retune(Stepper::from_config(&change.config)?);
    }
    let last = if rig.is_electromagnet() {
        let voltage = forces.voltage(rig.tick()).unwrap_or([0.0; 2]);
        rig.peek_coil(voltage)
    } else {
        let external = forces.force(rig.tick()).unwrap_or(0.0);
        rig.peek(external)
    };
    forces.verify(&last).map_err(|detail| RunError::Diverged {
        tick: last.tick,
        detail,
    })?;
    if let Some(out) = rows {
        last.write_csv(out, None)?;
    }
    Ok(run)
}

/// Forces replayed from a CSV with a `force_n` column (a `simulate --csv` or a
/// `serve --record` file), by tick.
#[derive(Debug)]
pub struct Replay {
    forces: Vec<f64>,
    /// The `u_a_v,u_b_v` columns of an electromagnet plant's recording.
    voltages: Vec<[f64; 2]>,
    /// The recorded state and force of each row, as bits, to check the replay against.
    recorded: Vec<[u64; 7]>,
    /// Whether `force_n` is replayed as the external force (`excitation.source =
    /// external`); otherwise the built-in source is regenerated and only checked.
    replays_force: bool,
    /// The line number of a last line without its newline (a recording cut by a
    /// killed process): left out, the replay ends at the last complete row.
    pub cut_line: Option<usize>,
}

impl Replay {
    /// Reads the file. Every complete line must be a row with the next tick; a damaged
    /// one is refused with its line number. Only the very last line may be cut off
    /// (no newline): it is left out and named in [`Replay::cut_line`].
    pub fn read(path: &Path) -> Result<Self, String> {
        let f = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut reader = io::BufReader::new(f);
        let mut line = String::new();
        let mut read_line = |line: &mut String| {
            line.clear();
            reader
                .read_line(line)
                .map_err(|e| format!("{}: {e}", path.display()))
        };
        if read_line(&mut line)? == 0 {
            return Err(format!("{}: empty file", path.display()));
        }
        let header = line.trim_end().to_owned();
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
        let voltage_cols = cols
            .iter()
            .position(|c| *c == "u_a_v")
            .zip(cols.iter().position(|c| *c == "u_b_v"));
        let mut voltages = Vec::new();
        let state_cols: Option<Vec<usize>> = ["x1_m", "x2_m", "x3_m", "v1_m_s", "v2_m_s", "v3_m_s"]
            .iter()
            .map(|name| cols.iter().position(|c| c == name))
            .collect();
        let mut recorded = Vec::new();
        let mut forces = Vec::new();
        let mut number = 1;
        loop {
            if read_line(&mut line)? == 0 {
                return Ok(Self {
                    forces,
                    voltages,
                    recorded,
                    replays_force: true,
                    cut_line: None,
                });
            }
            number += 1;
            if !line.ends_with('\n') {
                return Ok(Self {
                    forces,
                    voltages,
                    recorded,
                    replays_force: true,
                    cut_line: Some(number),
                });
            }
            let fields: Vec<&str> = line.trim_end().split(',').collect();
            let bad = |what: &str| format!("{}: line {number}: {what}", path.display());
            if fields.len() != cols.len() {
                return Err(bad(&format!(
                    "{} fields, the header has {}",
                    fields.len(),
                    cols.len()
                )));
            }
            let tick: u64 = fields[tick_col].parse().map_err(|_| bad("bad tick"))?;
            if tick == 0 && !forces.is_empty() {
                return Err(bad(
                    "the tick column restarts at 0 (the run was reset): only the rows before this line replay; cut the file there",
                ));
            }
            if tick != forces.len() as u64 {
                return Err(bad(&format!(
                    "tick {tick} out of sequence (expected {})",
                    forces.len()
                )));
            }
            let force: f64 = fields[force_col].parse().map_err(|_| bad("bad force_n"))?;
            if let Some((a, b)) = voltage_cols {
                let volts = |c: usize| {
                    fields[c]
                        .parse::<f64>()
                        .map_err(|_| bad(&format!("bad {}", cols[c])))
                };
                voltages.push([volts(a)?, volts(b)?]);
            }
            if let Some(state_cols) = &state_cols {
                let mut row = [force.to_bits(); 7];
                for (bits, &c) in row.iter_mut().zip(state_cols) {
                    let v: f64 = fields[c]
                        .parse()
                        .map_err(|_| bad(&format!("bad {}", cols[c])))?;
                    *bits = v.to_bits();
                }
                recorded.push(row);
            }
            forces.push(force);
        }
    }

    /// `force_n` is the external force (true, the default) or only checked against the
    /// regenerated built-in source (false: `excitation.source = internal`).
    pub fn replay_force(mut self, replays_force: bool) -> Self {
        self.replays_force = replays_force;
        self
    }

    /// Ticks with a force that can be stepped over (the last row has none after it).
    pub fn steps(&self) -> u64 {
        self.forces.len().saturating_sub(1) as u64
    }
}

impl ForceSource for Replay {
    fn force(&mut self, tick: u64) -> Option<f64> {
        let force = self.forces.get(tick as usize).copied()?;
        Some(if self.replays_force { force } else { 0.0 })
    }

    /// The recorded coil voltages (an electromagnet recording of `excitation.source =
    /// external`), or zeros when the built-in supply is regenerated.
    fn voltage(&mut self, tick: u64) -> Option<[f64; 2]> {
        let volts = self.voltages.get(tick as usize).copied();
        self.force(tick)?;
        Some(if self.replays_force {
            volts.unwrap_or([0.0; 2])
        } else {
            [0.0; 2]
        })
    }

    /// Every replayed row must equal the recorded row of its tick, bit for bit.
    fn verify(&mut self, row: &Tick) -> Result<(), String> {
        let Some(recorded) = self.recorded.get(row.tick as usize) else {
            return Ok(());
        };
        let ours = [
            row.x_m[0],
            row.x_m[1],
            row.x_m[2],
            row.v_m_s[0],
            row.v_m_s[1],
            row.v_m_s[2],
        ];
        const NAMES: [&str; 6] = ["x1_m", "x2_m", "x3_m", "v1_m_s", "v2_m_s", "v3_m_s"];
        for ((name, ours), &theirs) in NAMES.iter().zip(ours).zip(recorded) {
            if ours.to_bits() != theirs {
                let theirs = f64::from_bits(theirs);
                return Err(format!("{name} = {ours} replayed, {theirs} recorded"));
            }
        }
        let theirs = f64::from_bits(recorded[6]);
        if row.force_n.to_bits() != recorded[6] {
            return Err(format!(
                "force_n = {} replayed, {theirs} recorded",
                row.force_n
            ));
        }
        Ok(())
    }
}

/// The free-armature drift velocity `P/(m_p ω)` for sine forcing from rest, m/s;
/// 0 when the sine is zero (`P = 0` or `ω = 0`: no force, no drift).
pub fn armature_drift_m_s(config: &PlantConfig) -> f64 {
    let e = &config.excitation;
    if e.amplitude_n == 0.0 || e.omega_rad_s == 0.0 {
        return 0.0;
    }
    e.amplitude_n / (config.plant.m_p * e.omega_rad_s)
}

/// The most ticks an offline run takes: 1e12, days of work at ten million steps per
/// second, and far inside `u64` (and exact as an `f64`).
pub const MAX_TICKS: u64 = 1_000_000_000_000;

/// The ticks of an offline run of `duration_s` at the step `dt_s` (`simulate
/// --duration`): `duration_s` finite, >= 0 and at most [`MAX_TICKS`] steps.
pub fn run_ticks(duration_s: f64, dt_s: f64) -> Result<u64, String> {
    let ticks = (duration_s / dt_s).round();
    if duration_s.is_finite() && duration_s >= 0.0 && ticks <= MAX_TICKS as f64 {
        return Ok(ticks as u64);
    }
    Err(format!(
        "--duration {} is invalid: must be finite and >= 0 and <= {} (s: at most {} ticks of integration.dt_s = {} s)",
        crate::params::number(duration_s),
        crate::params::number(MAX_TICKS as f64 * dt_s),
        crate::params::number(MAX_TICKS as f64),
        crate::params::number(dt_s),
    ))
}
