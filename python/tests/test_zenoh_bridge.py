"""The pure-zenoh Python controller (examples/zenoh_lockstep.py: eclipse-zenoh,
no iceoryx2) through `vibroplant-bridge expose`, authenticated with the rig's
credentials (`vibroplant-bridge credentials`): every tick carries the force the
controller sent, a second run continues at the server's tick (the expose bridge
answers a `get` on the state key), and the recording replays bit-identically with
`vibroplant simulate --force-from`."""

from __future__ import annotations

import csv
import importlib.util
import json
import signal
import socket
import struct
import subprocess
import time
from pathlib import Path

import pytest

from conftest import assert_no_residue, required_binary, run_example

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("zenoh") is None,
    reason="eclipse-zenoh is not installed (pip install eclipse-zenoh==1.10.2; python/ci.sh installs it)",
)

STATE_COLUMNS = ["x1_m", "x2_m", "x3_m", "v1_m_s", "v2_m_s", "v3_m_s"]
TICKS = 1000


@pytest.fixture(scope="session")
def bridge_bin() -> Path:
    return required_binary(
        "VIBROPLANT_BRIDGE_BIN", "vibroplant-bridge", "cargo build -p vibroplant-bridge"
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bits(value: float) -> bytes:
    return struct.pack("<d", value)


def read_csv(path: Path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_pure_zenoh_lockstep_through_expose_replays_bit_identically(serve, vibroplant_bin, bridge_bin, tmp_path):
    server = serve(sets={"excitation.source": "external"}, record=True)
    port = free_port()
    credentials = tmp_path / "bridge" / "credentials"
    made = subprocess.run([str(bridge_bin), "credentials", "--file", str(credentials)],
                          capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    stats = tmp_path / "expose.json"
    stderr_path = tmp_path / "expose.stderr"
    with open(stderr_path, "w") as stderr:
        expose = subprocess.Popen(
            [str(bridge_bin), "expose", "--prefix", server.prefix, "--listen",
             f"tcp/127.0.0.1:{port}", "--credentials", str(credentials), "--stats-json", str(stats)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr,
        )
    try:
        deadline = time.monotonic() + 30
        while "Ctrl-C to stop" not in stderr_path.read_text():
            assert expose.poll() is None, stderr_path.read_text()
            assert time.monotonic() < deadline, stderr_path.read_text()
            time.sleep(0.01)
        # A plain zenoh session (no credentials, as any local user could open) gets no
        # session with the expose bridge: no state, no command.
        plain = run_example(
            "zenoh_lockstep.py", "--prefix", server.prefix, "--connect", f"tcp/127.0.0.1:{port}",
            "--insecure-listener", "--ticks", "10",
        )
        assert plain.returncode != 0 and plain.stdout == "", (plain.stdout, plain.stderr)
        forces = []
        for run in range(2):
            done = run_example(
                "zenoh_lockstep.py", "--prefix", server.prefix,
                "--connect", f"tcp/127.0.0.1:{port}", "--credentials", str(credentials),
                "--ticks", str(TICKS),
            )
            assert done.returncode == 0, done.stderr
            out = json.loads(done.stdout)
            # The first run starts at tick 0 (the plain session drove nothing), the
            # second after the first one's last tick.
            assert out["first_tick"] == run * TICKS, out
            assert out["last_tick"] == (run + 1) * TICKS - 1 and out["rejected"] == 0, out
            forces += out["forces"]
    finally:
        expose.send_signal(signal.SIGTERM)
        code = expose.wait(timeout=30)
    assert code == 0, stderr_path.read_text()
    counted = json.loads(stats.read_text())
    assert counted["rejected_size"] == 0 and counted["rejected_version"] == 0, counted
    assert counted["queue_drops"] == 0, counted

    exit = server.terminate()
    assert exit.returncode == 0, exit.stderr
    recording = read_csv(exit.record_path)
    assert len(recording) == 2 * TICKS
    for k, row in enumerate(recording):
        assert int(row["tick"]) == k
        assert bits(float(row["force_n"])) == bits(forces[k]), f"tick {k}"
    replay = tmp_path / "replay.csv"
    subprocess.run(
        [str(vibroplant_bin), "simulate", "--force-from", str(exit.record_path), "--csv", str(replay)],
        check=True, capture_output=True,
    )
    for k, (a, b) in enumerate(zip(recording, read_csv(replay))):
        for column in STATE_COLUMNS + ["force_n"]:
            assert bits(float(a[column])) == bits(float(b[column])), f"tick {k} {column}"
    assert_no_residue(server.prefix)
