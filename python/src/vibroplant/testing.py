"""Test support: a real ``vibroplant serve`` process per test, on a fresh prefix,
stopped and cleaned up afterwards — the Python twin of
``vibroplant_client::testing``.

::

    from vibroplant.testing import TestServer

    with TestServer(sets={"excitation.source": "external"}, record=True) as server:
        with server.client() as client:          # lockstep by default
            for tick in range(100):
                client.send_force_for_tick(tick, 10.0)
                client.wait_tick(tick, timeout=5.0)
        exit = server.terminate()
    assert exit.returncode == 0, exit.stderr
    assert server.residue().is_empty()

Finding the binary: ``binary=`` if given, else ``$VIBROPLANT_BIN``, else
``vibroplant`` on ``PATH``. Build it with ``cargo build -p vibroplant-cli
--bin vibroplant``.

==========================  ======================================================
call                        fails when
==========================  ======================================================
``start()`` / ``with``      no binary (:class:`BinaryNotFound`), the process exits
                            early or no service appears in time (:class:`StartFailed`,
                            with its stderr)
``terminate()``             the process does not exit within the stop timeout (it is
                            then killed; :class:`StopTimeout`)
==========================  ======================================================

Leaving the ``with`` block never raises: it sends SIGTERM, kills after the stop
timeout, removes the stale iceoryx2 resources of the process, and deletes the
work directory (kept when the block raised, so a failed test's logs survive).
"""

from __future__ import annotations

import hashlib
import os
import re
import secrets
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

from ._iox import domain_config, iox2
from .client import PlantClient
from .schemas import ServiceNames

#: Env variable naming the ``vibroplant`` binary.
BINARY_ENV = "VIBROPLANT_BIN"
#: Default startup timeout, s.
DEFAULT_STARTUP_TIMEOUT_S = 30.0
#: Default stop timeout (SIGTERM → SIGKILL), s.
DEFAULT_STOP_TIMEOUT_S = 10.0

#: iceoryx2 0.10's messaging patterns, in the order of its ``MessagingPattern``
#: enum (the number is part of each service's hash, see :func:`service_hash`).
MESSAGING_PATTERNS: Tuple[Tuple[str, object], ...] = (
    ("PublishSubscribe", iox2.MessagingPattern.PublishSubscribe),
    ("Event", iox2.MessagingPattern.Event),
    ("RequestResponse", iox2.MessagingPattern.RequestResponse),
    ("Blackboard", iox2.MessagingPattern.Blackboard),
)


class TestServerError(Exception):
    """A :class:`TestServer` could not be started or stopped."""

    __test__ = False  # not a pytest test class


class BinaryNotFound(TestServerError):
    def __init__(self, looked_at: Sequence[str]):
        super().__init__(
            f"no `vibroplant` binary found (looked at: {', '.join(looked_at)}); build it with "
            f"`cargo build -p vibroplant-cli --bin vibroplant`, or set "
            f"{BINARY_ENV}=/path/to/vibroplant"
        )


class StartFailed(TestServerError):
    pass


class StopTimeout(TestServerError):
    pass


def unique_prefix(label: str = "py") -> str:
    """A prefix no other test uses: ``vibroplant-test/<label>-<pid>-<random>``."""
    return f"vibroplant-test/{label}-{os.getpid()}-{secrets.token_hex(4)}"


def find_binary(binary: Union[str, Path, None] = None) -> Path:
    """The ``vibroplant`` binary (see the module docs for the search order)."""
    looked_at: List[str] = []
    if binary is not None:
        path = Path(binary)
        if path.is_file():
            return path
        looked_at.append(str(path))
    env = os.environ.get(BINARY_ENV)
    if env:
        path = Path(env)
        if path.is_file():
            return path
        looked_at.append(f"${BINARY_ENV}={env}")
    found = shutil.which("vibroplant")
    if found:
        return Path(found)
    looked_at.append("vibroplant on PATH")
    raise BinaryNotFound(looked_at)


def service_hash(name: str, pattern_index: int) -> str:
    """iceoryx2 0.10's ``ServiceHash`` of a service: SHA-1 (hex) of the messaging
    pattern's number followed by the name. The files of a service carry it in
    their names. ``tests/test_residue.py`` checks it against iceoryx2's own."""
    return hashlib.sha1(f"{pattern_index}{name}".encode()).hexdigest()


def iceoryx2_dirs() -> List[Path]:
    """The directories iceoryx2 keeps ``ipc`` resources in."""
    root = domain_config().global_cfg.root_path.to_string()
    return [Path("/dev/shm"), Path(root)]


@dataclass
class Residue:
    """What a prefix left behind."""

    #: ``"<service name> (<messaging pattern>)"`` of each service that still exists.
    services: List[str] = field(default_factory=list)
    #: Files whose name carries the hash of one of the prefix's services, or whose
    #: name contains the prefix itself.
    files: List[Path] = field(default_factory=list)

    def is_empty(self) -> bool:
        return not self.services and not self.files


def residue(prefix: str, extra_names: Iterable[str] = ()) -> Residue:
    """The iceoryx2 resources under ``prefix`` that still exist: every name of
    :class:`~vibroplant.ServiceNames` (and ``extra_names``) under every messaging
    pattern, and files in :func:`iceoryx2_dirs` named after them."""
    config = domain_config()
    found = Residue()
    # A file named after the prefix itself (its last component) counts too.
    needles: List[str] = [prefix.rstrip("/").rsplit("/", 1)[-1]] if prefix.strip("/") else []
    for name in list(ServiceNames.for_prefix(prefix).all()) + list(extra_names):
        service_name = iox2.ServiceName.new(name)
        for index, (label, pattern) in enumerate(MESSAGING_PATTERNS):
            try:
                exists = iox2.Service.does_exist(service_name, config, pattern, iox2.ServiceType.Ipc)
            except Exception:
                exists = False
            if exists:
                found.services.append(f"{name} ({label})")
            needles.append(service_hash(name, index))
    for directory in iceoryx2_dirs():
        _scan(directory, needles, found.files)
    return found


def _scan(directory: Path, needles: Sequence[str], found: List[Path]) -> None:
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return
    for entry in entries:
        if any(n in entry.name for n in needles):
            found.append(Path(entry.path))
        if entry.is_dir(follow_symlinks=False):
            _scan(Path(entry.path), needles, found)


def _node_pid(state) -> Optional[int]:
    view = state[0]
    details = getattr(view, "details", None)
    if details is not None:
        return details.process_id
    node_id = view.id if hasattr(view, "id") else view
    try:
        return node_id.pid(iox2.ServiceType.Ipc)
    except Exception:
        return None


def remove_stale_resources_of(pid: int) -> int:
    """Removes the iceoryx2 resources of the dead nodes of process ``pid`` (a server
    or controller that was killed). Returns how many nodes were removed."""
    removed = 0
    try:
        states = iox2.Node.list(iox2.ServiceType.Ipc, domain_config())
    except Exception:
        return 0
    for state in states:
        if isinstance(state, iox2.NodeState.Dead) and _node_pid(state) == pid:
            try:
                if state[0].try_remove_stale_resources():
                    removed += 1
            except Exception:
                pass
    return removed


def nodes_of_process(pid: int) -> List[str]:
    """The iceoryx2 nodes (alive or dead) of process ``pid`` that still exist."""
    found = []
    try:
        states = iox2.Node.list(iox2.ServiceType.Ipc, domain_config())
    except Exception:
        return found
    for state in states:
        if _node_pid(state) == pid:
            found.append(f"{type(state).__name__} {state[0].id.value if hasattr(state[0], 'id') else ''}")
    return found


@dataclass
class ServerExit:
    """How a :class:`TestServer` process ended."""

    returncode: int
    stdout: str
    stderr: str
    record_path: Optional[Path]
    stats_json_path: Optional[Path]


class TestServer:
    """A ``vibroplant serve`` process on its own prefix, for one test.

    :param sets: ``--set KEY=VALUE`` overrides, a mapping or ``"KEY=VALUE"`` strings.
        ``server.mode`` is ``lockstep`` unless given here or in ``config_toml``.
    :param config_toml: the text of a config file, passed as ``--config``.
    :param record: pass ``--record <work dir>/record.csv`` (:attr:`record_path`).
    :param stats_json: pass ``--stats-json <work dir>/stats.json``.
    :param args: extra arguments after ``serve``, e.g. ``["--duration", "2"]``.
    :param prefix: serve this prefix instead of a fresh :func:`unique_prefix`.
    """

    __test__ = False  # not a pytest test class

    def __init__(
        self,
        *,
        binary: Union[str, Path, None] = None,
        sets: Union[Mapping[str, object], Iterable[str], None] = None,
        config_toml: str = "",
        record: bool = False,
        stats_json: bool = False,
        args: Sequence[str] = (),
        prefix: Optional[str] = None,
        startup_timeout: float = DEFAULT_STARTUP_TIMEOUT_S,
        stop_timeout: float = DEFAULT_STOP_TIMEOUT_S,
    ):
        self.binary = find_binary(binary)
        if sets is None:
            pairs: List[Tuple[str, str]] = []
        elif isinstance(sets, Mapping):
            pairs = [(k, str(v)) for k, v in sets.items()]
        else:
            pairs = [tuple(s.split("=", 1)) for s in sets]  # type: ignore[misc]
        self.sets = pairs
        self.config_toml = config_toml
        self.prefix = prefix or unique_prefix("server")
        self.startup_timeout = startup_timeout
        self.stop_timeout = stop_timeout
        self.work_dir = Path(tempfile.mkdtemp(prefix="vibroplant-pytest-"))
        self.record_path = self.work_dir / "record.csv" if record else None
        self.stats_json_path = self.work_dir / "stats.json" if stats_json else None
        self.stdout_path = self.work_dir / "stdout.log"
        self.stderr_path = self.work_dir / "stderr.log"
        self.extra_args = list(args)
        self.process: Optional[subprocess.Popen] = None
        self.exit: Optional[ServerExit] = None
        self._keep_work_dir = False

    # -- lifecycle -------------------------------------------------------------

    def command(self) -> List[str]:
        """The command line that starts the server."""
        cmd = [str(self.binary), "serve", "--prefix", self.prefix]
        if self.config_toml:
            config_path = self.work_dir / "config.toml"
            config_path.write_text(self.config_toml)
            cmd += ["--config", str(config_path)]
        sets = list(self.sets)
        mode_given = any(k == "server.mode" for k, _ in sets) or re.search(
            r"(?m)^\s*mode\s*=", self.config_toml
        )
        if not mode_given:
            sets.insert(0, ("server.mode", "lockstep"))
        for key, value in sets:
            cmd += ["--set", f"{key}={value}"]
        if self.record_path is not None:
            cmd += ["--record", str(self.record_path)]
        if self.stats_json_path is not None:
            cmd += ["--stats-json", str(self.stats_json_path)]
        return cmd + self.extra_args

    def start(self) -> "TestServer":
        """Starts the server and waits until its ``force``, ``state`` and ``status``
        services exist."""
        cmd = self.command()
        with open(self.stdout_path, "wb") as out, open(self.stderr_path, "wb") as err:
            self.process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=err)
        names = self.service_names
        wanted = [iox2.ServiceName.new(n) for n in (names.force, names.state, names.status)]
        config = domain_config()
        deadline = time.monotonic() + self.startup_timeout
        while True:
            if self.process.poll() is not None:
                self._keep_work_dir = True
                raise StartFailed(
                    f"`{' '.join(cmd)}` exited with {self.process.returncode} before serving; "
                    f"its stderr:\n{self.stderr()}"
                )
            if all(
                iox2.Service.does_exist(n, config, iox2.MessagingPattern.PublishSubscribe, iox2.ServiceType.Ipc)
                for n in wanted
            ):
                return self
            if time.monotonic() >= deadline:
                self._keep_work_dir = True
                self._stop(signal.SIGKILL)
                raise StartFailed(
                    f"`{' '.join(cmd)}` did not serve within {self.startup_timeout} s; "
                    f"its stderr so far:\n{self.stderr()}"
                )
            time.sleep(0.005)

    def __enter__(self) -> "TestServer":
        if self.process is None:
            self.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self._keep_work_dir = True
        self.close()

    def close(self) -> None:
        """Stops the server if it still runs (SIGTERM, SIGKILL after the stop
        timeout), removes its stale iceoryx2 resources and its work directory."""
        if self.process is not None and self.process.poll() is None:
            try:
                self._stop(signal.SIGTERM)
            except StopTimeout:
                pass
        if self.process is not None:
            remove_stale_resources_of(self.process.pid)
        if self._keep_work_dir:
            print(f"vibroplant TestServer on prefix `{self.prefix}`: files kept in {self.work_dir}")
        else:
            shutil.rmtree(self.work_dir, ignore_errors=True)

    def _stop(self, sig: int) -> int:
        assert self.process is not None
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            return self.process.wait(timeout=self.stop_timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            remove_stale_resources_of(self.process.pid)
            raise StopTimeout(
                f"the server did not exit within {self.stop_timeout} s and was killed; its "
                f"stderr:\n{self.stderr()}"
            ) from None

    def terminate(self) -> ServerExit:
        """Sends SIGTERM and waits for the exit (SIGKILL after the stop timeout)."""
        returncode = self._stop(signal.SIGTERM)
        return self._finish(returncode)

    def wait_exit(self, timeout: float) -> ServerExit:
        """Waits up to ``timeout`` s for the process to end on its own (``--duration``,
        lockstep timeout); kills it and raises :class:`StopTimeout` if it does not."""
        assert self.process is not None
        try:
            returncode = self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            remove_stale_resources_of(self.process.pid)
            raise StopTimeout(f"the server did not exit within {timeout} s and was killed") from None
        return self._finish(returncode)

    def kill(self) -> int:
        """SIGKILL, like a crash; the stale resources stay until a server, a client
        or :func:`remove_stale_resources_of` cleans them. Returns the dead pid."""
        assert self.process is not None
        self.process.kill()
        self.process.wait()
        return self.process.pid

    def _finish(self, returncode: int) -> ServerExit:
        assert self.process is not None
        remove_stale_resources_of(self.process.pid)
        self.exit = ServerExit(
            returncode=returncode,
            stdout=self.stdout(),
            stderr=self.stderr(),
            record_path=self.record_path,
            stats_json_path=self.stats_json_path,
        )
        return self.exit

    # -- inspection ------------------------------------------------------------

    @property
    def pid(self) -> int:
        assert self.process is not None
        return self.process.pid

    @property
    def service_names(self) -> ServiceNames:
        return ServiceNames.for_prefix(self.prefix)

    def is_running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace") if self.stdout_path.exists() else ""

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace") if self.stderr_path.exists() else ""

    def client(self, **kwargs) -> PlantClient:
        """A :class:`~vibroplant.PlantClient` on this server's prefix."""
        return PlantClient(self.prefix, **kwargs)

    def residue(self) -> Residue:
        """What this server's prefix left behind (see :func:`residue`)."""
        return residue(self.prefix)


def set_pairs(sets: Mapping[str, object]) -> Dict[str, str]:
    """``{key: str(value)}``; a helper for building ``sets``."""
    return {k: str(v) for k, v in sets.items()}
