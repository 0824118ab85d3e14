//! `vibroplant serve`: the real-time plant server.

use std::path::PathBuf;
use std::process::ExitCode;

/// Command-line options of `vibroplant serve`.
#[derive(Debug, Clone, Default)]
pub struct ServeOptions {
    pub config: Option<PathBuf>,
    pub sets: Vec<String>,
    pub prefix: String,
    pub duration_s: Option<f64>,
    pub stats_json: Option<PathBuf>,
    pub hgrm_dir: Option<PathBuf>,
    pub record: Option<PathBuf>,
}

pub fn run(opts: ServeOptions) -> ExitCode {
    eprintln!("vibroplant serve: not implemented yet ({opts:?})");
    ExitCode::FAILURE
}
