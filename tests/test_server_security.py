"""mTLS + access control on loopback with the example configs of server/configs/: an
unauthorised session can neither query plan nor publish on cmd. Zenoh fails silently, so
every check looks at peers, replies and received samples explicitly, with bounded waits."""

import time

import pytest

from server.certs import make_pki
from server.client import PlannerClient, ServiceTimeout
from server.config import open_session
from server.planner_service import PlannerService
from server.schema import PlanRequest
from server.testing import example_config, free_port, loopback_endpoint, sample_belief


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    return make_pki(tmp_path_factory.mktemp("pki") / "certs", ("robot", "intruder"), rogue=True)


def config(pki, name, port, cert="robot", wait=3.0, certs=None):
    return example_config(name, pki, port, cert, wait, folder=certs)


@pytest.fixture
def secured(pki):
    port = free_port()
    with PlannerService(config(pki, "tls_acl_service.json5", port, wait=0)) as service:
        yield service, port


def test_authorised_robot_plans_and_streams(pki, secured):
    service, port = secured
    mean, cov = sample_belief(3)
    with PlannerClient("team1", config(pki, "tls_client.json5", port)) as client, client.stream() as stream:
        assert client.session.info.routers_zid()  # connected over mTLS
        assert client.plan(PlanRequest.from_belief(mean, cov, 0.0, method="chain"), timeout=5.0).u.shape == (3, 3)
        assert stream.wait_ready(5.0)
        stream.put(PlanRequest.from_belief(mean, cov, 1.0, method="chain"))
        assert stream.get(timeout=5.0).t == 1.0
        assert client.alive()


def test_intruder_can_neither_plan_nor_publish_on_cmd(pki, secured):
    service, port = secured
    mean, cov = sample_belief(3)
    request = PlanRequest.from_belief(mean, cov, 0.0, method="chain")
    fake_cmd = (
        b'{"version": 1, "t": 99.0, "u": [[1, 1, 1]], "plan": [[[1, 1, 1]]], "status": "ok", '
        b'"iterations": 0, "solve_ms": 0, "target_cov_trace": 0}'
    )
    with PlannerClient("team1", config(pki, "tls_client.json5", port)) as robot, robot.stream(keep=100) as stream:
        assert stream.wait_ready(5.0)
        with PlannerClient("team1", config(pki, "tls_client.json5", port, cert="intruder")) as intruder:
            # The intruder's certificate is valid (same CA): it is connected, so what stops it is the ACL.
            assert intruder.session.info.routers_zid()
            with pytest.raises(ServiceTimeout):
                intruder.plan(request, timeout=1.0)
            replies = list(intruder.session.get("occtrack/team1/plan", payload=request.encode(), timeout=1.0))
            assert [r for r in replies if r.ok is not None] == []
            before = (service.stats.queries, service.stats.beliefs)
            for _ in range(5):
                intruder.session.put("occtrack/team1/cmd", fake_cmd)
                intruder.session.put("occtrack/team1/belief", request.encode())
            # An authorised robot may not put on cmd either (another session: a session's own
            # subscribers get its puts locally, without the router).
            with PlannerClient("team1", config(pki, "tls_client.json5", port)) as other_robot:
                other_robot.session.put("occtrack/team1/cmd", fake_cmd)
            # Control: a genuine cmd does reach the robot in the same window.
            stream.put(PlanRequest.from_belief(mean, cov, 2.0, method="chain"))
            received = []
            deadline = time.monotonic() + 1.5
            while time.monotonic() < deadline:
                reply = stream.get(timeout=0.1)
                if reply is not None:
                    received.append(reply.t)
            assert received == [2.0], received
            assert (service.stats.queries, service.stats.beliefs) == (before[0], before[1] + 1)


def test_untrusted_certificate_and_plain_tcp_cannot_connect(pki, secured):
    service, port = secured
    with pytest.raises(ConnectionError):  # a robot certificate from another CA: handshake fails
        open_session(config(pki, "tls_client.json5", port, wait=1.0, certs=pki / "rogue"))
    with pytest.raises(ConnectionError):  # no TLS at all: nothing listens on TCP
        PlannerClient("team1", loopback_endpoint(port), connect_timeout=1.0)
