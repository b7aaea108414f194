"""``occtrack simulate --live``: a WebSocket client with the Foxglove SDK's subprotocol subscribes
to /scene and decodes a scene; and the repository's layout and docs stay in step."""

import json
import queue
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from occtrack.recording import layout, topics
from server.testing import reap
from tests.foxglove_ws import first_message

ROOT = Path(__file__).resolve().parent.parent


def _lines(stream, into: queue.Queue) -> None:
    for line in stream:
        into.put(line)


@pytest.fixture
def live_simulation(tmp_path):
    """A paced simulation serving live on a free port; yields the port, then stops the process."""
    command = [sys.executable, "-m", "occtrack", "simulate", "figure8", "--method", "hover", "--steps", "3000",
               "--realtime", "--live", "--port", "0", "--quiet", "--out", str(tmp_path)]  # fmt: skip
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(process.stderr, lines), daemon=True).start()
    try:
        while True:
            line = lines.get(timeout=120)  # imports and the first step on a loaded machine
            if line.startswith("live view: ws://127.0.0.1:"):
                yield int(line.split("127.0.0.1:", 1)[1].split()[0])
                break
    finally:
        reap(process)


def test_live_view_serves_decodable_scenes(live_simulation):
    info, channel, log_time, scene = first_message(live_simulation, topics.SCENE)
    assert info["name"] == "occtrack"
    assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == (
        "protobuf",
        "foxglove.SceneUpdate",
        "protobuf",
    )
    ids = {e.id for e in scene.entities}
    assert {"camera/global", "quad0", "quad1", "quad2", "target", "target/estimate"} <= ids
    assert log_time > 10**18  # live stamps are wall-clock time, the clock of the viewer
    assert all(e.frame_id == "world" for e in scene.entities)


def test_layout_file_is_current_and_names_recorded_topics():
    assert (ROOT / "docs" / "foxglove_layout.json").read_text() == layout.layout_json()
    config = json.loads(layout.layout_json())
    panels = config["configById"]
    assert {p.split("!")[0] for p in panels} == {"3D", "Plot"}
    assert topics.SCENE in panels["3D!scene"]["topics"]
    series = [s["value"] for p in panels.values() for s in p.get("paths", [])]
    assert "/metrics.error_m" in series and "/metrics.target_cov_trace" in series
