//! Rows, their floors and goals, and the three outputs: markdown, JSON, `.hgrm`.
//!
//! # JSON keys
//!
//! Every row is one top-level key: a latency as `{count, min, p50, p90, p99, p999, max}` in
//! ns, a scalar as a number. The pinned keys of issue 5 ([`key::PINNED`]) carry the
//! `PlantState`-size (128 B) payload and the default knobs; extra keys carry the rest:
//!
//! | extra key | what |
//! |---|---|
//! | `iox_raw_64b_rtt_ns`, `iox_raw_event_64b_rtt_ns`, `udp_blocking_64b_rtt_ns`, `udp_poll_64b_rtt_ns` | the 64 B payload |
//! | `iox_raw_one_way_ns`, `iox_raw_event_one_way_ns` | ping send → peer receipt, 128 B (floor of the state latency) |
//! | `iox_raw_round_trips_per_s` | closed-loop raw round trips/s, poll, 128 B, median of 20 windows (floor of `lockstep_ticks_per_s`) |
//! | `lockstep_ticks_per_s_overall`, `iox_raw_round_trips_per_s_overall` | the same rates over the whole run, stalls included |
//! | `lockstep_bare_ports_rtt_ns` | lockstep with the controller on bare iceoryx2 ports instead of `PlantClient` |
//! | `lockstep_unpinned_rtt_ns` | lockstep, poll, neither side pinned to a CPU |
//! | `lockstep_server_step_ns`, `realtime_step_ns` | the server's own work per tick (its `step_ns`) |
//! | `realtime_period_ns`, `bare_timer_period_ns` | tick-to-tick period |
//! | `realtime_knobs_*`, `bare_timer_knobs_*` | the same rows with the timing knobs on |
//! | `realtime_alone_lateness_ns`, `realtime_alone_overruns_per_100k` | knobs off, the server without a subscriber |
//!
//! Besides the rows: `ratios` (each row against its floor), `goals` (issue 5's goals,
//! measured) and `meta` (date, machine, command, run kind and duration, knobs).

use std::fmt::Write as _;
use std::path::Path;

use hdrhistogram::Histogram;
use serde_json::{Value, json};
use vibroplant::server::histogram::{LatencySummary, write_hgrm_to};

use crate::args::{Options, RowGroup};
use crate::machine::Machine;

/// Row keys that other modules refer to.
pub mod key {
    pub const IOX_RAW: &str = "iox_raw_rtt_ns";
    pub const IOX_RAW_EVENT: &str = "iox_raw_event_rtt_ns";
    pub const IOX_RAW_64B: &str = "iox_raw_64b_rtt_ns";
    pub const IOX_RAW_EVENT_64B: &str = "iox_raw_event_64b_rtt_ns";
    pub const IOX_RAW_ONE_WAY: &str = "iox_raw_one_way_ns";
    pub const IOX_RAW_EVENT_ONE_WAY: &str = "iox_raw_event_one_way_ns";
    pub const IOX_RAW_ROUND_TRIPS_PER_S: &str = "iox_raw_round_trips_per_s";
    pub const LOCKSTEP: &str = "lockstep_rtt_ns";
    pub const LOCKSTEP_EVENT: &str = "lockstep_event_rtt_ns";
    pub const LOCKSTEP_TICKS_PER_S: &str = "lockstep_ticks_per_s";
    pub const UDP_BLOCKING: &str = "udp_blocking_rtt_ns";
    pub const UDP_POLL: &str = "udp_poll_rtt_ns";
    pub const REALTIME_STATE_LATENCY: &str = "realtime_state_latency_ns";
    pub const REALTIME_LATENESS: &str = "realtime_lateness_ns";
    pub const BARE_TIMER_LATENESS: &str = "bare_timer_lateness_ns";
    pub const REALTIME_OVERRUNS: &str = "realtime_overruns_per_100k";
    pub const BARE_TIMER_OVERRUNS: &str = "bare_timer_overruns_per_100k";

    /// The keys issue 5 pins, with the row group that measures each.
    pub const PINNED: [(&str, super::RowGroup); 12] = [
        (IOX_RAW, super::RowGroup::Iox),
        (IOX_RAW_EVENT, super::RowGroup::Iox),
        (LOCKSTEP, super::RowGroup::Lockstep),
        (LOCKSTEP_EVENT, super::RowGroup::Lockstep),
        (LOCKSTEP_TICKS_PER_S, super::RowGroup::Lockstep),
        (UDP_BLOCKING, super::RowGroup::Udp),
        (UDP_POLL, super::RowGroup::Udp),
        (REALTIME_STATE_LATENCY, super::RowGroup::Realtime),
        (REALTIME_LATENESS, super::RowGroup::Realtime),
        (BARE_TIMER_LATENESS, super::RowGroup::Realtime),
        (REALTIME_OVERRUNS, super::RowGroup::Realtime),
        (BARE_TIMER_OVERRUNS, super::RowGroup::Realtime),
    ];
}

/// What a row measured.
#[derive(Debug, Clone)]
pub enum Measure {
    /// A distribution in ns, with its `.hgrm` text (values in µs).
    Latency {
        summary: LatencySummary,
        hgrm: String,
    },
    /// One number, from `samples` samples (0 means nothing was measured).
    Scalar {
        value: f64,
        unit: &'static str,
        samples: u64,
    },
}

#[derive(Debug, Clone)]
pub struct Row {
    pub key: String,
    pub label: String,
    pub measure: Measure,
    /// The key of the row this one is compared to.
    pub floor: Option<String>,
}

impl Row {
    pub fn latency(
        key: &str,
        label: &str,
        histogram: &Histogram<u64>,
        floor: Option<&str>,
    ) -> Self {
        let mut hgrm = Vec::new();
        write_hgrm_to(&mut hgrm, histogram, 1_000.0).expect("writing to a Vec cannot fail");
        Self::server_latency(
            key,
            label,
            LatencySummary::from(histogram),
            String::from_utf8(hgrm).expect("hgrm text is ASCII"),
            floor,
        )
    }

    /// A distribution measured by someone else: its summary (ns) and `.hgrm` text (µs).
    pub fn server_latency(
        key: &str,
        label: &str,
        summary: LatencySummary,
        hgrm: String,
        floor: Option<&str>,
    ) -> Self {
        Self {
            key: key.to_owned(),
            label: label.to_owned(),
            measure: Measure::Latency { summary, hgrm },
            floor: floor.map(str::to_owned),
        }
    }

    pub fn scalar(
        key: &str,
        label: &str,
        value: f64,
        unit: &'static str,
        samples: u64,
        floor: Option<&str>,
    ) -> Self {
        Self {
            key: key.to_owned(),
            label: label.to_owned(),
            measure: Measure::Scalar {
                value,
                unit,
                samples,
            },
            floor: floor.map(str::to_owned),
        }
    }

    pub fn is_empty(&self) -> bool {
        match &self.measure {
            Measure::Latency { summary, .. } => summary.count == 0,
            Measure::Scalar { samples, value, .. } => *samples == 0 || !value.is_finite(),
        }
    }

    pub fn summary(&self) -> Option<&LatencySummary> {
        match &self.measure {
            Measure::Latency { summary, .. } => Some(summary),
            Measure::Scalar { .. } => None,
        }
    }

    pub fn scalar_value(&self) -> Option<f64> {
        match &self.measure {
            Measure::Scalar { value, .. } => Some(*value),
            Measure::Latency { .. } => None,
        }
    }

    /// Points (1/(1 − percentile), ns) of the `.hgrm` rows, the HdrHistogram plotter's axes;
    /// the maximum is placed at 1/(1 − percentile) = count.
    pub fn curve(&self) -> Vec<(f64, f64)> {
        let Measure::Latency { summary, hgrm } = &self.measure else {
            return Vec::new();
        };
        let mut points = Vec::new();
        for line in hgrm.lines().filter(|l| !l.starts_with('#')) {
            let fields: Vec<f64> = line
                .split_whitespace()
                .map_while(|f| f.parse().ok())
                .collect();
            match fields[..] {
                [value_us, _, _, inverse] => points.push((inverse, value_us * 1_000.0)),
                [value_us, _, count] if count > 0.0 => points.push((count, value_us * 1_000.0)),
                _ => {}
            }
        }
        if points.is_empty() && summary.count > 0 {
            points.push((1.0, summary.p50_ns as f64));
        }
        points
    }
}

/// Every row of one run, in table order.
#[derive(Debug, Default)]
pub struct Report {
    pub rows: Vec<Row>,
}

/// One goal of issue 5, measured.
#[derive(Debug, Clone)]
struct Goal {
    goal: &'static str,
    measured: String,
    met: Option<bool>,
}

impl Report {
    pub fn extend(&mut self, rows: Vec<Row>) {
        self.rows.extend(rows);
    }

    pub fn get(&self, key: &str) -> Option<&Row> {
        self.rows.iter().find(|row| row.key == key)
    }

    pub fn latency_rows(&self) -> impl Iterator<Item = &Row> {
        self.rows
            .iter()
            .filter(|row| matches!(row.measure, Measure::Latency { .. }))
    }

    /// Pinned keys of the selected row groups that no row measured.
    pub fn missing_pinned_keys(&self, options: &Options) -> Vec<&'static str> {
        key::PINNED
            .iter()
            .filter(|(k, group)| options.wants(*group) && self.get(k).is_none())
            .map(|(k, _)| *k)
            .collect()
    }

    fn p(&self, key: &str, pick: fn(&LatencySummary) -> u64) -> Option<f64> {
        self.get(key)
            .and_then(Row::summary)
            .filter(|s| s.count > 0)
            .map(|s| pick(s) as f64)
    }

    fn scalar(&self, key: &str) -> Option<f64> {
        self.get(key).and_then(Row::scalar_value)
    }

    /// Row over floor at p50 and p99 (latency) or value over floor (scalar).
    fn ratios(&self, row: &Row) -> Option<(f64, Option<f64>)> {
        let floor = self.get(row.floor.as_deref()?)?;
        match (&row.measure, &floor.measure) {
            (Measure::Latency { summary: s, .. }, Measure::Latency { summary: f, .. }) => {
                if s.count == 0 || f.count == 0 {
                    return None;
                }
                Some((
                    ratio(s.p50_ns as f64, f.p50_ns as f64),
                    Some(ratio(s.p99_ns as f64, f.p99_ns as f64)),
                ))
            }
            (Measure::Scalar { value: v, .. }, Measure::Scalar { value: f, .. }) => {
                Some((ratio(*v, *f), None))
            }
            _ => None,
        }
    }

    fn goals(&self) -> Vec<Goal> {
        let mut goals = Vec::new();
        let p50 = |s: &LatencySummary| s.p50_ns;
        let p99 = |s: &LatencySummary| s.p99_ns;
        // The lockstep round trip against raw iceoryx2's, same rows; the last two are
        // issue 12's tighter goals.
        let lockstep_vs_raw: [(&'static str, Pick, f64); 4] = [
            (
                "lockstep RTT p50 ≤ 1.3× raw iceoryx2 RTT p50 (poll, 128 B)",
                p50,
                1.3,
            ),
            (
                "lockstep RTT p99 ≤ 2× raw iceoryx2 RTT p99 (poll, 128 B)",
                p99,
                2.0,
            ),
            (
                "lockstep RTT p50 ≤ 1.2× raw iceoryx2 RTT p50 (poll, 128 B; issue 12)",
                p50,
                1.2,
            ),
            (
                "lockstep RTT p99 ≤ 1.5× raw iceoryx2 RTT p99 (poll, 128 B; issue 12)",
                p99,
                1.5,
            ),
        ];
        for (goal, percentile, max_ratio) in lockstep_vs_raw {
            goals.push(ratio_goal(
                goal,
                self.p(key::LOCKSTEP, percentile),
                self.p(key::IOX_RAW, percentile),
                max_ratio,
                &self.pair_us(key::LOCKSTEP, key::IOX_RAW, percentile),
            ));
        }
        let ticks = self.scalar(key::LOCKSTEP_TICKS_PER_S);
        goals.push(Goal {
            goal: "lockstep ≥ 300 k ticks/s (closed loop, poll, median window)",
            measured: ticks.map_or("not measured".to_owned(), |t| {
                format!("{:.0} k ticks/s", t / 1e3)
            }),
            met: ticks.map(|t| t >= 300e3),
        });
        // "p50 ≥ 20× lower than UDP blocking": UDP p50 / lockstep p50 ≥ 20.
        let (udp, lock) = (self.p(key::UDP_BLOCKING, p50), self.p(key::LOCKSTEP, p50));
        goals.push(Goal {
            goal: "lockstep RTT p50 ≥ 20× lower than UDP blocking RTT p50 (128 B)",
            measured: match (udp, lock) {
                (Some(u), Some(l)) => format!(
                    "{:.1}× lower ({})",
                    ratio(u, l),
                    self.pair_us(key::UDP_BLOCKING, key::LOCKSTEP, p50)
                ),
                _ => "not measured".to_owned(),
            },
            met: udp.zip(lock).map(|(u, l)| ratio(u, l) >= 20.0),
        });
        for (knobs, rt, bare) in [
            (
                "knobs off",
                key::REALTIME_LATENESS,
                key::BARE_TIMER_LATENESS,
            ),
            (
                "knobs on",
                "realtime_knobs_lateness_ns",
                "bare_timer_knobs_lateness_ns",
            ),
        ] {
            let goal = if knobs == "knobs off" {
                "real-time lateness p99 ≤ 1.2× bare timer p99 (knobs off)"
            } else {
                "real-time lateness p99 ≤ 1.2× bare timer p99 (knobs on)"
            };
            goals.push(ratio_goal(
                goal,
                self.p(rt, p99),
                self.p(bare, p99),
                1.2,
                &self.pair_us(rt, bare, p99),
            ));
        }
        for (goal, rt, bare) in [
            (
                "real-time overruns ≤ 1.2× bare timer (knobs off)",
                key::REALTIME_OVERRUNS,
                key::BARE_TIMER_OVERRUNS,
            ),
            (
                "real-time overruns ≤ 1.2× bare timer (knobs on)",
                "realtime_knobs_overruns_per_100k",
                "bare_timer_knobs_overruns_per_100k",
            ),
        ] {
            let (measured, met) = match (self.scalar(rt), self.scalar(bare)) {
                (Some(r), Some(b)) => (
                    format!("{r:.1} vs {b:.1} per 100 k ticks"),
                    // Both 0 is as good as the floor; a floor of 0 makes any overrun a miss.
                    Some(r <= 1.2 * b),
                ),
                _ => ("not measured".to_owned(), None),
            };
            goals.push(Goal {
                goal,
                measured,
                met,
            });
        }
        // Issue 12's acceptance, on the interleaved pairs (median of server ÷ bare).
        for (goal, key) in [
            (
                "server ÷ bare overruns ≤ 1.2×, median of interleaved pairs (knobs off)",
                "realtime_vs_bare_overruns_ratio",
            ),
            (
                "server ÷ bare lateness p99.9 ≤ 1.2×, median of interleaved pairs (knobs off)",
                "realtime_vs_bare_p999_ratio",
            ),
            (
                "server ÷ bare overruns ≤ 1.2×, median of interleaved pairs (knobs on)",
                "realtime_knobs_vs_bare_overruns_ratio",
            ),
            (
                "server ÷ bare lateness p99.9 ≤ 1.2×, median of interleaved pairs (knobs on)",
                "realtime_knobs_vs_bare_p999_ratio",
            ),
        ] {
            let value = self.scalar(key);
            goals.push(Goal {
                goal,
                measured: value.map_or("not measured".to_owned(), |v| format!("{v:.2}×")),
                met: value.map(|v| v <= 1.2),
            });
        }
        goals
    }

    fn pair_us(&self, a: &str, b: &str, pick: fn(&LatencySummary) -> u64) -> String {
        match (self.p(a, pick), self.p(b, pick)) {
            (Some(x), Some(y)) => format!("{:.2} vs {:.2} µs", x / 1e3, y / 1e3),
            _ => String::new(),
        }
    }

    pub fn markdown(&self, machine: &Machine, options: &Options, duration_s: f64) -> String {
        let mut out = String::new();
        let us = |ns: u64| format!("{:.2}", ns as f64 / 1e3);
        let _ = writeln!(
            out,
            "## vibroplant latency, {} run, {}\n",
            if options.quick { "quick" } else { "full" },
            machine.date
        );
        let _ = writeln!(out, "Machine: {}.  ", machine.describe());
        let _ = writeln!(out, "Command: `{}`.  ", command(options));
        let _ = writeln!(
            out,
            "Duration: {duration_s:.0} s. Load average at the end: {}.\n",
            crate::machine::load_average()
        );
        let _ = writeln!(
            out,
            "| row | key | count | min µs | p50 µs | p90 µs | p99 µs | p99.9 µs | max µs | floor | p50 × | p99 × |"
        );
        let _ = writeln!(out, "|---|---|--:|--:|--:|--:|--:|--:|--:|---|--:|--:|");
        for row in self.latency_rows() {
            let s = row.summary().expect("latency row");
            let (r50, r99) = match self.ratios(row) {
                Some((a, Some(b))) => (format!("{a:.2}"), format!("{b:.2}")),
                _ => ("—".to_owned(), "—".to_owned()),
            };
            let _ = writeln!(
                out,
                "| {} | `{}` | {} | {} | {} | {} | {} | {} | {} | {} | {r50} | {r99} |",
                row.label,
                row.key,
                s.count,
                us(s.min_ns),
                us(s.p50_ns),
                us(s.p90_ns),
                us(s.p99_ns),
                us(s.p999_ns),
                us(s.max_ns),
                row.floor
                    .as_deref()
                    .map_or("—".to_owned(), |f| format!("`{f}`")),
            );
        }
        let _ = writeln!(out, "\n| row | key | value | floor | × |");
        let _ = writeln!(out, "|---|---|--:|---|--:|");
        for row in &self.rows {
            let Measure::Scalar { value, unit, .. } = &row.measure else {
                continue;
            };
            let ratio = self
                .ratios(row)
                .map_or("—".to_owned(), |(r, _)| format_ratio(r));
            let _ = writeln!(
                out,
                "| {} | `{}` | {} {unit} | {} | {ratio} |",
                row.label,
                row.key,
                format_scalar(*value),
                row.floor
                    .as_deref()
                    .map_or("—".to_owned(), |f| format!("`{f}`")),
            );
        }
        let _ = writeln!(out, "\n| goal | measured | met |");
        let _ = writeln!(out, "|---|---|---|");
        for goal in self.goals() {
            let met = match goal.met {
                Some(true) => "met",
                Some(false) => "**missed**",
                None => "—",
            };
            let _ = writeln!(out, "| {} | {} | {met} |", goal.goal, goal.measured);
        }
        out
    }

    pub fn json(&self, machine: &Machine, options: &Options, duration_s: f64) -> Value {
        let mut doc = serde_json::Map::new();
        let mut ratios = serde_json::Map::new();
        for row in &self.rows {
            let value = match &row.measure {
                Measure::Latency { summary, .. } => {
                    serde_json::to_value(summary).expect("LatencySummary serializes")
                }
                Measure::Scalar { value, .. } => json!(value),
            };
            doc.insert(row.key.clone(), value);
            if let (Some(floor), Some((a, b))) = (&row.floor, self.ratios(row)) {
                let mut r = serde_json::Map::new();
                r.insert("floor".into(), json!(floor));
                match b {
                    Some(b) => {
                        r.insert("p50".into(), json_ratio(a));
                        r.insert("p99".into(), json_ratio(b));
                    }
                    None => {
                        r.insert("value".into(), json_ratio(a));
                    }
                }
                ratios.insert(row.key.clone(), Value::Object(r));
            }
        }
        doc.insert("ratios".into(), Value::Object(ratios));
        let goals: Vec<Value> = self
            .goals()
            .into_iter()
            .map(|g| json!({"goal": g.goal, "measured": g.measured, "met": g.met}))
            .collect();
        doc.insert("goals".into(), Value::Array(goals));
        doc.insert(
            "meta".into(),
            json!({
                "date": machine.date,
                "machine": machine.json(),
                "command": command(options),
                "quick": options.quick,
                "duration_s": (duration_s * 10.0).round() / 10.0,
                "rows": self.rows.iter().map(|r| json!({"key": r.key, "label": r.label})).collect::<Vec<_>>(),
                "payloads": "pinned keys: PlantState-size payload (128 B) in both directions for raw \
                             iceoryx2 and UDP, ForceCommand (40 B) → PlantState (128 B) for lockstep; \
                             keys with _64b: 64 B",
            }),
        );
        Value::Object(doc)
    }

    pub fn write_hgrms(&self, dir: &Path) -> std::io::Result<()> {
        std::fs::create_dir_all(dir)?;
        for row in self.latency_rows() {
            if let Measure::Latency { hgrm, .. } = &row.measure {
                std::fs::write(dir.join(format!("{}.hgrm", row.key)), hgrm)?;
            }
        }
        Ok(())
    }
}

/// A goal "a ≤ limit × b".
/// Which value of a latency summary a goal compares (`p50_ns`, `p99_ns`, …).
type Pick = fn(&LatencySummary) -> u64;

fn ratio_goal(goal: &'static str, a: Option<f64>, b: Option<f64>, limit: f64, what: &str) -> Goal {
    let (measured, met) = match (a, b) {
        (Some(a), Some(b)) => {
            let r = ratio(a, b);
            (format!("{r:.2}× ({what})"), Some(r <= limit))
        }
        _ => ("not measured".to_owned(), None),
    };
    Goal {
        goal,
        measured,
        met,
    }
}

fn ratio(a: f64, b: f64) -> f64 {
    if b == 0.0 {
        if a == 0.0 { 1.0 } else { f64::INFINITY }
    } else {
        a / b
    }
}

fn json_ratio(r: f64) -> Value {
    if r.is_finite() {
        json!((r * 1000.0).round() / 1000.0)
    } else {
        Value::Null
    }
}

fn format_ratio(r: f64) -> String {
    if r.is_finite() {
        format!("{r:.2}")
    } else {
        "∞ (floor 0)".to_owned()
    }
}

fn format_scalar(value: f64) -> String {
    if value.abs() >= 1_000.0 {
        format!("{value:.0}")
    } else {
        format!("{value:.1}")
    }
}

/// The command line that reproduces the run.
pub fn command(options: &Options) -> String {
    let mut command = "cargo bench --bench latency --".to_owned();
    if options.quick {
        command.push_str(" --quick");
    }
    if let Some(path) = &options.json {
        let _ = write!(command, " --json {}", path.display());
    }
    if let Some(dir) = &options.hgrm_dir {
        let _ = write!(command, " --hgrm-dir {}", dir.display());
    }
    if let Some(path) = &options.plot {
        let _ = write!(command, " --plot {}", path.display());
    }
    if options.rows.len() < 4 {
        let names: Vec<&str> = [
            (RowGroup::Iox, "iox"),
            (RowGroup::Lockstep, "lockstep"),
            (RowGroup::Udp, "udp"),
            (RowGroup::Realtime, "realtime"),
        ]
        .iter()
        .filter(|(g, _)| options.wants(*g))
        .map(|(_, n)| *n)
        .collect();
        let _ = write!(command, " --rows {}", names.join(","));
    }
    command
}
