"""The iceoryx2 Python bindings, checked against the version the server uses.

iceoryx2 keeps its shared-memory resources per version (the node registry in
``/dev/shm`` carries ``0_10_0`` in its name): a Python peer on another
iceoryx2 version than the Rust server does not see the server at all, and would
only report "server not running". So the version is checked once, at import,
and a mismatch fails with a message that says what to install.
"""

from __future__ import annotations

import importlib.metadata
import os

#: The iceoryx2 version of the Rust workspace (``Cargo.lock``) and of the
#: ``iceoryx2==`` pin in ``python/pyproject.toml``. A test keeps the three equal.
IOX2_VERSION = "0.10.0"


class Iceoryx2VersionError(ImportError):
    """The installed iceoryx2 Python package is not :data:`IOX2_VERSION`."""


def check_iceoryx2_version(found: str | None) -> None:
    """Raises :class:`Iceoryx2VersionError` unless ``found`` is :data:`IOX2_VERSION`.

    ``found`` is the installed version of the ``iceoryx2`` distribution, or
    ``None`` when it is not installed.
    """
    if found == IOX2_VERSION:
        return
    have = "is not installed" if found is None else f"{found} is installed"
    raise Iceoryx2VersionError(
        f"vibroplant needs the iceoryx2 Python package {IOX2_VERSION}, the iceoryx2 "
        f"version of the vibroplant server (processes on different iceoryx2 versions "
        f"do not see each other), but iceoryx2 {have}; install the pinned one with "
        f"`pip install iceoryx2=={IOX2_VERSION}`"
    )


def _installed_version() -> str | None:
    try:
        return importlib.metadata.version("iceoryx2")
    except importlib.metadata.PackageNotFoundError:
        return None


check_iceoryx2_version(_installed_version())

import iceoryx2 as iox2  # noqa: E402  (only after the version check)

# iceoryx2 logs at Info by default ("No config file was loaded, ..." on every
# node); a controller's output should be its own. IOX2_LOG_LEVEL overrides.
if "IOX2_LOG_LEVEL" not in os.environ:
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)

__all__ = ["IOX2_VERSION", "Iceoryx2VersionError", "check_iceoryx2_version", "iox2"]
