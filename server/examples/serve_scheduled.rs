//! `vibroplant serve --schedule` until the CLI flag is wired:
//! `serve_scheduled PREFIX SCHEDULE.toml DURATION_S [KEY=VALUE ...]`.
use std::process::ExitCode;

use vibroplant_server::serve::{ServeOptions, run_scheduled};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [prefix, schedule, duration, sets @ ..] = args.as_slice() else {
        eprintln!("usage: serve_scheduled PREFIX SCHEDULE.toml DURATION_S [KEY=VALUE ...]");
        return ExitCode::from(2);
    };
    run_scheduled(
        ServeOptions {
            prefix: prefix.clone(),
            sets: sets.to_vec(),
            duration_s: Some(duration.parse().expect("DURATION_S")),
            ..Default::default()
        },
        Some(schedule.into()),
    )
}
