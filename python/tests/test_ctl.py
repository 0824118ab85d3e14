"""The control plane. Against the stand-in server (tests/peers/fake_server.py),
which answers like the wire contract says, and against the real server as far
as it serves `<prefix>/control`."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

import vibroplant as vp
from vibroplant._iox import domain_config, iox2


def wait_for_flag(client: vp.PlantClient, flag: vp.Flags, present: bool, timeout: float = 5.0) -> vp.PlantState:
    deadline = time.monotonic() + timeout
    while True:
        state = client.wait_state(timeout=timeout)
        if bool(state.flags & flag) == present:
            return state
        assert time.monotonic() < deadline, f"{flag.name} never {'set' if present else 'cleared'}"


def test_pause_resume_reset_set_status_round_trip(fake_server):
    fake = fake_server("--control")
    with vp.Control(fake.prefix) as ctl, vp.PlantClient(fake.prefix) as client:
        assert ctl.pause() == "paused"
        wait_for_flag(client, vp.Flags.PAUSED, True)
        assert ctl.resume() == "resumed"
        wait_for_flag(client, vp.Flags.PAUSED, False)
        assert ctl.set("plant.m_a", 70.0) == "plant.m_a = 70.0"
        assert "m_a 70.0 kg" in ctl.status()
        assert ctl.reset() == "reset to tick 0"


def test_refused_set_raises_with_the_servers_message_and_changes_nothing(fake_server):
    fake = fake_server("--control")
    with vp.Control(fake.prefix) as ctl:
        with pytest.raises(vp.ControlRefused) as err:
            ctl.set("plant.m_a", -1)
        assert "plant.m_a = -1: must be finite and > 0 (kg)" in str(err.value)
        assert err.value.op == "SET plant.m_a=-1"
        assert "m_a 56.742 kg" in ctl.status()


def test_module_functions_and_cli(fake_server):
    fake = fake_server("--control")
    assert vp.ctl.pause(fake.prefix) == "paused"
    assert vp.ctl.resume(fake.prefix) == "resumed"
    cli = [sys.executable, "-m", "vibroplant.ctl", "--prefix", fake.prefix]
    done = subprocess.run(cli + ["set", "plant.m_a=60", "plant.m_a=61.5"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["plant.m_a = 60.0", "plant.m_a = 61.5"]
    refused = subprocess.run(cli + ["set", "plant.m_a=nan", "plant.m_a=1"], capture_output=True, text=True)
    assert refused.returncode == 1
    assert "must be finite and > 0" in refused.stderr
    assert "m_a 61.5 kg" in vp.ctl.status(fake.prefix)  # the request after the refusal was not sent


def test_cli_without_server_exits_2(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "vibroplant.ctl", "--prefix", "vibroplant-test/nobody-ctl", "status"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    assert "no vibroplant server on prefix" in done.stderr


def control_exists(prefix: str) -> bool:
    return iox2.Service.does_exist(
        iox2.ServiceName.new(vp.ServiceNames.for_prefix(prefix).control),
        domain_config(),
        iox2.MessagingPattern.RequestResponse,
        iox2.ServiceType.Ipc,
    )


def test_real_server_control_plane(serve):
    """Pause, resume, reset and a refused set against `vibroplant serve`. Until the
    server serves `<prefix>/control`, the client must say exactly that."""
    server = serve(sets={"server.mode": "realtime", "excitation.source": "internal"})
    with server.client() as client:
        client.wait_state(timeout=5.0)
        if not control_exists(server.prefix):
            with pytest.raises(vp.ControlUnavailable) as err:
                vp.Control(server.prefix)
            assert f"`{server.prefix}/control` does not exist" in str(err.value)
            pytest.skip("the server has no control plane yet: checked that ctl says so")
        with vp.Control(server.prefix) as ctl:
            assert "running" in ctl.status()
            ctl.pause()
            paused = wait_for_flag(client, vp.Flags.PAUSED, True)
            again = client.wait_state(timeout=5.0)
            assert again.tick == paused.tick  # frozen
            ctl.resume()
            wait_for_flag(client, vp.Flags.PAUSED, False)
            with pytest.raises(vp.ControlRefused) as err:
                ctl.set("plant.m_a", -1)
            assert "must be finite and > 0" in str(err.value)
            assert "plant.m_a" in ctl.set("plant.m_a", 70.0)
            before = client.wait_state(timeout=5.0).tick
            ctl.reset()
            deadline = time.monotonic() + 5.0
            while client.wait_state(timeout=5.0).tick >= before:
                assert time.monotonic() < deadline, "reset not seen in the state stream"


def test_a_full_control_plane_raises_control_busy_not_a_raw_iceoryx2_error(serve):
    server = serve(sets={"server.mode": "realtime"})
    held = []
    try:
        for _ in range(64):
            held.append(vp.Control(server.prefix))
        with pytest.raises(vp.ControlBusy, match="64 clients"):
            vp.Control(server.prefix)
        # The held ones are still answered.
        assert "tick" in held[0].status()
    finally:
        for ctl in held:
            ctl.close()
