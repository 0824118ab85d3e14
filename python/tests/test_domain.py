"""The Python peer builds its iceoryx2 nodes in the same vibroplant domain as the
Rust processes (``VIBROPLANT_DOMAIN``, ``VIBROPLANT_DOMAIN_ROOT``)."""

import os
import subprocess
import sys

import pytest

from vibroplant._iox import DomainError, domain_config, domain_name, domain_root


def test_the_default_domain_matches_the_rust_default(monkeypatch):
    monkeypatch.delenv("VIBROPLANT_DOMAIN", raising=False)
    monkeypatch.delenv("VIBROPLANT_DOMAIN_ROOT", raising=False)
    assert domain_name() == "vibroplant"
    assert domain_root() == "/tmp/iceoryx2/vibroplant/"
    cfg = domain_config().global_cfg
    assert "iox2_vibroplant_" in str(cfg.prefix)
    assert "/tmp/iceoryx2/vibroplant/" in str(cfg.root_path)


def test_the_env_names_the_domain_and_its_root(monkeypatch):
    monkeypatch.setenv("VIBROPLANT_DOMAIN", "rig-2")
    monkeypatch.setenv("VIBROPLANT_DOMAIN_ROOT", "/run/vibroplant")
    assert domain_root() == "/run/vibroplant/"
    cfg = domain_config().global_cfg
    assert "iox2_rig-2_" in str(cfg.prefix)
    assert "/run/vibroplant/" in str(cfg.root_path)


@pytest.mark.parametrize("name", ["a_b", "has space", "x" * 33])
def test_an_invalid_domain_name_is_refused_as_the_server_refuses_it(monkeypatch, name):
    monkeypatch.setenv("VIBROPLANT_DOMAIN", name)
    with pytest.raises(DomainError, match="invalid iceoryx2 domain name"):
        domain_config()


def _registries(name):
    return [f"/dev/shm/{f}" for f in os.listdir("/dev/shm") if f.startswith(f"iox2_{name}_") and f.endswith(".global_mgmt")]


def _ctl(env, prefix):
    # The harness's own bound: a hang is killed and fails the test (nothing is timed).
    return subprocess.run(
        [sys.executable, "-m", "vibroplant.ctl", "--prefix", prefix, "status"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.fixture
def scratch_domain(tmp_path):
    name = f"vpy{os.getpid()}-reg"
    env = dict(os.environ, VIBROPLANT_DOMAIN=name, VIBROPLANT_DOMAIN_ROOT=str(tmp_path / "root"))
    yield name, env
    for path in _registries(name) + [f"/dev/shm/{f}" for f in os.listdir("/dev/shm") if f.startswith(f"iox2_{name}_")]:
        try:
            os.remove(path)
        except OSError:
            pass


def test_a_python_process_that_creates_the_node_registry_leaves_it_0600(scratch_domain):
    name, env = scratch_domain
    done = _ctl(env, "vp-py/registry")
    assert done.returncode == 2, done.stderr  # no server
    (registry,) = _registries(name)
    assert os.stat(registry).st_mode & 0o777 == 0o600


def test_an_empty_node_registry_is_refused_instead_of_hanging(scratch_domain):
    name, env = scratch_domain
    _ctl(env, "vp-py/empty")
    (registry,) = _registries(name)
    open(registry, "w").close()  # truncated, as an intruder with write access did
    done = _ctl(env, "vp-py/empty")
    assert done.returncode == 2, done.stderr
    assert "node registry" in done.stderr and f"rm {registry}" in done.stderr, done.stderr
