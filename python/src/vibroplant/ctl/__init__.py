"""The control plane: pause, resume, reset, set and status of a running server,
over iceoryx2 request–response on ``<prefix>/control``
(:class:`~vibroplant.ControlRequest` → :class:`~vibroplant.ControlResponse`).

::

    from vibroplant import Control

    with Control(prefix="lab/rig2") as ctl:
        ctl.pause()
        ctl.set("plant.m_a", 70.0)        # the tray load rises to 70 kg
        ctl.resume()
        print(ctl.status())

or from a shell, like ``vibroplant ctl`` (see ``vibroplant/ctl/__main__.py``)::

    python -m vibroplant.ctl --prefix lab/rig2 set plant.m_a=70 plant.mu1=290

Every call returns the server's message on success and raises
:class:`~vibroplant.ControlRefused` (with the server's message, e.g. the config
error for an invalid value) when the server refuses.
"""

from __future__ import annotations

import time
from typing import Union

from .._iox import Closing, create_node, domain_config, iox2
from ..errors import (
    ControlBusy,
    ControlRefused,
    ControlUnavailable,
    IncompatibleService,
    InvalidPrefix,
    IpcError,
    SchemaMismatch,
    ServerNotRunning,
    Timeout,
)
from ..schemas import (
    DEFAULT_PREFIX,
    SCHEMA_VERSION,
    ControlRequest,
    ControlResponse,
    Op,
    ServiceNames,
)

#: Default of ``Control(timeout=...)``: how long one request waits for its answer, s.
DEFAULT_CONTROL_TIMEOUT_S = 2.0
#: Name of the control client's iceoryx2 node.
DEFAULT_CTL_NODE_NAME = "vibroplant-ctl-py"

_POLL_S = 0.0005

Value = Union[str, float, int, bool]


def format_value(value: Value) -> str:
    """The text a value travels as: ``str`` unchanged, ``bool`` as ``true`` /
    ``false``, numbers as the shortest text that reads back to the same value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


class Control(Closing):
    """A control-plane client of one server.

    :param prefix: the server's service prefix.
    :param timeout: seconds one request waits for its response.
    :raises ServerNotRunning: no server serves ``prefix``
        (:class:`~vibroplant.ControlUnavailable` if one does, without a control plane).
    """

    def __init__(
        self,
        prefix: str = DEFAULT_PREFIX,
        *,
        timeout: float = DEFAULT_CONTROL_TIMEOUT_S,
        node_name: str = DEFAULT_CTL_NODE_NAME,
    ):
        self._prefix = prefix
        self._names = ServiceNames.for_prefix(prefix)
        self._timeout = float(timeout)
        self._client = None
        self._service = None
        try:
            name = iox2.NodeName.new(node_name)
        except iox2.SemanticStringError as e:
            raise ValueError(f"node name {node_name!r}: {e}") from None
        self._node = create_node(name, "the control node")
        self._open_or_close(self._open)

    def _open(self) -> None:
        try:
            name = iox2.ServiceName.new(self._names.control)
        except iox2.SemanticStringError as e:
            raise InvalidPrefix(self._prefix, str(e)) from None
        try:
            self._service = (
                self._node.service_builder(name)
                .request_response(ControlRequest, ControlResponse)
                .open()
            )
        except iox2.RequestResponseOpenError as e:
            kind = str(e)
            if kind in ("DoesNotExist", "IsMarkedForDestruction"):
                raise self._unavailable() from None
            if kind.startswith("Incompatible"):
                raise IncompatibleService(self._names.control, kind) from None
            raise IpcError(f"opening the service `{self._names.control}`", e) from None
        try:
            self._client = self._service.client_builder().create()
        except iox2.ClientCreateError as e:
            if "ExceedsMaxSupportedClients" in str(e):
                raise ControlBusy(self._prefix) from None
            raise IpcError("creating the control client", e) from None

    def _unavailable(self) -> ServerNotRunning:
        state_exists = iox2.Service.does_exist(
            iox2.ServiceName.new(self._names.state),
            domain_config(),
            iox2.MessagingPattern.PublishSubscribe,
            iox2.ServiceType.Ipc,
        )
        if state_exists:
            return ControlUnavailable(self._prefix, self._names.control)
        return ServerNotRunning(self._prefix, self._names.control)

    def close(self) -> None:
        """Releases the port and the node."""
        if self._client is not None:
            self._client.delete()
            self._client = None
        self._service = None
        self._node = None

    @property
    def prefix(self) -> str:
        return self._prefix

    def pause(self) -> str:
        """Freezes the plant; the loop keeps publishing with ``Flags.PAUSED``."""
        return self.request(Op.PAUSE)

    def resume(self) -> str:
        """Continues after :meth:`pause`."""
        return self.request(Op.RESUME)

    def reset(self) -> str:
        """Returns the plant to its initial conditions (tick 0) and clears a fault."""
        return self.request(Op.RESET)

    def set(self, key: str, value: Value) -> str:
        """Sets config key ``key`` (e.g. ``plant.m_a``) to ``value``; the server
        refuses invalid values with the same message as the config."""
        return self.request(Op.SET, key, format_value(value))

    def status(self) -> str:
        """The server's one-line status summary."""
        return self.request(Op.STATUS)

    def request(self, op: Op, key: str = "", value: str = "") -> str:
        """Sends one request and waits for its response; returns the message.

        :raises ValueError: ``key`` or ``value`` does not fit 64 bytes.
        :raises Timeout: no response within the timeout.
        :raises ControlRefused: the server answered ``ok = 0``.
        """
        if self._client is None:
            raise IpcError("using a closed Control", "closed")
        request = ControlRequest.new(op, key, value)
        try:
            pending = self._client.send_copy(request)
        except (iox2.LoanError, iox2.RequestSendError) as e:
            raise IpcError("sending a control request", e) from None
        try:
            response = self._await(pending, Op(op))
        finally:
            pending.delete()
        if response.schema_version != SCHEMA_VERSION:
            raise SchemaMismatch(response.schema_version, SCHEMA_VERSION)
        message = response.message_text()
        if not response.is_ok():
            raise ControlRefused(_describe(op, key, value), message)
        return message

    def _await(self, pending, op: Op) -> ControlResponse:
        if pending.number_of_server_connections == 0:
            raise self._unavailable()
        deadline = time.monotonic() + self._timeout
        while True:
            try:
                response = pending.receive()
            except iox2.ReceiveError as e:
                raise IpcError("receiving a control response", e) from None
            if response is not None:
                value = ControlResponse.from_address_copy(response.payload_ptr)
                response.delete()
                return value
            if not pending.is_connected:
                raise IpcError(
                    f"control {op.name}", "the server dropped the request without answering"
                )
            if time.monotonic() >= deadline:
                raise Timeout(self._timeout, f"answer to control {op.name}")
            time.sleep(_POLL_S)


def _describe(op: Op, key: str, value: str) -> str:
    op = Op(op)
    return f"SET {key}={value}" if op is Op.SET else op.name


def _call(prefix: str, timeout: float, op: Op, key: str = "", value: str = "") -> str:
    with Control(prefix, timeout=timeout) as ctl:
        return ctl.request(op, key, value)


def pause(prefix: str = DEFAULT_PREFIX, timeout: float = DEFAULT_CONTROL_TIMEOUT_S) -> str:
    """One-shot :meth:`Control.pause`."""
    return _call(prefix, timeout, Op.PAUSE)


def resume(prefix: str = DEFAULT_PREFIX, timeout: float = DEFAULT_CONTROL_TIMEOUT_S) -> str:
    """One-shot :meth:`Control.resume`."""
    return _call(prefix, timeout, Op.RESUME)


def reset(prefix: str = DEFAULT_PREFIX, timeout: float = DEFAULT_CONTROL_TIMEOUT_S) -> str:
    """One-shot :meth:`Control.reset`."""
    return _call(prefix, timeout, Op.RESET)


def status(prefix: str = DEFAULT_PREFIX, timeout: float = DEFAULT_CONTROL_TIMEOUT_S) -> str:
    """One-shot :meth:`Control.status`."""
    return _call(prefix, timeout, Op.STATUS)


def set(  # noqa: A001  (the control plane's own word)
    key: str, value: Value, prefix: str = DEFAULT_PREFIX, timeout: float = DEFAULT_CONTROL_TIMEOUT_S
) -> str:
    """One-shot :meth:`Control.set`."""
    return _call(prefix, timeout, Op.SET, key, format_value(value))
