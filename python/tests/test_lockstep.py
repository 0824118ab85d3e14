"""Lockstep determinism across languages: the Python sine drive
(examples/sine_drive.py) gives bit-identical states to what the server
recorded, to `vibroplant simulate --force-from` of that recording, and to the
Rust `vibroplant-drive sine --lockstep` on another server."""

from __future__ import annotations

import csv
import json
import math
import struct
import subprocess
from pathlib import Path
from typing import Dict, List

import pytest


from conftest import run_example

DURATION_S = 1.0  # ticks 0..=10 000, as `vibroplant-drive --duration 1`
TICKS = 10_001
STATE_COLUMNS = ["x1_m", "x2_m", "x3_m", "v1_m_s", "v2_m_s", "v3_m_s"]


def read_csv(path: Path) -> List[Dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def bits(text: str) -> bytes:
    """The f64 a CSV cell spells, as its 8 bytes (so -0.0 != 0.0 and NaN == NaN)."""
    return struct.pack("<d", float(text))


def assert_same_rows(a: List[Dict[str, str]], b: List[Dict[str, str]], columns: List[str], what: str):
    assert len(a) == len(b), f"{what}: {len(a)} rows vs {len(b)}"
    for row_a, row_b in zip(a, b):
        assert int(row_a["tick"]) == int(row_b["tick"]), what
        for column in columns:
            assert bits(row_a[column]) == bits(row_b[column]), (
                f"{what}: tick {row_a['tick']} {column}: {row_a[column]} vs {row_b[column]}"
            )


def python_sine_run(serve, tmp_path: Path, **drive_args) -> tuple:
    server = serve(sets={"excitation.source": "external"}, record=True)
    states = tmp_path / "python_states.csv"
    args = ["--prefix", server.prefix, "--lockstep", "--duration-s", str(DURATION_S), "--quiet", "--json"]
    for key, value in drive_args.items():
        args += [f"--{key.replace('_', '-')}", str(value)]
    done = run_example("sine_drive.py", *args, "--states-csv", str(states))
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    exit = server.terminate()
    assert exit.returncode == 0, exit.stderr
    return summary, read_csv(states), read_csv(exit.record_path), exit.record_path


def test_python_sine_drive_forces_are_the_formula(serve, tmp_path):
    summary, states, _, _ = python_sine_run(serve, tmp_path)
    assert summary["states"] == summary["commands"] == TICKS
    assert (summary["first_tick"], summary["last_tick"]) == (0, TICKS - 1)
    assert not any(summary["flags"].values()), summary["flags"]
    for row in states:
        k = int(row["tick"])
        assert bits(row["force_n"]) == struct.pack("<d", 480.0 * math.sin(314.0 * (k * 1e-4)))


def test_python_lockstep_equals_the_recording_and_its_replay(serve, tmp_path, vibroplant_bin):
    _, states, recording, record_path = python_sine_run(serve, tmp_path)
    assert len(recording) == TICKS
    # What Python received is what the server recorded, bit for bit.
    assert_same_rows(states, recording, STATE_COLUMNS + ["force_n"], "python states vs recording")
    assert {row["flags"] for row in recording} == {"0"}
    # And the offline replay of the recorded forces integrates to the same states.
    replay = tmp_path / "replay.csv"
    subprocess.run(
        [str(vibroplant_bin), "simulate", "--force-from", str(record_path), "--csv", str(replay)],
        check=True,
        capture_output=True,
    )
    replayed = read_csv(replay)
    assert_same_rows(states, replayed, STATE_COLUMNS + ["force_n"], "python states vs simulate --force-from")


def test_python_lockstep_is_bit_identical_to_the_rust_drive(serve, tmp_path, drive_bin):
    if drive_bin is None:
        pytest.skip(
            "no vibroplant-drive binary with `sine --lockstep` (build it with `cargo build "
            "-p vibroplant-cli --bin vibroplant-drive` or set VIBROPLANT_DRIVE_BIN)"
        )
    _, _, python_recording, _ = python_sine_run(serve, tmp_path)
    server = serve(sets={"excitation.source": "external"}, record=True)
    done = subprocess.run(
        [
            str(drive_bin),
            "sine",
            "--prefix",
            server.prefix,
            "--lockstep",
            "--duration",
            str(DURATION_S),
            "--amplitude-n",
            "480",
            "--omega-rad-s",
            "314",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    exit = server.terminate()
    assert exit.returncode == 0, exit.stderr
    rust_recording = read_csv(exit.record_path)
    assert len(rust_recording) == len(python_recording) == TICKS
    assert_same_rows(
        python_recording,
        rust_recording,
        STATE_COLUMNS + ["force_n", "flags"],
        "python drive vs rust drive recordings",
    )
