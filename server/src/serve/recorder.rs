//! `--record FILE.csv`: every stepped tick, written by a non-RT thread, and the
//! effective configuration beside it (`FILE.csv.meta.toml`) so that
//! `vibroplant simulate --force-from FILE.csv` replays the run bit for bit.
//!
//! Row k is the state at tick k and the total force p applied over [t_k, t_{k+1})
//! (`Stepper::step`'s return value), the `simulate --csv` convention: row 0 is the
//! initial state. `t_s = tick · dt_s`. Floats are printed with Rust's `{}`, the shortest
//! text that parses back to the same `f64`. The loop never waits for the writer: a row
//! that does not fit the channel is lost and counted, and the tick column then has a
//! gap (which replay refuses), so a loss is never silent. Rows are written whole at
//! least every [`FLUSH_PERIOD`], so a killed server leaves a file that ends on a
//! complete row, at most that much behind.

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, TryRecvError};

use super::channels::{DRAIN_PERIOD, LoopCounters, RecordRow};
use super::schedule::Scheduled;
use super::signals;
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
    file: File,
    /// Whole rows not yet written.
    pending: Vec<u8>,
    /// Bytes of the file that end on a complete row.
    complete_bytes: u64,
}

/// Rows reach the file at least this often: the most a `kill -9` can lose (plus the
/// rows the loop had not handed over yet, normally under [`DRAIN_PERIOD`]).
pub const FLUSH_PERIOD: Duration = Duration::from_millis(50);
/// Or as soon as this many bytes are buffered (≈ 700 rows).
const FLUSH_BYTES: usize = 1 << 16;

/// Why a recording could not be started.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("--record: {}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("--record: the configuration does not serialize: {0}")]
    Meta(#[from] toml::ser::Error),
}

/// One `[[replay.change]]` table of the `.meta.toml`: the whole physics from `tick`
/// on (absolute, so the replay needs nothing else), and what changed, for people.
pub(crate) fn change_entry(tick: u64, physics: &[String], what: &str, origin: &str) -> String {
    let sets: Vec<String> = physics.iter().map(|s| format!("{s:?}")).collect();
    format!(
        "\n[[replay.change]]\ntick = {tick}\norigin = \"{origin}\"\nwhat = {what:?}\nset = [{}]\n",
        sets.join(", ")
    )
}

/// Appends a control-plane change to the `.meta.toml` of a running recording.
pub(crate) fn append_change(
    meta: &Path,
    tick: u64,
    physics: &[String],
    what: &str,
) -> io::Result<()> {
    let mut file = std::fs::OpenOptions::new().append(true).open(meta)?;
    file.write_all(change_entry(tick, physics, what, "ctl").as_bytes())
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
    pub(crate) fn create(
        path: &Path,
        config: &Config,
        prefix: &str,
        schedule: &[Scheduled],
    ) -> Result<Self, RecordError> {
        let io = |p: &Path| {
            let path = p.to_owned();
            move |source| RecordError::Io { path, source }
        };
        let meta = meta_path(path);
        let toml = toml::to_string(config)?;
        let mut text = format!(
            "# Effective configuration of `vibroplant serve --prefix {prefix} --record {csv}`.\n\
             # Replay: vibroplant simulate --force-from {csv}\n\
             # The replay.change tables below: every parameter change of the run (--schedule,\n\
             # ctl set), applied before its tick; simulate --force-from applies them the same way.\n\n{toml}",
            csv = path.display()
        );
        for change in schedule {
            text.push_str(&change_entry(
                change.tick,
                &change.physics,
                &change.text,
                "schedule",
            ));
        }
        std::fs::write(&meta, text).map_err(io(&meta))?;
        let mut file = File::create(path).map_err(io(path))?;
        // An electromagnet plant's rows carry its coil columns before `flags`.
        let header = if config.exciter.is_electromagnet() {
            format!(
                "{},{},flags\n",
                vibroplant_plant::CSV_HEADER,
                vibroplant_plant::rig::COIL_COLUMNS
            )
        } else {
            format!("{RECORD_HEADER}\n")
        };
        file.write_all(header.as_bytes()).map_err(io(path))?;
        Ok(Self {
            path: path.to_owned(),
            file,
            pending: Vec::with_capacity(2 * FLUSH_BYTES),
            complete_bytes: header.len() as u64,
        })
    }

    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// Writes rows until the loop hangs up. Runs on its own thread.
    ///
    /// Rows are formatted into a buffer and written whole, at least every
    /// [`FLUSH_PERIOD`]: a `kill -9` loses at most that much (plus what the loop had
    /// not handed over yet), and never leaves a cut line. A write error (disk full) is
    /// reported at once, the file is cut back to its last complete row, and the rest of
    /// the rows are counted as lost; with `required` the server stops.
    pub(crate) fn run(
        mut self,
        rows: Receiver<RecordRow>,
        counters: Arc<LoopCounters>,
        required: bool,
    ) -> Result<RecordReport, String> {
        let mut written = 0u64;
        let mut pending_rows = 0u64;
        let mut failed: Option<io::Error> = None;
        let mut last_flush = Instant::now();
        let mut full = false;
        loop {
            if !full {
                std::thread::sleep(DRAIN_PERIOD);
            }
            let done = loop {
                match rows.try_recv() {
                    Ok(row) if failed.is_none() => {
                        // Writing into a Vec cannot fail.
                        let _ = row.tick.write_csv(&mut self.pending, Some(row.flags));
                        pending_rows += 1;
                        if self.pending.len() >= FLUSH_BYTES {
                            break false;
                        }
                    }
                    // After a write error keep draining, so the loop sees no
                    // back-pressure, and count the rows as lost.
                    Ok(_) => LoopCounters::bump(&counters.record_drops),
                    Err(TryRecvError::Empty) => break false,
                    Err(TryRecvError::Disconnected) => break true,
                }
            };
            // A full buffer is written at once and the channel drained again, unslept.
            full = self.pending.len() >= FLUSH_BYTES;
            let due = done || full || last_flush.elapsed() >= FLUSH_PERIOD;
            if due && failed.is_none() && !self.pending.is_empty() {
                match self.write_pending() {
                    Ok(()) => written += pending_rows,
                    Err(e) => {
                        counters
                            .record_drops
                            .fetch_add(pending_rows, Ordering::Relaxed);
                        say!(
                            "vibroplant serve: --record {}: write failed after {written} rows: {e}; the file ends at its last complete row, later rows are lost (counted){}",
                            self.path.display(),
                            if required {
                                "; stopping (--record-required)"
                            } else {
                                "; the server keeps running (--record-required would stop it)"
                            }
                        );
                        if required {
                            signals::request_stop();
                        }
                        failed = Some(e);
                    }
                }
                self.pending.clear();
                pending_rows = 0;
            }
            if due {
                last_flush = Instant::now();
            }
            if done {
                break;
            }
        }
        if let Some(e) = failed {
            let lost = LoopCounters::get(&counters.record_drops);
            return Err(format!(
                "--record {}: write failed: {e}; {written} rows kept, {lost} lost",
                self.path.display()
            ));
        }
        Ok(RecordReport {
            path: self.path,
            rows: written,
        })
    }

    /// Writes the buffered rows; on an error cuts the file back to where they began.
    fn write_pending(&mut self) -> io::Result<()> {
        let result = self.file.write_all(&self.pending);
        if result.is_ok() {
            self.complete_bytes += self.pending.len() as u64;
        } else {
            let _ = self.file.set_len(self.complete_bytes);
        }
        result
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
        let recording = Recording::create(&csv, &config, "test", &[]).unwrap();
        drop(recording);
        let loaded = Config::load(Some(&meta_path(&csv)), &[]).unwrap();
        assert_eq!(loaded, config);
        let text = std::fs::read_to_string(&csv).unwrap();
        assert_eq!(text, format!("{RECORD_HEADER}\n"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
