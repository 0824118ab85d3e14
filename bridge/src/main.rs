//! `vibroplant-bridge`: `expose` a plant server's iceoryx2 services on zenoh
//! (plant host), `attach` them as local iceoryx2 services (controller host).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};
use vibroplant_bridge::attach::{self, AttachOptions};
use vibroplant_bridge::credentials::{self, Credentials};
use vibroplant_bridge::expose::{self, ExposeOptions};
use vibroplant_bridge::pump::PumpOptions;
use vibroplant_bridge::session::SessionOptions;
use vibroplant_ipc::signals::{self, Repeat};

/// A zenoh bridge: controllers on other hosts couple to a vibroplant server
#[derive(Parser, Debug)]
#[command(name = "vibroplant-bridge", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Once, on the plant's host: the rig's credentials (zenoh user/password: only
    /// their holders can connect); copy the file to the controller hosts.
    Credentials {
        /// Where to write them [default: $XDG_CONFIG_HOME/vibroplant/bridge/credentials,
        /// else ~/.config/vibroplant/bridge/credentials]; the file 0600, its directory 0700.
        #[arg(long, value_name = "FILE")]
        file: Option<PathBuf>,
        /// Replace an existing file (a new password: the old one stops working).
        #[arg(long)]
        replace: bool,
    },
    /// On the plant's host: the server's services as zenoh keys vibroplant/<prefix>/….
    Expose {
        /// Endpoint to listen on [default: tcp/127.0.0.1:7447, unless --zenoh-config sets it].
        #[arg(long)]
        listen: Vec<String>,
        #[command(flatten)]
        common: Common,
    },
    /// On the controller's host: local iceoryx2 services mirrored to an expose bridge.
    Attach {
        /// Endpoint of the expose bridge, e.g. tcp/plant-host:7447 [default: --zenoh-config's].
        #[arg(long)]
        connect: Vec<String>,
        /// How long to wait at start for the expose bridge and its server, ms.
        #[arg(long, default_value_t = 5000)]
        connect_timeout_ms: u64,
        #[command(flatten)]
        common: Common,
    },
}

#[derive(Args, Debug)]
struct Common {
    /// The server's service prefix (`vibroplant serve --prefix`), the same on both hosts.
    #[arg(long, default_value = vibroplant_schemas::DEFAULT_PREFIX)]
    prefix: String,
    /// This host's iceoryx2 domain (default: $VIBROPLANT_DOMAIN, else vibroplant; root
    /// $VIBROPLANT_DOMAIN_ROOT, else /tmp/iceoryx2/NAME/).
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
    /// A zenoh JSON5 configuration file (TLS, access control, …); --listen/--connect override its endpoints.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// The rig's credentials (`vibroplant-bridge credentials`) [default:
    /// $XDG_CONFIG_HOME/vibroplant/bridge/credentials, else ~/.config/vibroplant/bridge/credentials].
    #[arg(long, value_name = "FILE")]
    credentials: Option<PathBuf>,
    /// No authentication: on expose, anyone who reaches the listener — any local user,
    /// on loopback too — can read the states and drive the plant; on attach, for an
    /// expose bridge started with it.
    #[arg(long)]
    insecure_listener: bool,
    /// Keep polling without sleeping for this long after the last forwarded sample, µs
    /// (the lockstep round trip's latency; 0 = sleep between polls).
    #[arg(long, default_value_t = 20_000)]
    spin_us: u64,
    /// Write the counters as JSON to FILE at exit.
    #[arg(long)]
    stats_json: Option<PathBuf>,
    /// No status line per second.
    #[arg(long)]
    quiet: bool,
    /// Hand every sample to the bridge thread, lockstep ones too (by default zenoh's
    /// callback answers them itself: see ANSWER_WAIT in the docs). Slower; for comparison.
    #[arg(long)]
    no_callback_answers: bool,
}

impl Common {
    fn pump(&self) -> PumpOptions {
        PumpOptions {
            spin: Duration::from_micros(self.spin_us),
            quiet: self.quiet,
            callback_answers: !self.no_callback_answers,
            stats_json: self.stats_json.clone(),
        }
    }

    /// The session's options: `--zenoh-config`, the credentials, `--insecure-listener`.
    fn session(&self, listen: Vec<String>, connect: Vec<String>) -> SessionOptions {
        SessionOptions {
            config_file: self.zenoh_config.clone(),
            listen,
            connect,
            credentials: self
                .credentials
                .clone()
                .or_else(|| credentials::default_file().ok())
                .map(Credentials::new),
            insecure: self.insecure_listener,
        }
    }
}

/// Listen address unless one is given.
const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = signals::install(Repeat::Ignore) {
        eprintln!("vibroplant-bridge: cannot install the SIGINT/SIGTERM handlers: {e}");
        return ExitCode::from(1);
    }
    let common = match &cli.command {
        Command::Credentials { file, replace } => return make_credentials(file.clone(), *replace),
        Command::Expose { common, .. } | Command::Attach { common, .. } => common,
    };
    let domain = match vibroplant_ipc::Domain::from_arg(common.domain.as_deref()) {
        Ok(domain) => domain,
        Err(e) => {
            eprintln!("vibroplant-bridge: {e}");
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Expose { listen, common } => {
            let listen = if listen.is_empty() && common.zenoh_config.is_none() {
                vec![DEFAULT_LISTEN.to_owned()]
            } else {
                listen
            };
            expose::run(&ExposeOptions {
                prefix: common.prefix.clone(),
                domain,
                session: common.session(listen, Vec::new()),
                pump: common.pump(),
            })
        }
        Command::Attach {
            connect,
            connect_timeout_ms,
            common,
        } => {
            if connect.is_empty() && common.zenoh_config.is_none() {
                eprintln!(
                    "vibroplant-bridge attach: --connect tcp/HOST:PORT (or --zenoh-config FILE) is required"
                );
                return ExitCode::from(2);
            }
            attach::run(&AttachOptions {
                prefix: common.prefix.clone(),
                domain,
                session: common.session(Vec::new(), connect),
                connect_timeout: Duration::from_millis(connect_timeout_ms),
                pump: common.pump(),
            })
        }
        Command::Credentials { .. } => unreachable!("made above"),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vibroplant-bridge: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// `vibroplant-bridge credentials`: exit 0, or 2 with the reason and the fix.
fn make_credentials(file: Option<PathBuf>, replace: bool) -> ExitCode {
    let made = file
        .map_or_else(credentials::default_file, Ok)
        .map(Credentials::new)
        .and_then(|credentials| credentials.make(replace).map(|()| credentials));
    match made {
        Ok(credentials) => {
            println!(
                "vibroplant-bridge credentials: a new password for user `{}` in {} (mode 0600, \
                 its directory 0700): expose admits only the holders of this file; copy it to \
                 the same place on each controller host, mode 0600",
                credentials::USER,
                credentials.file.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("vibroplant-bridge credentials: {e}");
            ExitCode::from(2)
        }
    }
}
