//! `simulate --force-from`: what a recording's `.meta.toml` says about its run — the
//! configuration, and every parameter change with the tick it took effect
//! (`[[replay.change]]`, written by `--schedule` at start and by `ctl set` as it is
//! applied) — turned into what `simulate` applies.

use std::path::Path;

use serde::Deserialize;
use vibroplant_plant::simulate::Change;
use vibroplant_server::config::Config;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReplaySection {
    #[serde(default)]
    change: Vec<RecordedChange>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedChange {
    pub tick: u64,
    /// `schedule` or `ctl`.
    pub origin: String,
    /// What changed, for people (`plant.m_a=70`).
    #[serde(default)]
    pub what: String,
    /// The whole physics from `tick` on.
    pub set: Vec<String>,
}

/// The configuration of a recording (with `--set` overrides) and its changes, in tick order.
pub fn load_meta(meta: &Path, sets: &[String]) -> Result<(Config, Vec<RecordedChange>), String> {
    let origin = meta.display().to_string();
    let text = std::fs::read_to_string(meta).map_err(|e| format!("{origin}: {e}"))?;
    let mut table: toml::Table =
        toml::from_str(&text).map_err(|e| format!("{origin}: malformed TOML: {}", e.message()))?;
    let section: ReplaySection = match table.remove("replay") {
        Some(value) => value
            .try_into()
            .map_err(|e: toml::de::Error| format!("{origin}: [replay]: {}", e.message()))?,
        None => ReplaySection::default(),
    };
    let rest = toml::to_string(&table).map_err(|e| format!("{origin}: {e}"))?;
    let config = Config::from_toml(&origin, &rest, sets).map_err(|e| e.to_string())?;
    let mut changes = section.change;
    changes.sort_by_key(|c| c.tick);
    Ok((config, changes))
}

/// The physics configuration from each change on, or a refusal naming what a replay
/// cannot reproduce.
pub fn physics_changes(config: &Config, changes: &[RecordedChange]) -> Result<Vec<Change>, String> {
    let mut live = config.clone();
    let mut out = Vec::with_capacity(changes.len());
    for change in changes {
        let origin = format!(
            "[[replay.change]] at tick {} ({}: {})",
            change.tick, change.origin, change.what
        );
        let next = live
            .with_sets(&origin, &change.set)
            .map_err(|e| e.to_string())?;
        if next.excitation.source != live.excitation.source {
            return Err(format!(
                "{origin}: excitation.source changes from {:?} to {:?}: a recording holds the total force only, so a replay cannot follow a change of source; replay the part before tick {}",
                live.excitation.source, next.excitation.source, change.tick
            ));
        }
        live = next;
        out.push(Change {
            tick: change.tick,
            config: live.physics(),
            text: change.what.clone(),
        });
    }
    Ok(out)
}
