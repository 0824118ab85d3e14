//! `vibroplant-monitor`: a live terminal view of one vibroplant server, for a
//! person at the rig; `--once --json` prints one snapshot for scripts.
//!
//! ```text
//! vibroplant-monitor --prefix lab/rig2          # refreshes once a second
//! vibroplant-monitor --once --json | jq .tray   # one snapshot, exit 0
//! ```
//!
//! The monitor only listens: it subscribes to `<prefix>/state` and
//! `<prefix>/status` and never opens a force publisher, so it is not counted
//! as a controller and cannot disturb the plant. Per window (the last second
//! of simulated time by default) it shows, per mass, half the peak-to-peak
//! displacement (every mode included, e.g. the isolator bounce mode), the
//! force's amplitude and frequency (from its zero crossings), the command →
//! state latency seen in the states' echo (`published_at_ns −
//! applied_sent_at_ns`, one value per command), the flags, and the newest
//! [`ServerStatus`](vibroplant_client::ServerStatus).
//!
//! Exit status (README, "Exit codes"): 0 after `--once` or Ctrl-C; 1 when the
//! server goes silent or away (nothing arrives within `--timeout-ms`); 2 when no
//! server serves the prefix at start (its services do not exist) or on bad
//! arguments. Every message names the prefix.
//!
//! Modules: `watch` (the subscriptions and the server's liveness), `state_window`
//! (the window's states and their statistics), `snapshot` (what `--json` prints),
//! `render` (the text view and the output), `error` (messages and exit codes); this
//! file parses the arguments and runs the live loop.

mod error;
mod render;
mod snapshot;
mod state_window;
mod watch;

use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;
use vibroplant_client::Domain;
use vibroplant_ipc::signals::{self, Repeat};
use vibroplant_schemas::DEFAULT_PREFIX;

use error::{Failure, failure};
use render::print_snapshot;
use watch::{Monitor, POLL, snapshot_once};

/// Live view of one vibroplant server: amplitudes, status, latency, flags
#[derive(Parser, Debug)]
#[command(name = "vibroplant-monitor", version)]
struct Cli {
    /// The server's service prefix (`vibroplant serve --prefix`).
    #[arg(long, default_value = DEFAULT_PREFIX)]
    prefix: String,
    /// The server's iceoryx2 domain [default: $VIBROPLANT_DOMAIN, else vibroplant].
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
    /// Print one snapshot (after one window) and exit.
    #[arg(long)]
    once: bool,
    /// Print snapshots as JSON (one object per line when live).
    #[arg(long)]
    json: bool,
    /// Window of the amplitudes and counts, simulated time, s.
    #[arg(long, default_value_t = 1.0)]
    window_s: f64,
    /// Give up when neither a state nor a status arrives for this long, ms.
    #[arg(long, default_value_t = 2000)]
    timeout_ms: u64,
    /// Stop the live view after this many seconds of wall-clock time.
    #[arg(long)]
    duration: Option<f64>,
}

fn monitor(cli: &Cli) -> Result<(), Failure> {
    if !(cli.window_s.is_finite() && cli.window_s > 0.0) {
        return Err((
            2,
            format!(
                "--window-s {} is invalid: must be finite and > 0 (s)",
                cli.window_s
            ),
        ));
    }
    let timeout = Duration::from_millis(cli.timeout_ms.max(1));
    let domain = Domain::from_arg(cli.domain.as_deref()).map_err(|e| (2, e.to_string()))?;
    if cli.once {
        let snapshot =
            snapshot_once(&domain, &cli.prefix, cli.window_s, timeout).map_err(failure)?;
        return print_snapshot(&snapshot, cli.json, false).map_err(|e| (1, e));
    }
    let mut monitor =
        Monitor::open(&domain, &cli.prefix, cli.window_s, timeout).map_err(failure)?;
    let started = Instant::now();
    let mut next_refresh = started + Duration::from_secs(1);
    loop {
        monitor.poll().map_err(failure)?;
        let now = Instant::now();
        if now >= next_refresh {
            print_snapshot(&monitor.snapshot(), cli.json, true).map_err(|e| (1, e))?;
            next_refresh += Duration::from_secs(1);
        }
        if cli
            .duration
            .is_some_and(|d| (now - started).as_secs_f64() >= d)
            || !monitor.sleep(POLL)
        {
            return Ok(());
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    // SIGINT and SIGTERM end the live view at its next poll, exit 0.
    if let Err(e) = signals::install(Repeat::Ignore) {
        eprintln!("vibroplant-monitor: cannot install the SIGINT/SIGTERM handlers: {e}");
        return ExitCode::from(1);
    }
    match monitor(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err((code, message)) => {
            eprintln!("vibroplant-monitor: {message}");
            ExitCode::from(code)
        }
    }
}
