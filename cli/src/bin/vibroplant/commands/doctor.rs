//! `vibroplant doctor`: is this machine fit for real-time use?

use clap::Args;
use vibroplant_server::doctor;

use super::CmdResult;

#[derive(Args, Debug)]
pub struct DoctorArgs {
    /// Print the report as JSON (stable keys: README "vibroplant doctor").
    #[arg(long)]
    json: bool,
    /// Length of the timer-loop measurement, s.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// The loop's CPU to check (default: the last allowed one, as server.realtime = "auto" takes).
    #[arg(long)]
    cpu: Option<usize>,
}

/// Checks the kernel, CPU, limits and /dev/shm, then measures a bare 10 kHz timer loop.
pub fn run(a: DoctorArgs) -> CmdResult {
    let DoctorArgs { json, seconds, cpu } = a;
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
