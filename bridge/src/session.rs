//! Opening the zenoh session of a bridge or controller: the endpoints of the
//! command line over `--zenoh-config`, loopback and no multicast scouting
//! unless a configuration file says otherwise.

use std::path::Path;

use zenoh::Wait;

/// What to listen on or connect to.
#[derive(Debug, Clone, Default)]
pub struct SessionOptions {
    /// `--zenoh-config FILE`: a zenoh JSON5 configuration (TLS, access
    /// control, …); the endpoints below override its own when given.
    pub config_file: Option<std::path::PathBuf>,
    /// Endpoints to listen on (expose), e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to (attach, zenoh controllers).
    pub connect: Vec<String>,
}

/// Batches of zenoh's RealTime priority queue (zenoh allows 1 to 16, default 2),
/// unless `--zenoh-config` sets them.
pub const REALTIME_QUEUE_BATCHES: u32 = 16;

/// A publisher of lockstep samples (commands, states) on `key`: zenoh's `RealTime`
/// priority, `express` (no batching) and `CongestionControl::Block` (lockstep must
/// lose neither a command nor a state). The bench's ping-pong publishes the same way,
/// so its floor is zenoh's for these samples.
pub fn sample_publisher(
    session: &zenoh::Session,
    key: String,
    encoding: zenoh::bytes::Encoding,
) -> zenoh::Result<zenoh::pubsub::Publisher<'static>> {
    session
        .declare_publisher(key)
        .encoding(encoding)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::RealTime)
        .express(true)
        .wait()
}

/// Why the session could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The configuration file or an endpoint was refused.
    #[error("zenoh configuration: {0}")]
    Config(String),
    /// zenoh could not open the session (e.g. the listen address is in use).
    #[error("opening the zenoh session: {0}")]
    Open(String),
}

/// The zenoh configuration for `mode` (`peer` for expose: it listens;
/// `client` for attach and controllers: they only connect).
pub fn config(options: &SessionOptions, mode: &str) -> Result<zenoh::Config, SessionError> {
    let bad = |e: zenoh::Error| SessionError::Config(e.to_string());
    let mut config = match &options.config_file {
        Some(path) => load(path)?,
        None => {
            let mut config = zenoh::Config::default();
            config
                .insert_json5("mode", &json_string(mode))
                .map_err(bad)?;
            // Only the endpoints given: no discovery of, or by, other sessions.
            config
                .insert_json5("scouting/multicast/enabled", "false")
                .map_err(bad)?;
            config
                .insert_json5("scouting/gossip/enabled", "false")
                .map_err(bad)?;
            config.insert_json5("listen/endpoints", "[]").map_err(bad)?;
            // Room for 16 express (unbatched) RealTime messages in flight instead of
            // zenoh's 2: with 2, a put of a state or force blocks (`Block`) whenever
            // zenoh's sending thread has not run for two samples — on a busy 2-core host
            // the bridge then stalled long enough to drop states and commands.
            config
                .insert_json5(
                    "transport/link/tx/queue/size/real_time",
                    &REALTIME_QUEUE_BATCHES.to_string(),
                )
                .map_err(bad)?;
            config
        }
    };
    if !options.listen.is_empty() {
        config
            .insert_json5("listen/endpoints", &json_list(&options.listen))
            .map_err(bad)?;
    }
    if !options.connect.is_empty() {
        config
            .insert_json5("connect/endpoints", &json_list(&options.connect))
            .map_err(bad)?;
    }
    Ok(config)
}

/// Opens a session with [`config`].
pub fn open(options: &SessionOptions, mode: &str) -> Result<zenoh::Session, SessionError> {
    let config = config(options, mode)?;
    zenoh::open(config)
        .wait()
        .map_err(|e| SessionError::Open(e.to_string()))
}

fn load(path: &Path) -> Result<zenoh::Config, SessionError> {
    zenoh::Config::from_file(path)
        .map_err(|e| SessionError::Config(format!("{}: {e}", path.display())))
}

fn json_string(text: &str) -> String {
    serde_json::Value::String(text.to_owned()).to_string()
}

fn json_list(items: &[String]) -> String {
    serde_json::Value::from(items.to_vec()).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_of_the_command_line_are_used() {
        let options = SessionOptions {
            listen: vec!["tcp/127.0.0.1:17447".into()],
            ..SessionOptions::default()
        };
        let config = config(&options, "peer").unwrap();
        let text = format!("{config}");
        assert!(text.contains("tcp/127.0.0.1:17447"), "{text}");
        let queue = config
            .get_json("transport/link/tx/queue/size/real_time")
            .unwrap();
        assert_eq!(queue, REALTIME_QUEUE_BATCHES.to_string());
    }

    #[test]
    fn a_missing_config_file_is_an_error() {
        let options = SessionOptions {
            config_file: Some("/nonexistent/zenoh.json5".into()),
            ..SessionOptions::default()
        };
        assert!(matches!(
            config(&options, "peer"),
            Err(SessionError::Config(_))
        ));
    }

    #[test]
    fn the_example_tls_configs_parse() {
        for file in ["expose-tls.json5", "attach-tls.json5"] {
            let options = SessionOptions {
                config_file: Some(
                    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                        .join("config")
                        .join(file),
                ),
                ..SessionOptions::default()
            };
            let config = config(&options, "peer").unwrap_or_else(|e| panic!("{file}: {e}"));
            assert!(format!("{config}").contains("tls/"), "{file}");
        }
    }
}
