//! `vibroplant modes`: natural frequencies and mode shapes of K v = ω² M v.

use clap::Args;
use vibroplant_plant::analysis;

use super::stability::warn_free_armature;
use super::{CmdResult, PlantArgs, json_out};

#[derive(Args, Debug)]
pub struct ModesArgs {
    #[command(flatten)]
    plant: PlantArgs,
    /// Print JSON (pinned keys) instead of the table.
    #[arg(long)]
    json: bool,
}

/// Prints each mode's frequency and shape (tray, frame, armature).
pub fn run(a: ModesArgs) -> CmdResult {
    let config = a.plant.load()?;
    let modes = analysis::modes(&config.plant);
    warn_free_armature(&config);
    if a.json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            natural_frequencies_hz: Vec<f64>,
            modes: &'a [analysis::Mode],
        }
        return json_out(&Out {
            natural_frequencies_hz: modes.iter().map(|m| m.frequency_hz).collect(),
            modes: &modes,
        });
    }
    for (i, m) in modes.iter().enumerate() {
        println!(
            "mode {}: {:>10.4} Hz ({:>9.3} rad/s)  shape [tray {:+.6}, frame {:+.6}, armature {:+.6}]{}",
            i + 1,
            m.frequency_hz,
            m.frequency_hz * 2.0 * std::f64::consts::PI,
            m.shape[0],
            m.shape[1],
            m.shape[2],
            if m.rigid_body {
                "  rigid-body mode"
            } else {
                ""
            }
        );
    }
    Ok(())
}
