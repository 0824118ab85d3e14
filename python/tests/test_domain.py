"""The Python peer builds its iceoryx2 nodes in the same vibroplant domain as the
Rust processes (``VIBROPLANT_DOMAIN``, ``VIBROPLANT_DOMAIN_ROOT``)."""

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
