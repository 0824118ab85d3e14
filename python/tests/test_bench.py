"""Python lockstep RTT and ticks/s next to the Rust controllers', in the same run
(bench/lockstep_rtt.py with a short run). Prints the table; asserts only that
every row completed, never a speed."""

from __future__ import annotations

import importlib.util
import os

import pytest

from conftest import PYTHON_DIR

spec = importlib.util.spec_from_file_location("lockstep_rtt", PYTHON_DIR / "bench" / "lockstep_rtt.py")
lockstep_rtt = importlib.util.module_from_spec(spec)
spec.loader.exec_module(lockstep_rtt)


@pytest.mark.bench
def test_lockstep_rtt_python_next_to_rust(vibroplant_bin, drive_bin, capsys):
    ticks = int(os.environ.get("VIBROPLANT_BENCH_TICKS", "5000"))
    peer = lockstep_rtt.binary("VIBROPLANT_PEER_BIN", "target/debug/examples/serve_peer")
    medians = lockstep_rtt.run(ticks, 1, vibroplant_bin, drive_bin, peer)
    for name, row in medians.items():
        assert row.get("ticks_per_s", 1.0) > 0, name
    with capsys.disabled():
        print("\n" + lockstep_rtt.table(medians, ticks, 1))
