"""``occtrack view``: a team's traffic becomes the recording's topics; live, through a real
planning service, a Foxglove WebSocket client decodes the scene."""

import threading

import numpy as np

from occtrack.recording import topics
from occtrack.recording.sink import LiveSettings, Sink
from server.client import PlannerClient
from server.config import ZenohSettings, open_session, service_settings
from server.estimator_schema import EstimateMessage
from server.planner_service import PlannerService, ServiceSettings
from server.schema import PlanReply, PlanRequest
from server.testing import loopback_endpoint, sample_belief
from server.view import TeamView, view
from tests.foxglove_ws import first_message
from tests.mcap_reading import entity, read_recording, xyz


def test_beliefs_and_replies_become_scenes_estimates_and_commands(tmp_path):
    mean, cov = sample_belief(3, seed=1)
    request = PlanRequest.from_belief(mean, cov, 0.5, method="chain")
    plan = np.zeros((2, 3, 3))
    plan[:, :, 0] = 0.4
    reply = PlanReply(0.5, plan[0], plan, "ok", 0, 0.2, float(np.trace(cov[9:11, 9:11])))
    estimate = EstimateMessage(
        1.0, 2, (1, 2), np.array([[0.0, 1.0, 0.1], [2.0, -1.0, 3.0]]), np.array([0.5, 0.5, 0.1]), np.eye(3) * 1e-3, True
    )
    path = tmp_path / "view.mcap"
    ticks = iter(range(1, 100))
    with Sink(metrics_schema=topics.TEAM_METRICS_SCHEMA) as sink:
        sink.start_recording(path)
        team = TeamView(sink, clock=lambda: next(ticks) * 10**9)
        team.on_belief(request.encode())
        team.on_reply(reply.encode())
        team.on_estimate(estimate.encode())
    rec = read_recording(path)
    assert rec.counts["/scene"] == 3 and rec.counts["/quad0/cmd"] == 1 and rec.counts["/robot2/estimate"] == 1
    first, second = rec.messages["/scene"][0][1], rec.messages["/scene"][1][1]
    assert "plan" not in {e.id for e in first.entities}  # the belief before its reply
    np.testing.assert_allclose([xyz(p) for p in entity(second, "plan").lines[1].points],
                               [mean[3:6], mean[3:6] + [0.04, 0, 0], mean[3:6] + [0.08, 0, 0]], atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(xyz(rec.messages["/quad2/cmd"][0][1].twist.linear), [0.4, 0.0, 0.0])
    np.testing.assert_allclose(xyz(rec.messages["/target/estimate"][0][1].pose.pose.position), [*mean[9:11], 0.0])
    assert "target" not in {e.id for e in first.entities}  # a service knows no truth
    metrics = [m for _, m in rec.messages["/metrics"]]
    assert metrics[1]["status"] == "ok" and metrics[1]["solve_ms"] == 0.2
    robot = rec.messages["/robot2/estimate"][0][1].pose.pose
    assert xyz(robot.position) == [2.0, -1.0, 0.0] and np.isclose(
        2 * np.arctan2(robot.orientation.z, robot.orientation.w), 3.0
    )


def test_live_view_of_a_running_team():
    """The README's hub set-up (three processes need a router): the service and the viewer in
    client mode, the team's client a peer, all connected to one router."""
    mean, cov = sample_belief(3, seed=2)
    endpoint = loopback_endpoint()
    router = open_session(ZenohSettings(mode="router", listen=(endpoint,)))
    service = PlannerService(service_settings(None, None, [endpoint], "client"), ServiceSettings())
    try:
        service.start()
        _live_view(endpoint, mean, cov)
    finally:
        service.close()
        router.close()


def _live_view(endpoint, mean, cov):
    viewer_settings = ZenohSettings(mode="client", listen=(), connect=(endpoint,), connect_wait_s=10.0)
    with Sink(LiveSettings(port=0)) as sink:
        stop, ready = threading.Event(), threading.Event()
        viewer = threading.Thread(
            target=view, args=(viewer_settings, "occtrack", "t1", sink, stop, lambda keys: ready.set()), daemon=True
        )
        viewer.start()
        try:
            assert ready.wait(30)
            with PlannerClient("t1", endpoint, connect_timeout=10.0) as client, client.stream() as stream:
                assert stream.wait_ready(10)

                def feed():  # beliefs until the test has its scene: the viewer subscribes at its own pace
                    for k in range(3000):
                        if stop.is_set():
                            return
                        stream.put(PlanRequest.from_belief(mean, cov, 0.1 * k, method="chain"))
                        stream.get(timeout=1.0)

                feeder = threading.Thread(target=feed, daemon=True)
                feeder.start()
                _, channel, _, scene = first_message(sink.port, topics.SCENE, timeout=60)
                stop.set()
                feeder.join(timeout=30)
        finally:
            stop.set()
            viewer.join(timeout=30)
        assert not viewer.is_alive()
    assert channel["schemaName"] == "foxglove.SceneUpdate"
    quads = {e.id: e for e in scene.entities if e.id.startswith("quad")}
    assert set(quads) == {"quad0", "quad1", "quad2"}
    np.testing.assert_allclose(xyz(quads["quad1"].cylinders[0].pose.position), mean[3:6], atol=1e-12)
