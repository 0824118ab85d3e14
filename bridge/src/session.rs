//! Opening the zenoh session of a bridge or controller: the endpoints of the
//! command line over `--zenoh-config`, loopback and no multicast scouting
//! unless a configuration file says otherwise, zenoh's user/password
//! authentication with the rig's credentials ([`crate::credentials`]), and no
//! endpoint that authenticates nobody unless `--insecure-listener` says so.

use std::path::Path;

use zenoh::Wait;

use crate::credentials::Credentials;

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
    /// `--credentials FILE`: the rig's credentials (expose: the peers it admits;
    /// attach: its own), unless `config_file` configures authentication itself.
    pub credentials: Option<Credentials>,
    /// `--insecure-listener`: no credentials, and endpoints that authenticate no
    /// peer are allowed: anyone who reaches them can read the states and drive the plant.
    pub insecure: bool,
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
    /// An endpoint that authenticates no peer, without `--insecure-listener`; or
    /// the rig's credentials are missing or readable by others.
    #[error("{0}")]
    Unauthenticated(String),
}

/// The endpoints of `config` that authenticate no peer: any, without zenoh's
/// user/password authentication (a dictionary on a listener, a user and password
/// on a connecting side), except a listener of mutual TLS (`tls/` or `quic/` with
/// `enable_mtls`) or an outgoing TLS connection (the listener's certificate checked).
pub fn unauthenticated(config: &zenoh::Config) -> Vec<String> {
    let set = |key: &str| {
        config
            .get_json(&format!("transport/auth/usrpwd/{key}"))
            .is_ok_and(|v| v != "null")
    };
    let tls = |e: &str| e.starts_with("tls/") || e.starts_with("quic/");
    let mtls = config
        .get_json("transport/link/tls/enable_mtls")
        .is_ok_and(|v| v == "true");
    let dictionary = set("dictionary_file");
    let mut open: Vec<String> = endpoints(config, "listen")
        .into_iter()
        .filter(|e| !(dictionary || tls(e) && mtls))
        .collect();
    let credentials = set("user") && set("password");
    open.extend(
        endpoints(config, "connect")
            .into_iter()
            .filter(|e| !credentials && !tls(e)),
    );
    open
}

/// `listen/endpoints` or `connect/endpoints` of the configuration's mode (zenoh's
/// default `mode` is `peer`; a client never listens).
fn endpoints(config: &zenoh::Config, which: &str) -> Vec<String> {
    let json = |key: &str| {
        config
            .get_json(key)
            .ok()
            .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok())
    };
    let mode = json("mode")
        .and_then(|m| m.as_str().map(str::to_owned))
        .unwrap_or_else(|| "peer".to_owned());
    if which == "listen" && mode == "client" {
        return Vec::new();
    }
    let list = match json(&format!("{which}/endpoints")) {
        Some(serde_json::Value::Object(mut per_mode)) => per_mode.remove(&mode),
        other => other,
    };
    list.as_ref()
        .and_then(serde_json::Value::as_array)
        .into_iter()
        .flatten()
        .filter_map(|e| e.as_str().map(str::to_owned))
        .collect()
}

/// Whether `config` configures authentication of its own (a `--zenoh-config` with
/// TLS certificates or zenoh's user/password).
fn has_own_authentication(config: &zenoh::Config) -> bool {
    [
        "link/tls/root_ca_certificate",
        "link/tls/listen_certificate",
        "link/tls/connect_certificate",
        "auth/usrpwd/user",
        "auth/usrpwd/dictionary_file",
    ]
    .iter()
    .any(|key| {
        config
            .get_json(&format!("transport/{key}"))
            .is_ok_and(|v| v != "null")
    })
}

/// The rig's credentials into `config`: expose (`peer`) admits the peers in the file,
/// attach (`client`) presents them.
fn insert_credentials(
    config: &mut zenoh::Config,
    credentials: &Credentials,
    mode: &str,
) -> Result<(), SessionError> {
    let (user, password) = credentials
        .read()
        .map_err(|e| SessionError::Unauthenticated(e.to_string()))?;
    let file = credentials.file.to_string_lossy().into_owned();
    // One object: zenoh refuses a user without a password (and the reverse).
    let usrpwd = if mode == "client" {
        serde_json::json!({ "user": user, "password": password, "dictionary_file": null })
    } else {
        serde_json::json!({ "user": null, "password": null, "dictionary_file": file })
    };
    config
        .insert_json5("transport/auth/usrpwd", &usrpwd.to_string())
        .map_err(|e| SessionError::Config(e.to_string()))
}

/// The refusal of the endpoints in `open` (none of them authenticates its peer).
fn refusal(open: &[String], mode: &str) -> SessionError {
    let list = open.join(", ");
    SessionError::Unauthenticated(if mode == "client" {
        format!(
            "refusing to connect to {list} without authentication: give the rig's credentials \
             (made by `vibroplant-bridge credentials` on the plant host, copied here), or \
             --insecure-listener to reach an expose bridge started with it"
        )
    } else {
        format!(
            "refusing to listen on {list} without authentication: any local user or host that \
             reaches it could read the plant's states and drive it (loopback is no boundary \
             between users). Make the rig's credentials with `vibroplant-bridge credentials`, \
             or give --insecure-listener to accept that"
        )
    })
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
    if !options.insecure
        && !has_own_authentication(&config)
        && let Some(credentials) = &options.credentials
    {
        insert_credentials(&mut config, credentials, mode)?;
    }
    let open = unauthenticated(&config);
    if !open.is_empty() && !options.insecure {
        return Err(refusal(&open, mode));
    }
    Ok(config)
}

/// Checks `options` for `mode` before the bridge starts anything (certificates,
/// authentication) and says, for its banner, who can connect.
pub fn authentication(options: &SessionOptions, mode: &str) -> Result<String, SessionError> {
    let open = unauthenticated(&config(options, mode)?);
    Ok(match (open.is_empty(), mode == "client") {
        (true, false) => "peers authenticated (zenoh user/password or mutual TLS)".to_owned(),
        (true, true) => "authenticated to it (zenoh user/password or TLS)".to_owned(),
        (false, false) => format!(
            "UNAUTHENTICATED listener {} (--insecure-listener): anyone who reaches it can read \
             the states and drive the plant",
            open.join(", ")
        ),
        (false, true) => format!(
            "UNAUTHENTICATED connection to {} (--insecure-listener): the expose bridge there \
             is not verified",
            open.join(", ")
        ),
    })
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
            insecure: true,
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
    fn an_unauthenticated_endpoint_needs_insecure_listener_loopback_too() {
        for (mode, listen, connect) in [
            ("peer", vec!["tcp/127.0.0.1:17447".to_owned()], vec![]),
            ("client", vec![], vec!["tcp/127.0.0.1:17447".to_owned()]),
        ] {
            let mut options = SessionOptions {
                listen,
                connect,
                ..SessionOptions::default()
            };
            let refused = config(&options, mode).unwrap_err().to_string();
            assert!(
                refused.contains("tcp/127.0.0.1:17447") && refused.contains("--insecure-listener"),
                "{mode}: {refused}"
            );
            options.insecure = true;
            let config = config(&options, mode).unwrap();
            assert_eq!(unauthenticated(&config), ["tcp/127.0.0.1:17447"]);
        }
    }

    #[test]
    fn the_rigs_credentials_authenticate_a_tcp_endpoint() {
        let dir = std::env::temp_dir().join(format!("vibroplant-session-{}", std::process::id()));
        let credentials = Credentials::new(dir.join("credentials"));
        for (mode, listen, connect) in [
            ("peer", vec!["tcp/127.0.0.1:17447".to_owned()], vec![]),
            ("client", vec![], vec!["tcp/127.0.0.1:17447".to_owned()]),
        ] {
            let options = SessionOptions {
                listen,
                connect,
                credentials: Some(credentials.clone()),
                ..SessionOptions::default()
            };
            let _ = std::fs::remove_dir_all(&dir);
            // No credentials yet: refused, naming the command that makes them.
            let refused = config(&options, mode).unwrap_err().to_string();
            assert!(
                refused.contains("vibroplant-bridge credentials"),
                "{refused}"
            );
            credentials.make(false).unwrap();
            let made = config(&options, mode).unwrap();
            assert!(unauthenticated(&made).is_empty(), "{mode}");
            let key = if mode == "client" {
                "user"
            } else {
                "dictionary_file"
            };
            let set = made
                .get_json(&format!("transport/auth/usrpwd/{key}"))
                .unwrap();
            assert_ne!(set, "null", "{mode}");
        }
        let _ = std::fs::remove_dir_all(&dir);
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
            // A file with TLS of its own counts as authenticated (no --insecure-listener).
            assert!(unauthenticated(&config).is_empty(), "{file}");
        }
    }
}
