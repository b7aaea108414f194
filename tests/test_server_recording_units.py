"""``--record`` of the services: the refusals before a service starts, the file recorder of the
recording process, and the service's side that never waits (with the mcap reader)."""

import os
import signal
import sys

import numpy as np

from occtrack.cli import main
from occtrack.pfuclt.dataset import write_dataset
from occtrack.pfuclt.generator import GeneratorSettings, generate
from server.testing import loopback_endpoint
from tests.mcap_reading import read_recording
from tests.test_server_recording import metadata


def test_record_refuses_existing_files_and_needs_the_viz_extra(tmp_path, capsys, monkeypatch):
    existing = tmp_path / "r.mcap"
    existing.write_bytes(b"keep")
    planner = ["serve", "planner", "--listen", loopback_endpoint()]
    assert main([*planner, "--record", str(existing)]) == 2
    assert f"--record {existing}: exists; remove it or pass --overwrite-record" in capsys.readouterr().err
    (tmp_path / "w_w1.mcap").write_bytes(b"keep")
    assert main([*planner, "--workers", "2", "--record", str(tmp_path / "w.mcap")]) == 2
    assert f"--record {tmp_path / 'w_w1.mcap'}: exists" in capsys.readouterr().err
    assert main([*planner, "--overwrite-record"]) == 2
    assert "--overwrite-record: only with --record" in capsys.readouterr().err
    assert main([*planner, "--record", str(tmp_path / "r.bag")]) == 2
    assert "must end in .mcap" in capsys.readouterr().err
    team = write_dataset(generate(GeneratorSettings(robots=2, duration=0.2), np.random.default_rng(1)), tmp_path / "d")
    estimator = ["serve", "estimator", "--team", "t", "--robot", "1", "--map", str(team / "landmarks.csv")]
    assert main([*estimator, "--record", str(existing)]) == 2
    assert f"--record {existing}: exists" in capsys.readouterr().err
    assert existing.read_bytes() == b"keep"
    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove now raises ImportError
    for argv in (planner, estimator):
        assert main([*argv, "--record", str(tmp_path / "new.mcap")]) == 2
        err = capsys.readouterr().err
        assert "--record: needs foxglove, not installed; install it with pip install 'occtrack[viz]'" in err
    assert not (tmp_path / "new.mcap").exists()


def test_file_recorder_orders_stamps_and_reports_a_bad_item_once(tmp_path, caplog):
    import logging

    from occtrack.recording.topics import TEAM_METRICS_SCHEMA
    from server.record_file import FileRecorder, RecordSettings

    def convert(sink, ns, kind, args):
        if kind == "bad":
            raise ValueError("not a belief")
        sink.metrics({"t": args[0]}, ns)

    path = tmp_path / "unit.mcap"
    with caplog.at_level(logging.WARNING, logger="occtrack.server.recording"):
        recorder = FileRecorder(RecordSettings(path), convert, TEAM_METRICS_SCHEMA, {"service": "test"})
        for ns, kind, t in [(100, "m", 0), (101, "m", 1), (200, "bad", 2), (201, "bad", 3), (50, "m", 4)]:
            recorder.write(ns, kind, (t,))
        recorder.finish()
    assert recorder.stats.errors == 2 and recorder.stats.recorded == 3 and not recorder.failed
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 1 and "ValueError: not a belief" in warnings[0]
    rec = read_recording(path)  # stamped before the last: written at the newest time so far
    assert [(t, m["t"]) for t, m in rec.messages["/metrics"]] == [(100, 0), (101, 1), (201, 4)]
    assert metadata(path) == {"occtrack": {"service": "test"}}


def test_the_service_side_never_waits_for_a_stuck_recording_process(tmp_path):
    """The recording process stopped (SIGSTOP): the pipe and the queue fill, later items are
    dropped and counted at once; continued, it writes every item it was given."""
    from server.recording import RecordSettings, ServiceRecording

    path = tmp_path / "stuck.mcap"
    recording = ServiceRecording(RecordSettings(path, max_queued=8), "planner", {"prefix": "occtrack"})
    payload = b'{"pad": "' + b"x" * 4000 + b'"}'  # 4 kB a frame: the pipe's buffer holds a few dozen
    try:
        os.kill(recording._child.pid, signal.SIGSTOP)
        submitted = 0
        while recording.stats.dropped < 100:
            recording.submit("received", f"/t{submitted % 2}/measurements", payload)
            submitted += 1
            assert submitted < 100_000
    finally:
        os.kill(recording._child.pid, signal.SIGCONT)
        recording.close()
    assert not recording.failed and recording.stats.errors == 0
    assert recording.stats.recorded + recording.stats.dropped == submitted
    rec = read_recording(path)
    assert sum(rec.counts.values()) == recording.stats.recorded > 0
