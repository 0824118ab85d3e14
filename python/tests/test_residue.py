"""The residue check itself: it must find what a server leaves while it runs,
and a closed client must leave nothing."""

from __future__ import annotations

import os

from vibroplant._iox import domain_config, iox2
from vibroplant.testing import MESSAGING_PATTERNS, nodes_of_process, residue, service_hash


def services_under(prefix: str):
    for details in iox2.Service.list(domain_config(), iox2.ServiceType.Ipc):
        name = details.name().to_string()
        if name.startswith(prefix + "/"):
            yield name, details


def test_service_hash_is_iceoryx2s(serve):
    server = serve(sets={"excitation.source": "external"})
    seen = 0
    patterns = [label for label, _ in MESSAGING_PATTERNS]
    for name, details in services_under(server.prefix):
        pattern = str(details.messaging_pattern())
        index = next(i for i, label in enumerate(patterns) if label in pattern)
        assert service_hash(name, index) == details.service_hash().as_str, name
        seen += 1
    assert seen >= 5  # force, state, status, state_event, force_event


def test_residue_sees_a_running_server(serve):
    server = serve(sets={"excitation.source": "external"})
    found = residue(server.prefix)
    assert len(found.services) >= 5, found
    assert found.files, found


def test_closed_client_leaves_no_node(serve):
    server = serve(sets={"excitation.source": "external"})
    before = set(nodes_of_process(os.getpid()))
    client = server.client()
    assert len(set(nodes_of_process(os.getpid())) - before) == 1
    client.close()
    assert set(nodes_of_process(os.getpid())) == before
    assert not client.is_connected
