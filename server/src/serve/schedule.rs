//! `--schedule FILE.toml`: `set` commands at given simulated times, e.g. the tray load
//! rising from 56.742 kg to 70 kg at t = 2 s:
//!
//! ```toml
//! [[change]]
//! at_s = 2.0
//! set = ["plant.m_a=70"]
//! ```
//!
//! Every change is validated and discretized before the server starts (errors name the
//! change), and the loop applies it right before the tick `round(at_s / dt_s)` is stepped
//! — the same tick in every mode and run, so lockstep results stay deterministic. A
//! change applies once: a control-plane reset does not replay the schedule.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::channels::Retune;
use crate::config::Config;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    change: Vec<Change>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Change {
    /// Simulated time of the change, s.
    at_s: f64,
    /// `KEY=VALUE` like `--set`; plant.* and excitation.* keys only.
    set: Vec<String>,
}

/// One change, ready for the loop.
#[derive(Debug, Clone)]
pub(crate) struct Scheduled {
    /// Applied before this tick is stepped.
    pub tick: u64,
    pub retune: Retune,
    /// `t = 2 s: plant.m_a=70`, for the log.
    pub text: String,
    /// The whole physics from this change on (`Config::physics_sets`), for the
    /// recording's `.meta.toml`.
    pub physics: Vec<String>,
}

/// A schedule that cannot be used: the file and what is wrong, in one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{problem}")]
pub struct ScheduleError {
    pub path: PathBuf,
    /// `--schedule FILE: at_s = 2: plant.m_a = -1 is invalid: ...`
    pub problem: String,
}

/// Reads, validates and discretizes a schedule against the starting `config`; changes
/// come back in tick order.
pub(crate) fn load(path: &Path, config: &Config) -> Result<Vec<Scheduled>, ScheduleError> {
    parse(path, config).map_err(|problem| ScheduleError {
        path: path.to_owned(),
        problem,
    })
}

fn parse(path: &Path, config: &Config) -> Result<Vec<Scheduled>, String> {
    let origin = path.display();
    let text = std::fs::read_to_string(path).map_err(|e| format!("--schedule {origin}: {e}"))?;
    let file: File = toml::from_str(&text).map_err(|e| {
        let message = e.message().split_whitespace().collect::<Vec<_>>().join(" ");
        format!("--schedule {origin}: {message} (expected [[change]] tables with at_s = <s> and set = [\"KEY=VALUE\", ...])")
    })?;
    let mut changes = file.change;
    if let Some(bad) = changes
        .iter()
        .find(|c| !(c.at_s.is_finite() && c.at_s >= 0.0))
    {
        return Err(format!(
            "--schedule {origin}: at_s = {} must be finite and >= 0 (s)",
            bad.at_s
        ));
    }
    changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    let dt_s = config.integration.dt_s;
    let mut live = config.clone();
    let mut out = Vec::with_capacity(changes.len());
    for change in changes {
        for set in &change.set {
            let fail =
                |message: String| format!("--schedule {origin}: at_s = {}: {message}", change.at_s);
            let (key, value) = set
                .split_once('=')
                .ok_or_else(|| fail(format!("`{set}`: expected KEY=VALUE, e.g. plant.m_a=70")))?;
            let key = key.trim();
            if !(key.starts_with("plant.") || key.starts_with("excitation.")) {
                return Err(fail(format!(
                    "`{key}`: only plant.* and excitation.* keys can change while running"
                )));
            }
            live = with_set(&live, key, value.trim()).map_err(fail)?;
        }
        let retune = Retune::new(&live)
            .map_err(|e| format!("--schedule {origin}: at_s = {}: {e}", change.at_s))?;
        out.push(Scheduled {
            tick: (change.at_s / dt_s).round() as u64,
            retune,
            text: format!("t = {} s: {}", change.at_s, change.set.join(", ")),
            physics: live.physics_sets(),
        });
    }
    Ok(out)
}

/// `config` with `key = value` applied, checked like `--set` (same messages).
pub(crate) fn with_set(config: &Config, key: &str, value: &str) -> Result<Config, String> {
    config
        .with_sets("set", &[format!("{key}={value}")])
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load_text(text: &str) -> Result<Vec<Scheduled>, String> {
        load_file(text).map_err(|e| e.to_string())
    }

    fn load_file(text: &str) -> Result<Vec<Scheduled>, ScheduleError> {
        let path = std::env::temp_dir().join(format!(
            "vp-schedule-{}-{}.toml",
            std::process::id(),
            text.len()
        ));
        std::fs::write(&path, text).unwrap();
        let result = load(&path, &Config::default());
        std::fs::remove_file(&path).unwrap();
        result
    }

    #[test]
    fn changes_come_in_tick_order_and_accumulate() {
        let changes = load_text(
            "[[change]]\nat_s = 2.0\nset = [\"plant.m_a=70\"]\n\n[[change]]\nat_s = 0.5\nset = [\"excitation.omega_rad_s=300\", \"plant.mu1 = 290\"]\n",
        )
        .unwrap();
        assert_eq!(changes.len(), 2);
        assert_eq!((changes[0].tick, changes[1].tick), (5_000, 20_000));
        assert_eq!(changes[1].text, "t = 2 s: plant.m_a=70");
        assert_eq!(changes[1].retune.stepper.sine().unwrap().omega_rad_s, 300.0);
    }

    #[test]
    fn bad_changes_are_refused_with_the_config_message() {
        let err = load_text("[[change]]\nat_s = 1\nset = [\"plant.m_a=-1\"]\n").unwrap_err();
        assert!(err.contains("at_s = 1: plant.m_a"), "{err}");
        let err = load_text("[[change]]\nat_s = 1\nset = [\"server.mode=fast\"]\n").unwrap_err();
        assert!(err.contains("only plant.* and excitation.*"), "{err}");
        let err = load_text("[[change]]\nat = 1\n").unwrap_err();
        assert!(err.contains("expected [[change]] tables"), "{err}");
        let err = load_text("[[change]]\nat_s = -1\nset = []\n").unwrap_err();
        assert!(err.contains("must be finite and >= 0"), "{err}");
    }
}
