//! `vibroplant`: the plant server and its offline tools.

use clap::{Args, Parser, Subcommand};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

mod ctl;
mod replay;
use vibroplant_plant::analysis::{self, FREE_ARMATURE_WARNING};
use vibroplant_plant::simulate::{self, NoForce, Replay};
use vibroplant_plant::{EstimatedPoint, Integrator, Stimulus, Sweep, design};
use vibroplant_server::config::{Config, Source};
use vibroplant_server::serve::{self, ServeOptions};
use vibroplant_server::{doctor, plot};

#[derive(Parser, Debug)]
#[command(
    name = "vibroplant",
    version,
    about = "Real-time plant server for the three-mass vibratory conveyer"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the real-time plant server (the default).
    Serve(ServeArgs),
    /// The paper's design calculator, eq. (12)–(20).
    Design {
        /// Print JSON (pinned keys) instead of the table.
        #[arg(long)]
        json: bool,
        /// Also the electromagnet exciter: its operating point and stability verdict
        /// for the configuration (--config, --set; JSON key `exciter`).
        #[arg(long)]
        exciter: bool,
        #[command(flatten)]
        plant: PlantArgs,
    },
    /// Steady-state amplitudes and phases, eq. (9)–(11), and the AFC (Fig. 6).
    Response(ResponseArgs),
    /// Natural frequencies and mode shapes of K v = ω² M v.
    Modes {
        #[command(flatten)]
        plant: PlantArgs,
        /// Print JSON (pinned keys) instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Offline fixed-step simulation from rest (Figs. 8, 9).
    Simulate(SimulateArgs),
    /// Control a running server: pause, resume, reset, status, set KEY=VALUE...
    Ctl {
        /// Service-name prefix of the server (`vibroplant serve --prefix`).
        #[arg(long, default_value = vibroplant_schemas::DEFAULT_PREFIX)]
        prefix: String,
        /// iceoryx2 domain of the server (default: $VIBROPLANT_DOMAIN, else vibroplant; root
        /// $VIBROPLANT_DOMAIN_ROOT, else /tmp/iceoryx2/NAME/).
        #[arg(long, value_name = "NAME")]
        domain: Option<String>,
        #[command(subcommand)]
        command: CtlCommand,
    },
    /// Check this machine for real-time use (kernel, CPU, limits, /dev/shm), then
    /// measure a bare 10 kHz timer loop; a table with a fix for each warning.
    Doctor {
        /// Print the report as JSON (stable keys: README "vibroplant doctor").
        #[arg(long)]
        json: bool,
        /// Length of the timer-loop measurement, s.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// The loop's CPU to check (default: the last allowed one, as server.realtime = "auto" takes).
        #[arg(long)]
        cpu: Option<usize>,
    },
    /// Plot a recording (`serve --record`) or a `simulate --csv` run as panels: tray,
    /// frame, armature without its drift, force, and (recordings) the flags.
    Plot {
        /// The run's CSV (header tick,t_s,x1_m,x2_m,x3_m,...,force_n[,flags]).
        #[arg(value_name = "RUN.csv")]
        csv: PathBuf,
        /// Where to write the SVG [default: RUN.svg beside the CSV].
        #[arg(long, value_name = "FILE.svg")]
        out: Option<PathBuf>,
    },
    /// The wire contract's byte layout.
    Schema {
        /// Service-name prefix the JSON's service names use.
        #[arg(long, default_value = vibroplant_schemas::DEFAULT_PREFIX)]
        prefix: String,
        /// Print the layout as JSON (what `schemas/LAYOUT.md` is generated from).
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand, Debug)]
enum CtlCommand {
    /// Freeze the plant (the state is still published).
    Pause,
    Resume,
    /// Zero state, tick 0.
    Reset,
    /// Print the server's status.
    Status,
    /// Change plant or excitation parameters at a tick boundary, e.g. `set plant.m_a=70`.
    Set {
        #[arg(value_name = "KEY=VALUE", required = true)]
        pairs: Vec<String>,
    },
}

#[derive(Args, Debug, Clone)]
struct PlantArgs {
    /// TOML configuration file.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override one key, e.g. --set plant.c2=1500.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

impl PlantArgs {
    fn load(&self) -> Result<Config, String> {
        Config::load(self.config.as_deref(), &self.sets).map_err(|e| e.to_string())
    }
}

#[derive(Args, Debug)]
struct ServeArgs {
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

#[derive(Args, Debug)]
struct ResponseArgs {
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

/// `simulate --stimulus`: chirp, step or multisine instead of (or, with
/// `excitation.source = sum`, on top of) the internal sine.
#[derive(Args, Debug)]
struct StimulusArgs {
    /// Identification stimulus (excitation.source internal becomes external).
    #[arg(long, value_name = "KIND", value_parser = ["chirp", "step", "multisine"], conflicts_with = "force_from")]
    stimulus: Option<String>,
    /// Stimulus amplitude (chirp, multisine: total) or step level, N [default: excitation.amplitude_n].
    #[arg(
        long,
        value_name = "N",
        allow_negative_numbers = true,
        requires = "stimulus"
    )]
    stimulus_n: Option<f64>,
    /// Chirp start / multisine lowest frequency, Hz.
    #[arg(long, value_name = "HZ", default_value_t = 30.0, requires = "stimulus")]
    from_hz: f64,
    /// Chirp end / multisine highest frequency, Hz.
    #[arg(long, value_name = "HZ", default_value_t = 70.0, requires = "stimulus")]
    to_hz: f64,
    /// Chirp sweep law.
    #[arg(long, value_parser = ["log", "linear"], default_value = "log", requires = "stimulus")]
    sweep: String,
    /// Chirp / multisine duration, s [default: the run's --duration]; zero force after.
    #[arg(long, value_name = "S", requires = "stimulus")]
    stimulus_s: Option<f64>,
    /// Step time, s.
    #[arg(long, value_name = "S", default_value_t = 0.0, requires = "stimulus")]
    step_at_s: f64,
    /// Multisine: number of equally spaced lines from --from-hz to --to-hz.
    #[arg(long, value_name = "N", default_value_t = 10, requires = "stimulus")]
    lines: usize,
}

impl StimulusArgs {
    fn stimulus(&self, default_n: f64, run_s: f64) -> Result<Option<Stimulus>, String> {
        let Some(kind) = &self.stimulus else {
            return Ok(None);
        };
        let amplitude_n = self.stimulus_n.unwrap_or(default_n);
        let duration_s = self.stimulus_s.unwrap_or(run_s);
        let stimulus = match kind.as_str() {
            "chirp" => Stimulus::Chirp {
                amplitude_n,
                from_hz: self.from_hz,
                to_hz: self.to_hz,
                duration_s,
                sweep: if self.sweep == "linear" {
                    Sweep::Linear
                } else {
                    Sweep::Log
                },
            },
            "step" => Stimulus::Step {
                level_n: amplitude_n,
                at_s: self.step_at_s,
            },
            _ => {
                let n = self.lines.max(1);
                let frequencies_hz = (0..n)
                    .map(|i| {
                        if n == 1 {
                            self.from_hz
                        } else {
                            self.from_hz + (self.to_hz - self.from_hz) * i as f64 / (n - 1) as f64
                        }
                    })
                    .collect();
                Stimulus::Multisine {
                    amplitude_n,
                    frequencies_hz,
                    duration_s,
                }
            }
        };
        stimulus
            .validate()
            .map_err(|e| format!("--stimulus {kind}: {e}"))?;
        Ok(Some(stimulus))
    }
}

#[derive(Args, Debug)]
struct SimulateArgs {
    #[command(flatten)]
    plant: PlantArgs,
    /// Excitation of the paper's Table: nominal (480 N, 314 rad/s), a, b, c, d.
    #[arg(long, value_parser = ["nominal", "a", "b", "c", "d"])]
    case: Option<String>,
    /// Simulated time, s.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 1.6,
        allow_negative_numbers = true
    )]
    duration: f64,
    /// Override integration.integrator: exact (ZOH matrix exponential) or rk4.
    #[arg(long)]
    integrator: Option<Integrator>,
    /// Write every tick as CSV (tick,t_s,x1_m,...,force_n).
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Plot the displacements (SVG).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    /// Print the run's summary as JSON (pinned keys).
    #[arg(long)]
    json: bool,
    /// Replay the `force_n` column of a recording (or simulate CSV) by tick — an
    /// electromagnet plant's `u_a_v,u_b_v` coil voltages — checking every row against
    /// it. `FILE.csv.meta.toml` beside it supplies the configuration and the changes it
    /// was made with. Alias: --input-from.
    #[arg(long, value_name = "FILE.csv", visible_alias = "input-from")]
    force_from: Option<PathBuf>,
    /// With --force-from and no FILE.csv.meta.toml: replay on the default (or --set)
    /// configuration anyway.
    #[arg(long, requires = "force_from")]
    assume_defaults: bool,
    #[command(flatten)]
    stimulus: StimulusArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if !matches!(cli.command, None | Some(Command::Serve(_))) {
        // `vibroplant schema --json | head`: a closed pipe ends the tool quietly, as it
        // does every Unix filter. The server keeps Rust's default (SIGPIPE ignored, the
        // write fails): a closed stderr never takes it down.
        // SAFETY: restoring a signal's default disposition has no preconditions.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    }
    let result = match cli.command {
        None => {
            return serve::run(ServeOptions {
                prefix: vibroplant_schemas::DEFAULT_PREFIX.to_owned(),
                ..Default::default()
            });
        }
        Some(Command::Serve(a)) => {
            let opts = ServeOptions {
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
            };
            return serve::run(opts);
        }
        Some(Command::Ctl {
            prefix,
            domain,
            command,
        }) => {
            let command = match command {
                CtlCommand::Pause => ctl::Command::Pause,
                CtlCommand::Resume => ctl::Command::Resume,
                CtlCommand::Reset => ctl::Command::Reset,
                CtlCommand::Status => ctl::Command::Status,
                CtlCommand::Set { pairs } => ctl::Command::Set(pairs),
            };
            return ctl::run(&prefix, domain.as_deref(), &command);
        }
        Some(Command::Design {
            json,
            exciter,
            plant,
        }) => cmd_design(json, exciter.then_some(&plant)),
        Some(Command::Response(a)) => cmd_response(a),
        Some(Command::Modes { plant, json }) => cmd_modes(plant, json),
        Some(Command::Simulate(a)) => cmd_simulate(a),
        Some(Command::Plot { csv, out }) => cmd_plot(&csv, out),
        Some(Command::Doctor { json, seconds, cpu }) => cmd_doctor(json, seconds, cpu),
        Some(Command::Schema { prefix, json }) => {
            if json {
                println!("{}", vibroplant_schemas::layout_json(&prefix));
            } else {
                print!("{}", vibroplant_schemas::layout_markdown());
            }
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vibroplant: {e}");
            ExitCode::from(2)
        }
    }
}

type CmdResult = Result<(), String>;

fn cmd_doctor(json: bool, seconds: f64, cpu: Option<usize>) -> CmdResult {
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(format!("--seconds {seconds}: must be finite and > 0"));
    }
    if !json {
        eprintln!("vibroplant doctor: measuring a bare 10 kHz timer loop for {seconds} s ...");
    }
    let report = doctor::run_doctor(&doctor::DoctorOptions {
        cpu,
        seconds,
        ..Default::default()
    });
    if json {
        let text = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
        println!("{text}");
    } else {
        print!("{}", doctor::format_table(&report));
    }
    Ok(())
}

fn json_out(value: &impl serde::Serialize) -> CmdResult {
    let text = serde_json::to_string_pretty(value).map_err(|e| e.to_string())?;
    println!("{text}");
    Ok(())
}

/// The paper's design table; with `exciter`, the exciter of that configuration after it.
fn cmd_design(json: bool, exciter: Option<&PlantArgs>) -> CmdResult {
    let report = design::design(&design::DesignInputs::default());
    let config = exciter.map(PlantArgs::load).transpose()?;
    if json {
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

/// What `serve` and `simulate` will say of this exciter: the static margin and the
/// start from rest (`Stepper::from_config`), as an electromagnet plant.
fn exciter_verdict(config: &Config) -> Result<(), String> {
    let mut physics = config.physics();
    physics.exciter.kind = vibroplant_plant::ExciterKind::Electromagnet;
    vibroplant_plant::Stepper::from_config(&physics)
        .map(|_| ())
        .map_err(|e| e.to_string())
}

fn warn_free_armature(config: &Config) {
    if config.exciter.is_electromagnet() {
        warn_exciter(config);
    } else if config.plant.armature_is_free() {
        eprintln!("warning: {FREE_ARMATURE_WARNING}");
    }
}

/// An electromagnet plant's stability, as `serve` and `simulate` will judge it: the
/// static margin of `plant.c2` over the magnets' negative stiffness and the start of
/// the built-in supply from rest (docs/exciter.md).
fn warn_exciter(config: &Config) {
    let op = vibroplant_plant::exciter::operating_point(
        &config.exciter,
        &config.plant,
        config.excitation.omega_rad_s,
    );
    match exciter_verdict(config) {
        Ok(()) => eprintln!(
            "exciter: stable: the magnets' negative stiffness is {:.3e} N/m, plant.c2 outweighs it {:.2}-fold (>= {}), and the armature survives the built-in supply switching on from rest",
            op.negative_stiffness_n_m,
            op.stiffness_margin,
            vibroplant_plant::exciter::MIN_STIFFNESS_MARGIN
        ),
        Err(e) => eprintln!("warning: exciter: unstable, serve and simulate refuse it: {e}"),
    }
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

fn cmd_response(a: ResponseArgs) -> CmdResult {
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

fn cmd_modes(plant: PlantArgs, json: bool) -> CmdResult {
    let config = plant.load()?;
    let modes = analysis::modes(&config.plant);
    warn_free_armature(&config);
    if json {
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

/// `vibroplant plot RUN.csv`: the panels of any recording or simulate CSV.
fn cmd_plot(csv: &std::path::Path, out: Option<PathBuf>) -> CmdResult {
    let text = std::fs::read_to_string(csv).map_err(|e| format!("{}: {e}", csv.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| format!("{}: empty file", csv.display()))?
        .split(',')
        .collect();
    let column = |name: &str| header.iter().position(|h| *h == name);
    let need = |name: &str| {
        column(name).ok_or_else(|| {
            format!(
                "{}: no column {name} (header: {}; expected the simulate --csv / serve --record header)",
                csv.display(),
                header.join(",")
            )
        })
    };
    let (ct, cx1, cx2, cx3, cf) = (
        need("t_s")?,
        need("x1_m")?,
        need("x2_m")?,
        need("x3_m")?,
        need("force_n")?,
    );
    let cflags = column("flags");
    let (mut t, mut x, mut f, mut flags) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (i, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != header.len() {
            // A recording cut by a crash ends on a partial line: plot what is whole.
            eprintln!(
                "vibroplant plot: {}: line {} is incomplete; plotting the rows before it",
                csv.display(),
                i + 2
            );
            break;
        }
        let num = |c: usize| -> Result<f64, String> {
            fields[c]
                .parse()
                .map_err(|e| format!("{}: line {}: {}: {e}", csv.display(), i + 2, header[c]))
        };
        t.push(num(ct)?);
        x.push([num(cx1)?, num(cx2)?, num(cx3)?]);
        f.push(num(cf)?);
        if let Some(c) = cflags {
            flags.push(
                fields[c]
                    .parse::<u32>()
                    .map_err(|e| format!("{}: line {}: flags: {e}", csv.display(), i + 2))?,
            );
        }
    }
    let out = out.unwrap_or_else(|| csv.with_extension("svg"));
    let meta = serve::meta_path(csv);
    let mut title = format!(
        "{}: {} ticks, t = {:.3} to {:.3} s",
        csv.file_name().map_or_else(
            || csv.display().to_string(),
            |n| n.to_string_lossy().into_owned()
        ),
        t.len(),
        t.first().copied().unwrap_or(0.0),
        t.last().copied().unwrap_or(0.0)
    );
    if meta.exists() {
        title += " (configuration in its .meta.toml)";
    }
    plot::panels_svg(
        &out,
        &title,
        &t,
        &x,
        Some(&f),
        cflags.map(|_| flags.as_slice()),
    )
    .map_err(|e| e.to_string())?;
    eprintln!("vibroplant plot: {}", out.display());
    Ok(())
}

fn cmd_simulate(a: SimulateArgs) -> CmdResult {
    let mut changes = Vec::new();
    let mut config = match (&a.force_from, &a.plant.config) {
        (Some(rec), None) => {
            // A recording carries its configuration, and its changes, beside it.
            let meta = serve::meta_path(rec);
            if meta.exists() {
                let (config, recorded) = replay::load_meta(&meta, &a.plant.sets)?;
                changes = recorded;
                config
            } else if a.assume_defaults {
                a.plant.load()?
            } else {
                return Err(format!(
                    "--force-from {}: {} is missing, so the run's plant, excitation and changes are unknown; \
                     replaying on the defaults would not be the recorded run. Give --config FILE, or --assume-defaults",
                    rec.display(),
                    meta.display()
                ));
            }
        }
        _ => a.plant.load()?,
    };
    if let Some(case) = &a.case {
        let (p, w) = simulate::case(case).expect("clap restricts --case");
        config.excitation.amplitude_n = p;
        config.excitation.omega_rad_s = w;
    }
    if let Some(i) = a.integrator {
        config.integration.integrator = i;
    }
    let dt = config.integration.dt_s;
    let mut replay = match &a.force_from {
        Some(path) => {
            let replay = Replay::read(path)?;
            if let Some(line) = replay.cut_line {
                eprintln!(
                    "vibroplant: warning: {}: line {line} is cut off (the recording was interrupted); replaying the {} complete rows before it",
                    path.display(),
                    line - 2
                );
            }
            Some(replay)
        }
        None => None,
    };
    if !(a.duration.is_finite() && a.duration >= 0.0) {
        return Err(format!(
            "--duration {} is invalid: must be finite and >= 0 (s)",
            a.duration
        ));
    }
    let ticks = match &replay {
        Some(r) => r.steps(),
        None => simulate::run_ticks(a.duration, dt)?,
    };
    let physics_changes = replay::physics_changes(&config, &changes)?;
    let mut forces: Box<dyn simulate::ForceSource> = match replay.take() {
        // The internal source is regenerated exactly (and checked against the
        // recording); only external force is replayed.
        Some(_) if config.excitation.source == Source::Sum => {
            return Err("excitation.source = sum: a recording holds the total force only, so replay cannot separate the internal part; record with source internal or external".into());
        }
        Some(r) => Box::new(r.replay_force(config.excitation.source == Source::External)),
        None => match a
            .stimulus
            .stimulus(config.excitation.amplitude_n, a.duration)?
        {
            Some(stimulus) => {
                if config.excitation.source == Source::Internal {
                    config.excitation.source = Source::External;
                }
                Box::new(vibroplant_plant::StimulusForce { stimulus, dt_s: dt })
            }
            None => Box::new(NoForce),
        },
    };
    let mut writer = match &a.csv {
        Some(path) => {
            let f = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
            let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
            let header = vibroplant_plant::rig::csv_header(config.exciter.is_electromagnet());
            writeln!(w, "{header}").map_err(|e| e.to_string())?;
            Some(w)
        }
        None => None,
    };
    let history = if a.plot.is_some() { 20_000 } else { 0 };
    let started = Instant::now();
    let run = simulate::run_with_changes(
        &config.physics(),
        &physics_changes,
        ticks,
        forces.as_mut(),
        writer.as_mut().map(|w| w as &mut dyn Write),
        history,
    )
    .map_err(|e| e.to_string())?;
    if let Some(mut w) = writer {
        w.flush().map_err(|e| e.to_string())?;
    }
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(path) = &a.plot {
        let t: Vec<f64> = run.history.iter().map(|h| h.0).collect();
        let x: Vec<[f64; 3]> = run.history.iter().map(|h| h.1).collect();
        let mut title = format!(
            "P = {} N, omega = {} rad/s, {} integrator",
            config.excitation.amplitude_n,
            config.excitation.omega_rad_s,
            config.integration.integrator
        );
        // Name what differs from the paper's plant, so a figure says what it shows.
        if !a.plant.sets.is_empty() {
            title += &format!("; {}", a.plant.sets.join(", "));
        }
        if let Some(file) = &a.plant.config {
            title += &format!("; --config {}", file.display());
        }
        if let Some(kind) = &a.stimulus.stimulus {
            title += &format!("; --stimulus {kind}");
        }
        plot::panels_svg(path, &title, &t, &x, None, None).map_err(|e| e.to_string())?;
    }
    if config.plant.armature_is_free() && config.excitation.source != Source::External {
        eprintln!(
            "warning: {FREE_ARMATURE_WARNING} (here {} m/s)",
            vibroplant_plant::params::number_with(
                simulate::armature_drift_m_s(&config.physics()),
                4
            )
        );
    }
    if a.json {
        #[derive(serde::Serialize)]
        struct Out {
            steps: u64,
            dt_s: f64,
            integrator: String,
            wall_s: f64,
            steps_per_s: f64,
            peak_abs_x_m: [f64; 3],
            peak_abs_x_last_0_1_s_m: [f64; 3],
        }
        return json_out(&Out {
            steps: run.steps,
            dt_s: dt,
            integrator: config.integration.integrator.to_string(),
            wall_s,
            steps_per_s: run.steps as f64 / wall_s,
            peak_abs_x_m: run.peak_m.0,
            peak_abs_x_last_0_1_s_m: run.peak_last_0_1_s_m.0,
        });
    }
    if a.csv.is_none() || a.plot.is_some() {
        let p = run.peak_last_0_1_s_m.0;
        eprintln!(
            "{} steps in {wall_s:.3} s ({:.1} M steps/s); peak |x| over the last 0.1 s: tray {:.4} mm, frame {:.4} mm, armature {:.4} mm",
            run.steps,
            run.steps as f64 / wall_s / 1e6,
            p[0] * 1e3,
            p[1] * 1e3,
            p[2] * 1e3
        );
    }
    Ok(())
}
