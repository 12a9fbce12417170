"""The contract matrix's probe: sees each message's retain flag and QoS as its publisher sent them."""

from __future__ import annotations

import pytest

from tests.harness.broker import Broker
from tests.harness.bus_probe import Probe


@pytest.fixture
def contract_probe(broker: Broker):
    """Subscribed to fgc/# with QoS 2 and retain-as-published; at teardown every message it saw (but
    test input) must keep the contract, the publisher's retain flag and QoS included."""
    p = Probe(broker.host, broker.port, client_id="fgc-contract-probe", retain_as_published=True, qos=2)
    yield p
    p.close()
    bad = p.check()
    assert not bad, "messages that break the contract:\n" + "\n".join(bad[:20])
