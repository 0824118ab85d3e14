"""Each example runs against a real server (two processes) with one command."""

from __future__ import annotations

import json

from conftest import run_example


def test_sine_drive_in_real_time(serve):
    server = serve(sets={"server.mode": "realtime", "excitation.source": "external"})
    done = run_example("sine_drive.py", "--prefix", server.prefix, "--duration-s", "1", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["controller"] == "sine" and summary["mode"] == "realtime"
    assert summary["stop_reason"] == "duration" and summary["error"] is None
    assert summary["states"] > 0 and summary["commands"] == summary["states"]
    assert summary["sim_time_s"] >= 1.0
    assert abs(summary["last_force_n"]) <= 480.0
    assert summary["tray_amplitude_m"] > 0.0
    assert "command -> state latency" in done.stderr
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
    assert summary["controller"] == "amplitude" and summary["error"] is None
    assert summary["settling_time_s"] is not None, summary
    assert abs(summary["final_amplitude_mm"] - 0.7) <= 0.02 * 0.7, summary
    assert summary["steady_error_pct"] <= 2.0, summary
    # Below the clamp: the 525 N the steady state needs (0.7 mm / 0.64 mm × 480 N).
    assert 480.0 < summary["drive_amplitude_n"] < 600.0 and not summary["saturated"], summary
    assert server.terminate().returncode == 0
