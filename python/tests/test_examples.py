"""Each example runs against a real server (two processes) with one command."""

from __future__ import annotations

import json

from conftest import run_example


def test_sine_drive_in_real_time(serve):
    server = serve(sets={"server.mode": "realtime", "excitation.source": "external"})
    done = run_example("sine_drive.py", "--prefix", server.prefix, "--duration-s", "1", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["ticks"] > 0
    assert 0.0 < summary["force_amplitude_n"] <= 480.0
    assert summary["tray_amplitude_mm"] > 0.0
    assert "sine_drive:" in done.stderr and "ticks/s" in done.stderr
    assert server.terminate().returncode == 0


def test_amplitude_control_holds_the_target_within_2_percent(serve):
    # A damped plant (mu1 = 290 N·s/m, about 2 % damping of the working mode):
    # the paper's undamped plant never settles.
    server = serve(sets={"excitation.source": "external", "plant.mu1": 290})
    done = run_example(
        "amplitude_control.py", "--prefix", server.prefix, "--lockstep", "--duration-s", "4",
        "--target-mm", "0.7", "--json", "--quiet",
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["settling_time_s"] is not None, summary
    assert abs(summary["final_amplitude_mm"] - 0.7) <= 0.02 * 0.7, summary
    assert summary["steady_error_pct"] <= 2.0, summary
    # Below the clamp: the 525 N the steady state needs (0.7 mm / 0.64 mm × 480 N).
    assert 480.0 < summary["final_force_amplitude_n"] < 600.0, summary
    assert server.terminate().returncode == 0
