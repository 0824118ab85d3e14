//! `--record FILE.csv`: every stepped tick, written by a non-RT thread, and the
//! effective configuration beside it (`FILE.csv.meta.toml`) so that
//! `vibroplant simulate --force-from FILE.csv` replays the run bit for bit.
//!
//! Row k is the state at tick k and the total force p applied over [t_k, t_{k+1})
//! (`Stepper::step`'s return value), the `simulate --csv` convention: row 0 is the
//! initial state. `t_s = tick · dt_s`. Floats are printed with Rust's `{}`, the shortest
//! text that parses back to the same `f64`. The loop never waits for the writer: a row
//! that does not fit the channel is lost and counted, and the tick column then has a
//! gap (which replay refuses), so a loss is never silent.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;

use crossbeam_channel::{Receiver, TryRecvError};

use super::channels::{Counters, DRAIN_PERIOD, RecordRow};
use crate::config::Config;

/// The recording's header: `simulate --csv`'s columns (`vibroplant_plant::CSV_HEADER`) plus `flags`.
pub const RECORD_HEADER: &str = "tick,t_s,x1_m,x2_m,x3_m,v1_m_s,v2_m_s,v3_m_s,force_n,flags";

/// The sidecar with the effective configuration: `<FILE.csv>.meta.toml`.
pub fn meta_path(csv: &Path) -> PathBuf {
    PathBuf::from(format!("{}.meta.toml", csv.display()))
}

/// An open recording, before its thread starts.
#[derive(Debug)]
pub(crate) struct Recording {
    path: PathBuf,
    out: BufWriter<File>,
}

/// Why a recording could not be started.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("--record: {}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("--record: the configuration does not serialize: {0}")]
    Meta(#[from] toml::ser::Error),
}

/// What the recorder wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct RecordReport {
    pub path: PathBuf,
    pub rows: u64,
}

impl Recording {
    /// Creates the CSV (header written) and its `.meta.toml`. Done before the loop
    /// starts, so a bad path refuses to start the server.
    pub(crate) fn create(path: &Path, config: &Config, prefix: &str) -> Result<Self, RecordError> {
        let io = |p: &Path| {
            let path = p.to_owned();
            move |source| RecordError::Io { path, source }
        };
        let meta = meta_path(path);
        let toml = toml::to_string(config)?;
        let text = format!(
            "# Effective configuration of `vibroplant serve --prefix {prefix} --record {csv}`.\n\
             # Replay: vibroplant simulate --force-from {csv}\n\n{toml}",
            csv = path.display()
        );
        std::fs::write(&meta, text).map_err(io(&meta))?;
        let file = File::create(path).map_err(io(path))?;
        let mut out = BufWriter::with_capacity(1 << 20, file);
        writeln!(out, "{RECORD_HEADER}").map_err(io(path))?;
        Ok(Self {
            path: path.to_owned(),
            out,
        })
    }

    /// Writes rows until the loop hangs up, then flushes. Runs on its own thread.
    pub(crate) fn run(
        mut self,
        rows: Receiver<RecordRow>,
        counters: Arc<Counters>,
    ) -> Result<RecordReport, String> {
        let mut written = 0u64;
        let mut result = Ok(());
        loop {
            std::thread::sleep(DRAIN_PERIOD);
            let done = loop {
                match rows.try_recv() {
                    Ok(row) if result.is_ok() => {
                        result = self.write(&row);
                        written += u64::from(result.is_ok());
                    }
                    // After a write error keep draining, so the loop sees no
                    // back-pressure, and count the rows as lost.
                    Ok(_) => {
                        counters.record_drops.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(TryRecvError::Empty) => break false,
                    Err(TryRecvError::Disconnected) => break true,
                }
            };
            if done {
                break;
            }
        }
        let result = result.and_then(|()| self.out.flush());
        result.map_err(|e| format!("--record: {}: {e}", self.path.display()))?;
        Ok(RecordReport {
            path: self.path,
            rows: written,
        })
    }

    fn write(&mut self, r: &RecordRow) -> io::Result<()> {
        r.tick.write_csv(&mut self.out, Some(r.flags))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_simulate_plus_flags() {
        assert_eq!(
            RECORD_HEADER,
            format!("{},flags", vibroplant_plant::CSV_HEADER)
        );
    }

    #[test]
    fn meta_round_trips_through_config_load() {
        let mut config = Config::default();
        config.plant.mu1 = 290.5;
        config.excitation.source = crate::config::Source::External;
        config.server.mode = crate::config::Mode::Lockstep;
        config.integration.dt_s = 2e-4;
        config.server.rate_hz = 5000.0;
        let dir = std::env::temp_dir().join(format!("vp-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("run.csv");
        let recording = Recording::create(&csv, &config, "test").unwrap();
        drop(recording);
        let loaded = Config::load(Some(&meta_path(&csv)), &[]).unwrap();
        assert_eq!(loaded, config);
        let text = std::fs::read_to_string(&csv).unwrap();
        assert_eq!(text, format!("{RECORD_HEADER}\n"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
