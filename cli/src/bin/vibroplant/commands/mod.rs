//! One module per `vibroplant` command: its arguments (clap) and what it does.

pub mod conveying;
pub mod ctl;
pub mod design;
pub mod doctor;
pub mod modes;
pub mod plot;
pub mod response;
pub mod schema;
pub mod serve;
pub mod simulate;

mod plant_args;
mod stability;

pub use plant_args::PlantArgs;

/// What an offline command returns; `main` prints the error as `vibroplant: ERROR`
/// and exits 2.
pub type CmdResult = Result<(), String>;

/// Prints `value` as pretty JSON on stdout.
fn json_out(value: &impl serde::Serialize) -> CmdResult {
    let text = serde_json::to_string_pretty(value).map_err(|e| e.to_string())?;
    println!("{text}");
    Ok(())
}
