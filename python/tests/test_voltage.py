"""``PlantClient.send_voltage_for_tick`` and ``send_voltage`` against a real
electromagnet server; a force plant has no ``voltage`` service."""

from __future__ import annotations

import math

import pytest

import vibroplant as vp

ELECTROMAGNET = {
    "exciter.kind": "electromagnet",
    "plant.c2": "1e6",
    "plant.mu1": 290,
    "plant.mu_i3": 500,
    "excitation.source": "external",
}


def half_wave(tick: int):
    s = math.sin(2.0 * math.pi * 50.0 * tick * 1e-4)
    return (60.0 * max(s, 0.0), 60.0 * max(-s, 0.0))


def test_lockstep_voltages_are_applied_and_echoed(serve):
    server = serve(sets=ELECTROMAGNET)
    peak = 0.0
    with vp.PlantClient(server.prefix, server_timeout=30.0) as client:
        for tick in range(1000):
            seq = client.send_voltage_for_tick(tick, half_wave(tick))
            state = client.wait_tick(tick, timeout=30.0)
            assert state.tick == tick
            assert state.applied_seq == seq
            assert tuple(state.coil_voltage_v) == half_wave(tick)
            assert state.flags & (vp.Flags.INPUT_REJECTED | vp.Flags.FAULTED) == 0
            peak = max(peak, state.coil_current_a[0], state.coil_current_a[1])
    assert peak > 0.5, peak
    assert server.terminate().returncode == 0


def test_a_force_plant_has_no_voltage_service(serve):
    server = serve(sets={"excitation.source": "external"})
    with vp.PlantClient(server.prefix, server_timeout=30.0) as client:
        with pytest.raises(vp.ServerNotRunning) as caught:
            client.send_voltage((10.0, 0.0))
        assert f"{server.prefix}/voltage" in str(caught.value)
        client.send_force(1.0)
    assert server.terminate().returncode == 0
