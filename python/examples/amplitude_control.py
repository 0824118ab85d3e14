#!/usr/bin/env python3
"""Closed-loop amplitude control from Python: hold the tray's displacement
amplitude at a target by adjusting the drive amplitude P of p = P·sin(ω t).

    # Terminal 1: a damped plant (the paper's μ = 0 plant never settles)
    vibroplant serve --set excitation.source=external --set plant.mu1=290
    # Terminal 2
    python python/examples/amplitude_control.py --target-mm 0.7

Once per drive cycle (2π/ω) the tray amplitude of that cycle comes from a
lock-in on the drive frequency (`vibroplant.drive.TrayMeter`: the first Fourier
coefficient of x1, blind to the offset and the slow 4.6 Hz mode), and a PI sets
P for the next cycle: P = clamp(kp·e + I, 0, max_force_n), e = target − Â,
I += ki·e·T, with conditional integration as anti-windup (I stops where the
clamp holds). Flags, status line and --json keys are those of
`vibroplant-drive`, plus `settling_time_s` (last entry into ±band of the target),
`steady_error_pct` (largest error over the last fifth of the cycles) and
`final_amplitude_mm`.
"""

from __future__ import annotations

import argparse
import math
import sys

import vibroplant as vp
from vibroplant import drive


class AmplitudePI:
    def __init__(self, args: argparse.Namespace):
        self.target_m = args.target_mm * 1e-3
        self.kp = args.kp_n_per_mm * 1e3  # N/m
        self.ki = args.ki_n_per_mm_s * 1e3  # N/(m·s)
        self.max_force_n = args.max_force_n
        self.omega_rad_s = args.omega_rad_s
        self.dt_s = args.dt_s
        self.band = args.band
        self.period_s = 2 * math.pi / args.omega_rad_s
        self.meter = drive.TrayMeter(args.omega_rad_s, args.dt_s, cycles=1)
        self.integral_n = 0.0
        self.p_n = 0.0  # drive amplitude P of the current cycle
        self.saturated = False
        self.history = []  # (t_s, amplitude_m, P_n) per cycle

    def force_at(self, tick: int) -> float:
        return self.p_n * math.sin(self.omega_rad_s * (tick * self.dt_s))

    def start(self, tick: int) -> float:
        return self.force_at(tick)

    def update(self, state: vp.PlantState) -> float:
        if self.meter.add(state):
            self.on_cycle(self.meter.amplitude_m(), state.sim_time_s)
        return self.force_at(state.tick + 1)

    def on_cycle(self, amplitude_m: float, t_s: float) -> None:
        error = self.target_m - amplitude_m
        integral = self.integral_n + self.ki * error * self.period_s
        unclamped = self.kp * error + integral
        winding_up = unclamped > self.max_force_n and error > 0
        winding_down = unclamped < 0 and error < 0
        if not (winding_up or winding_down):
            self.integral_n = integral
        self.p_n = min(max(self.kp * error + self.integral_n, 0.0), self.max_force_n)
        self.saturated = self.p_n >= self.max_force_n
        self.history.append((t_s, amplitude_m, self.p_n))

    def report(self) -> dict:
        return {
            "tray_amplitude_m": self.meter.amplitude_m(),
            "tray_phase_rad": self.meter.phase_rad(),
            "drive_amplitude_n": self.p_n,
            "omega_rad_s": self.omega_rad_s,
            "saturated": self.saturated,
        }

    def summary_extra(self) -> dict:
        settled_at = None
        for t, amplitude, _ in self.history:
            inside = abs(amplitude - self.target_m) <= self.band * self.target_m
            if inside and settled_at is None:
                settled_at = t
            elif not inside:
                settled_at = None
        tail = [a for _, a, _ in self.history[-max(1, len(self.history) // 5):]]
        return {
            "target_mm": self.target_m * 1e3,
            "cycles": len(self.history),
            "final_amplitude_mm": self.history[-1][1] * 1e3 if self.history else None,
            "settling_time_s": settled_at,
            "steady_error_pct": (
                100.0 * max(abs(a - self.target_m) for a in tail) / self.target_m if self.history else None
            ),
        }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--target-mm", type=float, default=0.7, help="tray amplitude to hold, mm")
    parser.add_argument("--omega-rad-s", type=float, default=314.0, help="drive frequency ω, rad/s")
    parser.add_argument("--kp-n-per-mm", type=float, default=300.0, help="proportional gain, N/mm")
    parser.add_argument("--ki-n-per-mm-s", type=float, default=6000.0, help="integral gain, N/(mm·s)")
    parser.add_argument("--max-force-n", type=float, default=5000.0, help="clamp of P (server.max_force_n), N")
    parser.add_argument("--band", type=float, default=0.02, help="settled: within this fraction of the target")
    drive.add_run_arguments(parser)
    args = parser.parse_args(argv)
    controller = AmplitudePI(args)
    summary, code = drive.run("amplitude", controller, args)
    extra = controller.summary_extra()
    if extra["settling_time_s"] is not None:
        print(
            f"  settled within {100 * args.band:g} % at t = {extra['settling_time_s']:.3f} s; "
            f"steady error {extra['steady_error_pct']:.2f} %",
            file=sys.stderr,
        )
    return code


if __name__ == "__main__":
    sys.exit(main())
