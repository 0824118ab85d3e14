//! Opening the zenoh session of a bridge or controller: the endpoints of the
//! command line over `--zenoh-config`, loopback and no multicast scouting
//! unless a configuration file says otherwise, mutual TLS with the rig's
//! certificates ([`crate::certs`]) on `tls/` endpoints, and no endpoint that
//! authenticates nobody (`tcp/`) unless `--insecure-listener` says so.

use std::path::Path;

use zenoh::Wait;

use crate::certs::{CertDir, Role};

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
    /// `--certs DIR`: the rig's certificates for `tls/` endpoints, unless
    /// `config_file` configures TLS itself.
    pub certs: Option<CertDir>,
    /// `--insecure-listener`: endpoints that authenticate no peer (`tcp/`) are
    /// allowed: anyone who reaches them can read the states and drive the plant.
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
    /// the rig's certificates are missing or readable by others.
    #[error("{0}")]
    Unauthenticated(String),
}

/// The endpoints of `config` that authenticate no peer: a listener that is not
/// mutual TLS (`tls/` or `quic/` with `enable_mtls`), an outgoing connection that
/// is not TLS (the listener's certificate checked).
pub fn unauthenticated(config: &zenoh::Config) -> Vec<String> {
    let tls = |e: &str| e.starts_with("tls/") || e.starts_with("quic/");
    let mtls = config
        .get_json("transport/link/tls/enable_mtls")
        .is_ok_and(|v| v == "true");
    let mut open: Vec<String> = endpoints(config, "listen")
        .into_iter()
        .filter(|e| !(tls(e) && mtls))
        .collect();
    open.extend(endpoints(config, "connect").into_iter().filter(|e| !tls(e)));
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

/// Whether `config` names TLS files of its own (a `--zenoh-config` with TLS).
fn has_own_tls(config: &zenoh::Config) -> bool {
    ["root_ca_certificate", "listen_certificate", "connect_certificate"]
        .iter()
        .any(|key| {
            config
                .get_json(&format!("transport/link/tls/{key}"))
                .is_ok_and(|v| v != "null")
        })
}

/// The rig's certificates for `role` into `config`: the CA as the only trust
/// anchor of a listener, mutual TLS, the role's certificate and key.
fn insert_certs(config: &mut zenoh::Config, certs: &CertDir, role: Role) -> Result<(), SessionError> {
    certs
        .check(role)
        .map_err(|e| SessionError::Unauthenticated(e.to_string()))?;
    let side = match role {
        Role::Expose => "listen",
        Role::Attach => "connect",
    };
    let path = |p: std::path::PathBuf| json_string(&p.to_string_lossy());
    for (key, value) in [
        ("root_ca_certificate".to_owned(), path(certs.ca())),
        (format!("{side}_certificate"), path(certs.certificate(role))),
        (format!("{side}_private_key"), path(certs.private_key(role))),
        ("enable_mtls".to_owned(), "true".to_owned()),
    ] {
        config
            .insert_json5(&format!("transport/link/tls/{key}"), &value)
            .map_err(|e| SessionError::Config(e.to_string()))?;
    }
    Ok(())
}

/// The refusal of the endpoints in `open` (none of them authenticates its peer).
fn refusal(open: &[String], mode: &str) -> SessionError {
    let list = open.join(", ");
    SessionError::Unauthenticated(if mode == "client" {
        format!(
            "refusing to connect to {list} without authentication: whoever listens there \
             would be taken for the plant. Connect to tls/HOST:PORT with the rig's certificates \
             (made by `vibroplant-bridge certs` on the plant host, ca.pem and attach.* copied \
             here), or give --insecure-listener to reach an expose bridge started with it"
        )
    } else {
        format!(
            "refusing to listen on {list} without authentication: any local user or host that \
             reaches it could read the plant's states and drive it (loopback is no boundary \
             between users). Make the rig's certificates with `vibroplant-bridge certs` and \
             listen on tls/ (the default: tls/127.0.0.1:7447), or give --insecure-listener to \
             accept that"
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
    let role = if mode == "client" {
        Role::Attach
    } else {
        Role::Expose
    };
    let any_tls = endpoints(&config, "listen")
        .iter()
        .chain(&endpoints(&config, "connect"))
        .any(|e| e.starts_with("tls/"));
    if any_tls
        && !has_own_tls(&config)
        && let Some(certs) = &options.certs
    {
        insert_certs(&mut config, certs, role)?;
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
        (true, _) => "peers authenticated by mutual TLS".to_owned(),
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
    fn a_tls_endpoint_gets_the_rigs_certificates_and_mutual_tls() {
        let dir = std::env::temp_dir().join(format!("vibroplant-session-{}", std::process::id()));
        let certs = CertDir::new(&dir);
        let options = SessionOptions {
            listen: vec!["tls/127.0.0.1:17447".into()],
            certs: Some(certs.clone()),
            ..SessionOptions::default()
        };
        // No certificates yet: refused, naming the command that makes them.
        let refused = config(&options, "peer").unwrap_err().to_string();
        assert!(refused.contains("vibroplant-bridge certs"), "{refused}");
        certs.make(&[], false).unwrap();
        let made = config(&options, "peer").unwrap();
        assert!(unauthenticated(&made).is_empty());
        let key = made
            .get_json("transport/link/tls/listen_private_key")
            .unwrap();
        assert!(key.contains("expose.key"), "{key}");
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
