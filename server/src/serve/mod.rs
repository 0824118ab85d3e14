//! `vibroplant serve`: the real-time plant server.
//!
//! Threads and what joins them (the channels: `channels.rs`):
//!
//! ```text
//!  supervisor ──departures, commands──▶ loop (RT) ──TickSample, LoopEvent──▶ telemetry ──▶ status, stderr
//!  (control plane,                       │ state, state_event                                --stats-json, --hgrm-dir
//!   dead-publisher watch)  ◀──acks───────┤
//!                                        └──RecordRow──▶ recorder ──▶ --record FILE.csv
//! ```
//!
//! [`Server::builder`] checks and prepares everything; [`Server::run`] starts the loop
//! (`tick_loop.rs`: the plant, the input state and its iceoryx2 ports), the telemetry and
//! recorder threads, and supervises on the calling thread until the loop ends. Every
//! channel out of the loop is bounded and written with `try_send`. Each thread has its
//! own iceoryx2 node (`transport.rs`).

/// `eprintln!` that never panics: a server whose stderr was closed keeps serving.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

mod channels;
mod control_plane;
mod events;
mod input;
mod overload;
mod pacing;
mod recorder;
mod schedule;
mod server;
mod server_builder;
mod signals;
mod supervisor;
mod telemetry;
mod tick_loop;
mod transport;

#[cfg(test)]
mod tests;

use std::path::PathBuf;
use std::process::ExitCode;

pub use recorder::{RECORD_HEADER, RecordError, meta_path};
pub use schedule::ScheduleError;
pub use server::{Report, ServeError, Server};
pub use server_builder::ServerBuilder;
pub use transport::TransportError;

/// Command-line options of `vibroplant serve`.
#[derive(Debug, Clone, Default)]
pub struct ServeOptions {
    pub config: Option<PathBuf>,
    pub sets: Vec<String>,
    pub prefix: String,
    pub duration_s: Option<f64>,
    pub stats_json: Option<PathBuf>,
    pub hgrm_dir: Option<PathBuf>,
    /// `--events FILE.jsonl`.
    pub events: Option<PathBuf>,
    pub record: Option<PathBuf>,
    pub schedule: Option<PathBuf>,
    pub record_required: bool,
    /// `--domain NAME`: the iceoryx2 domain (else `$VIBROPLANT_DOMAIN`, else `vibroplant`).
    pub domain: Option<String>,
}

impl ServeOptions {
    /// The server these options describe.
    pub fn builder(&self) -> Result<ServerBuilder, ServeError> {
        let config = server::load_config(self.config.as_deref(), &self.sets)?;
        let domain = vibroplant_ipc::Domain::from_arg(self.domain.as_deref())
            .map_err(TransportError::Domain)?;
        let mut builder = Server::builder()
            .config(config)
            .prefix(&self.prefix)
            .domain(domain);
        if let Some(s) = self.duration_s {
            builder = builder.duration_s(s);
        }
        if let Some(p) = &self.record {
            builder = builder.record(p);
        }
        if let Some(p) = &self.stats_json {
            builder = builder.stats_json(p);
        }
        if let Some(p) = &self.hgrm_dir {
            builder = builder.hgrm_dir(p);
        }
        if let Some(p) = &self.events {
            builder = builder.events(p);
        }
        if let Some(p) = &self.schedule {
            builder = builder.schedule(p);
        }
        Ok(builder.record_required(self.record_required))
    }
}

/// Runs the server of `opts` until SIGINT/SIGTERM, the end of `--duration` or a lockstep
/// timeout; the exit code of `vibroplant serve`.
pub fn run(opts: ServeOptions) -> ExitCode {
    match opts
        .builder()
        .and_then(ServerBuilder::create)
        .and_then(Server::run)
    {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            say!("vibroplant serve: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
