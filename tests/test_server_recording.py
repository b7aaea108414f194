"""``occtrack serve planner --record`` and ``serve estimator --record`` as subprocesses: teams
driven over Zenoh, SIGTERM, then the MCAP file read back with the mcap reader and the protobuf
and ROS 2 decoders holds what each team received and sent."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from occtrack.pfuclt.dataset import write_dataset
from occtrack.pfuclt.generator import GeneratorSettings, generate
from server.client import PlannerClient
from server.estimator_client import EstimatorClient, RobotPublisher, play_dataset
from server.measurements import measurement_message
from server.schema import PlanRequest
from server.testing import loopback_endpoint, reap, sample_belief, wait_for
from tests.mcap_reading import read_recording, xyz
from tests.test_server_cli import read_line

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
SCENE = ("protobuf", "foxglove.SceneUpdate", "protobuf")
TF = ("protobuf", "foxglove.FrameTransform", "protobuf")
POSE = ("cdr", "geometry_msgs/msg/PoseWithCovarianceStamped", "ros2msg")
TWIST = ("cdr", "geometry_msgs/msg/TwistStamped", "ros2msg")


def start(argv, ready: str, stderr=subprocess.PIPE, prefix=()):
    process = subprocess.Popen(
        [sys.executable, *prefix, "-m", "occtrack", *argv], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
        stderr=stderr, text=True,
    )  # fmt: skip
    line = read_line(process, 60.0)
    if not line or ready not in line:
        process.kill()
        _, err = process.communicate(timeout=10)
        pytest.fail(f"service did not start: {line!r} {(err or '')[-2000:]}")
    return process


def stop(process) -> str:
    process.send_signal(signal.SIGTERM)
    try:
        assert process.wait(timeout=60) == 0
        return process.stderr.read() if process.stderr is not None else ""
    finally:
        reap(process)


def metadata(path: Path) -> dict:
    with open(path, "rb") as handle:
        return {m.name: dict(m.metadata) for m in make_reader(handle).iter_metadata()}


def increasing(stamped) -> bool:
    times = [t for t, _ in stamped]
    return all(b > a for a, b in zip(times, times[1:], strict=False))


def test_planner_records_what_each_team_received_and_sent(tmp_path):
    path = tmp_path / "planner.mcap"
    endpoint = loopback_endpoint()
    process = start(["serve", "planner", "--listen", endpoint, "--record", str(path)], "planner service")
    sent = {"q": [], "s": []}  # team -> [(request, reply the client received)]
    try:
        mean, cov = sample_belief(3, seed=3)
        with PlannerClient("q", endpoint, connect_timeout=10.0) as client:  # queries
            for k in range(4):
                request = PlanRequest.from_belief(mean + 0.01 * k, cov, 0.1 * k, method="chain")
                sent["q"].append((request, client.plan(request, timeout=20.0)))
        with PlannerClient("s", endpoint, connect_timeout=10.0) as client, client.stream() as stream:  # beliefs
            assert stream.wait_ready(10.0)
            for k in range(3):
                request = PlanRequest.from_belief(mean - 0.02 * k, cov, 0.5 + 0.1 * k, method="chain")
                stream.put(request)
                assert wait_for(lambda k=k: stream.received > k, 20.0)  # one belief at a time: none is stale
                sent["s"].append((request, stream.get(timeout=1.0)))
        with PlannerClient("m", endpoint, connect_timeout=10.0) as client, client.measurement_stream() as stream:
            assert stream.wait_ready(10.0)
            messages = [measurement_message(0.0, [], init=(mean, cov), method="chain", scenario={"dt": 0.1})]
            messages += [measurement_message(0.1 * k, [("global->q0", mean[0:3] + 0.01)], u=np.zeros((3, 3)))
                         for k in (1, 2)]  # fmt: skip
            for message in messages:
                stream.put(message)
            estimates, cmds = [], []

            def collect(get, into, done):
                item = get(timeout=0.05)
                if item is not None:
                    into.append(item)
                return done(into)

            assert wait_for(lambda: collect(stream.get_estimate, estimates, lambda e: len(e) == 3), 30.0)
            assert wait_for(lambda: collect(stream.get, cmds, lambda c: bool(c) and c[-1].t == 0.2), 30.0)
    finally:
        err = stop(process)
    assert "Traceback" not in err and f"recording {path}: complete" in err, err
    rec = read_recording(path)
    for team, pairs in sent.items():
        n = len(pairs)
        assert rec.schemas[f"/{team}/scene"] == SCENE and rec.schemas[f"/{team}/tf"] == TF
        assert rec.schemas[f"/{team}/metrics"] == ("json", "occtrack.TeamMetrics", "jsonschema")
        assert rec.schemas[f"/{team}/target/estimate"] == POSE and rec.schemas[f"/{team}/quad2/cmd"] == TWIST
        assert rec.counts[f"/{team}/scene"] == n and rec.counts[f"/{team}/tf"] == n * 4
        for i in range(3):
            assert rec.counts[f"/{team}/quad{i}/cmd"] == n and increasing(rec.messages[f"/{team}/quad{i}/cmd"])
            got = [xyz(m.twist.linear) for _, m in rec.messages[f"/{team}/quad{i}/cmd"]]
            assert got == [reply.u[i].tolist() for _, reply in pairs]  # doubles carried exactly
            positions = [xyz(m.pose.pose.position) for _, m in rec.messages[f"/{team}/quad{i}/estimate"]]
            assert positions == [request.quads[i].tolist() for request, _ in pairs]
        assert increasing(rec.messages[f"/{team}/scene"])
        targets = [xyz(m.pose.pose.position) for _, m in rec.messages[f"/{team}/target/estimate"]]
        assert targets == [[*request.target[:2], 0.0] for request, _ in pairs]
        metrics = [m for _, m in rec.messages[f"/{team}/metrics"]]
        assert [(m["t"], m["step"], m["status"], m["iterations"], m["solve_ms"]) for m in metrics] == [
            (request.t, k, reply.status, reply.iterations, reply.solve_ms) for k, (request, reply) in enumerate(pairs)
        ]
        frames = {m.child_frame_id for _, m in rec.messages[f"/{team}/tf"]}
        assert frames == {f"{team}/quad0", f"{team}/quad1", f"{team}/quad2", f"{team}/global_camera"}
    # Measurement mode: each message as received, each belief estimated, each command sent.
    received = [m for _, m in rec.messages["/m/measurements"]]
    assert rec.schemas["/m/measurements"] == ("json", "occtrack.MeasurementMessage", "jsonschema")
    assert [m["t"] for m in received] == [0.0, 0.1, 0.2] and received[1]["measurements"][0]["camera"] == "global"
    assert rec.counts["/m/quad0/cmd"] == len(cmds) and rec.counts["/m/scene"] == 3 + len(cmds)
    assert [xyz(m.twist.linear) for _, m in rec.messages["/m/quad1/cmd"]] == [c.u[1].tolist() for c in cmds]
    recorded_targets = [xyz(m.pose.pose.position)[:2] for _, m in rec.messages["/m/target/estimate"]]
    for estimate in estimates:
        assert estimate.target[:2].tolist() in recorded_targets
    assert metadata(path)["occtrack"]["service"] == "planner"
    assert not [t for t in rec.schemas if not t.startswith(("/q/", "/s/", "/m/"))]  # every topic under a team


def test_estimator_records_what_the_instance_received_and_sent(tmp_path):
    everything = dict(landmark_range=float("inf"), target_range=float("inf"), occlusions=False)
    ds = generate(GeneratorSettings(robots=2, duration=1.0, landmarks=4, **everything), np.random.default_rng(7))
    assert all(np.any(table["robot"] == r) for table in (ds.landmark_obs, ds.object_obs) for r in ds.meta.robots)
    folder = write_dataset(ds, tmp_path / "team")
    path = tmp_path / "estimator.mcap"
    endpoint = loopback_endpoint()
    argv = ["serve", "estimator", "--team", "est", "--robot", "1", "--map", str(folder / "landmarks.csv"),
            "--particles", "40", "--listen", endpoint, "--record", str(path)]  # fmt: skip
    process = start(argv, "estimator service")
    last_t = float(np.max(ds.odometry["t"]))
    try:
        with EstimatorClient("est", 1, endpoint) as client:
            pubs = {r: RobotPublisher("est", r, endpoint) for r in ds.meta.robots}
            try:
                assert all(p.wait_ready(10.0) for p in pubs.values())
                play_dataset(ds, pubs)
                estimates = []

                def until_last() -> bool:
                    estimate = client.get(timeout=0.1)
                    if estimate is not None:
                        estimates.append(estimate)
                    return bool(estimates) and estimates[-1].t >= last_t

                assert wait_for(until_last, 60.0)
            finally:
                for pub in pubs.values():
                    pub.close()
    finally:
        err = stop(process)
    assert "Traceback" not in err and f"recording {path}: complete" in err, err
    rec = read_recording(path)
    n = len(estimates)
    assert rec.schemas["/scene"] == SCENE and rec.schemas["/robot2/estimate"] == POSE
    assert rec.schemas["/particles"] == ("protobuf", "foxglove.PointCloud", "protobuf")
    assert rec.schemas["/metrics"] == ("json", "occtrack.EstimateMetrics", "jsonschema")
    assert rec.counts["/scene"] == rec.counts["/particles"] == rec.counts["/object/estimate"] == n
    assert increasing(rec.messages["/scene"]) and increasing(rec.messages["/robot1/odom"])
    for k, robot in enumerate(ds.meta.robots):
        poses = [xyz(m.pose.pose.position)[:2] for _, m in rec.messages[f"/robot{robot}/estimate"]]
        assert poses == [e.poses[k][:2].tolist() for e in estimates]
        od = ds.odometry
        rows = od["robot"] == robot
        odom = [m for _, m in rec.messages[f"/robot{robot}/odom"]]
        assert rec.schemas[f"/robot{robot}/odom"] == ("json", "occtrack.RobotMessage", "jsonschema")
        assert [m["t"] for m in odom] == od["t"][rows].tolist()
        assert [m["robot"] for m in odom] == [robot] * int(rows.sum())
        lm = ds.landmark_obs
        assert rec.counts[f"/robot{robot}/landmarks"] == len(np.unique(lm["t"][lm["robot"] == robot]))
        assert rec.counts.get(f"/robot{robot}/target", 0) == int(np.sum(ds.object_obs["robot"] == robot))
        assert rec.counts[f"/robot{robot}/sync"] == 1
    objects = [xyz(m.pose.pose.position) for _, m in rec.messages["/object/estimate"]]
    assert objects == [e.target.tolist() for e in estimates]
    assert [m["t"] for _, m in rec.messages["/metrics"]] == [e.t for e in estimates]
    cloud = rec.messages["/particles"][-1][1]
    assert len(cloud.data) == 16 * 40 * (len(ds.meta.robots) + 1)  # every sub-particle, 4 float32 each
    scene = rec.messages["/scene"][0][1]
    assert {"landmarks", "robot1", "robot2", "object/estimate"} <= {e.id for e in scene.entities}
    assert metadata(path)["occtrack"] == {
        "service": "estimator", "prefix": "occtrack", "team": "est", "robot": "1", "stamps": "wall clock, ns"
    }  # fmt: skip


def recording_process(service) -> int:
    (pid,) = Path(f"/proc/{service.pid}/task/{service.pid}/children").read_text().split()
    return int(pid)


@pytest.mark.parametrize("fault", ["file size limit", "recording process killed"])
def test_a_failing_recording_is_one_line_and_the_service_keeps_serving(tmp_path, fault):
    """The file's writes fail with EFBIG (a 4 kB RLIMIT_FSIZE set on the recording process once
    it runs), or the recording process is killed: one error line, every plan still answered."""
    import resource

    path = tmp_path / "small.mcap"
    endpoint = loopback_endpoint()
    log = tmp_path / "service.log"
    argv = [sys.executable, "-m", "occtrack", "serve", "planner", "--listen", endpoint, "--record", str(path)]
    with open(log, "w") as err:
        process = subprocess.Popen(argv, cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        line = read_line(process, 60.0)
        assert line and "planner service" in line, (line, log.read_text())
        if fault == "file size limit":
            resource.prlimit(recording_process(process), resource.RLIMIT_FSIZE, (4096, 4096))
        else:
            os.kill(recording_process(process), signal.SIGKILL)
        mean, cov = sample_belief(3, seed=5)
        with PlannerClient("f", endpoint, connect_timeout=10.0) as client:
            plans = 0

            def plan() -> bool:
                nonlocal plans
                reply = client.plan(PlanRequest.from_belief(mean, cov, 0.01 * plans, method="chain"), timeout=20.0)
                plans += 1
                return reply.u.shape == (3, 3) and "failed" in log.read_text()

            assert wait_for(plan, 120.0, poll_s=0.0), log.read_text()
            for _ in range(5):  # still serving
                assert client.plan(PlanRequest.from_belief(mean, cov, 0.01 * plans, method="chain"), timeout=20.0)
                plans += 1
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=60) == 0
    finally:
        reap(process)
    text = log.read_text()
    failures = [row for row in text.splitlines() if "failed" in row]
    assert len(failures) == 2, text  # the error line, and the shutdown line saying so
    why = "File too large" if fault == "file size limit" else "the recording process stopped"
    assert why in failures[0] and "goes on without recording" in failures[0], failures
    assert f"recording {path}: failed" in failures[1]
    assert "Traceback" not in text and "foxglove" not in text  # no warning per message from the SDK
    assert f"{plans} plan replies" in text


def exited(pid: int) -> bool:
    """Gone, or a zombie its new parent has not reaped yet."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def test_a_killed_service_still_leaves_a_finished_file(tmp_path):
    """SIGKILL: the recording process sees the end of its pipe and finishes the file."""
    path = tmp_path / "killed.mcap"
    endpoint = loopback_endpoint()
    process = start(["serve", "planner", "--listen", endpoint, "--record", str(path)], "planner service")
    try:
        recorder = recording_process(process)
        mean, cov = sample_belief(3, seed=6)
        with PlannerClient("k", endpoint, connect_timeout=10.0) as client:
            for k in range(3):
                client.plan(PlanRequest.from_belief(mean, cov, 0.1 * k, method="chain"), timeout=20.0)
        process.kill()
        process.wait(timeout=30)
        assert wait_for(lambda: exited(recorder), 60.0, poll_s=0.05)
    finally:
        reap(process)
    rec = read_recording(path)  # the summary and the footer are there
    assert 0 < rec.counts["/k/scene"] <= 3 and rec.counts["/k/quad0/cmd"] == rec.counts["/k/scene"]


def test_workers_record_one_file_each(tmp_path):
    """``--workers 2``: each worker records the teams it serves into ``FILE_w<k>.mcap``; a worker
    killed leaves its file finished, and its restart records into ``FILE_w<k>_r1.mcap``."""
    import types

    from server.config import client_settings, open_session
    from server.sharding import live_instances, owner_of
    from tests.test_server_workers import statuses, views

    path = tmp_path / "w.mcap"
    endpoint = loopback_endpoint()
    log = tmp_path / "service.log"
    argv = [sys.executable, "-m", "occtrack", "serve", "planner", "--workers", "2", "--listen", endpoint]
    with open(log, "w") as err:
        process = subprocess.Popen([*argv, "--record", str(path)], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                                   stderr=err, text=True)  # fmt: skip
    teams = [f"t{k}" for k in range(6)]
    replies = {}
    try:
        line = read_line(process, 90.0) or ""
        assert "2 workers" in line, (line, log.read_text())
        zids = line.rsplit("zid ", 1)[1].split()  # in the order of the workers
        with open_session(client_settings(endpoint)) as session:
            assert wait_for(lambda: views(session, zids) == [sorted(zids)] * 2, 30.0, poll_s=0.1)
        mean, cov = sample_belief(3, seed=8)
        for team in teams:
            with PlannerClient(team, endpoint, connect_timeout=10.0) as client:
                requests = [PlanRequest.from_belief(mean, cov, 0.1 * k, method="chain") for k in range(2)]
                replies[team] = [client.plan(request, timeout=20.0) for request in requests]
        with open_session(client_settings(endpoint)) as session:  # worker 0 dies and is started again
            (pid,) = [s["pid"] for s in statuses(session, zids) if s["instance"] == zids[0]]
            recorder = recording_process(types.SimpleNamespace(pid=pid))
            os.kill(pid, signal.SIGKILL)
            assert wait_for(lambda: len(set(live_instances(session, "occtrack")) - set(zids)) == 1, 60.0, 0.1)
        assert wait_for(lambda: exited(recorder), 60.0, poll_s=0.05)  # it finished w_w0.mcap
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=60) == 0
    finally:
        reap(process)
    names = ["w_w0.mcap", "w_w0_r1.mcap", "w_w1.mcap"]
    assert sorted(p.name for p in tmp_path.glob("*.mcap")) == names, log.read_text()
    assert read_recording(tmp_path / "w_w0_r1.mcap").counts == {}  # the restarted worker served nothing
    for k, zid in enumerate(zids):
        rec = read_recording(tmp_path / f"w_w{k}.mcap")
        mine = [team for team in teams if owner_of(team, zids) == zid]
        assert {topic.split("/")[1] for topic in rec.schemas} == set(mine)
        for team in mine:
            got = [xyz(m.twist.linear) for _, m in rec.messages[f"/{team}/quad0/cmd"]]
            assert got == [reply.u[0].tolist() for reply in replies[team]]
