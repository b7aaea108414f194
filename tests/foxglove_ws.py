"""A minimal client of the Foxglove WebSocket protocol (subprotocol ``foxglove.sdk.v1``) for tests:
read the advertised channels, subscribe to one, decode its protobuf messages with the schema
the server advertised (a FileDescriptorSet), as the Foxglove app does."""

from __future__ import annotations

import base64
import json
import struct
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # binary opcode: subscription id (uint32), log time (uint64), payload


def protobuf_class(channel: dict):
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def first_message(port: int, topic: str, timeout: float = 30.0):
    """``(server info, advertised channel, log time, decoded message)`` of the first ``topic``
    message received after subscribing; every wait is bounded by ``timeout`` in total."""
    deadline = time.monotonic() + timeout
    with connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=timeout) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        info, channel = None, None
        while channel is None:
            text = ws.recv(timeout=max(deadline - time.monotonic(), 0.01))
            if isinstance(text, bytes):
                continue
            message = json.loads(text)
            if message["op"] == "serverInfo":
                info = message
            elif message["op"] == "advertise":
                channel = next((c for c in message["channels"] if c["topic"] == topic), None)
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel["id"]}]}))
        decode = protobuf_class(channel)
        while True:
            data = ws.recv(timeout=max(deadline - time.monotonic(), 0.01))
            if isinstance(data, bytes) and data[0] == MESSAGE_DATA:
                subscription, log_time = struct.unpack_from("<IQ", data, 1)
                assert subscription == 1
                return info, channel, log_time, decode.FromString(data[13:])
