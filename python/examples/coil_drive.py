#!/usr/bin/env python3
"""Half-wave coil drive from Python: an electromagnet plant driven with coil
voltages, sensed through its tray accelerometer — a small Python twin of
`vibroplant-drive coil --no-search` (open loop: no amplitude regulation, no
resonance search).

    # Terminal 1
    vibroplant serve --set exciter.kind=electromagnet --set plant.c2=1e6 \\
        --set plant.mu1=290 --set plant.mu_i3=500 --set excitation.source=external
    # Terminal 2
    python python/examples/coil_drive.py --voltage-v 60 --duration-s 3

The voltages of tick k are `u_A = U·max(sin 2πf·k·dt, 0)`, `u_B =
U·max(−sin 2πf·k·dt, 0)` with U ramped from 0 over `--soft-start-s` (a hard
start overshoots, see docs/exciter.md "Stability"). Every drive period the
accelerometer's output `accel_sensor_v` (`--accel-v-per-g`, 0.3 V/g) is
demodulated at f over that whole period: its amplitude in g, and the tray
displacement amplitude it implies, `a / (2πf)²`. Exit codes: 0 done, 1 a
runtime error (the server gone), 2 no server at start.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import vibroplant as vp

G = 9.80665  # standard gravity, m/s²


class HalfWave:
    """The half-wave output and a per-period lock-in of the accelerometer."""

    def __init__(self, voltage_v: float, frequency_hz: float, soft_start_s: float, dt_s: float, v_per_g: float):
        self.voltage_v = voltage_v
        self.omega = 2.0 * math.pi * frequency_hz
        self.soft_start_s = soft_start_s
        self.dt_s = dt_s
        self.v_per_g = v_per_g
        self.t0_tick = 0
        self.period = None  # the drive period the running sums belong to
        self.s = self.c = 0.0
        self.n = 0
        self.current_sq = 0.0
        self.accel_m_s2 = None  # amplitude at f over the last whole period
        self.current_rms_a = None

    def anchor(self, tick: int) -> None:
        self.t0_tick = tick

    def voltages_at(self, tick: int):
        t = (tick - self.t0_tick) * self.dt_s
        ramp = min(t / self.soft_start_s, 1.0) if self.soft_start_s > 0 else 1.0
        u = self.voltage_v * ramp
        s = math.sin(self.omega * t)
        return (u * max(s, 0.0), u * max(-s, 0.0))

    def observe(self, state: vp.PlantState) -> None:
        theta = self.omega * (state.tick - self.t0_tick) * self.dt_s
        period = int(theta // (2.0 * math.pi))
        if period != self.period:
            if self.period is not None and self.n > 0:
                self.accel_m_s2 = 2.0 * math.hypot(self.s, self.c) / self.n
                self.current_rms_a = math.sqrt(self.current_sq / self.n)
            self.period, self.s, self.c, self.n, self.current_sq = period, 0.0, 0.0, 0, 0.0
        a = state.accel_sensor_v / self.v_per_g * G
        self.s += a * math.sin(theta)
        self.c += a * math.cos(theta)
        i = state.coil_current_sensed_a
        self.current_sq += 0.5 * (i[0] * i[0] + i[1] * i[1])
        self.n += 1

    def tray_amplitude_m(self):
        return None if self.accel_m_s2 is None else self.accel_m_s2 / self.omega**2


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--prefix", default=vp.DEFAULT_PREFIX, help="the server's service prefix")
    parser.add_argument("--voltage-v", type=float, default=60.0, help="half-wave amplitude U, V")
    parser.add_argument("--frequency-hz", type=float, default=50.0, help="drive frequency f, Hz")
    parser.add_argument("--soft-start-s", type=float, default=0.5, help="U ramps up over this time, s")
    parser.add_argument("--accel-v-per-g", type=float, default=0.3, help="accelerometer sensitivity, V/g")
    parser.add_argument("--duration-s", type=float, default=None, help="simulated time to drive, s")
    parser.add_argument("--lockstep", action="store_true", help="one command per tick (server.mode = lockstep)")
    parser.add_argument("--dt-s", type=float, default=1e-4, help="the server's step, s")
    parser.add_argument("--timeout-ms", type=float, default=1000.0, help="longest wait for one state, ms")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    parser.add_argument("--quiet", action="store_true", help="no status line per second")
    args = parser.parse_args(argv)
    drive = HalfWave(args.voltage_v, args.frequency_hz, args.soft_start_s, args.dt_s, args.accel_v_per_g)
    timeout_s = args.timeout_ms / 1e3
    states = commands = 0
    first_tick = last_tick = None
    stop_reason, error, code = "duration", None, 0
    wall0 = time.monotonic()
    next_status = wall0 + 1.0
    try:
        client = vp.PlantClient(args.prefix, server_timeout=timeout_s, node_name="vibroplant-coil-py")
    except vp.ServerNotRunning as e:
        print(f"coil_drive: {e}", file=sys.stderr)
        return 2
    try:
        with client:
            if args.lockstep:
                try:
                    tick = client.wait_state(0.05).tick + 1
                except vp.Timeout:
                    tick = 0
            else:
                tick = client.wait_state(timeout_s).tick + 1
            drive.anchor(tick)
            first_tick = tick
            def done() -> bool:
                return (
                    args.duration_s is not None
                    and last_tick is not None
                    and (last_tick - first_tick) * args.dt_s >= args.duration_s
                )

            while not done():
                voltage = drive.voltages_at(tick)
                if args.lockstep:
                    client.send_voltage_for_tick(tick, voltage)
                else:
                    client.send_voltage(voltage)
                commands += 1
                while True:
                    state = client.next_state(timeout_s) if args.lockstep else client.wait_state(timeout_s)
                    if state.tick >= tick or state.flags & vp.Flags.RESET:
                        break
                states += 1
                last_tick = state.tick
                drive.observe(state)
                tick = state.tick + 1
                if not args.quiet and time.monotonic() >= next_status:
                    next_status += 1.0
                    amp = drive.tray_amplitude_m()
                    print(
                        f"t {state.sim_time_s:8.3f} s  U {drive.voltage_v:.1f} V  f {args.frequency_hz:.3f} Hz  "
                        f"accel {state.accel_sensor_v:+7.3f} V  amplitude "
                        + ("-" if amp is None else f"{drive.accel_m_s2 / G:.3f} g, tray {amp * 1e3:.4f} mm")
                        + f"  I_A {state.coil_current_sensed_a[0]:.3f} A",
                        file=sys.stderr,
                    )
    except vp.VibroplantError as e:
        stop_reason, error, code = "error", str(e), 1
    except KeyboardInterrupt:
        stop_reason, code = "signal", 0
    amp = drive.tray_amplitude_m()
    summary = {
        "controller": "coil_drive",
        "prefix": args.prefix,
        "mode": "lockstep" if args.lockstep else "realtime",
        "stop_reason": stop_reason,
        "error": error,
        "states": states,
        "commands": commands,
        "first_tick": first_tick,
        "last_tick": last_tick,
        "wall_s": time.monotonic() - wall0,
        "frequency_hz": args.frequency_hz,
        "voltage_amplitude_v": args.voltage_v,
        "accel_amplitude_g": None if drive.accel_m_s2 is None else drive.accel_m_s2 / G,
        "tray_amplitude_m": amp,
        "current_rms_a": drive.current_rms_a,
    }
    print(
        f"coil_drive ({summary['mode']}, prefix {args.prefix}): {states} states, {commands} commands, "
        f"stopped by {stop_reason}; accel "
        + ("-" if amp is None else f"{summary['accel_amplitude_g']:.4f} g, tray {amp * 1e3:.4f} mm")
        + (f"; error: {error}" if error else ""),
        file=sys.stderr,
    )
    if args.json:
        print(json.dumps(summary, indent=2))
    return code


if __name__ == "__main__":
    sys.exit(main())
