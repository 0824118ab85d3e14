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
//! - `coil`: an electromagnet plant's feeder controller: half-wave coil voltages,
//!   soft start, amplitude regulation on the accelerometer, resonance search.
//!
//! Every controller prints a status line per second to stderr, a summary at
//! the end, and with `--json` the summary as JSON on stdout.

mod amplitude;
mod coil;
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
use vibroplant_ipc::signals::{self, Repeat};

use amplitude::{AmplitudeConfig, AmplitudeController};
use coil::{CoilConfig, CoilDrive};
use resonance::{ResonanceConfig, ResonanceTracker};
use run::{RunOptions, Summary};
use sine::SineDrive;

/// Example drive controllers for a vibroplant server
#[derive(Parser, Debug)]
#[command(name = "vibroplant-drive", version)]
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
    /// Electromagnet plant (`exciter.kind = electromagnet`, `excitation.source =
    /// external`): half-wave coil voltages at a free frequency, soft start, PI on the
    /// accelerometer's amplitude, automatic resonance search (best amplitude per
    /// ampere), re-searched when a load change detunes the plant. Senses only
    /// `accel_sensor_v` and `coil_current_sensed_a`.
    Coil(CoilArgs),
}

// `vibroplant-drive coil`'s arguments (a plain comment: the variant's doc is its help).
#[derive(Args, Debug)]
struct CoilArgs {
    /// Tray displacement amplitude to hold at the drive frequency, mm
    /// (regulated as the acceleration amplitude (2πf)²·x).
    #[arg(long, default_value_t = CoilConfig::DEFAULT_TARGET_MM)]
    target_mm: f64,
    /// Drive frequency held with --no-search, Hz.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_FREQUENCY_HZ)]
    frequency_hz: f64,
    /// Resonance search band LOW:HIGH, Hz.
    #[arg(long, value_name = "LOW:HIGH", default_value = "45:55", value_parser = parse_band)]
    band: (f64, f64),
    /// No resonance search: hold --frequency-hz.
    #[arg(long)]
    no_search: bool,
    /// Frequency step of the search sweep, Hz.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_STEP_HZ)]
    step_hz: f64,
    /// Time at each sweep step before measuring, s.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_SETTLE_S)]
    settle_s: f64,
    /// Whole drive periods per measuring window.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_MEASURE_PERIODS)]
    measure_periods: u32,
    /// Soft start: U ramps from 0 to --start-voltage-v over this time, s.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_SOFT_START_S)]
    soft_start_s: f64,
    /// Half-wave amplitude U at the end of the soft start (the first search's), V.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_START_VOLTAGE_V)]
    start_voltage_v: f64,
    /// Largest U the regulator commands, V.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_MAX_VOLTAGE_V)]
    max_voltage_v: f64,
    /// Proportional gain, V per g of acceleration amplitude error.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_KP_V_PER_G)]
    kp_v_per_g: f64,
    /// Integral gain, V per g·s of acceleration amplitude error.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_KI_V_PER_G_S)]
    ki_v_per_g_s: f64,
    /// Relative drop of the amplitude per ampere² that starts a new search.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_RESEARCH_DROP)]
    research_drop: f64,
    /// Accelerometer sensitivity (the server's sensors.accel_v_per_g), V/g.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_ACCEL_V_PER_G)]
    accel_v_per_g: f64,
    /// Real time: send the voltages this many ticks ahead (the server files them
    /// by target tick, up to 63 ahead), so the drive's own scheduling delays do
    /// not leave one sample of the half-wave held; 0: each applies on arrival.
    #[arg(long, default_value_t = CoilConfig::DEFAULT_LEAD_TICKS)]
    lead_ticks: u64,
    #[command(flatten)]
    common: Common,
}

/// `LOW:HIGH` in Hz, 0 < LOW < HIGH.
fn parse_band(text: &str) -> Result<(f64, f64), String> {
    let (lo, hi) = text
        .split_once(':')
        .ok_or_else(|| format!("`{text}` is not LOW:HIGH (Hz), e.g. 45:55"))?;
    let parse = |t: &str| {
        t.trim()
            .parse::<f64>()
            .map_err(|e| format!("`{t}` in --band {text}: {e}"))
    };
    let (lo, hi) = (parse(lo)?, parse(hi)?);
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi) {
        return Err(format!("--band {text}: needs 0 < LOW < HIGH (Hz)"));
    }
    Ok((lo, hi))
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
    /// resume; wait through a stall of a live server (no state, its process
    /// there) up to 30 s (without it: stop, exit 1).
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
#[derive(Debug, PartialEq, Eq)]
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
        ControllerCommand::Coil(args) => {
            let config = coil_config(&args)?;
            run_controller("coil", &args.common, &|dt| {
                Box::new(CoilDrive::new(CoilConfig { dt_s: dt, ..config }))
            })
        }
    }
}

/// The checked configuration of `coil`'s arguments; `Err` names the flag.
fn coil_config(a: &CoilArgs) -> Result<CoilConfig, String> {
    for (flag, value, unit) in [
        ("target-mm", a.target_mm, "mm"),
        ("frequency-hz", a.frequency_hz, "Hz"),
        ("step-hz", a.step_hz, "Hz"),
        ("start-voltage-v", a.start_voltage_v, "V"),
        ("max-voltage-v", a.max_voltage_v, "V"),
        ("accel-v-per-g", a.accel_v_per_g, "V/g"),
    ] {
        positive(flag, value, unit)?;
    }
    if !(a.settle_s.is_finite()
        && a.settle_s >= 0.0
        && a.soft_start_s.is_finite()
        && a.soft_start_s >= 0.0)
    {
        return Err("--settle-s and --soft-start-s must be finite and >= 0 (s)".into());
    }
    if a.measure_periods == 0 {
        return Err("--measure-periods must be >= 1".into());
    }
    if !(a.kp_v_per_g >= 0.0 && a.ki_v_per_g_s >= 0.0) {
        return Err("--kp-v-per-g and --ki-v-per-g-s must be >= 0".into());
    }
    if !(a.research_drop > 0.0 && a.research_drop < 1.0) {
        return Err(format!(
            "--research-drop {} is invalid: must be in (0, 1)",
            a.research_drop
        ));
    }
    if a.lead_ticks >= 64 {
        return Err(format!(
            "--lead-ticks {} is invalid: must be < 64 (the server's window of ticks ahead)",
            a.lead_ticks
        ));
    }
    if a.start_voltage_v > a.max_voltage_v {
        return Err(format!(
            "--start-voltage-v {} exceeds --max-voltage-v {}",
            a.start_voltage_v, a.max_voltage_v
        ));
    }
    Ok(CoilConfig {
        frequency_hz: a.frequency_hz,
        band_hz: a.band,
        search: !a.no_search,
        step_hz: a.step_hz,
        settle_s: a.settle_s,
        measure_periods: a.measure_periods,
        soft_start_s: a.soft_start_s,
        start_voltage_v: a.start_voltage_v,
        max_voltage_v: a.max_voltage_v,
        kp_v_per_g: a.kp_v_per_g,
        ki_v_per_g_s: a.ki_v_per_g_s,
        research_drop: a.research_drop,
        accel_v_per_g: a.accel_v_per_g,
        lead_ticks: a.lead_ticks,
        ..CoilConfig::new(a.target_mm * 1e-3)
    })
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
    // SIGINT and SIGTERM end the run after the current tick, with a summary.
    signals::install(Repeat::Ignore)
        .map_err(|e| format!("cannot install the SIGINT/SIGTERM handlers: {e}"))?;
    let (summary, error) = match run::run(name, &options, factory) {
        Ok(summary) => (summary, None),
        Err((summary, e)) => (*summary, Some(e)),
    };
    print_summary(&summary);
    if common.json {
        let text = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
        println!("{text}");
    }
    Ok(ended(&summary, error))
}

/// How a run that printed `summary` ends: its exit code and last line (README, "Exit
/// codes").
fn ended(summary: &Summary, error: Option<ClientError>) -> Ended {
    match error {
        None if summary.stop_reason == run::StopReason::Faulted => Ended::Failed {
            code: 1,
            message: format!(
                "stopping: the plant on prefix `{}` faulted at tick {} (the server's log names why, e.g. a struck armature); `vibroplant ctl --prefix {} reset` clears it",
                summary.prefix,
                summary.faulted_at_tick.unwrap_or(0),
                summary.prefix
            ),
        },
        None => Ended::Done,
        // The library's message promises a reconnect; this program stops instead.
        Some(ClientError::ServerGone { prefix, reason }) => Ended::Failed {
            code: 1,
            message: format!(
                "stopping: the vibroplant server on prefix `{prefix}` is gone: {reason}; restart it with `vibroplant serve --prefix {prefix}` and start the controller again (or run it with --reconnect)"
            ),
        },
        Some(ClientError::ServerNotRunning { prefix, service })
            if service.ends_with("/voltage") =>
        {
            Ended::Failed {
                code: 2,
                message: format!(
                    "the vibroplant server on prefix `{prefix}` has no `{service}` service: it runs a force plant; `coil` needs `vibroplant serve --prefix {prefix} --set exciter.kind=electromagnet --set plant.c2=1e6 --set excitation.source=external`"
                ),
            }
        }
        Some(
            e @ (ClientError::ServerNotRunning { .. }
            | ClientError::InvalidPrefix { .. }
            | ClientError::Permission { .. }),
        ) => Ended::Failed {
            code: 2,
            message: e.to_string(),
        },
        Some(e) => Ended::Failed {
            code: 1,
            message: e.to_string(),
        },
    }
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
    if let Some(c) = &s.report.coil {
        eprintln!(
            "  coil: {:?} at {:.3} Hz, U {:.1} V{}, accel {} (target {:.3} g), tray {} mm, I_rms {}, searches {}{}",
            c.phase,
            c.frequency_hz,
            c.voltage_amplitude_v,
            if c.saturated { " (max)" } else { "" },
            c.accel_amplitude_m_s2
                .map(|a| format!("{:.4} g", a / coil::G))
                .unwrap_or_else(|| "-".into()),
            c.accel_target_m_s2 / coil::G,
            s.report
                .tray_amplitude_m
                .map(|a| format!("{:.4}", a * 1e3))
                .unwrap_or_else(|| "-".into()),
            c.current_rms_a
                .map(|i| format!("{i:.3} A"))
                .unwrap_or_else(|| "-".into()),
            c.searches,
            c.best_frequency_hz
                .map(|f| format!(
                    ", best {f:.3} Hz (searched at U {:.1} V)",
                    c.search_voltage_v.unwrap_or(0.0)
                ))
                .unwrap_or_default(),
        );
    } else {
        eprintln!(
            "  tray {}  phase {}  P {:.1} N{}  omega {:.3} rad/s{}",
            s.report
                .tray_amplitude_m
                .map(|a| format!("{:.4} mm", a * 1e3))
                .unwrap_or_else(|| "-".into()),
            s.report
                .tray_phase_rad
                .map(|p| format!("{:.2} deg", p.to_degrees()))
                .unwrap_or_else(|| "-".into()),
            s.report.drive_amplitude_n,
            if s.report.saturated {
                " (saturated)"
            } else {
                ""
            },
            s.report.omega_rad_s,
            s.report
                .natural_omega_rad_s
                .map(|w| format!(
                    "  omega_n {w:.3} rad/s ({:.3} Hz)",
                    w / std::f64::consts::TAU
                ))
                .unwrap_or_default(),
        );
    }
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
