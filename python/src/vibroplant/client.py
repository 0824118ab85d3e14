""":class:`PlantClient`: one controller's connection to a plant server.

The Python twin of the Rust ``vibroplant_client::PlantClient``: the same
calls, the same errors, the same iceoryx2 services, zero-copy on the force
path (the command is written straight into the loaned shared-memory sample).
"""

from __future__ import annotations

import enum
import os
import time
from typing import List, Optional

from ._iox import Closing, create_node, iox2
from .errors import (
    GoneReason,
    IncompatibleService,
    InvalidPrefix,
    IpcError,
    SchemaMismatch,
    ServerGone,
    ServerNotRunning,
    Timeout,
)
from .schemas import (
    DEFAULT_PREFIX,
    SCHEMA_VERSION,
    ForceCommand,
    PlantState,
    ServerStatus,
    ServiceNames,
    VoltageCommand,
    server_node_name,
)

#: Default of ``PlantClient(server_timeout=...)``, seconds.
DEFAULT_SERVER_TIMEOUT_S = 1.0
#: Name of the client's iceoryx2 node unless ``node_name`` is given.
DEFAULT_NODE_NAME = "vibroplant-client-py"

_MAX_CHECK_INTERVAL_S = 0.1  # longest pause between liveness checks of a silent server
_MIN_CHECK_INTERVAL_S = 0.005  # shortest one
_RECONNECT_INTERVAL_S = 0.01  # between attempts to reopen a gone server's services
_OPTIONAL_RETRY_S = 0.1  # between attempts to open status and event services

_ALIVE, _NO_PUBLISHER, _DEAD = "alive", "no publisher", "dead"


class WaitMode(enum.Enum):
    """How :meth:`PlantClient.wait_state` waits for the next state."""

    #: Sleep on the server's ``<prefix>/state_event`` notification: no CPU
    #: while waiting, a few µs of wake-up latency.
    EVENT = "event"
    #: Poll the state subscriber in a busy loop: one core at 100 % while waiting
    #: (and, in Python, the GIL held).
    SPIN = "spin"


def _service_name(text: str, prefix: str):
    try:
        return iox2.ServiceName.new(text)
    except iox2.SemanticStringError as e:
        raise InvalidPrefix(prefix, str(e)) from None


class _Ports:
    """The open services and ports of one connection; closed as a whole when the
    server is gone, reopened when it is back."""

    def __init__(self, node, names: ServiceNames, prefix: str, state_buffer: Optional[int]):
        self.node = node
        self.names = names
        self.prefix = prefix
        self.state_service = self._open_pub_sub(PlantState, names.state)
        self.force_service = self._open_pub_sub(ForceCommand, names.force)
        max_buffer = self.state_service.static_config.subscriber_max_buffer_size
        buffer = max_buffer if state_buffer is None else min(max(state_buffer, 1), max_buffer)
        try:
            self.state = self.state_service.subscriber_builder().buffer_size(buffer).create()
            self.force = self.force_service.publisher_builder().create()
        except (iox2.SubscriberCreateError, iox2.PublisherCreateError) as e:
            raise IpcError("creating the state subscriber and force publisher", e) from None
        #: opened by the first voltage command (only an electromagnet server has it)
        self.voltage_service = None
        self.voltage = None
        self.status_service = None
        self.status = None
        self.state_event = None
        self.force_event = None
        self.event_services: List[object] = []
        #: id of the server's node, learned from the first state sample's header
        self.server_node_id: Optional[int] = None
        #: a state arrived or the server was seen alive since the connection opened
        self.seen_server = False
        self.optional_retry_at = 0.0
        self.retry_optional(force=True)

    def _open_pub_sub(self, payload, name: str):
        service_name = _service_name(name, self.prefix)
        try:
            return self.node.service_builder(service_name).publish_subscribe(payload).open()
        except iox2.PublishSubscribeOpenError as e:
            kind = str(e)
            if kind in ("DoesNotExist", "IsMarkedForDestruction"):
                raise ServerNotRunning(self.prefix, name) from None
            if kind.startswith("Incompatible"):
                raise IncompatibleService(name, kind) from None
            raise IpcError(f"opening the service `{name}`", e) from None

    def open_voltage(self):
        """The ``voltage`` publisher, opened on first use.

        :raises ServerNotRunning: no ``<prefix>/voltage`` (not an electromagnet server).
        """
        if self.voltage is None:
            service = self._open_pub_sub(VoltageCommand, self.names.voltage)
            try:
                self.voltage = service.publisher_builder().create()
            except iox2.PublisherCreateError as e:
                raise IpcError("creating the voltage publisher", e) from None
            self.voltage_service = service
        return self.voltage

    def retry_optional(self, force: bool = False) -> None:
        """Opens the optional ports that are still missing (status, events); unless
        ``force``, at most every 100 ms."""
        if self.status is not None and self.state_event is not None and self.force_event is not None:
            return
        now = time.monotonic()
        if not force and now - self.optional_retry_at < _OPTIONAL_RETRY_S:
            return
        self.optional_retry_at = now
        if self.status is None:
            try:
                service = (
                    self.node.service_builder(_service_name(self.names.status, self.prefix))
                    .publish_subscribe(ServerStatus)
                    .open()
                )
                self.status = service.subscriber_builder().create()
                self.status_service = service
            except (iox2.PublishSubscribeOpenError, iox2.SubscriberCreateError):
                pass
        if self.state_event is None:
            self.state_event = self._try_event_port(self.names.state_event, lambda s: s.listener_builder())
        if self.force_event is None:
            self.force_event = self._try_event_port(self.names.force_event, lambda s: s.notifier_builder())

    def _try_event_port(self, name: str, port_builder):
        """The port ``port_builder`` gives for the event service ``name``, or
        ``None`` while the server does not offer it (an optional port)."""
        try:
            service = self.node.service_builder(_service_name(name, self.prefix)).event().open()
            port = port_builder(service).create()
        except (iox2.EventOpenError, iox2.ListenerCreateError, iox2.NotifierCreateError):
            return None
        self.event_services.append(service)
        return port

    def liveness(self) -> str:
        """Whether the server's node, among those that opened ``<prefix>/state``, is
        alive. The server is the node that sent our state samples, or (before the
        first one) the node named ``vibroplant serve <prefix>``."""
        server_name = server_node_name(self.prefix)
        alive = dead = False
        try:
            for state in self.state_service.nodes:
                if not isinstance(state, (iox2.NodeState.Alive, iox2.NodeState.Dead)):
                    continue
                view = state[0]
                if self.server_node_id is not None:
                    is_server = view.id.value == self.server_node_id
                else:
                    details = view.details
                    is_server = details is not None and details.name.as_str() == server_name
                if is_server and isinstance(state, iox2.NodeState.Alive):
                    alive = True
                elif is_server:
                    dead = True
        except Exception:  # the node list could not be read: declare nothing dead
            return _ALIVE
        if alive:
            return _ALIVE
        if dead:
            return _DEAD
        if self.state_service.dynamic_config.number_of_publishers > 0:
            # A publisher we cannot name (another server build, a test double).
            return _ALIVE
        return _NO_PUBLISHER

    def clean_dead_nodes(self) -> None:
        """Removes the stale resources of dead nodes of the state service, so the
        services vanish with our ports and a restarted server finds a clean prefix."""
        try:
            self.state_service.try_cleanup_dead_nodes()
        except Exception:
            pass

    def close(self) -> None:
        for port in (
            self.state,
            self.force,
            self.voltage,
            self.status,
            self.state_event,
            self.force_event,
        ):
            if port is not None:
                try:
                    port.delete()
                except Exception:
                    pass
        self.state = self.force = self.status = self.state_event = self.force_event = None
        self.voltage = self.voltage_service = None
        self.status_service = None
        self.event_services = []
        self.state_service = self.force_service = None
        self.node = None


class PlantClient(Closing):
    """One controller's connection to a vibroplant server: sends
    :class:`~vibroplant.ForceCommand`\\ s, receives
    :class:`~vibroplant.PlantState`\\ s and :class:`~vibroplant.ServerStatus`.

    ::

        with PlantClient(prefix="lab/rig2") as client:
            for tick in range(10_000):                  # lockstep server
                client.send_force_for_tick(tick, 100.0)
                state = client.wait_tick(tick, timeout=1.0)

    When the server goes away, calls raise :class:`~vibroplant.ServerGone` once
    and the client closes its ports; later calls reopen them as soon as a server
    serves the prefix again, so the same client survives a server restart.

    Use a client from the thread that created it (iceoryx2 ``ipc`` ports are
    single-threaded).

    :param prefix: the server's service prefix (``vibroplant serve --prefix``).
    :param wait: how :meth:`wait_state` waits, :class:`WaitMode` or ``"event"`` / ``"spin"``.
    :param server_timeout: seconds the server may stay silent (no state) before calls
        raise :class:`~vibroplant.ServerGone`; a dead server node is reported within a
        tenth of this (at least 5 ms, at most 100 ms).
    :param node_name: the client's iceoryx2 node name (``iox2 node list``).
    :param state_buffer: states queued between two receive calls before the oldest
        are overwritten; default the most the server's state service allows.
    :param schema_version: the ``SCHEMA_VERSION`` this client sends and expects. Only
        tests change it.
    :raises ServerNotRunning: the server's ``force`` or ``state`` service does not exist.
    :raises IncompatibleService: iceoryx2 refuses to connect the types (another schema).
    """

    def __init__(
        self,
        prefix: str = DEFAULT_PREFIX,
        *,
        wait: "WaitMode | str" = WaitMode.EVENT,
        server_timeout: float = DEFAULT_SERVER_TIMEOUT_S,
        node_name: str = DEFAULT_NODE_NAME,
        state_buffer: Optional[int] = None,
        schema_version: int = SCHEMA_VERSION,
    ):
        self._ports: Optional[_Ports] = None
        self._node = None
        self._prefix = prefix
        self._names = ServiceNames.for_prefix(prefix)
        for name in self._names.all():
            _service_name(name, prefix)
        self._wait = WaitMode(wait)
        self._server_timeout = float(server_timeout)
        self._check_interval = min(max(self._server_timeout / 10, _MIN_CHECK_INTERVAL_S), _MAX_CHECK_INTERVAL_S)
        self._check_wait = iox2.Duration.from_secs_f64(self._check_interval)
        self._state_buffer = state_buffer
        self._schema_version = schema_version
        self._seq = 0
        now = time.monotonic()
        self._last_state_at = now
        self._last_check_at = now
        self._last_connect_at = now
        self._gone: Optional[GoneReason] = None
        self._status: Optional[ServerStatus] = None
        try:
            name = iox2.NodeName.new(node_name)
        except iox2.SemanticStringError as e:
            raise IpcError("naming the client node", e) from None
        self._node = create_node(name, "the client node")
        self._open_or_close(self._connect)

    # -- closing (a `with` block closes the client at its end) ------------------

    def close(self) -> None:
        """Releases every port and the node. The client is unusable afterwards."""
        if self._ports is not None:
            self._ports.close()
            self._ports = None
        self._node = None

    # -- properties ------------------------------------------------------------

    @property
    def prefix(self) -> str:
        """The prefix this client serves."""
        return self._prefix

    @property
    def service_names(self) -> ServiceNames:
        """The service names under :attr:`prefix`."""
        return self._names

    @property
    def is_connected(self) -> bool:
        """Whether the client currently holds ports to a server."""
        return self._ports is not None

    @property
    def last_seq(self) -> int:
        """``seq`` of the last command sent; 0 before the first."""
        return self._seq

    # -- sending ---------------------------------------------------------------

    def send_force(self, force_n: float) -> int:
        """Sends ``force_n`` (N), applied by the server as soon as it arrives
        (realtime and fast modes). Returns the command's ``seq`` (from 1)."""
        return self._send(force_n, ForceCommand.NOT_LOCKSTEP)

    def send_force_for_tick(self, tick: int, force_n: float) -> int:
        """Sends ``force_n`` (N) for tick ``tick`` (lockstep: the server runs that
        tick once this command has arrived; the first tick is 0). Returns the
        command's ``seq``."""
        return self._send(force_n, tick)

    def _send(self, force_n: float, target_tick: int) -> int:
        ports = self._ports if self._ports is not None else self._ensure_connected()

        def payload(command: ForceCommand) -> None:
            command.force_n = force_n

        return self._publish(ports, ports.force, ForceCommand, "force", payload, target_tick)

    def _publish(self, ports, publisher, command_type, what: str, payload, target_tick: int) -> int:
        """Sends one ``command_type`` sample on ``publisher``: the next ``seq``, the
        send time, ``payload`` (writes the command's own fields) and
        ``target_tick``; then wakes a lockstep server. Force and voltage commands
        share the sequence."""
        seq = self._seq + 1
        try:
            sample = publisher.loan_uninit()
            command = command_type.from_address(sample.payload_ptr)
            command.schema_version = self._schema_version
            command._pad0 = 0
            command.seq = seq
            command.sent_at_ns = time.monotonic_ns()
            payload(command)
            command.target_tick = target_tick
            del command
            sample.assume_init().send()
        except (iox2.LoanError, iox2.SendError) as e:
            raise IpcError(f"sending a {what} sample", e) from None
        self._seq = seq
        if ports.force_event is not None:
            try:
                # A wake-up for a lockstep server; a failure only costs latency.
                ports.force_event.notify()
            except iox2.NotifierNotifyError:
                pass
        else:
            ports.retry_optional()
        return seq

    def send_voltage(self, voltage_v) -> int:
        """Sends the coil voltages ``voltage_v`` (V, magnet groups A and B) to an
        electromagnet plant (``exciter.kind = electromagnet``, ``excitation.source =
        external``), applied as soon as they arrive. Returns the command's ``seq``;
        force and voltage commands share one sequence.

        :raises ServerNotRunning: the server has no ``<prefix>/voltage`` service
            (a force plant); opened on the first call.
        """
        return self._send_voltage(voltage_v, VoltageCommand.NOT_LOCKSTEP)

    def send_voltage_for_tick(self, tick: int, voltage_v) -> int:
        """Sends the coil voltages ``voltage_v`` (V, groups A, B) for tick ``tick``
        (lockstep: the server runs that tick once this command has arrived). Returns
        the command's ``seq``. See :meth:`send_voltage`."""
        return self._send_voltage(voltage_v, tick)

    def _send_voltage(self, voltage_v, target_tick: int) -> int:
        ports = self._ports if self._ports is not None else self._ensure_connected()
        publisher = ports.open_voltage()
        a, b = voltage_v

        def payload(command: VoltageCommand) -> None:
            command.voltage_v[0] = a
            command.voltage_v[1] = b

        return self._publish(ports, publisher, VoltageCommand, "voltage", payload, target_tick)

    # -- receiving -------------------------------------------------------------

    def latest_state(self) -> Optional[PlantState]:
        """The newest state that arrived since the last one this client returned,
        or ``None``. Never blocks."""
        newest = None
        while True:
            state = self._poll_state()
            if state is None:
                return newest
            newest = state

    def wait_state(self, timeout: float = 1.0) -> PlantState:
        """Waits up to ``timeout`` seconds for a state newer than the last one
        returned and returns the newest available (older queued ones are skipped).

        :raises Timeout: none arrived.
        :raises ServerGone: the server was found gone during the call. A call that
            starts while the server is gone waits for it to come back, up to ``timeout``.
        """
        state = self._wait_for_state(timeout)
        newer = self.latest_state()
        return state if newer is None else newer

    def next_state(self, timeout: float = 1.0) -> PlantState:
        """Like :meth:`wait_state`, but returns queued states one by one, oldest
        first, so a recorder sees every tick (while it keeps up with the queue)."""
        return self._wait_for_state(timeout)

    def wait_tick(self, tick: int, timeout: float = 1.0) -> PlantState:
        """Waits up to ``timeout`` seconds for the state of tick ``tick`` (or a later
        one) and returns it; states of earlier ticks are skipped. The lockstep
        companion of :meth:`send_force_for_tick`."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            try:
                state = self._wait_for_state(max(remaining, 0.0))
            except Timeout:
                raise Timeout(timeout, f"state of tick {tick}") from None
            if state.tick >= tick:
                return state

    def status(self) -> Optional[ServerStatus]:
        """The newest :class:`~vibroplant.ServerStatus` received on this connection
        (the server publishes one per status period), ``None`` before the first."""
        ports = self._ports if self._ports is not None else self._ensure_connected()
        ports.retry_optional()
        if ports.status is not None:
            while True:
                try:
                    sample = ports.status.receive()
                except iox2.ReceiveError as e:
                    raise IpcError("receiving a status sample", e) from None
                if sample is None:
                    break
                status = ServerStatus.from_address_copy(sample.payload_ptr)
                sample.delete()
                if status.schema_version != self._schema_version:
                    raise SchemaMismatch(status.schema_version, self._schema_version)
                self._status = status
        return self._status

    def _wait_for_state(self, timeout: float) -> PlantState:
        deadline = time.monotonic() + timeout
        was_gone = self._gone is not None
        while True:
            error = None
            try:
                state = self._poll_state()
                if state is not None:
                    return state
            except (ServerGone, ServerNotRunning) as e:
                if not was_gone:
                    raise
                error = e
            now = time.monotonic()
            if now >= deadline:
                if error is not None:
                    raise error
                raise Timeout(timeout)
            ports = self._ports
            if ports is None:
                time.sleep(min(deadline - now, _RECONNECT_INTERVAL_S))
            elif self._wait is WaitMode.EVENT and ports.state_event is not None:
                remaining = deadline - now
                wait = (
                    self._check_wait
                    if remaining >= self._check_interval
                    else iox2.Duration.from_secs_f64(remaining)
                )
                try:
                    ports.state_event.timed_wait(wait)
                except iox2.ListenerWaitError as e:
                    raise IpcError("waiting on the state event", e) from None
            else:
                # Spin, but let the server run if it shares this core.
                os.sched_yield()

    def _poll_state(self) -> Optional[PlantState]:
        """One state in arrival order, ``None`` if none is queued; checks the
        server's liveness while it is silent."""
        ports = self._ports if self._ports is not None else self._ensure_connected()
        try:
            sample = ports.state.receive()
        except iox2.ReceiveError as e:
            raise IpcError("receiving a state sample", e) from None
        if sample is None:
            self._check_silence(ports)
            return None
        state = PlantState.from_address_copy(sample.payload_ptr)
        if ports.server_node_id is None:
            ports.server_node_id = sample.header.node_id.value
        sample.delete()
        self._last_state_at = time.monotonic()
        self._gone = None
        ports.seen_server = True
        if state.schema_version != self._schema_version:
            raise SchemaMismatch(state.schema_version, self._schema_version)
        return state

    def _check_silence(self, ports: _Ports) -> None:
        """While no state arrives: every check interval, is the server's node still
        alive? Closes the ports when it is dead or gone."""
        now = time.monotonic()
        silent_for = now - self._last_state_at
        if silent_for < self._check_interval or now - self._last_check_at < self._check_interval:
            return
        self._last_check_at = now
        ports.retry_optional(force=True)
        liveness = ports.liveness()
        if liveness == _ALIVE:
            ports.seen_server = True
            if silent_for < self._server_timeout:
                return
            reason = GoneReason.SILENT
        elif liveness == _DEAD:
            reason = GoneReason.NODE_DEAD
        elif ports.seen_server or silent_for >= self._server_timeout:
            reason = GoneReason.STOPPED
        else:
            return
        if reason is not GoneReason.SILENT:
            self._disconnect(clean_dead_nodes=reason is GoneReason.NODE_DEAD)
        self._gone = reason
        raise ServerGone(self._prefix, reason)

    # -- connection ------------------------------------------------------------

    def _disconnect(self, clean_dead_nodes: bool) -> None:
        ports = self._ports
        self._ports = None
        if ports is not None:
            if clean_dead_nodes:
                ports.clean_dead_nodes()
            ports.close()
        self._status = None
        self._last_connect_at = time.monotonic()

    def _ensure_connected(self) -> _Ports:
        if self._node is None:
            raise IpcError("using a closed PlantClient", "closed")
        now = time.monotonic()
        if now - self._last_connect_at >= _RECONNECT_INTERVAL_S:
            try:
                return self._connect()
            except ServerNotRunning:
                if self._gone is None:
                    raise
        if self._gone is not None:
            raise ServerGone(self._prefix, self._gone)
        raise ServerNotRunning(self._prefix, self._names.state)

    def _connect(self) -> _Ports:
        now = time.monotonic()
        self._last_connect_at = now
        ports = _Ports(self._node, self._names, self._prefix, self._state_buffer)
        # A dead server's services still exist: clean them and report it as not
        # running instead of waiting for states that never come.
        if ports.liveness() == _DEAD:
            ports.clean_dead_nodes()
            ports.close()
            raise ServerNotRunning(self._prefix, self._names.state)
        self._ports = ports
        self._last_state_at = now
        self._last_check_at = now
        self._gone = None
        return ports
