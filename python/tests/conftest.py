"""Fixtures: the real `vibroplant` binary, servers on unique prefixes torn down
without residue, and the stand-in peer of tests/peers/fake_server.py."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Callable, List, Optional

import pytest

from vibroplant.testing import (
    TestServer,
    nodes_of_process,
    remove_stale_resources_of,
    residue,
    unique_prefix,
)

PYTHON_DIR = Path(__file__).resolve().parents[1]
REPO = PYTHON_DIR.parent
EXAMPLES = PYTHON_DIR / "examples"
PEERS = Path(__file__).resolve().parent / "peers"


def _binary(env: str, name: str) -> Optional[Path]:
    given = os.environ.get(env)
    if given:
        return Path(given)
    candidate = REPO / "target" / "debug" / name
    return candidate if candidate.is_file() else None


def required_binary(env: str, name: str, build: str) -> Path:
    """$`env`, else target/debug/`name`; fails the test, naming the `build` command
    and the variable, when there is none."""
    path = _binary(env, name)
    if path is None or not path.is_file():
        pytest.fail(
            f"no {name} binary: build it with `{build}` or set {env} (python/ci.sh does both)"
        )
    return path


@pytest.fixture(scope="session")
def vibroplant_bin() -> Path:
    """The server binary: $VIBROPLANT_BIN, else target/debug/vibroplant."""
    return required_binary(
        "VIBROPLANT_BIN", "vibroplant", "cargo build -p vibroplant-cli --bin vibroplant"
    )


def drive_has_sine_lockstep(path: Path) -> bool:
    """Whether `vibroplant-drive sine` exists and takes --lockstep (the binary is
    being written alongside this package)."""
    try:
        done = subprocess.run([str(path), "sine", "--help"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0 and "--lockstep" in done.stdout


@pytest.fixture(scope="session")
def drive_bin() -> Optional[Path]:
    """The Rust example controllers: $VIBROPLANT_DRIVE_BIN, else
    target/debug/vibroplant-drive; None when not built or without `sine --lockstep`."""
    path = _binary("VIBROPLANT_DRIVE_BIN", "vibroplant-drive")
    if path is None or not path.is_file() or not drive_has_sine_lockstep(path):
        return None
    return path


def assert_no_residue(prefix: str, pid: Optional[int] = None) -> None:
    if pid is not None:
        remove_stale_resources_of(pid)
        left = nodes_of_process(pid)
        assert not left, f"iceoryx2 nodes of pid {pid} left behind: {left}"
    found = residue(prefix)
    assert found.is_empty(), f"prefix `{prefix}` left residue: {found}"


@pytest.fixture
def serve(vibroplant_bin: Path) -> Callable[..., TestServer]:
    """``serve(sets=..., record=..., ...)`` starts a TestServer (lockstep unless
    ``server.mode`` is given) on a unique prefix; every one is stopped with SIGTERM
    at teardown and must leave nothing in /dev/shm or /tmp/iceoryx2."""
    servers: List[TestServer] = []

    def start(**kwargs) -> TestServer:
        kwargs.setdefault("binary", vibroplant_bin)
        server = TestServer(**kwargs).start()
        servers.append(server)
        return server

    yield start
    for server in servers:
        server.close()
    for server in servers:
        assert_no_residue(server.prefix, server.pid)


class FakeServer:
    def __init__(self, prefix: str, args: List[str]):
        self.prefix = prefix
        self.process = subprocess.Popen(
            [sys.executable, str(PEERS / "fake_server.py"), "--prefix", prefix, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        line = self.process.stdout.readline()
        if line.strip() != "ready":
            self.process.kill()
            _, err = self.process.communicate()
            raise RuntimeError(f"fake server did not start: {line!r} {err}")

    def stop(self) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        try:
            code = self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            code = self.process.wait()
        self.process.stdout.close()
        self.process.stderr.close()
        return code


@pytest.fixture
def fake_server() -> Callable[..., FakeServer]:
    """``fake_server(*args)`` starts tests/peers/fake_server.py on a unique prefix."""
    fakes: List[FakeServer] = []

    def start(*args: str) -> FakeServer:
        fake = FakeServer(unique_prefix("fake"), list(args))
        fakes.append(fake)
        return fake

    yield start
    for fake in fakes:
        assert fake.stop() == 0
    for fake in fakes:
        assert_no_residue(fake.prefix, fake.process.pid)


def run_example(name: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """Runs python/examples/<name> with this interpreter; returns the finished process."""
    return subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
