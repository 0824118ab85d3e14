//! Latency and jitter of the plant server next to its floors, in one run.
//!
//! ```text
//! cargo bench --bench latency -- [--quick] [--json FILE] [--hgrm-dir DIR] [--plot FILE.svg]
//!                                [--rows iox,lockstep,udp,realtime]
//! ```
//!
//! Rows run one after the other, never two at once (the machine has two cores). The
//! measuring thread runs on CPU 0 and the peer process (or the server's loop thread) on
//! CPU 1 whenever both are allowed ([`affinity`]):
//!
//! 1. **raw iceoryx2 ping-pong** between this process and a re-executed copy of itself,
//!    busy-poll and event wake-up, 64 B and `size_of::<PlantState>()` = 128 B payloads, with
//!    the one-way latency and the closed-loop round-trip rate: the floor of the lockstep rows;
//! 2. **lockstep** round trips through the real `vibroplant serve` (controller sends
//!    `ForceCommand` for tick k, waits for `PlantState` k) with `PlantClient`, busy-poll and
//!    event, the closed-loop throughput in ticks/s, the same with a controller on bare
//!    iceoryx2 ports, unpinned, and the server's own work per tick;
//! 3. **UDP on 127.0.0.1**, same payloads, blocking `recv` and a non-blocking spin;
//! 4. **real time at 10 kHz**: one-way state latency (`published_at_ns` → receipt) and tick
//!    lateness, period and overruns from the server's `--stats-json`, with the timing knobs
//!    off and on, each bracketed by a bare timer loop with the same clock strategy and knobs
//!    (the cyclictest convention) as its floor; knobs off also without a subscriber.
//!
//! Output: a markdown table on stdout (µs, with ratios to each row's floor, and issue 5's
//! goals), `--json` with the pinned keys of issue 5 plus extra keys (see [`report`]), one
//! `.hgrm` file per latency row and an SVG latency-by-percentile plot. `--quick` runs in
//! about 10 s and exits non-zero when a row produced no samples; timings are never
//! asserted. The full run takes about two minutes.
//!
//! The plant server is `target/release/vibroplant` (or `$VIBROPLANT_BIN`); the harness runs
//! `cargo build --release -p vibroplant-cli --bin vibroplant` first (see [`server_bin`]).

#[path = "latency/affinity.rs"]
mod affinity;
#[path = "latency/args.rs"]
mod args;
#[path = "latency/cleanup.rs"]
mod cleanup;
#[path = "latency/iox_raw.rs"]
mod iox_raw;
#[path = "latency/lockstep.rs"]
mod lockstep;
#[path = "latency/machine.rs"]
mod machine;
#[path = "latency/peer.rs"]
mod peer;
#[path = "latency/plot.rs"]
mod plot;
#[path = "latency/rate.rs"]
mod rate;
#[path = "latency/realtime.rs"]
mod realtime;
#[path = "latency/report.rs"]
mod report;
#[path = "latency/server_bin.rs"]
mod server_bin;
#[path = "latency/udp.rs"]
mod udp;

use std::process::ExitCode;
use std::time::Instant;

use args::{Options, RowGroup};
use report::{Report, Row};

fn main() -> ExitCode {
    let argv: Vec<String> = std::env::args().collect();
    // The second process of a ping-pong pair is this binary, re-executed.
    if argv.get(1).map(String::as_str) == Some(args::PEER_ARG) {
        return peer_main(&argv[2..]);
    }
    let options = match Options::parse(&argv[1..]) {
        Ok(options) => options,
        Err(message) => {
            eprintln!("latency: {message}\n\n{}", args::USAGE);
            return ExitCode::from(2);
        }
    };
    if options.help {
        println!("{}", args::USAGE);
        return ExitCode::SUCCESS;
    }
    // Output directories are made (or refused) before minutes of measuring, not after.
    if let Err(message) = prepare_outputs(&options) {
        eprintln!("latency: {message}");
        return ExitCode::from(2);
    }
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let started = Instant::now();
    let result = run(&options);
    cleanup::remove_own_resources();
    let report = match result {
        Ok(report) => report,
        Err(message) => {
            eprintln!("latency: {message}");
            return ExitCode::FAILURE;
        }
    };
    let duration_s = started.elapsed().as_secs_f64();
    match finish(&options, &report, duration_s) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("latency: {message}");
            ExitCode::FAILURE
        }
    }
}

fn peer_main(args: &[String]) -> ExitCode {
    // Die with the measuring process, whatever happens to it.
    // SAFETY: PR_SET_PDEATHSIG takes the signal number by value.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL, 0, 0, 0) };
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    if let Err(message) = affinity::pin_peer_from_env() {
        eprintln!("latency peer: {message}");
        return ExitCode::FAILURE;
    }
    let result = match args.first().map(String::as_str) {
        Some(iox_raw::PEER_ROLE) => iox_raw::peer(&args[1..]),
        Some(udp::PEER_ROLE) => udp::peer(&args[1..]),
        other => Err(format!("unknown peer role {other:?}")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("latency peer: {message}");
            ExitCode::FAILURE
        }
    }
}

/// Runs the selected row groups in the fixed order of the table.
fn run(options: &Options) -> Result<Report, String> {
    let plan = options.plan();
    let mut report = Report::default();
    eprintln!(
        "latency: {} run, load average {}",
        if options.quick { "quick" } else { "full" },
        machine::load_average()
    );
    if options.wants(RowGroup::Iox) {
        report.extend(iox_raw::rows(&plan)?);
    }
    let binary = if options.wants(RowGroup::Lockstep) || options.wants(RowGroup::Realtime) {
        Some(server_bin::vibroplant_binary()?)
    } else {
        None
    };
    if let (true, Some(binary)) = (options.wants(RowGroup::Lockstep), &binary) {
        report.extend(lockstep::rows(binary, &plan)?);
    }
    if options.wants(RowGroup::Udp) {
        report.extend(udp::rows(&plan)?);
    }
    if let (true, Some(binary)) = (options.wants(RowGroup::Realtime), &binary) {
        report.extend(realtime::rows(binary, &plan)?);
    }
    Ok(report)
}

/// Creates the directories `--json`, `--plot` and `--hgrm-dir` write into.
fn prepare_outputs(options: &Options) -> Result<(), String> {
    let parents = [("--json", &options.json), ("--plot", &options.plot)]
        .into_iter()
        .filter_map(|(flag, path)| {
            let parent = path.as_deref()?.parent()?;
            (!parent.as_os_str().is_empty()).then(|| (flag, parent.to_owned()))
        });
    let hgrm = options
        .hgrm_dir
        .iter()
        .map(|dir| ("--hgrm-dir", dir.clone()));
    for (flag, dir) in parents.chain(hgrm) {
        std::fs::create_dir_all(&dir).map_err(|e| format!("{flag}: {}: {e}", dir.display()))?;
    }
    Ok(())
}

/// Prints and writes the outputs, then checks that every row produced samples.
fn finish(options: &Options, report: &Report, duration_s: f64) -> Result<(), String> {
    let machine = machine::Machine::probe();
    println!("{}", report.markdown(&machine, options, duration_s));
    if let Some(path) = &options.json {
        let json = report.json(&machine, options, duration_s);
        let text = serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("--json {}: {e}", path.display()))?;
        eprintln!("latency: wrote {}", path.display());
    }
    if let Some(dir) = &options.hgrm_dir {
        report
            .write_hgrms(dir)
            .map_err(|e| format!("--hgrm-dir {}: {e}", dir.display()))?;
        eprintln!("latency: wrote .hgrm files to {}", dir.display());
    }
    if let Some(path) = &options.plot {
        let curves: Vec<_> = report
            .latency_rows()
            .filter(|row| plot::PLOTTED.contains(&row.key.as_str()))
            .map(|row| (row.label.clone(), row.curve()))
            .collect();
        plot::percentile_svg(path, &curves)
            .map_err(|e| format!("--plot {}: {e}", path.display()))?;
        eprintln!("latency: wrote {}", path.display());
    }
    let empty: Vec<&Row> = report.rows.iter().filter(|row| row.is_empty()).collect();
    if !empty.is_empty() {
        let keys: Vec<&str> = empty.iter().map(|row| row.key.as_str()).collect();
        return Err(format!("rows without samples: {}", keys.join(", ")));
    }
    let missing = report.missing_pinned_keys(options);
    if !missing.is_empty() {
        return Err(format!("pinned keys not measured: {}", missing.join(", ")));
    }
    eprintln!("latency: done in {duration_s:.1} s");
    Ok(())
}
