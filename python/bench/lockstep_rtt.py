#!/usr/bin/env python3
"""Lockstep round trip from Python next to Rust, in one run.

    python python/bench/lockstep_rtt.py [--ticks 20000] [--rounds 3] [--pin] [--rust-bench] [--json FILE]

Each row drives a fresh `vibroplant serve --set server.mode=lockstep --set
excitation.source=external` on its own prefix for --ticks ticks: send the
command for tick k, wait for the state of tick k, repeat. The round trip (RTT)
is the wall time of one such iteration; ticks/s is the closed-loop throughput.
Rows alternate round by round (never two at once: the machine may have two
cores), and each row's numbers are the median over the rounds.

Rows:
- python event / python spin: `vibroplant.PlantClient` (this package), waiting on
  the state event or busy-polling; RTT percentiles measured per tick.
- rust drive: `vibroplant-drive sine --lockstep` (the Rust `PlantClient`), if built.
- rust raw: `serve_peer lockstep` (raw iceoryx2 ports, no client library; the
  server helper's example), if built: throughput only.
- rust PlantClient spin / event (benches/latency): with --rust-bench, the lockstep
  rows of `cargo bench --bench latency -- --quick --rows lockstep` on the same server
  binary (that bench pins its client to CPU 0 and the server loop to CPU 1; --pin
  does the same for the Python rows).

Binaries: $VIBROPLANT_BIN / target/debug/vibroplant, $VIBROPLANT_DRIVE_BIN /
target/debug/vibroplant-drive, $VIBROPLANT_PEER_BIN / target/debug/examples/serve_peer.
Timings are reported, never asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional

import vibroplant as vp
from vibroplant.testing import TestServer

REPO = Path(__file__).resolve().parents[2]


def binary(env: str, relative: str) -> Optional[Path]:
    given = os.environ.get(env)
    path = Path(given) if given else REPO / relative
    return path if path.is_file() else None


def drive_has_sine_lockstep(path: Path) -> bool:
    """Whether `vibroplant-drive sine` takes --lockstep yet."""
    try:
        done = subprocess.run([str(path), "sine", "--help"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0 and "--lockstep" in done.stdout


def percentile(sorted_ns: List[int], q: float) -> int:
    if not sorted_ns:
        return 0
    return sorted_ns[min(len(sorted_ns) - 1, max(0, int(round(q * len(sorted_ns) + 0.5)) - 1))]


def lockstep_server(server_bin: Path, pin: bool = False) -> TestServer:
    sets = {"excitation.source": "external"}
    if pin:
        sets["server.cpu"] = "1"
    return TestServer(binary=server_bin, sets=sets).start()


def can_pin() -> bool:
    return hasattr(os, "sched_setaffinity") and {0, 1} <= os.sched_getaffinity(0)


def python_row(server_bin: Path, ticks: int, wait: str, pin: bool = False) -> Dict[str, float]:
    affinity = os.sched_getaffinity(0) if pin else None
    with lockstep_server(server_bin, pin) as server:
        if pin:
            os.sched_setaffinity(0, {0})
        try:
            row = _python_loop(server, ticks, wait)
        finally:
            if affinity is not None:
                os.sched_setaffinity(0, affinity)
        server.terminate()
    return row


def _python_loop(server: TestServer, ticks: int, wait: str) -> Dict[str, float]:
    with server.client(wait=wait, server_timeout=5.0) as client:
        rtts = []
        clock = time.perf_counter_ns
        started = clock()
        for tick in range(ticks):
            t0 = clock()
            client.send_force_for_tick(tick, vp.sine_force_n(tick, 480.0, 314.0, 1e-4))
            client.wait_tick(tick, 5.0)
            rtts.append(clock() - t0)
        wall_ns = clock() - started
    rtts.sort()
    return {
        "ticks_per_s": ticks / (wall_ns * 1e-9),
        "rtt_mean_us": wall_ns / ticks / 1e3,
        "rtt_p50_us": percentile(rtts, 0.50) / 1e3,
        "rtt_p99_us": percentile(rtts, 0.99) / 1e3,
    }


def _on_cpu0() -> None:
    os.sched_setaffinity(0, {0})


def rust_drive_row(server_bin: Path, drive_bin: Path, ticks: int, pin: bool = False) -> Dict[str, float]:
    with lockstep_server(server_bin, pin) as server:
        done = subprocess.run(
            [str(drive_bin), "sine", "--prefix", server.prefix, "--lockstep",
             "--duration", repr((ticks - 1) * 1e-4), "--json", "--quiet"],
            capture_output=True, text=True, timeout=600, preexec_fn=_on_cpu0 if pin else None,
        )
        server.terminate()
    if done.returncode != 0:
        raise RuntimeError(f"vibroplant-drive failed: {done.stderr.strip()}")
    summary = json.loads(done.stdout)
    latency = summary["latency"]
    return {
        "ticks_per_s": summary["states"] / summary["wall_s"],
        "rtt_mean_us": summary["wall_s"] / summary["states"] * 1e6,
        "rtt_p50_us": latency["p50_ns"] / 1e3,
        "rtt_p99_us": latency["p99_ns"] / 1e3,
    }


def rust_raw_row(server_bin: Path, peer_bin: Path, ticks: int, pin: bool = False) -> Dict[str, float]:
    with lockstep_server(server_bin, pin) as server:
        done = subprocess.run(
            [str(peer_bin), "lockstep", "--prefix", server.prefix, "--ticks", str(ticks)],
            capture_output=True, text=True, timeout=600, preexec_fn=_on_cpu0 if pin else None,
        )
        server.terminate()
    match = re.search(r"\(([\d.]+) ticks/s\)", done.stdout)
    if done.returncode != 0 or not match:
        raise RuntimeError(f"serve_peer failed: {done.stdout.strip()} {done.stderr.strip()}")
    rate = float(match.group(1))
    return {"ticks_per_s": rate, "rtt_mean_us": 1e6 / rate}


def rust_bench_rows(server_bin: Path) -> Dict[str, Dict[str, float]]:
    """The lockstep rows of the Rust latency bench (PlantClient), on `server_bin`."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "latency.json"
        done = subprocess.run(
            ["cargo", "bench", "--bench", "latency", "--", "--quick", "--rows", "lockstep", "--json", str(out)],
            cwd=REPO, env={**os.environ, "VIBROPLANT_BIN": str(server_bin)},
            capture_output=True, text=True, timeout=3600,
        )
        if done.returncode != 0 or not out.exists():
            raise RuntimeError(f"cargo bench --bench latency failed: {done.stderr[-2000:]}")
        doc = json.loads(out.read_text())

    def latency(summary: dict) -> Dict[str, float]:
        return {"rtt_p50_us": summary["p50"] / 1e3, "rtt_p99_us": summary["p99"] / 1e3}

    spin = latency(doc["lockstep_rtt_ns"])
    spin["ticks_per_s"] = doc["lockstep_ticks_per_s"]
    spin["rtt_mean_us"] = 1e6 / doc["lockstep_ticks_per_s"]
    return {
        "rust PlantClient spin (benches/latency)": spin,
        "rust PlantClient event (benches/latency)": latency(doc["lockstep_event_rtt_ns"]),
    }


def run(ticks: int, rounds: int, server_bin: Path, drive_bin: Optional[Path], peer_bin: Optional[Path],
        pin: bool = False, rust_bench: bool = False):
    pin = pin and can_pin()
    rows = {"python event": [], "python spin": []}
    if pin:
        rows = {"python event, pinned": [], "python spin, pinned": []}
    if drive_bin is not None:
        rows["rust vibroplant-drive sine (PlantClient, event)"] = []
    if peer_bin is not None:
        rows["rust raw iceoryx2 (serve_peer, event)"] = []
    if rust_bench:
        rows["rust PlantClient spin (benches/latency)"] = []
        rows["rust PlantClient event (benches/latency)"] = []
    for _ in range(rounds):
        bench_rows = rust_bench_rows(server_bin) if rust_bench else {}
        for name in rows:
            if name.startswith("python event"):
                rows[name].append(python_row(server_bin, ticks, "event", pin))
            elif name.startswith("python spin"):
                rows[name].append(python_row(server_bin, ticks, "spin", pin))
            elif name in bench_rows:
                rows[name].append(bench_rows[name])
            elif name.startswith("rust vibroplant-drive"):
                rows[name].append(rust_drive_row(server_bin, drive_bin, ticks, pin))
            else:
                rows[name].append(rust_raw_row(server_bin, peer_bin, ticks, pin))
    medians = {}
    for name, results in rows.items():
        keys = results[0].keys()
        medians[name] = {k: statistics.median(r[k] for r in results if k in r) for k in keys}
    return medians


def table(medians, ticks: int, rounds: int) -> str:
    lines = [
        f"lockstep, {ticks} ticks per row, median of {rounds} rounds; {platform.node()}, "
        f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}",
        "",
        "| controller | ticks/s | RTT mean µs | RTT p50 µs | RTT p99 µs |",
        "|---|---:|---:|---:|---:|",
    ]

    def cell(row, *keys):
        for key in keys:
            if key in row:
                return f"{row[key]:.1f}" if "us" in key else f"{row[key]:.0f}"
        return "-"

    for name, row in medians.items():
        lines.append(
            f"| {name} | {cell(row, 'ticks_per_s')} | {cell(row, 'rtt_mean_us')} | "
            f"{cell(row, 'rtt_p50_us')} | {cell(row, 'rtt_p99_us')} |"
        )
        extra = {k: v for k, v in row.items() if k not in ("ticks_per_s", "rtt_mean_us", "rtt_p50_us", "rtt_p99_us")}
        if extra:
            lines.append(f"|   ({name} also reported: {json.dumps(extra)}) | | | | |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ticks", type=int, default=20_000)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--pin", action="store_true", help="Python on CPU 0, the server loop on CPU 1")
    p.add_argument("--rust-bench", action="store_true",
                   help="add the Rust PlantClient lockstep rows of `cargo bench --bench latency`")
    p.add_argument("--json", metavar="FILE", help="also write the medians as JSON")
    args = p.parse_args(argv)
    server_bin = binary("VIBROPLANT_BIN", "target/debug/vibroplant")
    if server_bin is None:
        print("lockstep_rtt: no vibroplant binary (cargo build -p vibroplant-cli --bin vibroplant)", file=sys.stderr)
        return 2
    drive_bin = binary("VIBROPLANT_DRIVE_BIN", "target/debug/vibroplant-drive")
    if drive_bin is not None and not drive_has_sine_lockstep(drive_bin):
        drive_bin = None
    peer_bin = binary("VIBROPLANT_PEER_BIN", "target/debug/examples/serve_peer")
    medians = run(args.ticks, args.rounds, server_bin, drive_bin, peer_bin, args.pin, args.rust_bench)
    print(table(medians, args.ticks, args.rounds))
    print(f"\nserver: {server_bin}")
    if drive_bin is None:
        print("\n(no vibroplant-drive binary: the Rust PlantClient row is missing)")
    if args.json:
        Path(args.json).write_text(json.dumps(medians, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
