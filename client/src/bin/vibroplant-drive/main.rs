//! `vibroplant-drive`: example drive controllers coupled to a vibroplant
//! server over iceoryx2.
//!
//! ```text
//! vibroplant serve --set excitation.source=external --set plant.mu1=290   # terminal 1
//! vibroplant-drive amplitude --target-mm 0.7                              # terminal 2
//! ```
//!
//! - `sine`: open loop `P sin(ω k dt)`, the paper's drive from outside.
//! - `amplitude`: PI on the tray amplitude by the drive amplitude P.
//! - `resonance`: tracks ω = z · ω_n of the working (tray–frame) mode.
//!
//! Every controller prints a status line per second to stderr, a summary at
//! the end, and with `--json` the summary as JSON on stdout.

mod amplitude;
mod controller;
mod estimator;
mod impulse;
#[cfg(test)]
mod process_tests;
mod resonance;
mod run;
#[cfg(test)]
mod sim;
mod sine;

use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Parser, Subcommand, ValueEnum};
use vibroplant_client::{ClientError, WaitMode};

use amplitude::{AmplitudeConfig, AmplitudeController};
use resonance::{ResonanceConfig, ResonanceTracker};
use run::{RunOptions, Summary};
use sine::SineDrive;

#[derive(Parser, Debug)]
#[command(
    name = "vibroplant-drive",
    version,
    about = "Example drive controllers for a vibroplant server"
)]
struct Cli {
    #[command(subcommand)]
    controller: ControllerCommand,
}

#[derive(Subcommand, Debug)]
enum ControllerCommand {
    /// Open loop p = P sin(ω k dt): the paper's drive as an external process.
    Sine {
        /// Drive amplitude P, N.
        #[arg(long, default_value_t = 480.0)]
        amplitude_n: f64,
        /// Drive frequency ω, rad/s.
        #[arg(long, default_value_t = 314.0)]
        omega_rad_s: f64,
        #[command(flatten)]
        common: Common,
    },
    /// Closed loop: PI on the tray amplitude by the drive amplitude P.
    Amplitude {
        /// Tray amplitude to hold (drive-frequency component of x1), mm.
        #[arg(long, default_value_t = 0.7)]
        target_mm: f64,
        /// Drive frequency ω, rad/s.
        #[arg(long, default_value_t = 314.0)]
        omega_rad_s: f64,
        /// Saturation of the drive amplitude P, N.
        #[arg(long, default_value_t = AmplitudeConfig::DEFAULT_MAX_FORCE_N)]
        max_force_n: f64,
        /// Proportional gain, N per mm of amplitude error.
        #[arg(long, default_value_t = AmplitudeConfig::DEFAULT_KP_N_PER_M * 1e-3)]
        kp_n_per_mm: f64,
        /// Integral gain, N/s per mm of amplitude error.
        #[arg(long, default_value_t = AmplitudeConfig::DEFAULT_KI_N_PER_M_S * 1e-3)]
        ki_n_per_mm_s: f64,
        #[command(flatten)]
        common: Common,
    },
    /// Tracks the drive frequency at ratio z below the working-mode resonance.
    Resonance {
        /// Frequency ratio to hold, ω = z · ω_n.
        #[arg(long, default_value_t = 0.97)]
        z: f64,
        /// Damping ratio assumed for the working mode.
        #[arg(long, default_value_t = 0.02)]
        zeta: f64,
        /// Drive amplitude P, N.
        #[arg(long, default_value_t = 480.0)]
        amplitude_n: f64,
        /// Drive frequency at the start, rad/s.
        #[arg(long, default_value_t = 314.0)]
        omega_rad_s: f64,
        /// Lowest frequency commanded, rad/s [default: half the start].
        #[arg(long)]
        omega_min_rad_s: Option<f64>,
        /// Highest frequency commanded, rad/s [default: twice the start].
        #[arg(long)]
        omega_max_rad_s: Option<f64>,
        /// Fraction of the way to the new estimate taken per drive cycle.
        #[arg(long, default_value_t = 0.05)]
        gain_per_cycle: f64,
        #[command(flatten)]
        common: Common,
    },
}

#[derive(Args, Debug, Clone)]
struct Common {
    /// The server's service prefix (`vibroplant serve --prefix`).
    #[arg(long, default_value = vibroplant_schemas::DEFAULT_PREFIX)]
    prefix: String,
    /// The server's iceoryx2 domain [default: $VIBROPLANT_DOMAIN, else vibroplant].
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
    /// When the server goes away, wait for a server on the same prefix and
    /// resume (without it: stop, exit 1).
    #[arg(long)]
    reconnect: bool,
    /// Stop after driving this much simulated time, s [default: until Ctrl-C].
    #[arg(long)]
    duration: Option<f64>,
    /// One command per tick (`server.mode = lockstep`): send the force for
    /// tick k, wait for the state of tick k.
    #[arg(long)]
    lockstep: bool,
    /// How to wait for states: `event` sleeps, `spin` busy-polls one core.
    #[arg(long, value_enum, default_value_t = Wait::Event)]
    wait: Wait,
    /// Longest wait for one state before giving up, ms.
    #[arg(long, default_value_t = 1000)]
    timeout_ms: u64,
    /// Server step assumed until the state stream shows it, s.
    #[arg(long, default_value_t = 1e-4)]
    dt_s: f64,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// No status line per second.
    #[arg(long)]
    quiet: bool,
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
enum Wait {
    Event,
    Spin,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // iceoryx2 warns on stderr about its missing config file; keep to errors.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    // Exit codes (README, "Exit codes"): 0 done (duration or SIGINT/SIGTERM), 1 a
    // runtime error (the server gone, ...), 2 usage or no server at start.
    match drive(cli.controller) {
        Ok(Ended::Done) => ExitCode::SUCCESS,
        Ok(Ended::Failed { code, message }) => {
            eprintln!("vibroplant-drive: {message}");
            ExitCode::from(code)
        }
        Err(message) => {
            eprintln!("vibroplant-drive: {message}");
            ExitCode::from(2)
        }
    }
}

fn positive(name: &str, value: f64, unit: &str) -> Result<(), String> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(format!(
            "--{name} {value} is invalid: must be finite and > 0 ({unit})"
        ))
    }
}

/// How a run ended, after its summary was printed.
enum Ended {
    Done,
    Failed { code: u8, message: String },
}

/// Runs the controller; `Err` is a usage error (nothing ran).
fn drive(command: ControllerCommand) -> Result<Ended, String> {
    match command {
        ControllerCommand::Sine {
            amplitude_n,
            omega_rad_s,
            common,
        } => {
            if !amplitude_n.is_finite() {
                return Err(format!(
                    "--amplitude-n {amplitude_n} is invalid: must be finite (N)"
                ));
            }
            positive("omega-rad-s", omega_rad_s, "rad/s")?;
            run_controller("sine", &common, &|dt| {
                Box::new(SineDrive::new(amplitude_n, omega_rad_s, dt))
            })
        }
        ControllerCommand::Amplitude {
            target_mm,
            omega_rad_s,
            max_force_n,
            kp_n_per_mm,
            ki_n_per_mm_s,
            common,
        } => {
            positive("target-mm", target_mm, "mm")?;
            positive("omega-rad-s", omega_rad_s, "rad/s")?;
            positive("max-force-n", max_force_n, "N")?;
            if !(kp_n_per_mm >= 0.0 && ki_n_per_mm_s >= 0.0) {
                return Err("--kp-n-per-mm and --ki-n-per-mm-s must be >= 0".into());
            }
            let config = AmplitudeConfig {
                max_force_n,
                kp_n_per_m: kp_n_per_mm * 1e3,
                ki_n_per_m_s: ki_n_per_mm_s * 1e3,
                ..AmplitudeConfig::new(target_mm * 1e-3, omega_rad_s)
            };
            run_controller("amplitude", &common, &|dt| {
                Box::new(AmplitudeController::new(AmplitudeConfig {
                    dt_s: dt,
                    ..config
                }))
            })
        }
        ControllerCommand::Resonance {
            z,
            zeta,
            amplitude_n,
            omega_rad_s,
            omega_min_rad_s,
            omega_max_rad_s,
            gain_per_cycle,
            common,
        } => {
            positive("z", z, "ratio")?;
            positive("zeta", zeta, "ratio")?;
            positive("omega-rad-s", omega_rad_s, "rad/s")?;
            if !amplitude_n.is_finite() {
                return Err(format!(
                    "--amplitude-n {amplitude_n} is invalid: must be finite (N)"
                ));
            }
            if !(gain_per_cycle > 0.0 && gain_per_cycle <= 1.0) {
                return Err(format!(
                    "--gain-per-cycle {gain_per_cycle} is invalid: must be in (0, 1]"
                ));
            }
            let mut config = ResonanceConfig::new(z, amplitude_n, omega_rad_s);
            config.zeta = zeta;
            config.gain_per_cycle = gain_per_cycle;
            config.omega_min_rad_s = omega_min_rad_s.unwrap_or(config.omega_min_rad_s);
            config.omega_max_rad_s = omega_max_rad_s.unwrap_or(config.omega_max_rad_s);
            positive("omega-min-rad-s", config.omega_min_rad_s, "rad/s")?;
            if !(config.omega_min_rad_s <= omega_rad_s && omega_rad_s <= config.omega_max_rad_s) {
                return Err(format!(
                    "--omega-rad-s {omega_rad_s} must lie within [--omega-min-rad-s {}, --omega-max-rad-s {}]",
                    config.omega_min_rad_s, config.omega_max_rad_s
                ));
            }
            run_controller("resonance", &common, &|dt| {
                Box::new(ResonanceTracker::new(ResonanceConfig {
                    dt_s: dt,
                    ..config
                }))
            })
        }
    }
}

fn run_controller(
    name: &'static str,
    common: &Common,
    factory: &run::Factory<'_>,
) -> Result<Ended, String> {
    positive("dt-s", common.dt_s, "s")?;
    if let Some(d) = common.duration
        && !(d.is_finite() && d >= 0.0)
    {
        return Err(format!(
            "--duration {d} is invalid: must be finite and >= 0 (s)"
        ));
    }
    let domain =
        vibroplant_client::Domain::from_arg(common.domain.as_deref()).map_err(|e| e.to_string())?;
    let options = RunOptions {
        prefix: common.prefix.clone(),
        domain,
        reconnect: common.reconnect,
        duration_s: common.duration,
        lockstep: common.lockstep,
        wait: match common.wait {
            Wait::Event => WaitMode::Event,
            Wait::Spin => WaitMode::Spin,
        },
        timeout: Duration::from_millis(common.timeout_ms.max(1)),
        dt_s: common.dt_s,
        quiet: common.quiet,
    };
    run::install_signal_handlers();
    let (summary, error) = match run::run(name, &options, factory) {
        Ok(summary) => (summary, None),
        Err((summary, e)) => (*summary, Some(e)),
    };
    print_summary(&summary);
    if common.json {
        let text = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
        println!("{text}");
    }
    Ok(match error {
        None => Ended::Done,
        // The library's message promises a reconnect; this program stops instead.
        Some(ClientError::ServerGone { prefix, reason }) => Ended::Failed {
            code: 1,
            message: format!(
                "stopping: the vibroplant server on prefix `{prefix}` is gone: {reason}; restart it with `vibroplant serve --prefix {prefix}` and start the controller again (or run it with --reconnect)"
            ),
        },
        Some(e @ (ClientError::ServerNotRunning { .. } | ClientError::InvalidPrefix { .. })) => {
            Ended::Failed {
                code: 2,
                message: e.to_string(),
            }
        }
        Some(e) => Ended::Failed {
            code: 1,
            message: e.to_string(),
        },
    })
}

fn print_summary(s: &Summary) {
    let lat = &s.latency;
    eprintln!(
        "vibroplant-drive {} ({}, prefix {}): {} states, {} commands, {:.3} s simulated in {:.3} s, stopped by {:?}",
        s.controller, s.mode, s.prefix, s.states, s.commands, s.sim_time_s, s.wall_s, s.stop_reason
    );
    if s.states == 0 {
        return;
    }
    eprintln!(
        "  tray {}  phase {}  P {:.1} N{}  omega {:.3} rad/s{}",
        s.tray_amplitude_m
            .map(|a| format!("{:.4} mm", a * 1e3))
            .unwrap_or_else(|| "-".into()),
        s.tray_phase_rad
            .map(|p| format!("{:.2} deg", p.to_degrees()))
            .unwrap_or_else(|| "-".into()),
        s.drive_amplitude_n,
        if s.saturated { " (saturated)" } else { "" },
        s.omega_rad_s,
        s.natural_omega_rad_s
            .map(|w| format!(
                "  omega_n {w:.3} rad/s ({:.3} Hz)",
                w / std::f64::consts::TAU
            ))
            .unwrap_or_default(),
    );
    eprintln!(
        "  command -> state latency: {} samples, p50 {:.1} us, p90 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
        lat.count,
        lat.p50_ns as f64 / 1e3,
        lat.p90_ns as f64 / 1e3,
        lat.p99_ns as f64 / 1e3,
        lat.p999_ns as f64 / 1e3,
        lat.max_ns as f64 / 1e3
    );
    eprintln!(
        "  controller update: p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        s.compute.p50_ns as f64 / 1e3,
        s.compute.p99_ns as f64 / 1e3,
        s.compute.max_ns as f64 / 1e3
    );
    let f = &s.flags;
    eprintln!(
        "  flags: stale {} rejected {} saturated {} overrun {} faulted {} paused {} lost {} reset {}",
        f.input_stale,
        f.input_rejected,
        f.input_saturated,
        f.overrun,
        f.faulted,
        f.paused,
        f.input_lost,
        f.reset
    );
}
