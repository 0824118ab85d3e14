//! `vibroplant serve` (and `vibroplant` alone): the real-time plant server.

use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;
use vibroplant_server::serve::{self, ServeOptions};

use super::PlantArgs;

#[derive(Args, Debug)]
pub struct ServeArgs {
    #[command(flatten)]
    plant: PlantArgs,
    /// Service-name prefix: <prefix>/force, <prefix>/state, ...
    #[arg(long, default_value = vibroplant_schemas::DEFAULT_PREFIX)]
    prefix: String,
    /// iceoryx2 domain to serve in (default: $VIBROPLANT_DOMAIN, else vibroplant; root
    /// $VIBROPLANT_DOMAIN_ROOT, else /tmp/iceoryx2/NAME/); checked at start.
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
    /// Stop cleanly after this much simulated time, s (at the tick rate).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Write the run's statistics (pinned keys, ns) here at exit.
    #[arg(long, value_name = "FILE")]
    stats_json: Option<PathBuf>,
    /// Write the lateness, period, step and input-age histograms (.hgrm, µs) here.
    #[arg(long, value_name = "DIR")]
    hgrm_dir: Option<PathBuf>,
    /// Record every stepped tick (CSV, with FILE.csv.meta.toml for replay).
    #[arg(long, value_name = "FILE.csv")]
    record: Option<PathBuf>,
    /// Write every event (control actions, schedule changes, input loss, overruns,
    /// faults) here, one JSON object per line with tick and simulated time t_s (s).
    #[arg(long, value_name = "FILE.jsonl")]
    events: Option<PathBuf>,
    /// Stop the server (exit 1) if the recording cannot be written (e.g. disk full);
    /// without it the server keeps running and counts the lost rows.
    #[arg(long, requires = "record")]
    record_required: bool,
    /// `set` commands at given simulated times (`[[change]] at_s = 2.0, set = ["plant.m_a=70"]`).
    #[arg(long, value_name = "FILE.toml")]
    schedule: Option<PathBuf>,
}

/// `vibroplant` without a command: `serve` with every default.
pub fn run_default() -> ExitCode {
    serve::run(ServeOptions {
        prefix: vibroplant_schemas::DEFAULT_PREFIX.to_owned(),
        ..Default::default()
    })
}

/// Runs the server until `--duration`, a signal or a fault; its exit code.
pub fn run(a: ServeArgs) -> ExitCode {
    serve::run(ServeOptions {
        config: a.plant.config,
        sets: a.plant.sets,
        prefix: a.prefix,
        duration_s: a.duration,
        stats_json: a.stats_json,
        hgrm_dir: a.hgrm_dir,
        events: a.events,
        record: a.record,
        schedule: a.schedule,
        record_required: a.record_required,
        domain: a.domain,
    })
}
