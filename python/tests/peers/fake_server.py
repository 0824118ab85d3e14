"""A stand-in for `vibroplant serve` that the real server cannot be made to be: one
that publishes states of another SCHEMA_VERSION, or serves a control plane with
canned answers (for the client side of `ctl` while the real server has none).

    python fake_server.py --prefix P [--schema-version N] [--control]

Creates `<prefix>/force`, `<prefix>/state`, `<prefix>/status` and the event
services like the real server, publishes one PlantState per millisecond, prints
`ready` on stdout, and runs until SIGTERM (exit 0).
"""

import argparse
import ctypes
import signal
import sys
import time

import vibroplant as vp
from vibroplant._iox import iox2, node_builder

stop = False


def on_term(signum, frame):
    global stop
    stop = True


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--prefix", required=True)
    p.add_argument("--schema-version", type=int, default=vp.SCHEMA_VERSION)
    p.add_argument("--control", action="store_true", help="serve <prefix>/control")
    p.add_argument("--bad-layout", action="store_true",
                   help="register a PlantState of another size under the same type name")
    args = p.parse_args()
    signal.signal(signal.SIGTERM, on_term)
    names = vp.ServiceNames.for_prefix(args.prefix)
    node = (
        node_builder()
        .name(iox2.NodeName.new(f"vibroplant fake-server {args.prefix}"))
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )

    def pub_sub(name, payload, buffer, history):
        return (
            node.service_builder(iox2.ServiceName.new(name))
            .publish_subscribe(payload)
            .max_publishers(8)
            .max_subscribers(16)
            .subscriber_max_buffer_size(buffer)
            .history_size(history)
            .enable_safe_overflow(True)
            .open_or_create()
        )

    force_service = pub_sub(names.force, vp.ForceCommand, 64, 0)
    force = force_service.subscriber_builder().buffer_size(64).create()
    state_type = vp.PlantState
    if args.bad_layout:
        class PlantState(vp.PlantState):  # 8 bytes longer: an older or newer schema
            _fields_ = [("extra", ctypes.c_uint64)]
        state_type = PlantState
    state_service = pub_sub(names.state, state_type, 1024, 1)
    state = state_service.publisher_builder().create()
    status_service = pub_sub(names.status, vp.ServerStatus, 16, 1)
    status = status_service.publisher_builder().create()
    events = []
    for name in (names.state_event, names.force_event):
        events.append(node.service_builder(iox2.ServiceName.new(name)).event().open_or_create())
    state_event = events[0].notifier_builder().create()
    control = None
    if args.control:
        control_service = (
            node.service_builder(iox2.ServiceName.new(names.control))
            .request_response(vp.ControlRequest, vp.ControlResponse)
            .open_or_create()
        )
        control = control_service.server_builder().create()
    paused = False
    m_a = 56.742
    print("ready", flush=True)
    tick = 0
    next_status = time.monotonic()
    while not stop:
        while force.receive() is not None:
            pass
        sample = state_type()
        sample.schema_version = args.schema_version
        sample.tick = tick
        sample.sim_time_s = tick * 1e-4
        sample.flags = int(vp.Flags.PAUSED) if paused else 0
        sample.published_at_ns = time.monotonic_ns()
        state.send_copy(sample)
        state_event.notify()
        if not paused:
            tick += 1
        if time.monotonic() >= next_status:
            st = vp.ServerStatus()
            st.schema_version = args.schema_version
            st.run_state = int(vp.RunState.PAUSED if paused else vp.RunState.RUNNING)
            st.ticks = tick
            status.send_copy(st)
            next_status += 0.1
        while control is not None:
            active = control.receive()
            if active is None:
                break
            request = vp.ControlRequest.from_address_copy(active.payload_ptr)
            op = vp.Op(request.op)
            if op is vp.Op.PAUSE:
                paused, answer = True, vp.ControlResponse.new(True, "paused")
            elif op is vp.Op.RESUME:
                paused, answer = False, vp.ControlResponse.new(True, "resumed")
            elif op is vp.Op.RESET:
                tick, answer = 0, vp.ControlResponse.new(True, "reset to tick 0")
            elif op is vp.Op.STATUS:
                answer = vp.ControlResponse.new(True, f"tick {tick}, m_a {m_a!r} kg, paused {paused}")
            elif request.key_text() == "plant.m_a":
                try:
                    value = float(request.value_text())
                except ValueError:
                    value = float("nan")
                if value > 0 and value != float("inf"):
                    m_a, answer = value, vp.ControlResponse.new(True, f"plant.m_a = {value!r}")
                else:
                    answer = vp.ControlResponse.new(
                        False, f"plant.m_a = {request.value_text()}: must be finite and > 0 (kg)"
                    )
            else:
                answer = vp.ControlResponse.new(False, f"unknown key `{request.key_text()}`")
            active.send_copy(answer)
            active.delete()
        time.sleep(0.001)
    for port in (force, state, status, state_event, control):
        if port is not None:
            port.delete()
    return 0


if __name__ == "__main__":
    sys.exit(main())
