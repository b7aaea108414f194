"""``occtrack estimate --record``: PF-UCLT runs read back with the mcap reader and decoders."""

import csv
import struct

import numpy as np
import pytest

from occtrack.cli import main
from tests.mcap_reading import entity, read_recording, xyz

PARTICLES = 40


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("est") / "ds"
    argv = ["generate-dataset", "--robots", "3", "--duration", "2", "--seed", "3", "--out", str(out)]
    assert main(argv) == 0
    return out


def _estimate(dataset, folder, method):
    path = folder / f"{method}.mcap"
    argv = ["estimate", str(dataset), "--method", method, "--particles", str(PARTICLES), "--no-progress"]
    assert main([*argv, "--out", str(folder / method), "--record", str(path)]) == 0
    with open(folder / method / "est_robots.csv", newline="") as handle:
        rows = [[float(v) for v in row] for row in list(csv.reader(handle))[1:]]
    return read_recording(path), np.array(rows)


def test_pfuclt_recording(dataset, tmp_path):
    rec, rows = _estimate(dataset, tmp_path, "pfuclt")
    robots = sorted({int(r) for r in rows[:, 1]})
    iterations = len(rows) // len(robots)
    pose = ("cdr", "geometry_msgs/msg/PoseWithCovarianceStamped", "ros2msg")
    expected = {
        "/scene": ("protobuf", "foxglove.SceneUpdate", "protobuf"),
        "/tf": ("protobuf", "foxglove.FrameTransform", "protobuf"),
        "/particles": ("protobuf", "foxglove.PointCloud", "protobuf"),
        "/metrics": ("json", "occtrack.EstimateMetrics", "jsonschema"),
        "/object/estimate": pose,
        **{f"/robot{r}/estimate": pose for r in robots},
    }
    assert rec.schemas == expected
    assert rec.counts["/tf"] == iterations * (len(robots) + 1)
    assert all(rec.counts[t] == iterations for t in expected if t != "/tf")
    for topic, messages in rec.messages.items():
        times = [t for t, _ in messages]
        assert times == sorted(times), topic
    np.testing.assert_allclose(np.unique(rows[:, 0]), [t * 1e-9 for t, _ in rec.messages["/scene"]], atol=1e-9)
    for robot in robots:
        mine = rows[rows[:, 1] == robot]
        got = np.array([xyz(m.pose.pose.position) for _, m in rec.messages[f"/robot{robot}/estimate"]])
        np.testing.assert_allclose(got[:, :2], mine[:, 2:4], rtol=1e-8, atol=1e-9)
        q = [m.pose.pose.orientation for _, m in rec.messages[f"/robot{robot}/estimate"]]
        np.testing.assert_allclose([2 * np.arctan2(o.z, o.w) for o in q], mine[:, 4], atol=1e-7)
        disc = [entity(s, f"robot{robot}").cylinders[0].pose.position for _, s in rec.messages["/scene"]]
        np.testing.assert_allclose([[p.x, p.y] for p in disc], mine[:, 2:4], rtol=1e-8, atol=1e-9)
    # Every sub-particle, four float32 a point: robots' (owner = id, z = 0), then the object's (owner = -1).
    cloud = rec.messages["/particles"][-1][1]
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "owner"] and cloud.point_stride == 16
    points = np.array(struct.unpack(f"<{len(cloud.data) // 4}f", cloud.data)).reshape(-1, 4)
    assert len(points) == PARTICLES * (len(robots) + 1)
    assert sorted(set(points[:, 3])) == [-1.0, *map(float, robots)]
    objects = points[points[:, 3] == -1.0, :3]
    estimate = xyz(rec.messages["/object/estimate"][-1][1].pose.pose.position)
    np.testing.assert_allclose(objects.mean(axis=0), estimate, atol=1e-5)  # the estimate is the particles' mean
    metrics = [m for _, m in rec.messages["/metrics"]]
    assert all(m["object_error_m"] >= 0 and m["object_cov_trace"] > 0 for m in metrics)
    assert set(metrics[-1]["robot_error_m"]) == {str(r) for r in robots}
    assert len(entity(rec.messages["/scene"][0][1], "landmarks").cylinders) > 0


def test_batch_method_recording_has_estimates_but_no_particles(dataset, tmp_path):
    rec, rows = _estimate(dataset, tmp_path, "independent")
    assert "/particles" not in rec.schemas
    assert rec.counts["/scene"] == len(np.unique(rows[:, 0]))
    assert all(m["object_cov_trace"] is None for _, m in rec.messages["/metrics"])


def test_existing_recording_is_refused(dataset, tmp_path, capsys):
    path = tmp_path / "r.mcap"
    path.write_bytes(b"keep me")
    argv = ["estimate", str(dataset), "--particles", "10", "--no-progress", "--out", str(tmp_path / "o")]
    assert main([*argv, "--record", str(path)]) == 2
    assert "r.mcap: exists; remove it or pass --overwrite-record" in capsys.readouterr().err
    assert path.read_bytes() == b"keep me"
