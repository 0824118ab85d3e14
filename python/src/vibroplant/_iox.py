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
import time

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

from .errors import IpcError, PermissionProblem  # noqa: E402

# iceoryx2 logs at Info by default ("No config file was loaded, ..." on every
# node); a controller's output should be its own. IOX2_LOG_LEVEL overrides.
if "IOX2_LOG_LEVEL" not in os.environ:
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)

#: Env variable naming the vibroplant iceoryx2 domain (the Rust side's
#: ``--domain`` / ``VIBROPLANT_DOMAIN``; ``vibroplant_client::Domain``).
DOMAIN_ENV = "VIBROPLANT_DOMAIN"
#: Env variable overriding the domain's root directory.
DOMAIN_ROOT_ENV = "VIBROPLANT_DOMAIN_ROOT"
#: The domain unless ``VIBROPLANT_DOMAIN`` names another.
DEFAULT_DOMAIN = "vibroplant"
_MAX_DOMAIN_LEN = 32


class DomainError(ValueError):
    """``VIBROPLANT_DOMAIN`` or ``VIBROPLANT_DOMAIN_ROOT`` is not usable."""


def domain_name() -> str:
    """``$VIBROPLANT_DOMAIN``, else :data:`DEFAULT_DOMAIN`; checked as the server checks it."""
    name = os.environ.get(DOMAIN_ENV) or DEFAULT_DOMAIN
    ok = 0 < len(name) <= _MAX_DOMAIN_LEN and all(c.isascii() and (c.isalnum() or c == "-") for c in name)
    if not ok:
        raise DomainError(
            f"invalid iceoryx2 domain name {name!r}: use 1 to {_MAX_DOMAIN_LEN} letters, digits or "
            f"`-` ({DOMAIN_ENV})"
        )
    return name


def domain_root() -> str:
    """The domain's root directory, with a trailing ``/``: ``$VIBROPLANT_DOMAIN_ROOT``,
    else ``/tmp/iceoryx2/<name>/``."""
    root = os.environ.get(DOMAIN_ROOT_ENV) or f"/tmp/iceoryx2/{domain_name()}/"
    if not root.startswith("/"):
        raise DomainError(f"invalid iceoryx2 domain root {root!r} ({DOMAIN_ROOT_ENV}): not an absolute path")
    return root if root.endswith("/") else root + "/"


def domain_config():
    """The iceoryx2 config of the vibroplant domain: iceoryx2's defaults with file
    prefix ``iox2_<name>_`` and the domain's root, exactly as the Rust processes build
    it (no ``iceoryx2.toml`` is read). Every node and listing of this package uses it."""
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(f"iox2_{domain_name()}_")
    config.global_cfg.root_path = iox2.Path.new(domain_root())
    return config


def permission_problem():
    """Why this process cannot use the domain, if the cause is a permission (the
    text names the path, its owner and the fix), else ``None``: what iceoryx2's
    ``InternalError`` or "does not exist" really meant, as on the Rust side."""
    try:
        name, root = domain_name(), domain_root()
    except DomainError as e:
        return str(e)
    uid = os.geteuid()
    paths = [root, root + "nodes", root + "services"]
    try:
        prefix = f"iox2_{name}_"
        paths += [f"/dev/shm/{f}" for f in os.listdir("/dev/shm") if f.startswith(prefix) and f.endswith(".global_mgmt")]
    except OSError:
        pass
    for path in paths:
        try:
            st = os.stat(path)
        except OSError:
            continue
        mode = os.R_OK | os.X_OK if os.path.isdir(path) else os.R_OK | os.W_OK
        if not os.access(path, mode) or (uid != 0 and st.st_uid != uid):
            return (
                f"permission denied on {path} in the iceoryx2 domain `{name}`: it belongs to uid "
                f"{st.st_uid}, this process runs as uid {uid}; run the rig's processes as one user, "
                f"or choose another domain ({DOMAIN_ENV})"
            )
    return None


def node_builder():
    """A node builder in the vibroplant domain."""
    return iox2.NodeBuilder.new().config(domain_config())


class Closing:
    """``with X(...) as x:`` closes ``x`` (its ``close()``) at the end, also on
    an exception: the ports and the node of a client never outlive the block."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _open_or_close(self, open_ports) -> None:
        """Runs ``open_ports``; if it fails, closes first: the node must not
        outlive a failed construction."""
        try:
            open_ports()
        except BaseException:
            self.close()
            raise


def create_node(name, what: str):
    """A node named ``name`` (an ``iox2.NodeName``) in the vibroplant domain, the
    node registry guarded before and after (:func:`guard_registry`), as
    ``Domain::create_node`` on the Rust side. A library must not take over the
    application's SIGINT/SIGTERM: the node leaves them alone. ``what`` names the
    node in errors ("the client node").

    :raises PermissionProblem: the domain or its registry is another user's, or damaged.
    :raises IpcError: iceoryx2 could not create the node for another reason; never a
        raw iceoryx2 exception.
    """
    action = f"creating {what}"
    problem = guard_registry()
    if problem:
        raise PermissionProblem(action, problem)
    try:
        node = (
            node_builder()
            .name(name)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
    except iox2.NodeCreationFailure as e:
        problem = permission_problem()
        if problem:
            raise PermissionProblem(action, problem) from None
        raise IpcError(action, e) from None
    problem = guard_registry()
    if problem:
        raise PermissionProblem(action, problem)
    return node


#: How long an empty node registry may stay empty (its creator between creating
#: and sizing it) before it counts as damaged; as the Rust processes wait.
REGISTRY_SETTLE_S = 0.5


def guard_registry():
    """The node-registry guard every vibroplant process runs before and after
    creating a node, as ``Domain::create_node`` on the Rust side: a registry of
    another user is refused (that user could truncate it and hang the domain), an
    empty one (iceoryx2 0.10 would wait on it for ever) is refused after
    :data:`REGISTRY_SETTLE_S`, and our own one is made 0600 (iceoryx2 creates it
    0666). Returns the problem as text (naming the file and the fix), else ``None``."""
    try:
        name = domain_name()
        prefix = f"iox2_{name}_"
        registries = [
            f"/dev/shm/{f}" for f in os.listdir("/dev/shm") if f.startswith(prefix) and f.endswith(".global_mgmt")
        ]
    except (OSError, DomainError):
        return None
    uid = os.geteuid()
    for path in registries:
        settle = time.monotonic() + REGISTRY_SETTLE_S
        while True:
            try:
                st = os.lstat(path)
            except OSError:
                break  # removed meanwhile: iceoryx2 creates a new one
            if st.st_uid != uid:
                return (
                    f"permission: {path} belongs to uid {st.st_uid}, but this process runs as uid {uid}: "
                    f"that user could squat or blind the domain `{name}`; remove it as its owner or root "
                    f"(`rm -rf {path}`), or run every process of the rig as uid {st.st_uid}, or choose "
                    f"another domain ({DOMAIN_ENV})"
                )
            if st.st_mode & 0o077:
                try:
                    os.chmod(path, 0o600)
                except OSError as e:
                    return f"permission: tightening {path} failed: {e}"
            if st.st_size > 0:
                break
            if time.monotonic() >= settle:
                return (
                    f"the node registry {path} of the iceoryx2 domain `{name}` is empty (damaged, or its "
                    f"creator died): iceoryx2 would wait on it for ever; fix: stop every process of the "
                    f"domain and `rm {path}`"
                )
            time.sleep(0.01)
    return None


__all__ = [
    "DEFAULT_DOMAIN",
    "DOMAIN_ENV",
    "DOMAIN_ROOT_ENV",
    "DomainError",
    "IOX2_VERSION",
    "Iceoryx2VersionError",
    "check_iceoryx2_version",
    "domain_config",
    "domain_name",
    "domain_root",
    "iox2",
    "guard_registry",
    "node_builder",
    "permission_problem",
]
