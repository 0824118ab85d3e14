//! `vibroplant simulate`: an offline fixed-step run from rest (Figs. 8, 9), driven by
//! the configured excitation, an identification stimulus, or a recording's force.

mod replay;
mod stimulus;

use clap::Args;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;
use vibroplant_plant::Integrator;
use vibroplant_plant::analysis::FREE_ARMATURE_WARNING;
use vibroplant_plant::simulate::{self, NoForce, Replay};
use vibroplant_server::config::Source;
use vibroplant_server::{plot, serve};

use super::{CmdResult, PlantArgs, json_out};
use stimulus::StimulusArgs;

#[derive(Args, Debug)]
pub struct SimulateArgs {
    #[command(flatten)]
    plant: PlantArgs,
    /// Excitation of the paper's Table: nominal (480 N, 314 rad/s), a, b, c, d.
    #[arg(long, value_parser = ["nominal", "a", "b", "c", "d"])]
    case: Option<String>,
    /// Simulated time, s.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 1.6,
        allow_negative_numbers = true
    )]
    duration: f64,
    /// Override integration.integrator: exact (ZOH matrix exponential) or rk4.
    #[arg(long)]
    integrator: Option<Integrator>,
    /// Write every tick as CSV (tick,t_s,x1_m,...,force_n).
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Plot the displacements (SVG).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    /// Print the run's summary as JSON (pinned keys).
    #[arg(long)]
    json: bool,
    /// Replay the `force_n` column of a recording (or simulate CSV) by tick — an
    /// electromagnet plant's `u_a_v,u_b_v` coil voltages — checking every row against
    /// it. `FILE.csv.meta.toml` beside it supplies the configuration and the changes it
    /// was made with. Alias: --input-from.
    #[arg(long, value_name = "FILE.csv", visible_alias = "input-from")]
    force_from: Option<PathBuf>,
    /// With --force-from and no FILE.csv.meta.toml: replay on the default (or --set)
    /// configuration anyway.
    #[arg(long, requires = "force_from")]
    assume_defaults: bool,
    #[command(flatten)]
    stimulus: StimulusArgs,
}

/// Steps the plant for `--duration` (or the recording's ticks); writes the CSV, the SVG
/// and the summary asked for.
pub fn run(a: SimulateArgs) -> CmdResult {
    let mut changes = Vec::new();
    let mut config = match (&a.force_from, &a.plant.config) {
        (Some(rec), None) => {
            // A recording carries its configuration, and its changes, beside it.
            let meta = serve::meta_path(rec);
            if meta.exists() {
                let (config, recorded) = replay::load_meta(&meta, &a.plant.sets)?;
                changes = recorded;
                config
            } else if a.assume_defaults {
                a.plant.load()?
            } else {
                return Err(format!(
                    "--force-from {}: {} is missing, so the run's plant, excitation and changes are unknown; \
                     replaying on the defaults would not be the recorded run. Give --config FILE, or --assume-defaults",
                    rec.display(),
                    meta.display()
                ));
            }
        }
        _ => a.plant.load()?,
    };
    if let Some(case) = &a.case {
        let (p, w) = simulate::case(case).expect("clap restricts --case");
        config.excitation.amplitude_n = p;
        config.excitation.omega_rad_s = w;
    }
    if let Some(i) = a.integrator {
        config.integration.integrator = i;
    }
    let dt = config.integration.dt_s;
    let mut replay = match &a.force_from {
        Some(path) => {
            let replay = Replay::read(path)?;
            if let Some(line) = replay.cut_line {
                eprintln!(
                    "vibroplant: warning: {}: line {line} is cut off (the recording was interrupted); replaying the {} complete rows before it",
                    path.display(),
                    line - 2
                );
            }
            Some(replay)
        }
        None => None,
    };
    if !(a.duration.is_finite() && a.duration >= 0.0) {
        return Err(format!(
            "--duration {} is invalid: must be finite and >= 0 (s)",
            a.duration
        ));
    }
    let ticks = match &replay {
        Some(r) => r.steps(),
        None => simulate::run_ticks(a.duration, dt)?,
    };
    let physics_changes = replay::physics_changes(&config, &changes)?;
    let mut forces: Box<dyn simulate::ForceSource> = match replay.take() {
        // The internal source is regenerated exactly (and checked against the
        // recording); only external force is replayed.
        Some(_) if config.excitation.source == Source::Sum => {
            return Err("excitation.source = sum: a recording holds the total force only, so replay cannot separate the internal part; record with source internal or external".into());
        }
        Some(r) => Box::new(r.replay_force(config.excitation.source == Source::External)),
        None => match a
            .stimulus
            .stimulus(config.excitation.amplitude_n, a.duration)?
        {
            Some(stimulus) => {
                if config.excitation.source == Source::Internal {
                    config.excitation.source = Source::External;
                }
                Box::new(vibroplant_plant::StimulusForce { stimulus, dt_s: dt })
            }
            None => Box::new(NoForce),
        },
    };
    let mut writer = match &a.csv {
        Some(path) => {
            let f = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
            let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
            let header = vibroplant_plant::rig::csv_header(config.exciter.is_electromagnet());
            writeln!(w, "{header}").map_err(|e| e.to_string())?;
            Some(w)
        }
        None => None,
    };
    let history = if a.plot.is_some() { 20_000 } else { 0 };
    let started = Instant::now();
    let run = simulate::run_with_changes(
        &config.physics(),
        &physics_changes,
        ticks,
        forces.as_mut(),
        writer.as_mut().map(|w| w as &mut dyn Write),
        history,
    )
    .map_err(|e| e.to_string())?;
    if let Some(mut w) = writer {
        w.flush().map_err(|e| e.to_string())?;
    }
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(path) = &a.plot {
        let t: Vec<f64> = run.history.iter().map(|h| h.0).collect();
        let x: Vec<[f64; 3]> = run.history.iter().map(|h| h.1).collect();
        let mut title = format!(
            "P = {} N, omega = {} rad/s, {} integrator",
            config.excitation.amplitude_n,
            config.excitation.omega_rad_s,
            config.integration.integrator
        );
        // Name what differs from the paper's plant, so a figure says what it shows.
        if !a.plant.sets.is_empty() {
            title += &format!("; {}", a.plant.sets.join(", "));
        }
        if let Some(file) = &a.plant.config {
            title += &format!("; --config {}", file.display());
        }
        if let Some(kind) = &a.stimulus.stimulus {
            title += &format!("; --stimulus {kind}");
        }
        plot::panels_svg(path, &title, &t, &x, None, None).map_err(|e| e.to_string())?;
    }
    if config.plant.armature_is_free() && config.excitation.source != Source::External {
        eprintln!(
            "warning: {FREE_ARMATURE_WARNING} (here {} m/s)",
            vibroplant_plant::params::number_with(
                simulate::armature_drift_m_s(&config.physics()),
                4
            )
        );
    }
    if a.json {
        #[derive(serde::Serialize)]
        struct Out {
            steps: u64,
            dt_s: f64,
            integrator: String,
            wall_s: f64,
            steps_per_s: f64,
            peak_abs_x_m: [f64; 3],
            peak_abs_x_last_0_1_s_m: [f64; 3],
        }
        return json_out(&Out {
            steps: run.steps,
            dt_s: dt,
            integrator: config.integration.integrator.to_string(),
            wall_s,
            steps_per_s: run.steps as f64 / wall_s,
            peak_abs_x_m: run.peak_m.0,
            peak_abs_x_last_0_1_s_m: run.peak_last_0_1_s_m.0,
        });
    }
    if a.csv.is_none() || a.plot.is_some() {
        let p = run.peak_last_0_1_s_m.0;
        eprintln!(
            "{} steps in {wall_s:.3} s ({:.1} M steps/s); peak |x| over the last 0.1 s: tray {:.4} mm, frame {:.4} mm, armature {:.4} mm",
            run.steps,
            run.steps as f64 / wall_s / 1e6,
            p[0] * 1e3,
            p[1] * 1e3,
            p[2] * 1e3
        );
    }
    Ok(())
}
