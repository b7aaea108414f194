"""Where recorded messages go: one Foxglove context feeding MCAP files and/or a live view.

A :class:`Sink` owns a private ``foxglove.Context`` (never the SDK's global one, so two sinks
in one process do not see each other's channels), an MCAP writer on it when recording and a
WebSocket endpoint (the SDK's ``start_server``) on it when serving live; every message logged on a channel goes to both.
Channels are made on first use, one per topic. Log times are nanoseconds.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import foxglove
from foxglove.channels import FrameTransformChannel, PointCloudChannel, SceneUpdateChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from occtrack.errors import InputError
from occtrack.recording import ros2, topics

#: Default port of the live view (Foxglove's own default).
DEFAULT_PORT = 8765


@dataclass(frozen=True)
class LiveSettings:
    """The live WebSocket endpoint: loopback by default, as every occtrack endpoint."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT  # 0: any free port (see Sink.port)
    name: str = "occtrack"


def check_record_path(path: Path, overwrite: bool, option: str = "--record") -> None:
    """Refuse a path that does not end in ``.mcap``, that exists (unless ``overwrite``) or whose folder is missing."""
    if path.suffix != ".mcap":
        raise InputError(f"{option} {path}: must end in .mcap")
    if path.exists() and not overwrite:
        raise InputError(f"{option} {path}: exists; remove it or pass --overwrite-record")
    if not path.parent.is_dir():
        raise InputError(f"{option} {path}: folder {path.parent} does not exist")


def run_record_path(path: Path, seed: int, runs: int) -> Path:
    """``FILE.mcap`` for a single run, ``FILE_<seed>.mcap`` for each of several runs."""
    return path if runs == 1 else path.with_name(f"{path.stem}_{seed}{path.suffix}")


class Sink:
    """A live view (``live``) and/or MCAP files (:meth:`start_recording`) behind one context manager."""

    def __init__(self, live: LiveSettings | None = None, metrics_schema: dict | None = None) -> None:
        self.context = foxglove.Context()
        self._writer = self._ws = None
        ros2.warm_up()
        if live is not None:
            try:
                self._ws = foxglove.start_server(name=live.name, host=live.host, port=live.port, context=self.context)
            except Exception as exc:  # the SDK's own error type for a socket that cannot be bound
                raise InputError(f"--port {live.port}: cannot serve on {live.host}: {exc}") from None
        self._metrics_schema = metrics_schema or {"type": "object"}
        self._scenes: dict[str, SceneUpdateChannel] = {}
        self._tfs: dict[str, FrameTransformChannel] = {}
        self._json: dict[str, foxglove.Channel] = {}
        self._clouds: dict[str, PointCloudChannel] = {}
        self._ros: dict[str, foxglove.Channel] = {}
        # The documented channels exist from the start (a live client sees them before the first step).
        self._scene_channel(topics.SCENE)
        self._tf_channel(topics.TF)
        self._json_channel(topics.METRICS, self._metrics_schema)

    def start_recording(self, path: Path, overwrite: bool = False, option: str = "--record") -> None:
        """Record every channel into the MCAP file ``path`` until :meth:`stop_recording`."""
        self.stop_recording()
        # Compression on this thread only: the machines running simulations are shared.
        options = MCAPWriteOptions(compression=MCAPCompression.Zstd, compression_threads=0)
        try:
            self._writer = foxglove.open_mcap(
                str(path), allow_overwrite=overwrite, context=self.context, writer_options=options
            )
        except Exception as exc:  # the SDK's own error type for a file that cannot be created
            raise InputError(f"{option} {path}: {exc}") from None

    def record_to(self, handle, chunk_bytes: int | None = None) -> None:
        """Record every channel into the open binary file ``handle`` (``write``, ``seek``, ``flush``)
        until :meth:`stop_recording`; ``chunk_bytes``: the uncompressed size of a chunk (default 1 MiB)."""
        self.stop_recording()
        size = {} if chunk_bytes is None else {"chunk_size": int(chunk_bytes)}
        options = MCAPWriteOptions(compression=MCAPCompression.Zstd, compression_threads=0, **size)
        self._writer = foxglove.open_mcap(handle, context=self.context, writer_options=options)

    def metadata(self, name: str, values: dict[str, str]) -> None:
        """A metadata record ``name`` (string keys and values) in the current MCAP file."""
        if self._writer is not None:
            self._writer.write_metadata(name, {str(k): str(v) for k, v in values.items()})

    def flush(self) -> None:
        """End the current chunk and flush the file (what a killed process would keep)."""
        if self._writer is not None:
            self._writer.flush()

    def stop_recording(self) -> None:
        """Finish the current MCAP file, if any."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()

    @property
    def port(self) -> int | None:
        """The live view's port (the real one when 0 was asked for), ``None`` without one."""
        return None if self._ws is None else self._ws.port

    def _scene_channel(self, topic: str) -> SceneUpdateChannel:
        channel = self._scenes.get(topic)
        if channel is None:
            channel = self._scenes[topic] = SceneUpdateChannel(topic, context=self.context)
        return channel

    def _tf_channel(self, topic: str) -> FrameTransformChannel:
        channel = self._tfs.get(topic)
        if channel is None:
            channel = self._tfs[topic] = FrameTransformChannel(topic, context=self.context)
        return channel

    def _json_channel(self, topic: str, schema: dict) -> foxglove.Channel:
        channel = self._json.get(topic)
        if channel is None:
            text = json.dumps(schema).encode()
            described = foxglove.Schema(name=schema.get("title", "occtrack.Metrics"), encoding="jsonschema", data=text)
            channel = self._json[topic] = foxglove.Channel(
                topic, schema=described, message_encoding="json", context=self.context
            )
        return channel

    def scene(self, update, log_ns: int, topic: str = topics.SCENE) -> None:
        self._scene_channel(topic).log(update, log_time=log_ns)

    def transform(self, transform, log_ns: int, topic: str = topics.TF) -> None:
        self._tf_channel(topic).log(transform, log_time=log_ns)

    def metrics(self, values: dict, log_ns: int, topic: str = topics.METRICS) -> None:
        self._json_channel(topic, self._metrics_schema).log(values, log_time=log_ns)

    def json(self, topic: str, message: dict | bytes, log_ns: int, schema: dict) -> None:
        """A JSON message (a dict, or the bytes of a JSON object as received) on ``topic`` with ``schema``."""
        self._json_channel(topic, schema).log(message, log_time=log_ns)

    def cloud(self, topic: str, cloud, log_ns: int) -> None:
        if topic not in self._clouds:
            self._clouds[topic] = PointCloudChannel(topic, context=self.context)
        self._clouds[topic].log(cloud, log_time=log_ns)

    def ros(self, topic: str, typename: str, payload: bytes, log_ns: int) -> None:
        """A CDR-encoded ROS 2 message of type ``typename`` (``ros2.POSE_WITH_COVARIANCE``, ...)."""
        channel = self._ros.get(topic)
        if channel is None:
            schema = foxglove.Schema(
                name=typename, encoding=ros2.SCHEMA_ENCODING, data=ros2.definition(typename).encode()
            )
            channel = self._ros[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding=ros2.ENCODING, context=self.context
            )
        channel.log(payload, log_time=log_ns)

    def close(self) -> None:
        """Finish the MCAP file and stop the live view; safe to call twice."""
        ws, self._ws = self._ws, None
        try:
            self.stop_recording()
        finally:
            if ws is not None:
                ws.stop()

    def __enter__(self) -> Sink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Namespaced:
    """``sink`` with every topic under ``/<namespace>`` (``/<team>/scene``, ``/<team>/quad0/cmd``, ...):
    several teams in one file, each on its own topics (a scene's deletions apply to its topic only)."""

    def __init__(self, sink: Sink, namespace: str) -> None:
        self.sink, self.prefix = sink, "/" + namespace

    def scene(self, update, log_ns: int) -> None:
        self.sink.scene(update, log_ns, self.prefix + topics.SCENE)

    def transform(self, transform, log_ns: int) -> None:
        self.sink.transform(transform, log_ns, self.prefix + topics.TF)

    def metrics(self, values: dict, log_ns: int) -> None:
        self.sink.metrics(values, log_ns, self.prefix + topics.METRICS)

    def json(self, topic: str, message, log_ns: int, schema: dict) -> None:
        self.sink.json(self.prefix + topic, message, log_ns, schema)

    def cloud(self, topic: str, cloud, log_ns: int) -> None:
        self.sink.cloud(self.prefix + topic, cloud, log_ns)

    def ros(self, topic: str, typename: str, payload: bytes, log_ns: int) -> None:
        self.sink.ros(self.prefix + topic, typename, payload, log_ns)
