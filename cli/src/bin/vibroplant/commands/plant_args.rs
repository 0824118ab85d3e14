//! `--config FILE` and `--set KEY=VALUE`: the plant configuration of every offline
//! command and of `serve`.

use clap::Args;
use std::path::PathBuf;
use vibroplant_server::config::Config;

#[derive(Args, Debug, Clone)]
pub struct PlantArgs {
    /// TOML configuration file.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override one key, e.g. --set plant.c2=1500.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

impl PlantArgs {
    /// The configuration file (or the defaults) with the `--set` overrides.
    pub fn load(&self) -> Result<Config, String> {
        Config::load(self.config.as_deref(), &self.sets).map_err(|e| e.to_string())
    }
}
