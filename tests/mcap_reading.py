"""Reading recordings back with the real libraries: the ``mcap`` reader and its protobuf and ROS 2 decoders."""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders


@dataclass
class Recording:
    schemas: dict[str, tuple[str, str, str]]  # topic -> (message encoding, schema name, schema encoding)
    counts: dict[str, int]  # topic -> messages, from the summary's statistics
    messages: dict[str, list[tuple[int, object]]]  # topic -> [(log time ns, decoded message)]


def read_recording(path: Path) -> Recording:
    with open(path, "rb") as handle:
        reader = make_reader(handle, decoder_factories=[ProtobufDecoders(), Ros2Decoders()])
        summary = reader.get_summary()
        schemas, counts = {}, {}
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            schemas[channel.topic] = (channel.message_encoding, schema.name, schema.encoding)
            counts[channel.topic] = summary.statistics.channel_message_counts[channel.id]
        messages = defaultdict(list)
        json_topics = [t for t, (encoding, _, _) in schemas.items() if encoding == "json"]
        for _, channel, message in reader.iter_messages(topics=json_topics):
            messages[channel.topic].append((message.log_time, json.loads(message.data)))
        others = [t for t in schemas if t not in json_topics]
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=others):
            messages[channel.topic].append((message.log_time, decoded))
    return Recording(schemas, counts, dict(messages))


def entity(scene, name: str):
    """The entity ``name`` of a decoded SceneUpdate."""
    (found,) = [e for e in scene.entities if e.id == name]
    return found


def xyz(vector) -> list[float]:
    return [vector.x, vector.y, vector.z]
