//! `vibroplant ctl`: the command line over [`ControlClient`] (iceoryx2
//! request–response on `<prefix>/control`, served by `vibroplant serve`).

use iceoryx2::prelude::*;
use std::process::ExitCode;
use vibroplant_client::{ControlClient, ControlError, Domain};
use vibroplant_schemas::{ControlRequest, op};

/// One control command, as parsed from the command line.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    Pause,
    Resume,
    Reset,
    Status,
    /// `KEY=VALUE` pairs, sent one request each, in order.
    Set(Vec<String>),
}

/// Sends `command` to the server on `prefix` and prints its answers. Exit code 0:
/// done; 1: refused by the server (nothing changed); 2: no server answered, or usage.
pub fn run(prefix: &str, domain: Option<&str>, command: &Command) -> ExitCode {
    set_log_level_from_env_or(LogLevel::Error);
    // Every pair is checked before anything is sent.
    let requests = match requests(command) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("vibroplant ctl: {e}");
            return ExitCode::from(2);
        }
    };
    let domain = match Domain::from_arg(domain) {
        Ok(domain) => domain,
        Err(e) => {
            eprintln!("vibroplant ctl: {e}");
            return ExitCode::from(2);
        }
    };
    match send_all(&domain, prefix, &requests) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e @ (ControlError::Refused { .. } | ControlError::Busy { .. })) => {
            eprintln!("vibroplant ctl: {e}");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("vibroplant ctl: {e}");
            ExitCode::from(2)
        }
    }
}

fn requests(command: &Command) -> Result<Vec<ControlRequest>, String> {
    match command {
        Command::Pause => Ok(vec![ControlRequest::new(op::PAUSE)]),
        Command::Resume => Ok(vec![ControlRequest::new(op::RESUME)]),
        Command::Reset => Ok(vec![ControlRequest::new(op::RESET)]),
        Command::Status => Ok(vec![ControlRequest::new(op::STATUS)]),
        Command::Set(pairs) if pairs.is_empty() => Err("set: expected KEY=VALUE...".into()),
        Command::Set(pairs) => pairs
            .iter()
            .map(|pair| {
                let (key, value) = pair
                    .split_once('=')
                    .ok_or_else(|| format!("set {pair}: expected KEY=VALUE, e.g. plant.m_a=70"))?;
                ControlRequest::set_config(key.trim(), value.trim())
                    .map_err(|e| format!("set {pair}: {e}"))
            })
            .collect(),
    }
}

/// Sends each request and prints each answer; stops at the first refusal.
fn send_all(
    domain: &Domain,
    prefix: &str,
    requests: &[ControlRequest],
) -> Result<(), ControlError> {
    let client = ControlClient::builder()
        .prefix(prefix)
        .domain(domain.clone())
        .create()?;
    for request in requests {
        let response = client.request(*request)?;
        println!("{}", response.message().unwrap_or("(message not UTF-8)"));
    }
    Ok(())
}
