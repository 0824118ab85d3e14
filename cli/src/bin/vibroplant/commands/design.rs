//! `vibroplant design`: the paper's design calculator, eq. (12)–(20), and with
//! `--exciter` the electromagnet's operating point and stability verdict.

use clap::Args;
use vibroplant_plant::design;
use vibroplant_server::config::Config;

use super::stability::exciter_verdict;
use super::{CmdResult, PlantArgs, json_out};

#[derive(Args, Debug)]
pub struct DesignArgs {
    /// Print JSON (pinned keys) instead of the table.
    #[arg(long)]
    json: bool,
    /// Also the electromagnet exciter: its operating point and stability verdict
    /// for the configuration (--config, --set; JSON key `exciter`).
    #[arg(long)]
    exciter: bool,
    #[command(flatten)]
    plant: PlantArgs,
}

/// The paper's design table; with `--exciter`, the exciter of that configuration after it.
pub fn run(a: DesignArgs) -> CmdResult {
    let report = design::design(&design::DesignInputs::default());
    let config = a
        .exciter
        .then_some(&a.plant)
        .map(PlantArgs::load)
        .transpose()?;
    if a.json {
        let mut value = serde_json::to_value(&report).map_err(|e| e.to_string())?;
        if let (Some(config), Some(object)) = (&config, value.as_object_mut()) {
            object.insert("exciter".into(), exciter_json(config)?);
        }
        return json_out(&value);
    }
    print!("{}", design::render_text(&report));
    if let Some(config) = &config {
        println!();
        print!(
            "{}",
            vibroplant_plant::exciter::render_operating_point(
                &config.exciter,
                &config.plant,
                config.excitation.omega_rad_s,
            )
        );
        match exciter_verdict(config) {
            Ok(()) => println!(
                "verdict: stable: the static margin holds and the armature survives the built-in supply switching on from rest"
            ),
            Err(e) => println!("verdict: UNSTABLE, serve and simulate refuse it: {e}"),
        }
    }
    Ok(())
}

/// `design --exciter --json`'s `exciter` object: the operating point, `stable`, and
/// the refusal when unstable.
fn exciter_json(config: &Config) -> Result<serde_json::Value, String> {
    let op = vibroplant_plant::exciter::operating_point(
        &config.exciter,
        &config.plant,
        config.excitation.omega_rad_s,
    );
    let mut value = serde_json::to_value(op).map_err(|e| e.to_string())?;
    let verdict = exciter_verdict(config);
    if let Some(object) = value.as_object_mut() {
        object.insert("stable".into(), verdict.is_ok().into());
        object.insert(
            "refusal".into(),
            verdict.err().map_or(serde_json::Value::Null, Into::into),
        );
    }
    Ok(value)
}
