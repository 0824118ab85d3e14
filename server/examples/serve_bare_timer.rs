//! The bare timer loop next to the server: same wait (hybrid, 50 µs margin), no work.
//! `serve_bare_timer SECONDS [knobs]` prints lateness p50/p99/p99.9/max and overruns.
use vibroplant_server::histogram::LatencySummary;
use vibroplant_server::rt::{Knobs, Timing, run_bare_timer};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seconds: u64 = args.first().map_or(30, |s| s.parse().expect("SECONDS"));
    let knobs = if args.get(1).is_some_and(|a| a == "knobs") {
        Knobs::all(1, 80)
    } else {
        Knobs::default()
    };
    let grace = 1_000;
    let r = run_bare_timer(
        100_000,
        grace + seconds * 10_000,
        grace,
        Timing::default(),
        &knobs,
    );
    let s = LatencySummary::from(&r.lateness);
    let us = |ns: u64| ns as f64 / 1e3;
    println!(
        "bare timer hybrid {:<8} p50 {:7.2}  p99 {:8.2}  p99.9 {:8.2}  max {:9.1} µs  overruns {} / {} = {:.1} per 100k",
        args.get(1).map_or("default", |s| s.as_str()),
        us(s.p50_ns),
        us(s.p99_ns),
        us(s.p999_ns),
        us(s.max_ns),
        r.overruns,
        s.count,
        r.overruns as f64 * 1e5 / s.count as f64
    );
    for k in r.knobs.iter().filter(|k| !k.applied) {
        println!("  not applied: {} {}", k.knob, k.detail);
    }
}
