#!/usr/bin/env python3
"""Open-loop drive from Python: the paper's force P·sin(ω t) as an external
controller, in lockstep or in real time.

    # Terminal 1                                          # Terminal 2
    vibroplant serve --set excitation.source=external     python python/examples/sine_drive.py
    vibroplant serve --set excitation.source=external \\
        --set server.mode=lockstep                        python python/examples/sine_drive.py --lockstep

Lockstep: the force for tick k is sent with ``target_tick = k`` and is
``amplitude_n * sin(omega_rad_s * (k * dt_s))``, the same f64 as the Rust
``vibroplant-drive sine --lockstep``, so both runs give bit-identical states.
Real time: on each state of tick k, the force of tick k + 1 is sent (the server
holds the newest one, zero-order hold).

Prints a status line per second (tray amplitude, force, command → state
latency) and a summary at the end to stderr; ``--json`` prints the summary as
JSON to stdout. ``--states-csv FILE`` writes every state received, with the
columns of ``vibroplant simulate --csv``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import vibroplant as vp


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--prefix", default=vp.DEFAULT_PREFIX, help="the server's service prefix")
    p.add_argument("--amplitude-n", type=float, default=480.0, help="P, N (default 480)")
    p.add_argument("--omega-rad-s", type=float, default=314.0, help="ω, rad/s (default 314)")
    p.add_argument("--dt-s", type=float, default=1e-4, help="the server's integration.dt_s, s")
    p.add_argument(
        "--duration-s",
        "--duration",
        type=float,
        default=2.0,
        help="lockstep: simulated time, s; real time: wall time, s (default 2)",
    )
    p.add_argument("--lockstep", action="store_true", help="one command per tick, for a lockstep server")
    p.add_argument("--wait", choices=["event", "spin"], default="event", help="how to wait for states")
    p.add_argument("--timeout-s", type=float, default=2.0, help="longest wait for one state, s")
    p.add_argument("--states-csv", metavar="FILE", help="write every received state here")
    p.add_argument("--json", action="store_true", help="print the summary as JSON to stdout")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    return p.parse_args(argv)


class Report:
    """Per-second status lines and the run's summary."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.latency = vp.RoundTrip()
        self.window_latency = vp.RoundTrip()
        self.started = time.monotonic()
        self.next_line = self.started + 1.0
        self.ticks = 0
        self.flags = 0
        self.last = None
        self._reset_window()
        self.tray_amplitude_mm = 0.0
        self.force_amplitude_n = 0.0

    def _reset_window(self) -> None:
        self.window_started = time.monotonic()
        self.x_min = float("inf")
        self.x_max = float("-inf")
        self.f_max = 0.0

    def add(self, state: vp.PlantState) -> None:
        now_ns = time.monotonic_ns()
        self.latency.record(state, now_ns)
        self.window_latency.record(state, now_ns)
        x = state.x_m[vp.TRAY]
        self.x_min = min(self.x_min, x)
        self.x_max = max(self.x_max, x)
        self.f_max = max(self.f_max, abs(state.force_applied_n))
        self.ticks += 1
        self.flags |= state.flags
        self.last = state
        if now_ns * 1e-9 >= self.next_line:
            self.line()

    def line(self) -> None:
        self.tray_amplitude_mm = (self.x_max - self.x_min) / 2 * 1e3
        self.force_amplitude_n = self.f_max
        lat = self.window_latency.summary()
        if not self.quiet and self.last is not None:
            print(
                f"t={self.last.sim_time_s:.3f} s  tray {self.tray_amplitude_mm:.4f} mm | "
                f"force {self.force_amplitude_n:.1f} N | latency p50 {lat.p50_ns / 1e3:.1f} µs "
                f"p99 {lat.p99_ns / 1e3:.1f} µs | flags {vp.flag_names(self.flags)}",
                file=sys.stderr,
            )
        self.window_latency.reset()
        self._reset_window()
        self.next_line += 1.0

    def summary(self) -> dict:
        partial_s = time.monotonic() - self.window_started
        full_seen = self.next_line > self.started + 1.0
        # The last full second, unless the partial one is longer than half of one.
        if self.x_max >= self.x_min and (partial_s >= 0.5 or not full_seen):
            self.tray_amplitude_mm = (self.x_max - self.x_min) / 2 * 1e3
            self.force_amplitude_n = self.f_max
        wall_s = time.monotonic() - self.started
        lat = self.latency.summary()
        return {
            "ticks": self.ticks,
            "last_tick": None if self.last is None else self.last.tick,
            "sim_time_s": None if self.last is None else self.last.sim_time_s,
            "wall_s": wall_s,
            "ticks_per_s": self.ticks / wall_s if wall_s > 0 else 0.0,
            "tray_amplitude_mm": self.tray_amplitude_mm,
            "force_amplitude_n": self.force_amplitude_n,
            "latency_ns": {
                "count": lat.count,
                "p50": lat.p50_ns,
                "p90": lat.p90_ns,
                "p99": lat.p99_ns,
                "max": lat.max_ns,
            },
            "flags_seen": self.flags,
        }


def write_row(out, state: vp.PlantState) -> None:
    x, v = state.x_m, state.v_m_s
    out.write(
        f"{state.tick},{state.sim_time_s!r},{x[0]!r},{x[1]!r},{x[2]!r},"
        f"{v[0]!r},{v[1]!r},{v[2]!r},{state.force_applied_n!r}\n"
    )


def run(args: argparse.Namespace) -> dict:
    report = Report(args.quiet)
    out = open(args.states_csv, "w") if args.states_csv else None
    if out:
        out.write("tick,t_s,x1_m,x2_m,x3_m,v1_m_s,v2_m_s,v3_m_s,force_n\n")
    force = lambda k: vp.sine_force_n(k, args.amplitude_n, args.omega_rad_s, args.dt_s)  # noqa: E731
    try:
        with vp.PlantClient(args.prefix, wait=args.wait, server_timeout=args.timeout_s) as client:
            if args.lockstep:
                for tick in range(round(args.duration_s / args.dt_s)):
                    client.send_force_for_tick(tick, force(tick))
                    state = client.wait_tick(tick, args.timeout_s)
                    report.add(state)
                    if out:
                        write_row(out, state)
            else:
                end = time.monotonic() + args.duration_s
                while time.monotonic() < end:
                    state = client.wait_state(args.timeout_s)
                    client.send_force(force(state.tick + 1))
                    report.add(state)
                    if out:
                        write_row(out, state)
    finally:
        if out:
            out.close()
    return report.summary()


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        summary = run(args)
    except vp.VibroplantError as e:
        print(f"sine_drive: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    lat = summary["latency_ns"]
    print(
        f"sine_drive: {summary['ticks']} ticks in {summary['wall_s']:.2f} s "
        f"({summary['ticks_per_s']:.0f} ticks/s); tray {summary['tray_amplitude_mm']:.4f} mm; "
        f"latency p50 {lat['p50'] / 1e3:.1f} µs p99 {lat['p99'] / 1e3:.1f} µs max {lat['max'] / 1e3:.1f} µs",
        file=sys.stderr,
    )
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
