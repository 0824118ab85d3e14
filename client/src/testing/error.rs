//! [`TestServerError`]: why a [`TestServer`](super::TestServer) could not be started or
//! stopped.

use std::process::ExitStatus;
use std::time::Duration;

use super::BINARY_ENV;

/// Why a [`TestServer`](super::TestServer) could not be started or stopped.
#[derive(Debug, thiserror::Error)]
pub enum TestServerError {
    /// No `vibroplant` binary was found.
    #[error(
        "no `vibroplant` binary found (looked at: {looked_at}); build it with \
         `cargo build -p vibroplant-cli`, or set {BINARY_ENV}=/path/to/vibroplant"
    )]
    BinaryNotFound {
        /// The places searched, in order.
        looked_at: String,
    },
    /// Starting the process or preparing its files failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The config given to
    /// [`TestServerBuilder::config_toml`](super::TestServerBuilder::config_toml) is not
    /// TOML.
    #[error("config_toml is not valid TOML: {0}")]
    Config(String),
    /// The process exited before its services appeared.
    #[error("`{command}` exited with {status} before serving; its stderr:\n{stderr}")]
    ExitedEarly {
        /// The command line.
        command: String,
        /// How it exited.
        status: ExitStatus,
        /// Everything it wrote to stderr.
        stderr: String,
    },
    /// The services did not appear within the startup timeout.
    #[error("`{command}` did not serve within {timeout:?}; its stderr so far:\n{stderr}")]
    StartTimeout {
        /// The command line.
        command: String,
        /// The startup timeout.
        timeout: Duration,
        /// Everything it wrote to stderr.
        stderr: String,
    },
    /// The process did not exit within the timeout and was killed.
    #[error("the server did not exit within {timeout:?} and was killed; its stderr:\n{stderr}")]
    StopTimeout {
        /// The timeout.
        timeout: Duration,
        /// Everything it wrote to stderr.
        stderr: String,
    },
}
