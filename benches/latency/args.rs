//! Command line and run sizes.

use std::path::PathBuf;

/// First argument of a re-executed peer process (never given by a user).
pub const PEER_ARG: &str = "__latency-peer";

pub const USAGE: &str = "\
usage: cargo bench --bench latency -- [--quick] [--json FILE] [--hgrm-dir DIR] [--plot FILE.svg]
                                     [--rows iox,lockstep,udp,realtime]

  --quick        CI smoke run (< 1 min): fewer samples; fails when a row has none
  --json FILE    pinned summary keys (ns) plus extras, machine and goals
  --hgrm-dir DIR one HdrHistogram percentile file per latency row (µs)
  --plot FILE    SVG latency-by-percentile plot, one line per row
  --rows LIST    only these row groups (default: all)
Unknown arguments (cargo passes --bench) are ignored.";

/// The four row groups, in table order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowGroup {
    Iox,
    Lockstep,
    Udp,
    Realtime,
}

impl RowGroup {
    const ALL: [RowGroup; 4] = [
        RowGroup::Iox,
        RowGroup::Lockstep,
        RowGroup::Udp,
        RowGroup::Realtime,
    ];

    fn name(self) -> &'static str {
        match self {
            RowGroup::Iox => "iox",
            RowGroup::Lockstep => "lockstep",
            RowGroup::Udp => "udp",
            RowGroup::Realtime => "realtime",
        }
    }
}

#[derive(Debug, Clone)]
pub struct Options {
    pub quick: bool,
    pub json: Option<PathBuf>,
    pub hgrm_dir: Option<PathBuf>,
    pub plot: Option<PathBuf>,
    pub rows: Vec<RowGroup>,
    pub help: bool,
}

impl Options {
    pub fn parse(args: &[String]) -> Result<Self, String> {
        let mut options = Options {
            quick: false,
            json: None,
            hgrm_dir: None,
            plot: None,
            rows: RowGroup::ALL.to_vec(),
            help: false,
        };
        let mut args = args.iter();
        while let Some(arg) = args.next() {
            let (flag, inline) = match arg.split_once('=') {
                Some((flag, value)) if flag.starts_with("--") => (flag, Some(value.to_owned())),
                _ => (arg.as_str(), None),
            };
            let mut value = |name: &str| {
                inline
                    .clone()
                    .or_else(|| args.next().cloned())
                    .ok_or_else(|| format!("{name} needs a value"))
            };
            match flag {
                "--quick" => options.quick = true,
                "--json" => options.json = Some(value("--json")?.into()),
                "--hgrm-dir" => options.hgrm_dir = Some(value("--hgrm-dir")?.into()),
                "--plot" => options.plot = Some(value("--plot")?.into()),
                "--rows" => {
                    let list = value("--rows")?;
                    options.rows = list
                        .split(',')
                        .map(|name| {
                            RowGroup::ALL
                                .into_iter()
                                .find(|g| g.name() == name.trim())
                                .ok_or_else(|| format!("--rows: unknown row group {name:?}"))
                        })
                        .collect::<Result<_, _>>()?;
                }
                "--help" | "-h" => options.help = true,
                // `cargo bench` passes `--bench`; criterion-style filters may follow.
                _ => {}
            }
        }
        Ok(options)
    }

    pub fn wants(&self, group: RowGroup) -> bool {
        self.rows.contains(&group)
    }

    pub fn plan(&self) -> Plan {
        if self.quick { Plan::QUICK } else { Plan::FULL }
    }
}

/// How many samples each row takes. Warm-up samples are taken and thrown away first.
#[derive(Debug, Clone, Copy)]
pub struct Plan {
    /// Busy-poll round trips (raw iceoryx2, UDP spin, lockstep spin).
    pub poll_round_trips: u64,
    /// Round trips that sleep in the kernel (event wake-up, blocking UDP).
    pub sleep_round_trips: u64,
    /// Round trips thrown away before each measurement.
    pub warmup_round_trips: u64,
    /// Closed-loop lockstep ticks timed for the throughput.
    pub throughput_ticks: u64,
    /// Measured real-time ticks per run (after the grace ticks).
    pub realtime_ticks: u64,
    /// Bare-loop / server pairs per knob set, run A B A B … (issue 12: ≥ 5 of 10 s).
    pub realtime_pairs: u64,
    /// Leading real-time ticks left out (the server's `server.grace_ticks` default).
    pub grace_ticks: u64,
}

impl Plan {
    const QUICK: Plan = Plan {
        poll_round_trips: 20_000,
        sleep_round_trips: 5_000,
        warmup_round_trips: 1_000,
        throughput_ticks: 50_000,
        realtime_ticks: 10_000,
        realtime_pairs: 1,
        grace_ticks: 1_000,
    };
    const FULL: Plan = Plan {
        poll_round_trips: 300_000,
        sleep_round_trips: 100_000,
        warmup_round_trips: 5_000,
        throughput_ticks: 1_000_000,
        realtime_ticks: 100_000,
        realtime_pairs: 5,
        grace_ticks: 1_000,
    };
}

/// The one of `all` whose `name` is `text`: how a helper process reads a mode from its
/// command line; else an error naming `what` ("wake mode") and the text.
pub fn parse_named<T: Copy>(
    text: &str,
    all: &[T],
    name: fn(T) -> &'static str,
    what: &str,
) -> Result<T, String> {
    all.iter()
        .copied()
        .find(|&v| name(v) == text)
        .ok_or_else(|| format!("unknown {what} {text:?}"))
}
