"""PlantClient's vocabulary against the real server: lockstep commands and their
echo, states in order or newest first, status, timeouts."""

from __future__ import annotations

import time

import pytest

import vibroplant as vp


def test_lockstep_commands_are_applied_and_echoed(serve):
    server = serve(sets={"excitation.source": "external"})
    with server.client() as client:
        latency = vp.RoundTrip()
        for tick in range(50):
            seq = client.send_force_for_tick(tick, 10.0 * tick)
            assert seq == tick + 1 == client.last_seq
            state = client.wait_tick(tick, timeout=5.0)
            assert state.tick == tick
            assert state.sim_time_s == tick * 1e-4
            assert state.force_applied_n == 10.0 * tick
            assert state.applied_seq == seq
            assert state.flags == 0, vp.flag_names(state.flags)
            assert state.published_at_ns >= state.applied_sent_at_ns > 0
            assert latency.record(state) > 0
        assert latency.summary().count == 50
        assert client.latest_state() is None  # nothing newer


def test_non_finite_force_is_rejected_and_flagged(serve):
    server = serve(sets={"excitation.source": "external"})
    with server.client() as client:
        client.send_force_for_tick(0, 5.0)
        client.wait_tick(0, timeout=5.0)
        client.send_force_for_tick(1, float("nan"))
        state = client.wait_tick(1, timeout=5.0)
        assert state.flags & vp.Flags.INPUT_REJECTED
        assert state.force_applied_n == 5.0  # the last valid force is held
        assert state.is_finite()


def test_next_state_returns_queued_states_in_order_and_wait_state_the_newest(serve):
    server = serve(sets={"excitation.source": "external"})
    with server.client() as client, server.client(node_name="observer") as observer:
        for tick in range(10):  # the server queues up to 64 commands ahead
            client.send_force_for_tick(tick, 1.0)
        assert observer.wait_tick(9, timeout=5.0).tick == 9  # all ten are published
        assert [client.next_state(timeout=5.0).tick for _ in range(3)] == [0, 1, 2]
        assert client.wait_state(timeout=5.0).tick == 9  # 3..8 skipped
        assert client.latest_state() is None


def test_status_arrives_and_counts_this_controller(serve):
    server = serve(sets={"server.mode": "realtime", "excitation.source": "external",
                         "server.status_period_ms": 100})
    with server.client() as client:
        deadline = time.monotonic() + 10.0
        status = None
        while time.monotonic() < deadline:
            client.send_force(1.0)
            client.wait_state(timeout=5.0)
            status = client.status()
            if status is not None and status.connected_controllers >= 1:
                break
            time.sleep(0.01)
        assert status is not None and status.schema_version == vp.SCHEMA_VERSION
        assert status.connected_controllers >= 1
        assert vp.RunState(status.run_state) is vp.RunState.RUNNING


def test_wait_state_times_out_when_nothing_comes(serve):
    server = serve(sets={"excitation.source": "external"})  # lockstep, no command sent
    with server.client(server_timeout=10.0) as client:
        with pytest.raises(vp.Timeout) as err:
            client.wait_state(timeout=0.05)
        assert "0.05 s" in str(err.value) and "send_force_for_tick" in str(err.value)
        with pytest.raises(vp.Timeout, match="state of tick 3"):
            client.wait_tick(3, timeout=0.05)


@pytest.mark.parametrize("wait", ["event", "spin"])
def test_both_wait_modes_step_lockstep(serve, wait):
    server = serve(sets={"excitation.source": "external"})
    with server.client(wait=wait) as client:
        for tick in range(200):
            client.send_force_for_tick(tick, 1.0)
            assert client.wait_tick(tick, timeout=5.0).tick == tick
