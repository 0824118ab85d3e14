"""The loop that couples a drive controller to a server, real time or lockstep,
with a status line per second and a summary at the end — the Python twin of
``vibroplant-drive``'s run loop (``client/src/bin/vibroplant-drive/run.rs``):
the same flags, the same status line, the same ``--json`` keys.

A controller is any object with

- ``start(tick) -> force_n``: the force for ``tick`` before any state was seen;
- ``update(state) -> force_n``: takes the state of tick k, returns the force of
  tick k + 1 (tick k's sample carries the state at t_k and the force over
  [t_k, t_{k+1}), so the state of k decides the force of k + 1);
- ``report() -> dict``: ``tray_amplitude_m``, ``drive_amplitude_n``,
  ``omega_rad_s`` (and optionally ``tray_phase_rad``, ``saturated``);
- optionally ``summary_extra() -> dict``: keys added to the summary.

::

    parser = argparse.ArgumentParser()
    vibroplant.drive.add_run_arguments(parser)
    args = parser.parse_args()
    summary = vibroplant.drive.run("sine", MyController(args.dt_s), args)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import deque
from typing import Any, Deque, Dict, Optional, Protocol, Tuple

from .client import PlantClient, WaitMode
from .errors import Timeout, VibroplantError
from .round_trip import RoundTrip
from .schemas import DEFAULT_PREFIX, TRAY, Flags, PlantState


class Controller(Protocol):
    def start(self, tick: int) -> float: ...

    def update(self, state: PlantState) -> float: ...

    def report(self) -> Dict[str, Any]: ...


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags every drive takes, as ``vibroplant-drive`` spells them."""
    parser.add_argument("--prefix", default=DEFAULT_PREFIX, help="the server's service prefix")
    parser.add_argument(
        "--duration",
        "--duration-s",
        dest="duration_s",
        type=float,
        default=None,
        help="stop after driving this much simulated time, s (default: until Ctrl-C)",
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="one command per tick (server.mode = lockstep): send the force for tick k, "
        "wait for the state of tick k",
    )
    parser.add_argument("--wait", choices=["event", "spin"], default="event", help="how to wait for states")
    parser.add_argument("--timeout-ms", type=float, default=1000.0, help="longest wait for one state, ms")
    parser.add_argument("--dt-s", type=float, default=1e-4, help="the server's step (integration.dt_s), s")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    parser.add_argument("--quiet", action="store_true", help="no status line per second")


class TrayMeter:
    """The tray amplitude and phase at the drive frequency: a lock-in over the last
    ``cycles`` whole drive cycles (the first Fourier coefficient of x1, which
    ignores the offset and the slow 4.6 Hz mode)."""

    def __init__(self, omega_rad_s: float, dt_s: float, cycles: int = 3):
        self.omega_rad_s = omega_rad_s
        self.dt_s = dt_s
        self.cycles: Deque[Tuple[float, float, int]] = deque(maxlen=cycles)
        self._cycle: Optional[int] = None
        self._s = self._c = 0.0
        self._n = 0

    def add(self, state: PlantState) -> bool:
        """Adds one state; returns True when it completed a drive cycle."""
        phase = self.omega_rad_s * (state.tick * self.dt_s)
        cycle = int(phase // (2 * math.pi))
        completed = False
        if self._cycle is not None and cycle != self._cycle:
            if self._n:
                self.cycles.append((self._s, self._c, self._n))
                completed = True
            self._s = self._c = 0.0
            self._n = 0
        self._cycle = cycle
        x = state.x_m[TRAY]
        self._s += x * math.sin(phase)
        self._c += x * math.cos(phase)
        self._n += 1
        return completed

    def clear(self) -> None:
        self.cycles.clear()
        self._cycle = None
        self._s = self._c = 0.0
        self._n = 0

    def amplitude_m(self) -> Optional[float]:
        """``None`` before the first whole cycle."""
        if not self.cycles:
            return None
        s = sum(c[0] for c in self.cycles)
        c = sum(c[1] for c in self.cycles)
        n = sum(c[2] for c in self.cycles)
        return 2.0 / n * math.hypot(s, c)

    def phase_rad(self) -> Optional[float]:
        """Tray phase relative to sin(ω t), negative = lag."""
        if not self.cycles:
            return None
        return math.atan2(sum(c[1] for c in self.cycles), sum(c[0] for c in self.cycles))


_FLAG_KEYS = [(f, f.name.lower()) for f in Flags]
_FLAG_BRIEF = {
    "input_stale": "stale",
    "input_rejected": "rejected",
    "input_saturated": "saturated",
    "overrun": "overrun",
    "faulted": "faulted",
    "paused": "paused",
    "input_lost": "lost",
    "reset": "reset",
}


def _count_flags(counts: Dict[str, int], bits: int) -> None:
    for flag, key in _FLAG_KEYS:
        if bits & flag:
            counts[key] += 1


def _brief(counts: Dict[str, int]) -> str:
    set_ = [f"{_FLAG_BRIEF[k]} {n}" for k, n in counts.items() if n]
    return ", ".join(set_) or "-"


def _latency_json(rt: RoundTrip) -> Dict[str, int]:
    s = rt.summary()
    return {
        "count": s.count,
        "min_ns": s.min_ns,
        "p50_ns": s.p50_ns,
        "p90_ns": s.p90_ns,
        "p99_ns": s.p99_ns,
        "p999_ns": s.p999_ns,
        "max_ns": s.max_ns,
    }


def _us(ns: int, count: int) -> str:
    return f"{ns / 1e3:.1f} us" if count else "-"


class _Book:
    """The run's bookkeeping, shared by both modes."""

    def __init__(self, name: str, controller: Controller, args: argparse.Namespace):
        self.name = name
        self.controller = controller
        self.args = args
        self.started = time.monotonic()
        self.total = RoundTrip()
        self.window = RoundTrip()
        self.flags = {key: 0 for _, key in _FLAG_KEYS}
        self.window_flags = dict(self.flags)
        self.states = 0
        self.commands = 0
        self.first_tick: Optional[int] = None
        self.last_tick: Optional[int] = None
        self.last_force_n = 0.0
        self.next_status = self.started + 1.0
        self.compute_ns = []

    def on_state(self, state: PlantState) -> float:
        now_ns = time.monotonic_ns()
        self.total.record(state, now_ns)
        self.window.record(state, now_ns)
        _count_flags(self.flags, state.flags)
        _count_flags(self.window_flags, state.flags)
        self.states += 1
        if self.first_tick is None:
            self.first_tick = state.tick
        self.last_tick = state.tick
        began = time.perf_counter_ns()
        force = self.controller.update(state)
        self.compute_ns.append(time.perf_counter_ns() - began)
        if not self.args.quiet and time.monotonic() >= self.next_status:
            self.status_line(state)
        return force

    def status_line(self, state: PlantState) -> None:
        report = self.controller.report()
        lat = self.window.summary()
        amplitude = report.get("tray_amplitude_m")
        tray = f"{amplitude * 1e3:.4f} mm" if amplitude is not None else "-"
        print(
            f"t {state.sim_time_s:8.3f} s  tray {tray}  P {report['drive_amplitude_n']:7.1f} N  "
            f"force {state.force_applied_n:+8.1f} N  omega {report['omega_rad_s']:7.3f} rad/s  "
            f"latency p50 {_us(lat.p50_ns, lat.count)} p99 {_us(lat.p99_ns, lat.count)}  "
            f"flags {_brief(self.window_flags)}",
            file=sys.stderr,
        )
        self.window.reset()
        self.window_flags = {key: 0 for _, key in _FLAG_KEYS}
        self.next_status += 1.0
        now = time.monotonic()
        if self.next_status < now:
            self.next_status = now + 1.0

    def done(self) -> bool:
        d = self.args.duration_s
        if d is None or self.first_tick is None or self.last_tick is None:
            return False
        return (self.last_tick - min(self.first_tick, self.last_tick)) * self.args.dt_s >= d

    def summary(self, stop_reason: str, error: Optional[str]) -> Dict[str, Any]:
        report = self.controller.report()
        sim_ticks = 0 if self.first_tick is None else max(0, self.last_tick - self.first_tick)
        wall_s = time.monotonic() - self.started
        compute = sorted(self.compute_ns)

        def rank(q: float) -> int:
            return compute[min(len(compute) - 1, int(q * len(compute)))] if compute else 0

        return {
            "controller": self.name,
            "prefix": self.args.prefix,
            "mode": "lockstep" if self.args.lockstep else "realtime",
            "stop_reason": stop_reason,
            "error": error,
            "states": self.states,
            "commands": self.commands,
            "first_tick": self.first_tick,
            "last_tick": self.last_tick,
            "sim_time_s": sim_ticks * self.args.dt_s,
            "wall_s": wall_s,
            "dt_s": self.args.dt_s,
            "tray_amplitude_m": report.get("tray_amplitude_m"),
            "tray_phase_rad": report.get("tray_phase_rad"),
            "drive_amplitude_n": report["drive_amplitude_n"],
            "omega_rad_s": report["omega_rad_s"],
            "natural_omega_rad_s": report.get("natural_omega_rad_s"),
            "saturated": bool(report.get("saturated", False)),
            "last_force_n": self.last_force_n,
            "latency": _latency_json(self.total),
            "compute": {"p50_ns": rank(0.5), "p99_ns": rank(0.99), "max_ns": compute[-1] if compute else 0},
            "flags": self.flags,
            # Python only: closed-loop throughput.
            "states_per_s": self.states / wall_s if wall_s > 0 else 0.0,
            **(self.controller.summary_extra() if hasattr(self.controller, "summary_extra") else {}),
        }


def _realtime(client: PlantClient, book: _Book, timeout_s: float) -> None:
    """Wait for the newest state, answer with the force for the next tick; the
    server applies it at the first tick that starts after it arrived."""
    while not book.done():
        state = client.wait_state(timeout_s)
        force = book.on_state(state)
        client.send_force(force)
        book.commands += 1
        book.last_force_n = force


def _lockstep(client: PlantClient, book: _Book, timeout_s: float) -> None:
    """One command per tick: the server steps tick k once the command for k has
    arrived, and its state is what the command for k + 1 is computed from."""
    # A server that already ran shows its last state (one sample of history):
    # continue after it. A fresh one waits for tick 0.
    try:
        tick = client.wait_state(0.05).tick + 1
    except Timeout:
        tick = 0
    force = book.controller.start(tick)
    while not book.done():
        client.send_force_for_tick(tick, force)
        book.commands += 1
        book.last_force_n = force
        while True:
            state = client.next_state(timeout_s)
            # Older states (history, or queued before this command) are skipped;
            # a later or restarted tick (another controller, a reset) resyncs.
            if state.tick >= tick or state.flags & Flags.RESET:
                break
        force = book.on_state(state)
        tick = state.tick + 1


def run(name: str, controller: Controller, args: argparse.Namespace) -> Tuple[Dict[str, Any], int]:
    """Runs ``controller`` against the server of ``args.prefix``; prints the
    summary (stderr, and JSON on stdout with ``--json``). Returns the summary and
    the process exit code (0, or 1 after a client error, 130 after Ctrl-C)."""
    book = _Book(name, controller, args)
    timeout_s = args.timeout_ms / 1e3
    stop_reason, error, code = "duration", None, 0
    try:
        with PlantClient(
            args.prefix, wait=WaitMode(args.wait), server_timeout=timeout_s, node_name="vibroplant-drive-py"
        ) as client:
            (_lockstep if args.lockstep else _realtime)(client, book, timeout_s)
    except VibroplantError as e:
        stop_reason, error, code = "error", str(e), 1
    except KeyboardInterrupt:
        stop_reason, code = "signal", 130
    summary = book.summary(stop_reason, error)
    print_summary(summary)
    if args.json:
        print(json.dumps(summary, indent=2))
    return summary, code


def print_summary(s: Dict[str, Any]) -> None:
    """The human summary, on stderr."""
    lat = s["latency"]
    amplitude = s["tray_amplitude_m"]
    phase = s["tray_phase_rad"]
    print(
        f"{s['controller']} ({s['mode']}, prefix {s['prefix']}): {s['states']} states, "
        f"{s['commands']} commands, {s['sim_time_s']:.3f} s simulated in {s['wall_s']:.3f} s, "
        f"stopped by {s['stop_reason']}" + (f": {s['error']}" if s["error"] else ""),
        file=sys.stderr,
    )
    print(
        f"  tray {'-' if amplitude is None else f'{amplitude * 1e3:.4f} mm'}"
        f"  phase {'-' if phase is None else f'{math.degrees(phase):.2f} deg'}"
        f"  P {s['drive_amplitude_n']:.1f} N  omega {s['omega_rad_s']:.3f} rad/s",
        file=sys.stderr,
    )
    print(
        f"  command -> state latency: {lat['count']} samples, p50 {_us(lat['p50_ns'], lat['count'])}, "
        f"p90 {_us(lat['p90_ns'], lat['count'])}, p99 {_us(lat['p99_ns'], lat['count'])}, "
        f"p99.9 {_us(lat['p999_ns'], lat['count'])}, max {_us(lat['max_ns'], lat['count'])}",
        file=sys.stderr,
    )
    print(f"  flags: {_brief(s['flags'])}", file=sys.stderr)
