"""What a client says when there is no server, and that it leaves nothing behind."""

from __future__ import annotations

import os

import pytest

import vibroplant as vp
from vibroplant.testing import nodes_of_process, residue, unique_prefix


def test_no_server_names_the_service_and_how_to_start_one():
    prefix = unique_prefix("nobody")
    with pytest.raises(vp.ServerNotRunning) as err:
        vp.PlantClient(prefix)
    assert err.value.prefix == prefix
    assert err.value.service == f"{prefix}/state"
    message = str(err.value)
    assert f"service `{prefix}/state` does not exist" in message
    assert f"vibroplant serve --prefix {prefix}" in message
    assert residue(prefix).is_empty()


def test_invalid_prefix_is_refused():
    with pytest.raises(vp.InvalidPrefix) as err:
        vp.PlantClient("x" * 300)
    assert "invalid iceoryx2 service names" in str(err.value)


def test_ctl_without_server_is_not_running():
    prefix = unique_prefix("nobody")
    with pytest.raises(vp.ServerNotRunning) as err:
        vp.Control(prefix)
    assert not isinstance(err.value, vp.ControlUnavailable)
    assert err.value.service == f"{prefix}/control"
    assert residue(prefix).is_empty()


def test_every_error_is_a_vibroplant_error():
    for error in (
        vp.ServerNotRunning("p", "p/state"),
        vp.SchemaMismatch(2, 1),
        vp.Timeout(0.5),
        vp.ServerGone("p", vp.GoneReason.NODE_DEAD),
        vp.IncompatibleService("p/state", "IncompatibleTypes"),
        vp.ControlRefused("PAUSE", "no"),
        vp.IpcError("x", "y"),
    ):
        assert isinstance(error, vp.VibroplantError)
    assert isinstance(vp.Timeout(1.0), TimeoutError)


def test_schema_mismatch_names_both_versions():
    message = str(vp.SchemaMismatch(server=2, client=1))
    assert "SCHEMA_VERSION 2" in message and "speaks 1" in message


def test_server_gone_says_why_and_that_the_client_reconnects():
    message = str(vp.ServerGone("lab/rig2", vp.GoneReason.NODE_DEAD))
    assert "dead iceoryx2 node" in message
    assert "vibroplant serve --prefix lab/rig2" in message
    assert "reconnects by itself" in message


def test_failed_construction_leaves_no_node():
    before = set(nodes_of_process(os.getpid()))
    for make in (vp.PlantClient, vp.Control):
        with pytest.raises(vp.ServerNotRunning):
            make(unique_prefix("nobody"))
    assert set(nodes_of_process(os.getpid())) == before


def test_a_server_of_another_layout_is_incompatible(fake_server):
    fake = fake_server("--bad-layout")
    with pytest.raises(vp.IncompatibleService) as err:
        vp.PlantClient(fake.prefix)
    assert err.value.service == f"{fake.prefix}/state"
    assert "IncompatibleTypes" in str(err.value) and "SCHEMA_VERSION" in str(err.value)
