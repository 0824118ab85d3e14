"""A client facing a server of another schema, a killed server, a stopped server
and a restarted one."""

from __future__ import annotations

import time

import pytest

import vibroplant as vp

REALTIME_INTERNAL = {"server.mode": "realtime", "excitation.source": "internal"}


def test_client_of_another_schema_version_gets_the_mismatch_naming_both(serve):
    # The real server publishes SCHEMA_VERSION 1; this client speaks 2.
    server = serve(sets=REALTIME_INTERNAL)
    with server.client(schema_version=vp.SCHEMA_VERSION + 1) as client:
        with pytest.raises(vp.SchemaMismatch) as err:
            client.wait_state(timeout=5.0)
    assert (err.value.server, err.value.client) == (vp.SCHEMA_VERSION, vp.SCHEMA_VERSION + 1)
    message = str(err.value)
    assert f"SCHEMA_VERSION {vp.SCHEMA_VERSION}," in message
    assert f"speaks {vp.SCHEMA_VERSION + 1}" in message


def test_server_of_another_schema_version_gets_the_mismatch_naming_both(fake_server):
    # A hand-built server whose samples carry SCHEMA_VERSION 7.
    fake = fake_server("--schema-version", "7")
    with vp.PlantClient(fake.prefix) as client:
        with pytest.raises(vp.SchemaMismatch) as err:
            client.wait_state(timeout=5.0)
        assert (err.value.server, err.value.client) == (7, vp.SCHEMA_VERSION)
        assert "SCHEMA_VERSION 7" in str(err.value) and f"speaks {vp.SCHEMA_VERSION}" in str(err.value)
        # The status samples (one per 100 ms) carry 7 too.
        with pytest.raises(vp.SchemaMismatch):
            deadline = time.monotonic() + 5.0
            while client.status() is None and time.monotonic() < deadline:
                time.sleep(0.01)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_killed_server_is_reported_gone_within_the_timeout(serve, mode):
    server = serve(sets={"server.mode": mode, "excitation.source": "external"})
    with server.client(server_timeout=1.0) as client:
        for tick in range(100):
            if mode == "lockstep":
                client.send_force_for_tick(tick, 10.0)
                client.wait_tick(tick, timeout=5.0)
            else:
                client.send_force(10.0)
                client.wait_state(timeout=5.0)
        server.kill()
        # Queued states may still arrive; then the dead node must be found before
        # the call's own timeout would end it with Timeout instead.
        started = time.monotonic()
        with pytest.raises(vp.ServerGone) as err:
            while True:
                client.wait_state(timeout=1.0)
        assert err.value.reason is vp.GoneReason.NODE_DEAD, str(err.value)
        print(f"{mode}: server gone reported {1e3 * (time.monotonic() - started):.1f} ms after kill -9")
        assert not client.is_connected
        # Further calls keep saying so while no server is back.
        with pytest.raises(vp.ServerGone):
            client.send_force(1.0)


def test_stopped_server_is_reported_gone(serve):
    server = serve(sets=REALTIME_INTERNAL)
    with server.client(server_timeout=1.0) as client:
        client.wait_state(timeout=5.0)
        assert server.terminate().returncode == 0
        with pytest.raises(vp.ServerGone) as err:
            while True:
                client.wait_state(timeout=2.0)
        assert err.value.reason is vp.GoneReason.STOPPED, str(err.value)


def test_same_client_continues_after_the_server_is_restarted(serve):
    first = serve(sets=REALTIME_INTERNAL)
    with first.client(server_timeout=1.0) as client:
        client.wait_state(timeout=5.0)
        first.kill()
        with pytest.raises(vp.ServerGone):
            while True:
                client.wait_state(timeout=2.0)
        second = serve(sets=REALTIME_INTERNAL, prefix=first.prefix)
        state = client.wait_state(timeout=10.0)
        assert client.is_connected
        assert state.schema_version == vp.SCHEMA_VERSION
        second.terminate()


def test_silent_lockstep_server_is_reported_silent(serve):
    # A lockstep server without commands publishes nothing: after the server
    # timeout the client says so (and stays connected: the node is alive).
    server = serve(sets={"excitation.source": "external"})
    with server.client(server_timeout=0.2) as client:
        with pytest.raises(vp.ServerGone) as err:
            client.wait_state(timeout=5.0)
        assert err.value.reason is vp.GoneReason.SILENT
        assert client.is_connected
        client.send_force_for_tick(0, 1.0)
        assert client.wait_tick(0, timeout=5.0).tick == 0
