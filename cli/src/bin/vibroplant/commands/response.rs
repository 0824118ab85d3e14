//! `vibroplant response`: steady-state amplitudes and phases, eq. (9)–(11), the AFC
//! (Fig. 6), and with `--from-sim chirp` the same estimated from a simulated run.

use clap::Args;
use std::path::PathBuf;
use vibroplant_plant::analysis;
use vibroplant_plant::{EstimatedPoint, Stimulus, Sweep};
use vibroplant_server::config::Config;
use vibroplant_server::plot;

use super::stability::warn_free_armature;
use super::{CmdResult, PlantArgs, json_out};

#[derive(Args, Debug)]
pub struct ResponseArgs {
    #[command(flatten)]
    plant: PlantArgs,
    /// A forcing frequency, rad/s (repeatable; one point each, in order).
    #[arg(long = "omega", value_name = "RAD_S", allow_negative_numbers = true)]
    omegas: Vec<f64>,
    /// AFC sweep: first frequency, Hz (with --to-hz and --points).
    #[arg(long, value_name = "HZ", requires_all = ["to_hz", "points"], allow_negative_numbers = true)]
    from_hz: Option<f64>,
    /// AFC sweep: last frequency, Hz.
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    to_hz: Option<f64>,
    /// AFC sweep: number of frequencies.
    #[arg(long, value_name = "N")]
    points: Option<usize>,
    /// Print JSON (pinned keys) instead of the table.
    #[arg(long, conflicts_with = "csv")]
    json: bool,
    /// Write the points as CSV.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Plot the AFC (SVG).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    /// Also estimate the response from a simulated stimulus run (a log chirp from 0.8×
    /// the lowest to 1.2× the highest frequency asked, at excitation.amplitude_n, from
    /// rest, then 4 s of ring-down) and print it beside the analytic one with the error.
    #[arg(long, value_name = "KIND", value_parser = ["chirp"])]
    from_sim: Option<String>,
    /// With --from-sim: the chirp's duration, s.
    #[arg(long, value_name = "S", default_value_t = 10.0, requires = "from_sim")]
    sim_duration: f64,
}

/// The analytic response at each `--omega` and over the `--from-hz` sweep (else at the
/// configured ω): a table, JSON, CSV or an SVG.
pub fn run(a: ResponseArgs) -> CmdResult {
    let config = a.plant.load()?;
    let amp = config.excitation.amplitude_n;
    let mut points = Vec::new();
    for &w in &a.omegas {
        if !(w.is_finite() && w >= 0.0) {
            return Err(format!(
                "--omega {w} is invalid: must be finite and >= 0 (rad/s)"
            ));
        }
        points.push(analysis::steady_state(&config.plant, amp, w).map_err(|e| e.to_string())?);
    }
    if let (Some(from), Some(to), Some(n)) = (a.from_hz, a.to_hz, a.points) {
        if !(from.is_finite() && to.is_finite() && from >= 0.0 && to > from && n >= 2) {
            return Err(format!(
                "--from-hz {from} --to-hz {to} --points {n} is invalid: must be 0 <= from < to, finite, and at least 2 points"
            ));
        }
        if !(from.is_finite() && to.is_finite() && from >= 0.0 && to > from) || n < 2 {
            return Err(format!(
                "--from-hz {from} --to-hz {to} --points {n} is invalid: need 0 <= from-hz < to-hz and points >= 2"
            ));
        }
        points.extend(analysis::afc(&config.plant, amp, from, to, n));
    }
    if points.is_empty() {
        points.push(
            analysis::steady_state(&config.plant, amp, config.excitation.omega_rad_s)
                .map_err(|e| e.to_string())?,
        );
    }
    let natural = analysis::natural_frequencies_hz(&config.plant);
    if let Some(path) = &a.plot {
        let f: Vec<f64> = points.iter().map(|p| p.frequency_hz).collect();
        let x: Vec<[f64; 3]> = points.iter().map(|p| p.amplitude_m).collect();
        let forced = config.excitation.omega_rad_s / (2.0 * std::f64::consts::PI);
        plot::afc_svg(path, &f, &x, &natural, Some(forced)).map_err(|e| e.to_string())?;
    }
    if let Some(path) = &a.csv {
        let mut out =
            String::from("omega_rad_s,frequency_hz,A1_m,A2_m,A3_m,phi1_rad,phi2_rad,phi3_rad\n");
        for p in &points {
            let [a1, a2, a3] = p.amplitude_m;
            let [f1, f2, f3] = p.phase_rad;
            out += &format!(
                "{},{},{a1},{a2},{a3},{f1},{f2},{f3}\n",
                p.omega_rad_s, p.frequency_hz
            );
        }
        std::fs::write(path, out).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    warn_free_armature(&config);
    let from_sim = match &a.from_sim {
        Some(_) => Some(response_from_sim(&config, &points, a.sim_duration)?),
        None => None,
    };
    if a.json {
        #[derive(serde::Serialize)]
        struct FromSim<'a> {
            stimulus: &'a str,
            points: &'a [EstimatedPoint],
        }
        #[derive(serde::Serialize)]
        struct Out<'a> {
            natural_frequencies_hz: &'a [f64],
            points: &'a [analysis::SteadyState],
            #[serde(skip_serializing_if = "Option::is_none")]
            from_sim: Option<FromSim<'a>>,
        }
        return json_out(&Out {
            natural_frequencies_hz: &natural,
            points: &points,
            from_sim: from_sim
                .as_ref()
                .map(|(stimulus, points)| FromSim { stimulus, points }),
        });
    }
    if let Some((stimulus, estimated)) = &from_sim {
        println!("natural frequencies: {}", fmt_hz(&natural));
        println!("from a simulated run: {stimulus}");
        println!(
            "{:>12} {:>10} {:>12} {:>12} {:>8} {:>12} {:>12} {:>8} {:>12} {:>12} {:>8}",
            "omega rad/s",
            "f Hz",
            "A1 mm",
            "A1 sim mm",
            "err %",
            "A2 mm",
            "A2 sim mm",
            "err %",
            "A3 mm",
            "A3 sim mm",
            "err %"
        );
        for (p, e) in points.iter().zip(estimated) {
            let mut line = format!("{:>12.3} {:>10.3}", p.omega_rad_s, p.frequency_hz);
            for i in 0..3 {
                let exact = p.amplitude_m[i];
                match e.amplitude_m[i] {
                    Some(sim) => {
                        line += &format!(
                            " {:>12.6} {:>12.6} {:>+8.3}",
                            exact * 1e3,
                            sim * 1e3,
                            100.0 * (sim / exact - 1.0)
                        );
                    }
                    None => line += &format!(" {:>12.6} {:>12} {:>8}", exact * 1e3, "-", "-"),
                }
            }
            println!("{line}");
        }
        return Ok(());
    }
    if a.csv.is_none() {
        println!("natural frequencies: {}", fmt_hz(&natural));
        println!(
            "{:>12} {:>10} {:>12} {:>12} {:>12} {:>8} {:>8} {:>8}",
            "omega rad/s", "f Hz", "A1 mm", "A2 mm", "A3 mm", "phi1", "phi2", "phi3"
        );
        for p in &points {
            println!(
                "{:>12.3} {:>10.3} {:>12.6} {:>12.6} {:>12.6} {:>8.4} {:>8.4} {:>8.4}",
                p.omega_rad_s,
                p.frequency_hz,
                p.amplitude_m[0] * 1e3,
                p.amplitude_m[1] * 1e3,
                p.amplitude_m[2] * 1e3,
                p.phase_rad[0],
                p.phase_rad[1],
                p.phase_rad[2]
            );
        }
    }
    Ok(())
}

fn fmt_hz(f: &[f64]) -> String {
    f.iter()
        .map(|f| format!("{f:.4} Hz"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `response --from-sim chirp`: a log chirp over the points' band, from rest, then a
/// 4-s ring-down, and the response estimated from it at every point.
fn response_from_sim(
    config: &Config,
    points: &[analysis::SteadyState],
    duration_s: f64,
) -> Result<(String, Vec<EstimatedPoint>), String> {
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return Err(format!(
            "--sim-duration {duration_s}: must be finite and > 0 (s)"
        ));
    }
    let lowest = points
        .iter()
        .map(|p| p.frequency_hz)
        .fold(f64::INFINITY, f64::min);
    let highest = points.iter().map(|p| p.frequency_hz).fold(0.0, f64::max);
    let (from_hz, to_hz) = ((0.8 * lowest).max(0.5), (1.2 * highest).max(1.0));
    let stimulus = Stimulus::Chirp {
        amplitude_n: config.excitation.amplitude_n,
        from_hz,
        to_hz,
        duration_s,
        sweep: Sweep::Log,
    };
    stimulus
        .validate()
        .map_err(|e| format!("--from-sim chirp: {e}"))?;
    const RING_DOWN_S: f64 = 4.0;
    let omegas: Vec<f64> = points.iter().map(|p| p.omega_rad_s).collect();
    let estimated = vibroplant_plant::estimate_response(
        &config.physics(),
        &stimulus,
        duration_s + RING_DOWN_S,
        &omegas,
    )
    .map_err(|e| e.to_string())?;
    let text = format!(
        "log chirp {from_hz:.3} -> {to_hz:.3} Hz, {} N, {duration_s} s, then {RING_DOWN_S} s of ring-down (armature: free, no estimate, when c2 = 0)",
        config.excitation.amplitude_n
    );
    Ok((text, estimated))
}
