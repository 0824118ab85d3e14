//! `vibroplant ctl`: the command line over [`ControlClient`] (iceoryx2
//! request–response on `<prefix>/control`, served by `vibroplant serve`).

use clap::{Args, Subcommand};
use iceoryx2::prelude::*;
use std::process::ExitCode;
use vibroplant_client::{ControlClient, ControlError, Domain};
use vibroplant_schemas::{ControlRequest, op};

#[derive(Args, Debug)]
pub struct CtlArgs {
    /// Service-name prefix of the server (`vibroplant serve --prefix`).
    #[arg(long, default_value = vibroplant_schemas::DEFAULT_PREFIX)]
    prefix: String,
    /// iceoryx2 domain of the server (default: $VIBROPLANT_DOMAIN, else vibroplant; root
    /// $VIBROPLANT_DOMAIN_ROOT, else /tmp/iceoryx2/NAME/).
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
    #[command(subcommand)]
    command: CtlCommand,
}

/// One control command, as parsed from the command line.
#[derive(Subcommand, Debug, Clone, PartialEq)]
pub enum CtlCommand {
    /// Freeze the plant (the state is still published).
    Pause,
    Resume,
    /// Zero state, tick 0.
    Reset,
    /// Print the server's status.
    Status,
    /// Change plant or excitation parameters at a tick boundary, e.g. `set plant.m_a=70`.
    Set {
        // Sent one request each, in order.
        #[arg(value_name = "KEY=VALUE", required = true)]
        pairs: Vec<String>,
    },
}

/// Sends the command to the server on `--prefix` and prints its answers. Exit code 0:
/// done; 1: refused by the server (nothing changed); 2: no server answered, or usage.
pub fn run(a: CtlArgs) -> ExitCode {
    let CtlArgs {
        prefix,
        domain,
        command,
    } = a;
    set_log_level_from_env_or(LogLevel::Error);
    // Every pair is checked before anything is sent.
    let requests = match requests(&command) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("vibroplant ctl: {e}");
            return ExitCode::from(2);
        }
    };
    let domain = match Domain::from_arg(domain.as_deref()) {
        Ok(domain) => domain,
        Err(e) => {
            eprintln!("vibroplant ctl: {e}");
            return ExitCode::from(2);
        }
    };
    match send_all(&domain, &prefix, &requests) {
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

fn requests(command: &CtlCommand) -> Result<Vec<ControlRequest>, String> {
    match command {
        CtlCommand::Pause => Ok(vec![ControlRequest::new(op::PAUSE)]),
        CtlCommand::Resume => Ok(vec![ControlRequest::new(op::RESUME)]),
        CtlCommand::Reset => Ok(vec![ControlRequest::new(op::RESET)]),
        CtlCommand::Status => Ok(vec![ControlRequest::new(op::STATUS)]),
        CtlCommand::Set { pairs } if pairs.is_empty() => Err("set: expected KEY=VALUE...".into()),
        CtlCommand::Set { pairs } => pairs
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
