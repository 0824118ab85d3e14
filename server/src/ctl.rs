//! `vibroplant ctl`: the control plane's command-line client (iceoryx2
//! request–response on `<prefix>/control`, served by `vibroplant serve`).

use iceoryx2::prelude::*;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use vibroplant_schemas::{ControlRequest, ControlResponse, ServiceNames, op};

/// How long to wait for the server's answer.
const RESPONSE_TIMEOUT: Duration = Duration::from_secs(3);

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
/// done; 1: refused by the server (nothing changed); 2: no server answered.
pub fn run(prefix: &str, command: &Command) -> ExitCode {
    set_log_level_from_env_or(LogLevel::Error);
    let requests: Result<Vec<ControlRequest>, String> = match command {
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
    };
    let requests = match requests {
        Ok(r) => r,
        Err(e) => {
            eprintln!("vibroplant ctl: {e}");
            return ExitCode::from(2);
        }
    };
    match send_all(prefix, &requests) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("vibroplant ctl: {e}");
            ExitCode::from(2)
        }
    }
}

/// Sends each request and prints each answer; stops at the first refusal.
fn send_all(prefix: &str, requests: &[ControlRequest]) -> Result<bool, String> {
    let names = ServiceNames::new(prefix);
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| format!("cannot create an iceoryx2 node: {e:?}"))?;
    let service_name: ServiceName = names
        .control
        .as_str()
        .try_into()
        .map_err(|e| format!("invalid prefix `{prefix}`: {e:?}"))?;
    let no_server = || {
        format!(
            "no vibroplant server on prefix `{prefix}`: service `{}` does not exist; start one with `vibroplant serve --prefix {prefix}`",
            names.control
        )
    };
    let service = node
        .service_builder(&service_name)
        .request_response::<ControlRequest, ControlResponse>()
        .open()
        .map_err(|_| no_server())?;
    let client = service
        .client_builder()
        .create()
        .map_err(|e| format!("cannot create a control client: {e:?}"))?;
    for request in requests {
        let pending = client
            .send_copy(*request)
            .map_err(|e| format!("cannot send the request: {e:?}"))?;
        let started = Instant::now();
        let response = loop {
            match pending.receive() {
                Ok(Some(r)) => break *r,
                Ok(None) if started.elapsed() < RESPONSE_TIMEOUT => {
                    std::thread::sleep(Duration::from_millis(1))
                }
                Ok(None) => {
                    return Err(format!(
                        "no answer from the server on `{prefix}` within {} s",
                        RESPONSE_TIMEOUT.as_secs()
                    ));
                }
                Err(e) => return Err(format!("lost the server on `{prefix}`: {e:?}")),
            }
        };
        let message = response.message().unwrap_or("(message not UTF-8)");
        if response.is_ok() {
            println!("{message}");
        } else {
            eprintln!("vibroplant ctl: refused: {message}");
            return Ok(false);
        }
    }
    Ok(true)
}
