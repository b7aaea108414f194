"""``occtrack simulate --record``: every recording read back with the mcap reader and decoders."""

import json
import math

import numpy as np
import pytest

from occtrack.cli import main
from occtrack.sim.runlog import read_run_csv
from tests.mcap_reading import entity, read_recording, xyz

STEPS = 8
N = 3  # figure8 has three quadrotors


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One recorded run of the default planner (horizon 2), with its CSV."""
    folder = tmp_path_factory.mktemp("rec")
    path = folder / "fig8.mcap"
    argv = [
        "simulate",
        "figure8",
        "--steps",
        str(STEPS),
        "--quiet",
        "--out",
        str(folder / "out"),
        "--record",
        str(path),
    ]
    assert main(argv) == 0
    return read_recording(path), read_run_csv(folder / "out" / "run_0.csv")


def test_channels_have_the_documented_schemas(recorded):
    rec, _ = recorded
    expected = {
        "/scene": ("protobuf", "foxglove.SceneUpdate", "protobuf"),
        "/tf": ("protobuf", "foxglove.FrameTransform", "protobuf"),
        "/metrics": ("json", "occtrack.TeamMetrics", "jsonschema"),
        "/target/estimate": ("cdr", "geometry_msgs/msg/PoseWithCovarianceStamped", "ros2msg"),
    }
    for i in range(N):
        expected[f"/quad{i}/estimate"] = ("cdr", "geometry_msgs/msg/PoseWithCovarianceStamped", "ros2msg")
        expected[f"/quad{i}/cmd"] = ("cdr", "geometry_msgs/msg/TwistStamped", "ros2msg")
    assert rec.schemas == expected


def test_message_counts_one_scene_per_state(recorded):
    rec, _ = recorded
    states = STEPS + 1  # t = 0 and after every step
    assert rec.counts["/scene"] == rec.counts["/metrics"] == rec.counts["/target/estimate"] == states
    assert rec.counts["/tf"] == states * (N + 2)  # quad<i>, target, global_camera
    for i in range(N):
        assert rec.counts[f"/quad{i}/estimate"] == states
        assert rec.counts[f"/quad{i}/cmd"] == STEPS  # one control per step
    assert {topic: len(messages) for topic, messages in rec.messages.items()} == rec.counts


def test_timestamps_increase_and_follow_the_simulated_clock(recorded):
    rec, csv = recorded
    for topic, messages in rec.messages.items():
        times = [t for t, _ in messages]
        assert times == sorted(times), topic
        if topic != "/tf":
            assert len(set(times)) == len(times), topic
    scene_times = np.array([t for t, _ in rec.messages["/scene"]]) * 1e-9
    np.testing.assert_allclose(scene_times[1:], csv["t"], atol=1e-9)
    for t, pose in rec.messages["/target/estimate"]:
        assert pose.header.stamp.sec * 10**9 + pose.header.stamp.nanosec == t
        assert pose.header.frame_id == "world"


def test_decoded_positions_equal_the_csv(recorded):
    rec, csv = recorded
    rows = slice(1, None)  # the CSV's rows are the states after each step

    def series(topic, get):
        return np.array([get(m) for _, m in rec.messages[topic]])[rows]

    scenes = [m for _, m in rec.messages["/scene"]][rows]
    target = np.array([xyz(entity(s, "target").spheres[0].pose.position) for s in scenes])
    np.testing.assert_allclose(target[:, :2], np.column_stack([csv["target_x"], csv["target_y"]]), rtol=1e-8)
    estimate = series("/target/estimate", lambda m: xyz(m.pose.pose.position))
    np.testing.assert_allclose(estimate[:, :2], np.column_stack([csv["target_est_x"], csv["target_est_y"]]), rtol=1e-8)
    trace = series("/target/estimate", lambda m: m.pose.covariance[0] + m.pose.covariance[7])
    np.testing.assert_allclose(trace, csv["target_cov_trace"], rtol=1e-8)
    metrics = series("/metrics", lambda m: [m["error_m"], m["target_cov_trace"]])
    error = np.hypot(csv["target_est_x"] - csv["target_x"], csv["target_est_y"] - csv["target_y"])
    np.testing.assert_allclose(metrics, np.column_stack([error, csv["target_cov_trace"]]), rtol=1e-7, atol=1e-9)
    for i in range(N):
        true = np.column_stack([csv[f"q{i}_{a}"] for a in "xyz"])
        est = np.column_stack([csv[f"q{i}_est_{a}"] for a in "xyz"])
        body = np.array([xyz(entity(s, f"quad{i}").cylinders[0].pose.position) for s in scenes])
        np.testing.assert_allclose(body, true, rtol=1e-8)
        np.testing.assert_allclose(series(f"/quad{i}/estimate", lambda m: xyz(m.pose.pose.position)), est, rtol=1e-8)
        frames = [m for _, m in rec.messages["/tf"] if m.child_frame_id == f"quad{i}"][rows]
        np.testing.assert_allclose([xyz(m.translation) for m in frames], true, rtol=1e-8)
        # /quad<i>/cmd at t_k is the control applied from k to k + 1: the CSV's row k + 1.
        cmd = np.array([xyz(m.twist.linear) for _, m in rec.messages[f"/quad{i}/cmd"]])
        np.testing.assert_allclose(cmd, np.column_stack([csv[f"u{i}_{a}"] for a in "xyz"]), rtol=1e-8, atol=1e-12)


def test_scene_draws_frusta_shadows_and_plans(recorded):
    rec, csv = recorded
    from occtrack.geometry.view import ViewGeometry
    from occtrack.recording import scene as geometry
    from occtrack.scenario import load_scenario

    scenario = load_scenario("figure8")
    view = ViewGeometry.from_camera(scenario.camera)
    k = 3
    scene = rec.messages["/scene"][k][1]
    assert scene.deletions[0].type == 1  # ALL: nothing of the previous step lingers
    quads = np.array([[csv[f"q{i}_{a}"][k - 1] for a in "xyz"] for i in range(N)])
    for i in range(N):
        camera = entity(scene, f"camera/quad{i}")
        frustum = camera.lines[0]
        points = np.array([xyz(p) for p in frustum.points]) + xyz(frustum.pose.position)
        np.testing.assert_allclose(points, geometry.frustum_edges(quads[i], view), rtol=1e-8, atol=1e-9)
        shadows = geometry.ground_shadows(
            quads[i], geometry.camera_occluders(quads, i), scenario.quadrotors.body_radius
        )
        drawn = [(*xyz(c.pose.position)[:2], c.size.x / 2) for c in camera.cylinders]
        # The CSV keeps 9 significant digits, and a shadow cast far out on the ground (up to
        # 300 m when two quadrotors fly at nearly one height) multiplies that rounding by the
        # ratio of its distance to their height gap: agreement to 1e-6 relative, 10 µm absolute.
        np.testing.assert_allclose(drawn, shadows, rtol=1e-6, atol=1e-5)
    assert len(entity(scene, "camera/global").cylinders) == N  # every quadrotor shadows the global camera
    plan = entity(scene, "plan")
    assert len(plan.lines) == N and all(len(line.points) == scenario.planner.horizon + 1 for line in plan.lines)
    est = [xyz(m.pose.pose.position) for _, m in [rec.messages[f"/quad{i}/estimate"][k] for i in range(N)]]
    np.testing.assert_allclose([xyz(line.points[0]) for line in plan.lines], est, rtol=1e-12)
    ellipse = entity(scene, "target/estimate").cylinders[0]
    cov = np.array(rec.messages["/target/estimate"][k][1].pose.covariance).reshape(6, 6)[:2, :2]
    a, b, _ = geometry.ellipse(cov)
    assert math.isclose(ellipse.size.x / 2, a, rel_tol=1e-9) and math.isclose(ellipse.size.y / 2, b, rel_tol=1e-9)


def test_metrics_carry_the_solver_statistics(recorded):
    rec, _ = recorded
    metrics = [m for _, m in rec.messages["/metrics"]]
    assert [m["step"] for m in metrics] == list(range(STEPS + 1))
    assert all(m["status"] and m["iterations"] >= 0 and m["solve_ms"] > 0 for m in metrics[:-1])
    assert metrics[-1]["status"] is None  # no plan after the last step
    assert metrics[0]["target_visible"] is None and all(isinstance(m["target_visible"], bool) for m in metrics[1:])
    schema = json.loads(json.dumps(metrics[0]))
    assert set(schema) == {
        "t", "step", "error_m", "target_cov_trace", "target_visible", "status", "iterations", "solve_ms"
    }  # fmt: skip


def test_several_runs_one_file_each_and_no_silent_overwrite(tmp_path, capsys):
    path = tmp_path / "walk.mcap"
    out = ["--out", str(tmp_path / "o"), "--overwrite"]
    base = ["simulate", "figure8", "--method", "hover", "--steps", "3", "--quiet", *out]
    assert main([*base, "--runs", "2", "--seed", "4", "--record", str(path)]) == 0
    assert sorted(p.name for p in tmp_path.glob("*.mcap")) == ["walk_4.mcap", "walk_5.mcap"]
    assert read_recording(tmp_path / "walk_5.mcap").counts["/scene"] == 4
    capsys.readouterr()
    assert main([*base, "--runs", "2", "--seed", "4", "--record", str(path)]) == 2
    err = capsys.readouterr().err
    assert "walk_4.mcap: exists; remove it or pass --overwrite-record" in err and "Traceback" not in err
    assert main([*base, "--runs", "2", "--seed", "4", "--record", str(path), "--overwrite-record"]) == 0
    assert main([*base, "--record", str(tmp_path / "x.bag")]) == 2
    assert "--record" in capsys.readouterr().err
    assert main([*base, "--realtime"]) == 2
    assert "--realtime: only with --record or --live" in capsys.readouterr().err


def test_recording_does_not_change_results(tmp_path):
    base = ["simulate", "figure8", "--method", "random", "--steps", "5", "--quiet"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    assert main([*base, "--out", str(tmp_path / "b"), "--record", str(tmp_path / "b.mcap")]) == 0
    a, b = read_run_csv(tmp_path / "a" / "run_0.csv"), read_run_csv(tmp_path / "b" / "run_0.csv")
    for column in a:
        if column != "solve_ms":
            np.testing.assert_array_equal(a[column], b[column], err_msg=column)


def test_missing_viz_libraries_say_how_to_install(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove now raises ImportError
    argv = ["simulate", "figure8", "--method", "hover", "--steps", "2", "--quiet", "--out", str(tmp_path)]
    assert main([*argv, "--record", str(tmp_path / "r.mcap")]) == 2
    err = capsys.readouterr().err
    assert "--record: needs foxglove, not installed; install it with pip install 'occtrack[viz]'" in err
    assert main([*argv, "--live"]) == 2
    assert "--live: needs foxglove" in capsys.readouterr().err
