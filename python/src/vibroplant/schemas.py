"""ctypes mirrors of the wire contract in ``schemas/`` (see ``schemas/LAYOUT.md``).

Every type is a ``ctypes.Structure`` with the same fields, offsets, sizes and
iceoryx2 type name as its Rust ``#[repr(C)]`` original, so iceoryx2 connects a
Python port to the server's. ``tests/test_layout.py`` compares each field with
``vibroplant schema --json`` and fails on any difference.

Each type lists its fields once, in ``_layout_``, as ``(name, ctype, unit)``;
``_fields_`` (for ctypes) and ``units()`` are derived from it.
"""

from __future__ import annotations

import ctypes
import enum
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Dict, List, Tuple

#: Version of the wire contract; every sample carries it in ``schema_version``.
#: Receivers drop (the client: raise on) samples of another version.
SCHEMA_VERSION = 2

#: The prefix ``vibroplant serve`` uses unless ``--prefix`` is given.
DEFAULT_PREFIX = "vibroplant"

u8 = ctypes.c_uint8
u32 = ctypes.c_uint32
u64 = ctypes.c_uint64
f64 = ctypes.c_double

#: Indices of the ``[f64; 3]`` arrays of :class:`PlantState`: the
#: generalized coordinates x1, x2, x3 of eq. (7).
TRAY = 0
FRAME = 1
ARMATURE = 2


class Flags(enum.IntFlag):
    """Bits of :attr:`PlantState.flags` (LAYOUT.md, "PlantState.flags bits")."""

    #: No fresh command for this tick; ``force_applied_n`` is the fallback.
    INPUT_STALE = 1 << 0
    #: Newest command rejected, not applied (wrong schema_version, non-finite
    #: force_n, target_tick in the past).
    INPUT_REJECTED = 1 << 1
    #: Commanded force_n clamped to the force limit.
    INPUT_SATURATED = 1 << 2
    #: This tick started one period or more after its deadline.
    OVERRUN = 1 << 3
    #: Server faulted: state frozen, no force applied until RESET.
    FAULTED = 1 << 4
    #: Paused by the control plane: tick and sim_time_s do not advance.
    PAUSED = 1 << 5
    #: Controller lost (dead node or silent): zero force until one reconnects.
    INPUT_LOST = 1 << 6
    #: Plant reset to initial conditions on this tick.
    RESET = 1 << 7


def flag_names(flags: int) -> str:
    """The set bits of a ``flags`` field by name, ``INPUT_STALE|OVERRUN``; ``-`` for
    none; unknown bits as hex."""
    names = [bit.name for bit in Flags if flags & bit]
    unknown = flags & ~sum(Flags)
    if unknown:
        names.append(hex(unknown))
    return "|".join(n for n in names if n) or "-"


class RunState(enum.IntEnum):
    """Values of :attr:`ServerStatus.run_state`."""

    RUNNING = 1
    PAUSED = 2
    FAULTED = 3
    STOPPING = 4


class Op(enum.IntEnum):
    """Values of :attr:`ControlRequest.op`."""

    PAUSE = 1
    RESUME = 2
    RESET = 3
    SET = 4
    STATUS = 5


def _ctypes_fields(layout: Tuple[Tuple[str, Any, str], ...]) -> List[Tuple[str, Any]]:
    return [(name, ctype) for name, ctype, _unit in layout]


class _Wire(ctypes.Structure):
    """Common behaviour of the wire types: iceoryx2 type name, units, copies."""

    _type_name_: ClassVar[str]
    _layout_: ClassVar[Tuple[Tuple[str, Any, str], ...]]

    @classmethod
    def type_name(cls) -> str:
        """The iceoryx2 type name (``vibroplant::PlantState``, ...); iceoryx2's
        ``get_type_name`` calls this."""
        return cls._type_name_

    @classmethod
    def units(cls) -> Dict[str, str]:
        """Unit of each field, as in LAYOUT.md (``-`` for none)."""
        return {name: unit for name, _ctype, unit in cls._layout_}

    @classmethod
    def from_address_copy(cls, address: int):
        """A copy of the instance at ``address`` (e.g. a sample's ``payload_ptr``)."""
        value = cls()
        ctypes.memmove(ctypes.addressof(value), address, ctypes.sizeof(cls))
        return value

    def copy(self):
        """An independent copy."""
        return type(self).from_address_copy(ctypes.addressof(self))

    def to_dict(self) -> Dict[str, Any]:
        """Field name → value; arrays as lists, text fields as ``str``, padding left out."""
        out: Dict[str, Any] = {}
        for name, ctype, unit in self._layout_:
            if name.startswith("_pad"):
                continue
            value = getattr(self, name)
            if unit == "utf8":
                value = _decode(value, errors="replace")
            elif isinstance(value, ctypes.Array):
                value = list(value)
            out[name] = value
        return out

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v!r}" for k, v in self.to_dict().items())
        return f"{type(self).__name__}({fields})"

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return bytes(self) == bytes(other)  # type: ignore[call-overload]

    __hash__ = None  # type: ignore[assignment]  (mutable)


def _command_layout(payload: Tuple[str, Any, str]) -> Tuple[Tuple[str, Any, str], ...]:
    """The layout of a command to the server: the header, ``payload`` (the
    command's own field) and the tick it is for."""
    return (
        ("schema_version", u32, "-"),  # wire contract version, SCHEMA_VERSION
        ("_pad0", u32, "-"),  # explicit padding, send 0
        ("seq", u64, "count"),  # controller sequence number, from 1; 0 = no command
        ("sent_at_ns", u64, "ns"),  # send time, CLOCK_MONOTONIC
        payload,
        ("target_tick", u64, "tick"),  # lockstep tick to apply at, or NOT_LOCKSTEP
    )


class _Command(_Wire):
    """What the commands to the server share: the header, a sequence that force
    and voltage commands share, and the lockstep tick."""

    #: ``target_tick`` sentinel: not lockstep, apply on arrival.
    NOT_LOCKSTEP: ClassVar[int] = 2**64 - 1

    @classmethod
    def _new(cls, seq: int, sent_at_ns: int, payload: Any, target_tick: int | None, schema_version: int):
        return cls(
            schema_version,
            0,
            seq,
            sent_at_ns,
            payload,
            cls.NOT_LOCKSTEP if target_tick is None else target_tick,
        )

    def is_lockstep(self) -> bool:
        """Whether the command is bound to a tick (lockstep, or sent ahead in real time)."""
        return self.target_tick != self.NOT_LOCKSTEP


class ForceCommand(_Command):
    """One force command, controller → server, on ``<prefix>/force``: the p(t) of
    eq. (7), applied −p on the frame and +p on the armature."""

    _type_name_ = "vibroplant::ForceCommand"
    _layout_ = _command_layout(("force_n", f64, "N"))  # p(t) of eq. (7)
    _fields_ = _ctypes_fields(_layout_)

    @classmethod
    def new(
        cls,
        seq: int,
        sent_at_ns: int,
        force_n: float,
        target_tick: int | None = None,
        schema_version: int = SCHEMA_VERSION,
    ) -> "ForceCommand":
        """A command of ``force_n`` newtons; for tick ``target_tick`` (lockstep)
        or, with ``None``, applied on arrival."""
        return cls._new(seq, sent_at_ns, force_n, target_tick, schema_version)


class VoltageCommand(_Command):
    """Coil voltages of an electromagnet plant (``exciter.kind = electromagnet``,
    ``excitation.source = external``), controller → server, on
    ``<prefix>/voltage``: groups A (pulls the armature towards +x) and B."""

    _type_name_ = "vibroplant::VoltageCommand"
    # Coil voltages of groups A and B, held over the tick.
    _layout_ = _command_layout(("voltage_v", f64 * 2, "V"))
    _fields_ = _ctypes_fields(_layout_)

    @classmethod
    def new(
        cls,
        seq: int,
        sent_at_ns: int,
        voltage_v: tuple[float, float],
        target_tick: int | None = None,
        schema_version: int = SCHEMA_VERSION,
    ) -> "VoltageCommand":
        """A command of ``voltage_v`` volts (A, B); for tick ``target_tick``
        (lockstep) or, with ``None``, applied on arrival."""
        return cls._new(seq, sent_at_ns, (f64 * 2)(*voltage_v), target_tick, schema_version)


class PlantState(_Wire):
    """The plant after one tick, server → controllers, on ``<prefix>/state``.

    Tick k carries the state at t_k and the force applied over [t_k, t_{k+1}).
    Arrays are indexed :data:`TRAY`, :data:`FRAME`, :data:`ARMATURE`.
    """

    _type_name_ = "vibroplant::PlantState"
    _layout_ = (
        ("schema_version", u32, "-"),
        ("flags", u32, "bits"),  # Flags of this tick
        ("tick", u64, "tick"),  # step index since the last reset
        ("sim_time_s", f64, "s"),  # tick · dt
        ("x_m", f64 * 3, "m"),  # displacements x1, x2, x3
        ("v_m_s", f64 * 3, "m/s"),  # velocities
        ("a_m_s2", f64 * 3, "m/s^2"),  # accelerations
        ("force_applied_n", f64, "N"),  # force p actually applied this tick
        ("applied_seq", u64, "count"),  # seq of the applied command; 0 = none
        ("applied_sent_at_ns", u64, "ns"),  # sent_at_ns of the applied command
        ("published_at_ns", u64, "ns"),  # publish time, CLOCK_MONOTONIC
        ("coil_voltage_v", f64 * 2, "V"),  # electromagnet: coil voltages applied (A, B)
        ("coil_current_a", f64 * 2, "A"),  # electromagnet: coil currents
        ("flux_linkage_wb", f64 * 2, "Wb"),  # electromagnet: flux linkages
        ("gap_m", f64 * 2, "m"),  # electromagnet: air gaps
        ("accel_sensor_v", f64, "V"),  # tray accelerometer output
        ("coil_current_sensed_a", f64 * 2, "A"),  # electromagnet: sensed coil currents
    )
    _fields_ = _ctypes_fields(_layout_)

    @property
    def flag_set(self) -> Flags:
        """:attr:`flags` as :class:`Flags`."""
        return Flags(self.flags)

    def is_finite(self) -> bool:
        """Whether every displacement, velocity and acceleration is finite."""
        return all(math.isfinite(v) for a in (self.x_m, self.v_m_s, self.a_m_s2) for v in a)


class ServerStatus(_Wire):
    """Health and timing of the server, on ``<prefix>/status`` (a few times per
    second). Counters count since server start; percentiles cover the
    server's current reporting window."""

    _type_name_ = "vibroplant::ServerStatus"
    _layout_ = (
        ("schema_version", u32, "-"),
        ("run_state", u32, "enum"),  # RunState
        ("ticks", u64, "count"),
        ("overruns", u64, "count"),
        ("missed_ticks", u64, "count"),
        ("rejected_inputs", u64, "count"),
        ("saturated_inputs", u64, "count"),
        ("input_loss_events", u64, "count"),
        ("telemetry_drops", u64, "count"),
        ("connected_controllers", u32, "count"),
        ("_pad0", u32, "-"),
        ("lateness_p50_ns", u64, "ns"),
        ("lateness_p99_ns", u64, "ns"),
        ("lateness_p999_ns", u64, "ns"),
        ("lateness_max_ns", u64, "ns"),
        ("step_p50_ns", u64, "ns"),
        ("step_p99_ns", u64, "ns"),
        ("step_max_ns", u64, "ns"),
        ("period_p50_ns", u64, "ns"),
        ("period_p99_ns", u64, "ns"),
        ("input_age_p50_ns", u64, "ns"),
        ("input_age_p99_ns", u64, "ns"),
        ("published_at_ns", u64, "ns"),
        ("sim_time_s", f64, "s"),
        ("compute_p50_ns", u64, "ns"),
        ("compute_p99_ns", u64, "ns"),
        ("compute_max_ns", u64, "ns"),
        ("notify_p50_ns", u64, "ns"),
        ("notify_p99_ns", u64, "ns"),
        ("idle_p50_ns", u64, "ns"),
        ("idle_min_ns", u64, "ns"),
        ("period_max_ns", u64, "ns"),
    )
    _fields_ = _ctypes_fields(_layout_)


#: Capacity of :attr:`ControlRequest.key` and :attr:`ControlRequest.value`, bytes.
CONTROL_TEXT_BYTES = 64
#: Capacity of :attr:`ControlResponse.message`, bytes.
CONTROL_MESSAGE_BYTES = 192


class ControlRequest(_Wire):
    """A control-plane request, client → server, on ``<prefix>/control``.

    Text fields are NUL-padded UTF-8; a text of exactly the capacity has no
    terminator."""

    _type_name_ = "vibroplant::ControlRequest"
    _layout_ = (
        ("schema_version", u32, "-"),
        ("op", u32, "enum"),  # Op
        ("key", u8 * CONTROL_TEXT_BYTES, "utf8"),  # config key for SET, e.g. plant.m_a
        ("value", u8 * CONTROL_TEXT_BYTES, "utf8"),  # value for SET as text
    )
    _fields_ = _ctypes_fields(_layout_)

    @classmethod
    def new(cls, op: Op, key: str = "", value: str = "") -> "ControlRequest":
        """A request for ``op``; raises ``ValueError`` if ``key`` or ``value``
        is longer than 64 bytes of UTF-8 or contains a NUL."""
        request = cls()
        request.schema_version = SCHEMA_VERSION
        request.op = int(op)
        request.key = _encode(key, CONTROL_TEXT_BYTES, "key")
        request.value = _encode(value, CONTROL_TEXT_BYTES, "value")
        return request

    def key_text(self) -> str:
        """The key up to its first NUL."""
        return _decode(self.key)

    def value_text(self) -> str:
        """The value up to its first NUL."""
        return _decode(self.value)


class ControlResponse(_Wire):
    """The answer to one :class:`ControlRequest`, server → client."""

    _type_name_ = "vibroplant::ControlResponse"
    _layout_ = (
        ("schema_version", u32, "-"),
        ("ok", u32, "bool"),  # 1 = carried out, 0 = refused
        ("message", u8 * CONTROL_MESSAGE_BYTES, "utf8"),  # result or error text
    )
    _fields_ = _ctypes_fields(_layout_)

    @classmethod
    def new(cls, ok: bool, message: str) -> "ControlResponse":
        """A response; the message is cut at the last whole character that fits."""
        response = cls()
        response.schema_version = SCHEMA_VERSION
        response.ok = 1 if ok else 0
        raw = message.split("\0", 1)[0].encode()
        cut = raw[:CONTROL_MESSAGE_BYTES].decode("utf-8", errors="ignore").encode()
        response.message = _encode(cut.decode(), CONTROL_MESSAGE_BYTES, "message")
        return response

    def is_ok(self) -> bool:
        """Whether the request was carried out."""
        return self.ok != 0

    def message_text(self) -> str:
        """The message up to its first NUL (invalid UTF-8 replaced)."""
        return _decode(self.message, errors="replace")


def _encode(text: str, capacity: int, what: str) -> Any:
    raw = text.encode()
    if len(raw) > capacity:
        raise ValueError(f"{what}: text is {len(raw)} bytes, the field holds {capacity}")
    nul = raw.find(b"\0")
    if nul >= 0:
        raise ValueError(f"{what}: text contains a NUL byte at byte {nul}")
    return (u8 * capacity).from_buffer_copy(raw.ljust(capacity, b"\0"))


def _decode(field: Any, errors: str = "strict") -> str:
    raw = bytes(field)
    return raw.split(b"\0", 1)[0].decode("utf-8", errors=errors)


#: Every wire type, in the order of LAYOUT.md.
WIRE_TYPES = (
    ForceCommand,
    VoltageCommand,
    PlantState,
    ServerStatus,
    ControlRequest,
    ControlResponse,
)


@dataclass(frozen=True)
class ServiceNames:
    """The iceoryx2 service names under one prefix (``schemas/src/services.rs``)."""

    #: publish–subscribe of :class:`ForceCommand`, controllers → server
    force: str
    #: publish–subscribe of :class:`PlantState`, server → controllers
    state: str
    #: publish–subscribe of :class:`VoltageCommand` (an electromagnet plant), controllers → server
    voltage: str
    #: publish–subscribe of :class:`ServerStatus`, server → monitors
    status: str
    #: request–response of :class:`ControlRequest` → :class:`ControlResponse`
    control: str
    #: event, notified by the server after each ``state`` sample
    state_event: str
    #: event, notified by controllers after each ``force`` sample
    force_event: str

    @classmethod
    def for_prefix(cls, prefix: str = DEFAULT_PREFIX) -> "ServiceNames":
        """``<prefix>/force``, ``<prefix>/state``, ...; trailing ``/`` of the
        prefix are ignored and an empty prefix gives bare names."""
        prefix = prefix.rstrip("/")

        def name(leaf: str) -> str:
            return f"{prefix}/{leaf}" if prefix else leaf

        return cls(
            force=name("force"),
            state=name("state"),
            voltage=name("voltage"),
            status=name("status"),
            control=name("control"),
            state_event=name("state_event"),
            force_event=name("force_event"),
        )

    def all(self) -> Tuple[str, ...]:
        """Every name, in declaration order."""
        return (
            self.force,
            self.state,
            self.voltage,
            self.status,
            self.control,
            self.state_event,
            self.force_event,
        )


def server_node_name(prefix: str) -> str:
    """The name of the server loop's iceoryx2 node, which marks the live server of
    ``prefix`` (``server/src/serve/transport.rs``)."""
    return f"vibroplant serve {prefix}"
