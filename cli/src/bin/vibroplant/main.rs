//! `vibroplant`: the plant server and its offline tools. This file parses the command
//! line and hands it to the command's module (`commands/`).

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod commands;

use commands::{conveying, ctl, design, doctor, modes, plot, response, schema, serve, simulate};

/// Real-time plant server for the three-mass vibratory conveyer
#[derive(Parser, Debug)]
#[command(name = "vibroplant", version)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the real-time plant server (the default).
    Serve(serve::ServeArgs),
    /// The paper's design calculator, eq. (12)–(20).
    Design(design::DesignArgs),
    /// Steady-state amplitudes and phases, eq. (9)–(11), and the AFC (Fig. 6).
    Response(response::ResponseArgs),
    /// The product on a sine-moving tray: mean conveying speed, throw number, regime.
    Conveying(conveying::ConveyingArgs),
    /// Natural frequencies and mode shapes of K v = ω² M v.
    Modes(modes::ModesArgs),
    /// Offline fixed-step simulation from rest (Figs. 8, 9).
    Simulate(simulate::SimulateArgs),
    /// Control a running server: pause, resume, reset, status, set KEY=VALUE...
    Ctl(ctl::CtlArgs),
    /// Check this machine for real-time use (kernel, CPU, limits, /dev/shm), then
    /// measure a bare 10 kHz timer loop; a table with a fix for each warning.
    Doctor(doctor::DoctorArgs),
    /// Plot a recording (`serve --record`) or a `simulate --csv` run as panels: tray,
    /// frame, armature without its drift, force, and (recordings) the flags.
    Plot(plot::PlotArgs),
    /// The wire contract's byte layout.
    Schema(schema::SchemaArgs),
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
    // `serve` and `ctl` have exit codes of their own; every other command exits 0 or,
    // on an error, 2.
    let result = match cli.command {
        None => return serve::run_default(),
        Some(Command::Serve(a)) => return serve::run(a),
        Some(Command::Ctl(a)) => return ctl::run(a),
        Some(Command::Design(a)) => design::run(a),
        Some(Command::Response(a)) => response::run(a),
        Some(Command::Modes(a)) => modes::run(a),
        Some(Command::Conveying(a)) => conveying::run(a),
        Some(Command::Simulate(a)) => simulate::run(a),
        Some(Command::Plot(a)) => plot::run(a),
        Some(Command::Doctor(a)) => doctor::run(a),
        Some(Command::Schema(a)) => schema::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vibroplant: {e}");
            ExitCode::from(2)
        }
    }
}
