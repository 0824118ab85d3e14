//! `vibroplant conveying`: the product's mean conveying speed, throw number and regime
//! on a tray that moves exactly `x1 = A sin(2πF t)` (docs/conveying.md).

use clap::Args;
use std::path::PathBuf;
use vibroplant_plant::conveying::{ConveyingConfig, ConveyingPoint, KinematicRun};

use super::{CmdResult, json_out};

#[derive(Args, Debug)]
pub struct ConveyingArgs {
    /// The tray's amplitude along the masses' line, mm.
    #[arg(long, value_name = "MM", allow_negative_numbers = true)]
    amplitude_mm: f64,
    /// The drive frequency, Hz.
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    hz: f64,
    /// TOML configuration file (its `[conveying]` and `[integration]` sections are used).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override one key, e.g. --set conveying.friction=0.3.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Drive periods run before the mean is taken.
    #[arg(long, value_name = "N", default_value_t = 100)]
    settle_periods: u64,
    /// Drive periods the mean speed is taken over.
    #[arg(long, value_name = "N", default_value_t = 200)]
    periods: u64,
    /// Print JSON (pinned keys) instead of the summary.
    #[arg(long)]
    json: bool,
}

/// The most ticks one run takes (a few seconds of work).
const MAX_TICKS: u64 = 1_000_000_000;

/// Runs the particle on the kinematic tray and prints the point.
pub fn run(a: ConveyingArgs) -> CmdResult {
    let (origin, text) = match &a.config {
        Some(p) => (
            p.display().to_string(),
            std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?,
        ),
        None => ("--set".to_owned(), String::new()),
    };
    let (plant, conveying) = ConveyingConfig::with_plant_from_toml(&origin, &text, &a.sets)
        .map_err(|e| e.to_string())?;
    let amplitude_mm = a.amplitude_mm;
    if !(amplitude_mm.is_finite() && (0.0..=1000.0).contains(&amplitude_mm)) {
        return Err(format!(
            "--amplitude-mm {amplitude_mm} is invalid: must be finite and >= 0 and <= 1000 (mm)"
        ));
    }
    if !(a.hz.is_finite() && a.hz > 0.0 && a.hz <= 1e4) {
        return Err(format!(
            "--hz {} is invalid: must be finite and > 0 and <= 10000 (Hz)",
            a.hz
        ));
    }
    if a.periods == 0 {
        return Err("--periods 0 is invalid: must be at least 1 (drive periods)".into());
    }
    let run = KinematicRun {
        amplitude_m: amplitude_mm * 1e-3,
        frequency_hz: a.hz,
        dt_s: plant.integration.dt_s,
        settle_periods: a.settle_periods,
        periods: a.periods,
    };
    let ticks = a
        .settle_periods
        .checked_add(a.periods)
        .and_then(|p| p.checked_mul(run.ticks_per_period()));
    if ticks.is_none_or(|t| t > MAX_TICKS) {
        return Err(format!(
            "--settle-periods {} --periods {} is invalid: at {} ticks a period the run must stay within {MAX_TICKS} ticks",
            a.settle_periods,
            a.periods,
            run.ticks_per_period()
        ));
    }
    let point = run.run(&conveying);
    if a.json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            points: &'a [ConveyingPoint],
        }
        return json_out(&Out { points: &[point] });
    }
    println!(
        "tray {} mm at {} Hz, β = {}°, α = {}°, μ = {}, landing {}",
        amplitude_mm,
        a.hz,
        conveying.throw_angle_deg,
        conveying.incline_deg,
        conveying.friction,
        conveying.landing.name()
    );
    println!(
        "throw number {:.4}: {}; mean speed {:.3} mm/s over {} periods (after {}); in flight {:.1} %, sliding {:.1} %",
        point.throw_number,
        point.regime.name(),
        point.mean_speed_m_s * 1e3,
        a.periods,
        a.settle_periods,
        100.0 * point.flight_fraction,
        100.0 * point.slide_fraction
    );
    Ok(())
}
