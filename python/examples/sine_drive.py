#!/usr/bin/env python3
"""Open-loop drive from Python: the paper's force p = P·sin(ω t) as an external
controller, in lockstep or in real time — the Python twin of
`vibroplant-drive sine` (same flags, status line and --json keys).

    # Terminal 1                                          # Terminal 2
    vibroplant serve --set excitation.source=external     python python/examples/sine_drive.py
    vibroplant serve --set excitation.source=external \\
        --set server.mode=lockstep                        python python/examples/sine_drive.py --lockstep --duration 2

The force of tick k is `amplitude_n * sin(omega_rad_s * (k * dt_s))`
(`vibroplant.sine_force_n`), the same f64 as the Rust drive's, so a lockstep
run gives bit-identical states. `--states-csv FILE` writes every state
received, with the columns of `vibroplant simulate --csv`.
"""

from __future__ import annotations

import argparse
import sys

import vibroplant as vp
from vibroplant import drive


class SineDrive:
    """Open loop: the force of tick k is a pure function of k."""

    def __init__(self, amplitude_n: float, omega_rad_s: float, dt_s: float):
        self.amplitude_n = amplitude_n
        self.omega_rad_s = omega_rad_s
        self.dt_s = dt_s
        self.meter = drive.TrayMeter(omega_rad_s, dt_s)  # for status lines only

    def force_at(self, tick: int) -> float:
        return vp.sine_force_n(tick, self.amplitude_n, self.omega_rad_s, self.dt_s)

    def start(self, tick: int) -> float:
        return self.force_at(tick)

    def update(self, state: vp.PlantState) -> float:
        self.meter.add(state)
        return self.force_at(state.tick + 1)

    def report(self) -> dict:
        return {
            "tray_amplitude_m": self.meter.amplitude_m(),
            "tray_phase_rad": self.meter.phase_rad(),
            "drive_amplitude_n": self.amplitude_n,
            "omega_rad_s": self.omega_rad_s,
        }


class StatesCsv:
    """Wraps a controller and writes every state it sees."""

    def __init__(self, controller, path: str):
        self.controller = controller
        self.out = open(path, "w")
        self.out.write("tick,t_s,x1_m,x2_m,x3_m,v1_m_s,v2_m_s,v3_m_s,force_n\n")

    def start(self, tick: int) -> float:
        return self.controller.start(tick)

    def update(self, state: vp.PlantState) -> float:
        x, v = state.x_m, state.v_m_s
        self.out.write(
            f"{state.tick},{state.sim_time_s!r},{x[0]!r},{x[1]!r},{x[2]!r},"
            f"{v[0]!r},{v[1]!r},{v[2]!r},{state.force_applied_n!r}\n"
        )
        return self.controller.update(state)

    def report(self) -> dict:
        return self.controller.report()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--amplitude-n", type=float, default=480.0, help="drive amplitude P, N")
    parser.add_argument("--omega-rad-s", type=float, default=314.0, help="drive frequency ω, rad/s")
    parser.add_argument("--states-csv", metavar="FILE", help="write every received state here")
    drive.add_run_arguments(parser)
    args = parser.parse_args(argv)
    controller = SineDrive(args.amplitude_n, args.omega_rad_s, args.dt_s)
    if args.states_csv:
        controller = StatesCsv(controller, args.states_csv)
    try:
        _, code = drive.run("sine", controller, args)
    finally:
        if args.states_csv:
            controller.out.close()
    return code


if __name__ == "__main__":
    sys.exit(main())
