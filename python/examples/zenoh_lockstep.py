#!/usr/bin/env python3
"""A lockstep controller with zenoh alone: no iceoryx2, no shared memory, no
`vibroplant` package — for a host that reaches the plant only over the network.

    # Plant host (once: vibroplant-bridge credentials; copy the file it names to the
    # same place on the controller host, mode 0600)
    vibroplant serve --set server.mode=lockstep --set excitation.source=external --prefix rig2
    vibroplant-bridge expose --prefix rig2 --listen tcp/0.0.0.0:7447
    # Controller host (pip install eclipse-zenoh==1.10.*)
    python python/examples/zenoh_lockstep.py --prefix rig2 --connect tcp/plant-host:7447 --ticks 10000

Sends `ForceCommand` for tick k (p = P·sin(ω k dt)) on `vibroplant/<prefix>/force`,
waits for the `PlantState` of tick k on `vibroplant/<prefix>/state`: the same
`#[repr(C)]` bytes as on shared memory (schemas/LAYOUT.md, "zenoh keys"). Starts
after the newest state the expose bridge answers a `get` on the state key with
(a server that already ran), else at tick 0. Prints one JSON line: ticks, the
first and last tick, the last state, the round trip p50/p99 (µs), and the forces
sent (for bit-identity checks against the server's recording).

It authenticates with the rig's credentials (`vibroplant-bridge credentials`:
zenoh's user/password, what the expose bridge admits by default) from
`--credentials FILE`, by default where the bridge looks:
$XDG_CONFIG_HOME/vibroplant/bridge/credentials, else
~/.config/vibroplant/bridge/credentials. `--insecure-listener`: none, for an
expose bridge started with it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import struct
import sys
import time

import zenoh

SCHEMA_VERSION = 2
# ForceCommand: schema_version u32, _pad0 u32, seq u64, sent_at_ns u64, force_n f64, target_tick u64.
FORCE = struct.Struct("<IIQQdQ")
# PlantState: schema_version u32, flags u32, tick u64, sim_time_s f64, x_m[3], v_m_s[3],
# a_m_s2[3] f64, force_applied_n f64, applied_seq u64, applied_sent_at_ns u64, published_at_ns u64,
# then (an electromagnet plant; 0 otherwise) coil_voltage_v[2], coil_current_a[2],
# flux_linkage_wb[2], gap_m[2], accel_sensor_v, coil_current_sensed_a[2] f64: 216 bytes.
STATE = struct.Struct("<IIQd3d3d3ddQQQ2d2d2d2dd2d")
assert STATE.size == 216
PAUSED, FAULTED = 1 << 5, 1 << 4


def default_credentials() -> str:
    """Where `vibroplant-bridge` keeps the rig's credentials by default."""
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return os.path.join(base, "vibroplant", "bridge", "credentials")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prefix", default="vibroplant")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    parser.add_argument("--credentials", default=None,
                        help="the rig's credentials (vibroplant-bridge credentials)")
    parser.add_argument("--insecure-listener", action="store_true",
                        help="no credentials: an expose bridge that authenticates nobody")
    parser.add_argument("--ticks", type=int, default=10_000)
    parser.add_argument("--amplitude-n", type=float, default=480.0)
    parser.add_argument("--omega-rad-s", type=float, default=314.0)
    parser.add_argument("--dt-s", type=float, default=1e-4)
    parser.add_argument("--timeout-s", type=float, default=5.0)
    args = parser.parse_args()

    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([args.connect]))
    config.insert_json5("scouting/multicast/enabled", "false")
    if not args.insecure_listener:
        path = args.credentials or default_credentials()
        try:
            user, password = open(path).read().strip().split(":", 1)
        except (OSError, ValueError) as e:
            print(f"no bridge credentials: {path}: {e}; make them with "
                  "`vibroplant-bridge credentials` (or give --insecure-listener)", file=sys.stderr)
            return 2
        config.insert_json5("transport/auth/usrpwd",
                            json.dumps({"user": user, "password": password}))
    base = f"vibroplant/{args.prefix}"
    states: queue.Queue[bytes] = queue.Queue(maxsize=1024)
    rejected = 0

    def on_state(sample: zenoh.Sample) -> None:
        nonlocal rejected
        data = sample.payload.to_bytes()
        if len(data) != STATE.size or struct.unpack_from("<I", data)[0] != SCHEMA_VERSION:
            rejected += 1
            return
        try:
            states.put_nowait(data)
        except queue.Full:
            rejected += 1

    with zenoh.open(config) as session:
        subscriber = session.declare_subscriber(f"{base}/state", on_state)
        publisher = session.declare_publisher(
            f"{base}/force",
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        token = session.liveliness().declare_token(f"{base}/alive/controller/{session.zid()}")

        def state_of_tick(tick: int, timeout_s: float):
            deadline = time.monotonic() + timeout_s
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                try:
                    fields = STATE.unpack(states.get(timeout=left))
                except queue.Empty:
                    return None
                if fields[2] >= tick and fields[1] & (PAUSED | FAULTED) == 0:
                    return fields

        def send(seq: int, tick: int, force_n: float) -> None:
            publisher.put(FORCE.pack(SCHEMA_VERSION, 0, seq, time.monotonic_ns(), force_n, tick))

        # A lockstep server sends no state before a command, and zenoh keeps no
        # history: ask the expose bridge for the newest state (none: a fresh server).
        first = 0
        for reply in session.get(f"{base}/state", timeout=args.timeout_s):
            data = reply.ok.payload.to_bytes() if reply.ok is not None else b""
            if len(data) == STATE.size and struct.unpack_from("<I", data)[0] == SCHEMA_VERSION:
                first = STATE.unpack(data)[2] + 1

        forces, rtt_ns = [], []
        # Until the expose bridge has matched our publisher, the first command may be
        # lost: resend it.
        force0 = 0.0
        for attempt in range(50):
            send(attempt + 1, first, force0)
            if state_of_tick(first, 0.2) is not None:
                break
        else:
            print(f"no state of tick {first}: is `vibroplant-bridge expose` running?", file=sys.stderr)
            return 2
        forces.append(force0)
        seq = 50
        last = None
        for tick in range(first + 1, first + args.ticks):
            force_n = args.amplitude_n * math.sin(args.omega_rad_s * tick * args.dt_s)
            seq += 1
            start = time.monotonic_ns()
            send(seq, tick, force_n)
            last = state_of_tick(tick, args.timeout_s)
            if last is None:
                print(f"no state of tick {tick} within {args.timeout_s} s", file=sys.stderr)
                return 1
            rtt_ns.append(time.monotonic_ns() - start)
            forces.append(force_n)
        token.undeclare()
        subscriber.undeclare()
        publisher.undeclare()

    rtt_ns.sort()

    def at(q: float) -> float:
        return rtt_ns[int((len(rtt_ns) - 1) * q)] / 1e3 if rtt_ns else float("nan")

    print(json.dumps({
        "ticks": args.ticks,
        "first_tick": first,
        "last_tick": last[2] if last else first,
        "tray_x_m": last[4] if last else 0.0,
        "rtt_p50_us": at(0.5),
        "rtt_p99_us": at(0.99),
        "rejected": rejected,
        "forces": forces,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
