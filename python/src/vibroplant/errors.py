"""What a :class:`~vibroplant.PlantClient` or :mod:`~vibroplant.ctl` call can fail
with, and what to do about it. The messages match the Rust client's
(``client/src/error.rs``).

==========================================  ==================================================
call                                        can raise
==========================================  ==================================================
``PlantClient(...)``                        ServerNotRunning, IncompatibleService, InvalidPrefix, IpcError
``send_force``, ``send_force_for_tick``     ServerGone, IpcError
``latest_state``, ``status``                SchemaMismatch, ServerGone, IpcError
``wait_state``, ``next_state``,             all of the above, and Timeout
``wait_tick``
``Control(...)``, ``ctl.*``                 ServerNotRunning (ControlUnavailable), Timeout,
                                            ControlRefused, IpcError
==========================================  ==================================================

Every exception derives from :class:`VibroplantError`.
"""

from __future__ import annotations

import enum


class VibroplantError(Exception):
    """Base of every vibroplant exception."""

    def __init__(self, text: str, /, **fields):
        # ``str(e)`` is the text; each field is an attribute (``e.prefix``).
        super().__init__(text)
        self.__dict__.update(fields)


class ServerNotRunning(VibroplantError):
    """The server's services do not exist (or belong to a dead server)."""

    def __init__(self, prefix: str, service: str):
        super().__init__(
            f"no vibroplant server on prefix `{prefix}`: service `{service}` does not exist; "
            f"start one with `vibroplant serve --prefix {prefix}`",
            prefix=prefix,
            service=service,
        )


class ControlUnavailable(ServerNotRunning):
    """The server runs (its state service exists) but serves no control plane."""

    def __init__(self, prefix: str, service: str):
        VibroplantError.__init__(
            self,
            f"the vibroplant server on prefix `{prefix}` has no control plane: service "
            f"`{service}` does not exist (a server without `ctl` support?)",
            prefix=prefix,
            service=service,
        )


class InvalidPrefix(VibroplantError, ValueError):
    """The prefix gives no valid iceoryx2 service or node names."""

    def __init__(self, prefix: str, detail: str = ""):
        extra = f" ({detail})" if detail else ""
        super().__init__(
            f"prefix `{prefix}` gives invalid iceoryx2 service names{extra}: use letters, "
            f"digits, `-`, `_`, `.` and `/`, e.g. `lab/rig2`",
            prefix=prefix,
        )


class SchemaMismatch(VibroplantError):
    """A received sample carries another ``SCHEMA_VERSION`` than this client."""

    def __init__(self, server: int, client: int):
        super().__init__(
            f"schema version mismatch: the server sends SCHEMA_VERSION {server}, this client "
            f"speaks {client}; use a vibroplant Python package and a server built from the "
            f"same vibroplant-schemas",
            server=server,
            client=client,
        )


class IncompatibleService(VibroplantError):
    """iceoryx2 refused to connect: the service's payload type (name, size or
    alignment) or messaging pattern differs from this client's."""

    def __init__(self, service: str, detail: str):
        super().__init__(
            f"service `{service}` is incompatible with this client ({detail}): the server was "
            f"probably built with another SCHEMA_VERSION; use a vibroplant Python package and a "
            f"server built from the same vibroplant-schemas",
            service=service,
            detail=detail,
        )


class Timeout(VibroplantError, TimeoutError):
    """Nothing arrived within the timeout given to the call."""

    def __init__(self, timeout_s: float, what: str = "new state"):
        hint = (
            " (in lockstep the server waits for send_force_for_tick of its next tick)"
            if what == "new state"
            else ""
        )
        super().__init__(f"no {what} within {timeout_s:g} s{hint}", timeout_s=timeout_s)


class GoneReason(enum.Enum):
    """Why a client considers its server gone."""

    #: The server's iceoryx2 node died (the process crashed or was killed).
    NODE_DEAD = "its process died (dead iceoryx2 node)"
    #: Nothing publishes ``<prefix>/state`` any more: the server stopped.
    STOPPED = "it stopped publishing (no publisher on the state service)"
    #: The server is registered but sent no state within the server timeout.
    SILENT = "it sent no state within the server timeout"

    def __str__(self) -> str:
        return self.value


class ServerGone(VibroplantError):
    """The server was reachable and is not any more. The client reconnects by
    itself once a server serves the prefix again."""

    def __init__(self, prefix: str, reason: GoneReason):
        super().__init__(
            f"vibroplant server on prefix `{prefix}` is gone: {reason}; restart it with "
            f"`vibroplant serve --prefix {prefix}`, this client reconnects by itself",
            prefix=prefix,
            reason=reason,
        )


class ControlRefused(VibroplantError):
    """The server answered a control request with ``ok = 0``."""

    def __init__(self, op: str, message: str):
        super().__init__(f"control {op} refused by the server: {message}", op=op, message=message)


class ControlBusy(VibroplantError):
    """Every control-plane client slot of the server is taken (64, as in Rust)."""

    def __init__(self, prefix: str):
        super().__init__(
            f"busy: the control plane of prefix `{prefix}` already serves 64 clients; "
            "close one (a process holding Control objects) and retry",
            prefix=prefix,
        )


class IpcError(VibroplantError):
    """An iceoryx2 operation failed for another reason."""

    def __init__(self, operation: str, detail: object):
        super().__init__(
            f"iceoryx2: {operation} failed: {detail!r}", operation=operation, detail=str(detail)
        )


class PermissionProblem(IpcError):
    """iceoryx2 failed because this process may not use a file or directory of its
    domain (another user's): the message names the path and says "permission"."""

    def __init__(self, operation: str, problem: str):
        VibroplantError.__init__(
            self, f"iceoryx2: {operation} failed: {problem}", operation=operation, detail=problem
        )
