"""Python controller peer of the vibroplant plant server.

Controllers publish force samples and receive the plant's states over the same
zero-copy iceoryx2 shared memory as Rust controllers (PyPI ``iceoryx2``, the
same version as the server's, checked at import).

::

    import vibroplant

    # A lockstep server: vibroplant serve --set server.mode=lockstep --set excitation.source=external
    with vibroplant.PlantClient() as client:
        for tick in range(10_000):
            client.send_force_for_tick(tick, 100.0)
            state = client.wait_tick(tick, timeout=1.0)
        print(state.x_m[vibroplant.TRAY])

Errors are listed in :mod:`vibroplant.errors`; the wire types mirror
``schemas/LAYOUT.md`` field for field.
"""

from ._iox import IOX2_VERSION, Iceoryx2VersionError, check_iceoryx2_version
from .client import DEFAULT_NODE_NAME, DEFAULT_SERVER_TIMEOUT_S, PlantClient, WaitMode
from .ctl import Control
from .errors import (
    ControlBusy,
    ControlRefused,
    ControlUnavailable,
    GoneReason,
    IncompatibleService,
    InvalidPrefix,
    IpcError,
    PermissionProblem,
    SchemaMismatch,
    ServerGone,
    ServerNotRunning,
    Timeout,
    VibroplantError,
)
from .round_trip import LatencySummary, RoundTrip
from .schemas import (
    ARMATURE,
    DEFAULT_PREFIX,
    FRAME,
    SCHEMA_VERSION,
    TRAY,
    WIRE_TYPES,
    ControlRequest,
    ControlResponse,
    Flags,
    ForceCommand,
    Op,
    PlantState,
    RunState,
    ServerStatus,
    ServiceNames,
    VoltageCommand,
    flag_names,
)
from .sine import sine_force_n

__version__ = "0.1.0"

__all__ = [
    "ARMATURE",
    "Control",
    "ControlBusy",
    "ControlRefused",
    "ControlRequest",
    "ControlResponse",
    "ControlUnavailable",
    "DEFAULT_NODE_NAME",
    "DEFAULT_PREFIX",
    "DEFAULT_SERVER_TIMEOUT_S",
    "FRAME",
    "Flags",
    "ForceCommand",
    "GoneReason",
    "IOX2_VERSION",
    "Iceoryx2VersionError",
    "IncompatibleService",
    "InvalidPrefix",
    "IpcError",
    "PermissionProblem",
    "LatencySummary",
    "Op",
    "PlantClient",
    "PlantState",
    "RoundTrip",
    "RunState",
    "SCHEMA_VERSION",
    "SchemaMismatch",
    "ServerGone",
    "ServerNotRunning",
    "ServerStatus",
    "ServiceNames",
    "TRAY",
    "Timeout",
    "VibroplantError",
    "VoltageCommand",
    "WIRE_TYPES",
    "WaitMode",
    "check_iceoryx2_version",
    "flag_names",
    "sine_force_n",
]
