#!/usr/bin/env python3
"""Closed-loop amplitude control from Python: hold the tray's displacement
amplitude at a target by adjusting the drive amplitude P of p(t) = P·sin(ω t).

    # Terminal 1: a damped plant (the paper's μ = 0 plant never settles)
    vibroplant serve --set excitation.source=external --set plant.mu1=290
    # Terminal 2
    python python/examples/amplitude_control.py --target-mm 0.7

Once per drive cycle (2π/ω) the tray amplitude is estimated by a lock-in on
the drive frequency (the first Fourier coefficient of x1 over the cycle, which
ignores the slow 4.6 Hz mode and the offset), and a PI controller sets the next
cycle's P. P is clamped to [0, --max-force-n] (the server's
server.max_force_n) with anti-windup: the integral stops where the clamp holds.

With ``--lockstep`` (a lockstep server) the same loop runs as fast as the
server steps, deterministically. Prints a status line per second and a summary
(settling time, steady error) to stderr; ``--json`` prints the summary as JSON
to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import vibroplant as vp


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--prefix", default=vp.DEFAULT_PREFIX, help="the server's service prefix")
    p.add_argument("--target-mm", type=float, default=0.7, help="tray amplitude to hold, mm")
    p.add_argument("--omega-rad-s", type=float, default=314.0, help="drive frequency ω, rad/s")
    p.add_argument("--dt-s", type=float, default=1e-4, help="the server's integration.dt_s, s")
    p.add_argument("--kp-n-per-mm", type=float, default=300.0, help="proportional gain, N/mm")
    p.add_argument("--ki-n-per-mm-s", type=float, default=6000.0, help="integral gain, N/(mm·s)")
    p.add_argument("--max-force-n", type=float, default=5000.0, help="clamp of P, N")
    p.add_argument("--duration-s", "--duration", type=float, default=5.0,
                   help="lockstep: simulated time, s; real time: wall time, s")
    p.add_argument("--lockstep", action="store_true", help="one command per tick")
    p.add_argument("--wait", choices=["event", "spin"], default="event")
    p.add_argument("--timeout-s", type=float, default=2.0, help="longest wait for one state, s")
    p.add_argument("--band", type=float, default=0.02, help="settled: within this fraction of the target")
    p.add_argument("--json", action="store_true", help="print the summary as JSON to stdout")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    return p.parse_args(argv)


class LockIn:
    """The amplitude of x at ω over one cycle: 2/N·|Σ x_k e^{−iω t_k}|."""

    def __init__(self, omega_rad_s: float):
        self.omega = omega_rad_s
        self.clear()

    def clear(self) -> None:
        self.s = self.c = 0.0
        self.n = 0

    def add(self, t_s: float, x: float) -> None:
        phase = self.omega * t_s
        self.s += x * math.sin(phase)
        self.c += x * math.cos(phase)
        self.n += 1

    def amplitude(self) -> float:
        return 2.0 / self.n * math.hypot(self.s, self.c) if self.n else 0.0


class AmplitudePI:
    """P of the next cycle from the amplitude of the last: PI with clamp and
    conditional-integration anti-windup."""

    def __init__(self, target_m: float, kp_n_per_m: float, ki_n_per_m_s: float, max_force_n: float):
        self.target_m = target_m
        self.kp = kp_n_per_m
        self.ki = ki_n_per_m_s
        self.max_force_n = max_force_n
        self.integral_n = 0.0
        self.force_amplitude_n = 0.0

    def update(self, amplitude_m: float, cycle_s: float) -> float:
        error = self.target_m - amplitude_m
        integral = self.integral_n + self.ki * error * cycle_s
        unclamped = self.kp * error + integral
        command = min(max(unclamped, 0.0), self.max_force_n)
        if command == unclamped or (unclamped > self.max_force_n) == (error < 0):
            self.integral_n = integral  # integrate unless it would wind further into the clamp
        self.force_amplitude_n = command
        return command


def run(args: argparse.Namespace) -> dict:
    target_m = args.target_mm * 1e-3
    controller = AmplitudePI(target_m, args.kp_n_per_mm * 1e3, args.ki_n_per_mm_s * 1e3, args.max_force_n)
    cycle_ticks = max(1, round(2 * math.pi / (args.omega_rad_s * args.dt_s)))
    cycle_s = cycle_ticks * args.dt_s
    lock_in = LockIn(args.omega_rad_s)
    latency = vp.RoundTrip()
    history = []  # (sim time s, amplitude m, P N) per cycle
    started = time.monotonic()
    next_line = started + 1.0
    ticks = 0

    def on_state(state: vp.PlantState) -> None:
        nonlocal next_line, ticks
        ticks += 1
        latency.record(state)
        lock_in.add(state.sim_time_s, state.x_m[vp.TRAY])
        if lock_in.n >= cycle_ticks:
            amplitude = lock_in.amplitude()
            lock_in.clear()
            controller.update(amplitude, cycle_s)
            history.append((state.sim_time_s, amplitude, controller.force_amplitude_n))
        if not args.quiet and time.monotonic() >= next_line and history:
            t, a, p = history[-1]
            lat = latency.summary()
            print(
                f"t={t:.3f} s  tray {a * 1e3:.4f} mm (target {args.target_mm} mm) | P {p:.1f} N | "
                f"latency p50 {lat.p50_ns / 1e3:.1f} µs p99 {lat.p99_ns / 1e3:.1f} µs",
                file=sys.stderr,
            )
            next_line += 1.0

    def force(tick: int) -> float:
        return controller.force_amplitude_n * math.sin(args.omega_rad_s * (tick * args.dt_s))

    with vp.PlantClient(args.prefix, wait=args.wait, server_timeout=args.timeout_s) as client:
        if args.lockstep:
            for tick in range(round(args.duration_s / args.dt_s)):
                client.send_force_for_tick(tick, force(tick))
                on_state(client.wait_tick(tick, args.timeout_s))
        else:
            end = time.monotonic() + args.duration_s
            while time.monotonic() < end:
                state = client.wait_state(args.timeout_s)
                client.send_force(force(state.tick + 1))
                on_state(state)
    return summarize(args, history, ticks, time.monotonic() - started, latency)


def summarize(args, history, ticks, wall_s, latency) -> dict:
    target_m = args.target_mm * 1e-3
    settled_at = None
    for t, amplitude, _ in history:
        inside = abs(amplitude - target_m) <= args.band * target_m
        if inside and settled_at is None:
            settled_at = t
        elif not inside:
            settled_at = None
    tail = [a for t, a, _ in history[-max(1, len(history) // 5):]]  # the last fifth
    final = history[-1] if history else (0.0, 0.0, 0.0)
    lat = latency.summary()
    return {
        "ticks": ticks,
        "wall_s": wall_s,
        "cycles": len(history),
        "target_mm": args.target_mm,
        "final_amplitude_mm": final[1] * 1e3,
        "final_force_amplitude_n": final[2],
        "settling_time_s": settled_at,
        "steady_error_pct": (
            100.0 * max(abs(a - target_m) for a in tail) / target_m if tail else None
        ),
        "latency_ns": {"count": lat.count, "p50": lat.p50_ns, "p99": lat.p99_ns, "max": lat.max_ns},
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        summary = run(args)
    except vp.VibroplantError as e:
        print(f"amplitude_control: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    settle = summary["settling_time_s"]
    print(
        f"amplitude_control: {summary['cycles']} cycles; tray {summary['final_amplitude_mm']:.4f} mm "
        f"(target {args.target_mm} mm) at P {summary['final_force_amplitude_n']:.1f} N; "
        f"settled within {100 * args.band:g} % "
        + (f"at t = {settle:.3f} s" if settle is not None else "never")
        + f"; steady error {summary['steady_error_pct']:.2f} %",
        file=sys.stderr,
    )
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
