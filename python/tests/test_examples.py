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


def test_coil_drive_drives_a_lockstep_electromagnet_plant(serve):
    # The electromagnet plant (docs/exciter.md): its voltages in, its accelerometer out.
    server = serve(
        sets={
            "exciter.kind": "electromagnet",
            "plant.c2": "1e6",
            "plant.mu1": 290,
            "plant.mu_i3": 500,
            "excitation.source": "external",
        }
    )
    done = run_example(
        "coil_drive.py", "--prefix", server.prefix, "--lockstep", "--duration-s", "1",
        "--voltage-v", "60", "--json", "--quiet",
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["controller"] == "coil_drive" and summary["error"] is None, summary
    assert summary["stop_reason"] == "duration" and summary["mode"] == "lockstep"
    assert (summary["first_tick"], summary["last_tick"]) == (0, 10000), summary
    assert summary["commands"] == summary["states"] == 10001, summary
    # The tray moves at the drive frequency and the coils carry current.
    assert summary["accel_amplitude_g"] > 0.5, summary
    assert 0.05e-3 < summary["tray_amplitude_m"] < 1.0e-3, summary
    assert summary["current_rms_a"] > 0.5, summary
    assert server.terminate().returncode == 0


def test_coil_drive_without_a_server_exits_2():
    done = run_example("coil_drive.py", "--prefix", "vp-py-coil-nobody", "--duration-s", "0.1")
    assert done.returncode == 2, done.stderr
    assert "vibroplant serve --prefix vp-py-coil-nobody" in done.stderr
