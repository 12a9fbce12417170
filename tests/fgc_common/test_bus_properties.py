"""fgc_common.bus.LeanProperties: the same MQTT v5 properties as paho's own class, and in use."""

from __future__ import annotations

import paho.mqtt._packet as paho_packet
import pytest
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties

from fgc_common.bus import LeanProperties


def _packed(**values) -> bytes:
    props = Properties(PacketTypes.PUBLISH)
    for name, value in values.items():
        setattr(props, name, value)
    return props.pack()


@pytest.mark.parametrize(
    "values",
    [
        {},
        {"MessageExpiryInterval": 30},
        {"ContentType": "application/json", "PayloadFormatIndicator": 1},
        {"UserProperty": [("a", "1"), ("b", "2")], "CorrelationData": b"\x00\x01"},
        {"ResponseTopic": "fgc/rig1/x", "SubscriptionIdentifier": 7},
    ],
)
def test_unpacks_what_paho_unpacks(values):
    buffer = _packed(**values) + b'{"payload": 1}'
    theirs, their_len = Properties(PacketTypes.PUBLISH).unpack(buffer)
    ours, our_len = LeanProperties(PacketTypes.PUBLISH).unpack(buffer)
    assert our_len == their_len
    assert ours.json() == theirs.json()
    assert ours.isEmpty() == theirs.isEmpty() == (not values)


def test_a_reused_instance_is_cleared_as_paho_clears_it():
    props = LeanProperties(PacketTypes.PUBLISH)
    props.unpack(_packed(MessageExpiryInterval=5))
    props.unpack(_packed())
    assert props.isEmpty()


def test_paho_decodes_publish_packets_with_it():
    assert paho_packet.Properties is LeanProperties, "paho moved decode_publish's Properties: the shim is off"
    body = b"\x00\x03a/b" + b"\x00\x07" + _packed(MessageExpiryInterval=9) + b"hello"
    packet = paho_packet.decode_publish(0x32, body, 5)  # PUBLISH, QoS 1, MQTT v5
    assert isinstance(packet.properties, LeanProperties)
    assert (packet.topic, packet.mid, packet.payload) == (b"a/b", 7, b"hello")
    assert packet.properties.MessageExpiryInterval == 9
