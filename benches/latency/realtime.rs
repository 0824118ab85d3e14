//! Row 4: the server in real time at 10 kHz, next to a bare timer loop.
//!
//! For each knob set (off: the defaults, timer slack 1 ns; on: CPU 1, `SCHED_FIFO` 80,
//! `mlockall`, `/dev/cpu_dma_latency` held at 0), `realtime_pairs` pairs of runs, bare loop
//! then server, A B A B … (so a change of the machine's load reaches both), each
//! `realtime_ticks` long. Each pair gives a ratio server ÷ bare of the overruns per 100 k
//! ticks (`(server + 1) / (bare + 1)` on the counts, so a pair without bare overruns stays
//! finite) and of the lateness p99.9; the rows `realtime[_knobs]_vs_bare_*_ratio` are the
//! medians over the pairs. The bare rows add up every bare run; the server rows are the
//! run whose lateness p99.9 is the median of the pairs.
//!
//! - **bare timer**: [`run_bare_timer`] on a thread of this process with `hybrid` timing
//!   (50 µs margin, the server's default) and the same knobs: lateness (wake − deadline),
//!   period, overruns (ticks woken ≥ one period late);
//! - **server**: `vibroplant serve --set server.mode=realtime --duration S --stats-json …
//!   --hgrm-dir …` with the built-in source, and a [`PlantClient`] in this process sleeping
//!   on `state_event` ([`WaitMode::Event`]) that records `receipt − published_at_ns` of
//!   every `PlantState` (same `CLOCK_MONOTONIC`). Lateness, period and overruns come from the
//!   server's `--stats-json` and `.hgrm` files.
//!
//! Both leave out the first `grace_ticks` ticks (the server's `server.grace_ticks`). With
//! the knobs off the server also runs once without a subscriber (`realtime_alone_*`), which
//! separates what the subscriber's wake-ups cost the loop from what the loop costs itself.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use vibroplant::client::testing::{TestServer, unique_prefix};
use vibroplant::client::{ClientError, WaitMode};
use vibroplant::server::histogram::{LatencySummary, new_histogram};
use vibroplant::server::rt::{Knobs, Timing, now_ns, run_bare_timer};

use crate::args::Plan;
use crate::report::{Row, key};

const PERIOD_NS: u64 = 100_000;
const RATE_HZ: u64 = 10_000;

/// One knob set, as `Knobs` for the bare timer and as `--set` pairs for the server.
struct KnobSet {
    name: &'static str,
    /// `""` for the pinned keys, `"_knobs"` for the knobs-on keys.
    infix: &'static str,
    knobs: Knobs,
    sets: &'static [(&'static str, &'static str)],
}

fn knob_sets() -> [KnobSet; 2] {
    [
        KnobSet {
            name: "knobs off",
            infix: "",
            knobs: Knobs::default(),
            sets: &[],
        },
        KnobSet {
            name: "knobs on",
            infix: "_knobs",
            knobs: Knobs {
                cpu: Some(1),
                fifo_priority: Some(80),
                mlockall: true,
                cpu_dma_latency: true,
                timer_slack_ns: Some(1),
            },
            sets: &[
                ("server.cpu", "1"),
                ("server.fifo_priority", "80"),
                ("server.mlockall", "true"),
                ("server.cpu_dma_latency", "true"),
            ],
        },
    ]
}

pub fn rows(binary: &Path, plan: &Plan) -> Result<Vec<Row>, String> {
    let mut rows = Vec::new();
    for set in knob_sets() {
        let bare_key = |what: &str| format!("bare_timer{}_{what}", set.infix);
        let rt_key = |what: &str| format!("realtime{}_{what}", set.infix);

        // Pairs, bare loop then server, interleaved.
        let mut bare: Option<Bare> = None;
        let mut servers = Vec::new();
        let mut overrun_ratios = Vec::new();
        let mut p999_ratios = Vec::new();
        for pair in 1..=plan.realtime_pairs.max(1) {
            let run = bare_timer(&set, plan, plan.realtime_ticks);
            eprintln!(
                "latency: server in real time, {}, pair {pair}: {} ticks at 10 kHz",
                set.name, plan.realtime_ticks
            );
            let server = run_server(binary, &set, plan, true)?;
            overrun_ratios.push((server.overruns + 1) as f64 / (run.overruns + 1) as f64);
            p999_ratios.push(
                server.lateness.p999_ns as f64
                    / run.lateness.value_at_quantile(0.999).max(1) as f64,
            );
            match &mut bare {
                Some(b) => b.add(run),
                None => bare = Some(run),
            }
            servers.push(server);
        }
        let bare = bare.expect("at least one pair");
        servers.sort_by_key(|s| s.lateness.p999_ns);
        let server = servers.swap_remove(servers.len() / 2);
        let alone = if set.infix.is_empty() {
            eprintln!(
                "latency: server in real time, {}, no subscriber: {} ticks at 10 kHz",
                set.name, plan.realtime_ticks
            );
            Some(run_server(binary, &set, plan, false)?)
        } else {
            None
        };
        for (ratio_key, what, ratios) in [
            ("vs_bare_overruns_ratio", "overruns", &mut overrun_ratios),
            ("vs_bare_p999_ratio", "lateness p99.9", &mut p999_ratios),
        ] {
            rows.push(Row::scalar(
                &rt_key(ratio_key),
                &format!(
                    "server ÷ bare loop, {what}, median of {} interleaved pairs, {}",
                    ratios.len(),
                    set.name
                ),
                median(ratios),
                "×",
                ratios.len() as u64,
                None,
            ));
        }

        rows.push(Row::latency(
            &bare_key("lateness_ns"),
            &format!("bare timer lateness, hybrid, {}", set.name),
            &bare.lateness,
            None,
        ));
        rows.push(Row::latency(
            &bare_key("period_ns"),
            &format!("bare timer period, {}", set.name),
            &bare.period,
            None,
        ));
        rows.push(Row::scalar(
            &bare_key("overruns_per_100k"),
            &format!("bare timer overruns per 100 k ticks, {}", set.name),
            per_100k(bare.overruns, bare.lateness.len()),
            "",
            bare.lateness.len(),
            None,
        ));
        rows.push(Row::latency(
            &rt_key("state_latency_ns"),
            &format!(
                "real-time state latency (published_at_ns → receipt, event), {}",
                set.name
            ),
            &server.state_latency,
            Some(key::IOX_RAW_EVENT_ONE_WAY),
        ));
        // Against the bare loop's row of the same name.
        for (name, what, summary, hgrm) in [
            (
                "lateness_ns",
                "tick lateness, hybrid",
                server.lateness,
                server.lateness_hgrm,
            ),
            (
                "period_ns",
                "tick period",
                server.period,
                server.period_hgrm,
            ),
        ] {
            rows.push(Row::server_latency(
                &rt_key(name),
                &format!("real-time {what}, {}", set.name),
                summary,
                hgrm,
                Some(&bare_key(name)),
            ));
        }
        rows.push(Row::server_latency(
            &rt_key("step_ns"),
            &format!(
                "real-time server work per tick (wake → state published), {}",
                set.name
            ),
            server.step,
            server.step_hgrm,
            None,
        ));
        rows.push(Row::scalar(
            &rt_key("overruns_per_100k"),
            &format!("real-time overruns per 100 k ticks, {}", set.name),
            per_100k(server.overruns, server.lateness.count),
            "",
            server.lateness.count,
            Some(&bare_key("overruns_per_100k")),
        ));
        if let Some(alone) = alone {
            rows.push(Row::server_latency(
                "realtime_alone_lateness_ns",
                &format!("real-time tick lateness, {}, no subscriber", set.name),
                alone.lateness,
                alone.lateness_hgrm,
                Some(&bare_key("lateness_ns")),
            ));
            rows.push(Row::scalar(
                "realtime_alone_overruns_per_100k",
                &format!(
                    "real-time overruns per 100 k ticks, {}, no subscriber",
                    set.name
                ),
                per_100k(alone.overruns, alone.lateness.count),
                "",
                alone.lateness.count,
                Some(&bare_key("overruns_per_100k")),
            ));
        }
    }
    debug_assert!(rows.iter().any(|r| r.key == key::REALTIME_LATENESS));
    Ok(rows)
}

/// The bare timer's lateness, period and overruns over `ticks` measured ticks.
struct Bare {
    lateness: Histogram<u64>,
    period: Histogram<u64>,
    overruns: u64,
}

impl Bare {
    fn add(&mut self, other: Bare) {
        self.lateness
            .add(&other.lateness)
            .expect("histograms of one shape add up");
        self.period
            .add(&other.period)
            .expect("histograms of one shape add up");
        self.overruns += other.overruns;
    }
}

fn bare_timer(set: &KnobSet, plan: &Plan, ticks: u64) -> Bare {
    eprintln!("latency: bare timer, {}: {ticks} ticks at 10 kHz", set.name);
    let result = run_bare_timer(
        PERIOD_NS,
        plan.grace_ticks + ticks,
        plan.grace_ticks,
        Timing::default(),
        &set.knobs,
    );
    for report in result.knobs.iter().filter(|r| !r.applied) {
        eprintln!(
            "latency: bare timer: knob {} not applied: {}",
            report.knob, report.detail
        );
    }
    Bare {
        lateness: result.lateness,
        period: result.period,
        overruns: result.overruns,
    }
}

fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

fn per_100k(count: u64, ticks: u64) -> f64 {
    if ticks == 0 {
        f64::NAN
    } else {
        count as f64 * 100_000.0 / ticks as f64
    }
}

struct ServerRun {
    state_latency: Histogram<u64>,
    lateness: LatencySummary,
    lateness_hgrm: String,
    period: LatencySummary,
    period_hgrm: String,
    step: LatencySummary,
    step_hgrm: String,
    overruns: u64,
}

/// A private directory for the server's `--stats-json` and `--hgrm-dir`, removed on drop.
pub struct WorkDir(PathBuf);

impl WorkDir {
    pub fn new(tag: &str) -> Result<Self, String> {
        let dir = std::env::temp_dir().join(format!(
            "vibroplant-bench-{}-{tag}-{}",
            std::process::id(),
            now_ns()
        ));
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        Ok(Self(dir))
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs the server for `plan.grace_ticks + plan.realtime_ticks` ticks; with `subscribe`, a
/// [`PlantClient`](vibroplant::client::PlantClient) here records the state latency.
fn run_server(
    binary: &Path,
    set: &KnobSet,
    plan: &Plan,
    subscribe: bool,
) -> Result<ServerRun, String> {
    let work = WorkDir::new("realtime")?;
    let stats_json = work.path().join("stats.json");
    let hgrm_dir = work.path().join("hgrm");
    let slots = plan.grace_ticks + plan.realtime_ticks;
    let duration_s = slots as f64 / RATE_HZ as f64;
    let mut builder = TestServer::builder()
        .binary(binary)
        .prefix(unique_prefix("bench-realtime"))
        .set("server.mode", "realtime")
        .set("server.grace_ticks", plan.grace_ticks)
        .arg("--duration")
        .arg(duration_s.to_string())
        .arg("--stats-json")
        .arg(&stats_json)
        .arg("--hgrm-dir")
        .arg(&hgrm_dir);
    for (k, v) in set.sets {
        builder = builder.set(*k, *v);
    }
    let server = builder
        .spawn()
        .map_err(|e| format!("starting the real-time server: {e}"))?;
    let mut state_latency = new_histogram();
    if subscribe {
        record_state_latency(&server, duration_s, plan.grace_ticks, &mut state_latency)?;
    }
    let exit = server
        .wait_exit(Duration::from_secs_f64(duration_s + 30.0))
        .map_err(|e| format!("the real-time server: {e}"))?;
    if !exit.status.success() {
        return Err(format!(
            "the real-time server exited with {}:\n{}",
            exit.status, exit.stderr
        ));
    }
    for line in exit
        .stderr
        .lines()
        .filter(|l| l.contains("not applied") || l.contains("warning"))
    {
        eprintln!("latency: server: {line}");
    }

    let text = std::fs::read_to_string(&stats_json)
        .map_err(|e| format!("{}: {e}", stats_json.display()))?;
    let stats: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", stats_json.display()))?;
    let summary = |name: &str| -> Result<LatencySummary, String> {
        serde_json::from_value(stats[name].clone()).map_err(|e| format!("--stats-json {name}: {e}"))
    };
    let hgrm = |name: &str| -> Result<String, String> {
        let path = hgrm_dir.join(format!("{name}.hgrm"));
        std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))
    };
    Ok(ServerRun {
        state_latency,
        lateness: summary("lateness_ns")?,
        lateness_hgrm: hgrm("lateness")?,
        period: summary("period_ns")?,
        period_hgrm: hgrm("period")?,
        step: summary("step_ns")?,
        step_hgrm: hgrm("step")?,
        overruns: stats["overruns"]
            .as_u64()
            .ok_or("--stats-json has no overruns count")?,
    })
}

/// Records `receipt − published_at_ns` of every state after the grace ticks until the
/// server stops by itself (`--duration`).
fn record_state_latency(
    server: &TestServer,
    duration_s: f64,
    grace_ticks: u64,
    state_latency: &mut Histogram<u64>,
) -> Result<(), String> {
    let mut client = server
        .client_builder()
        .wait(WaitMode::Event)
        .create()
        .map_err(|e| format!("connecting to the real-time server: {e}"))?;
    let deadline = Instant::now() + Duration::from_secs_f64(duration_s + 30.0);
    loop {
        match client.next_state(Duration::from_millis(500)) {
            Ok(state) => {
                let received_at_ns = now_ns();
                if state.tick >= grace_ticks {
                    state_latency
                        .saturating_record(received_at_ns.saturating_sub(state.published_at_ns));
                }
            }
            Err(ClientError::ServerGone { .. } | ClientError::Timeout(_)) => return Ok(()),
            Err(e) => return Err(format!("real-time subscriber: {e}")),
        }
        if Instant::now() > deadline {
            return Err("the real-time server did not stop after --duration".into());
        }
    }
}
