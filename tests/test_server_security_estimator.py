"""mTLS + access control for the estimation keys, with server/configs/tls_acl_estimator_hub.json5
(a router hub) and tls_estimator_client.json5: each robot publishes on its own keys only, runs
its own estimator, and cannot forge a teammate's odometry or estimate; a station only watches;
another certificate of the same CA connects but can do nothing. Zenoh drops denied messages
silently, so each check compares what arrived with a genuine control sent in the same window."""

import contextlib
import time

import numpy as np
import pytest

from occtrack.pfuclt.generator import GeneratorSettings, generate
from server.certs import make_pki
from server.config import open_session
from server.estimator_client import EstimatorClient, RobotPublisher, play_dataset
from server.estimator_schema import EstimateMessage, RobotMessage
from server.estimator_service import EstimatorService, EstimatorSettings
from server.testing import example_config, free_port, wait_for

ROBOTS = (1, 2, 3)


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    return make_pki(tmp_path_factory.mktemp("pki") / "certs", (*(f"robot{r}" for r in ROBOTS), "station", "intruder"))


@pytest.fixture(scope="module")
def dataset():
    return generate(GeneratorSettings(robots=len(ROBOTS), duration=1.0, landmarks=6), np.random.default_rng(11))


def config(pki, name, port, cert="robot1", wait=3.0):
    return example_config(name, pki, port, cert, wait)


@contextlib.contextmanager
def team(pki, dataset):
    """The hub, robot 2's estimator (a client with robot2's certificate) and a station."""
    port = free_port()
    with contextlib.ExitStack() as stack:
        hub = open_session(config(pki, "tls_acl_estimator_hub.json5", port, wait=0))
        stack.callback(hub.close)
        settings = EstimatorSettings(team="sec", robot=2, particles=50, seed=3, latency_s=5.0)
        service = stack.enter_context(
            EstimatorService(
                config(pki, "tls_estimator_client.json5", port, "robot2"), settings, dataset.meta, dataset.landmark_xy()
            )
        )
        station = stack.enter_context(
            EstimatorClient("sec", None, config(pki, "tls_estimator_client.json5", port, "station"))
        )
        yield port, service, station


def test_team_estimates_over_mtls_and_the_station_watches(pki, dataset):
    with team(pki, dataset) as (port, service, station):
        with contextlib.ExitStack() as stack:
            pubs = {
                r: stack.enter_context(
                    RobotPublisher("sec", r, config(pki, "tls_estimator_client.json5", port, f"robot{r}"))
                )
                for r in ROBOTS
            }
            assert all(p.wait_ready(5.0) for p in pubs.values())
            play_dataset(dataset, pubs)
            assert wait_for(lambda: service.stats.iterations >= 3, 10.0), service.stats
        estimate = station.get(timeout=5.0)
        assert estimate is not None and estimate.robot == 2, list(station.errors)
        assert station.alive(2, timeout=2.0)
        assert not service.stats.errors, service.stats


def test_robot_cannot_forge_a_teammate_and_outsiders_can_do_nothing(pki, dataset):
    odom = RobotMessage("odom", 0.01, 3, np.array([0.01, 0.0, 0.0])).encode()
    fake_estimate = EstimateMessage(
        0.0, 2, ROBOTS, np.zeros((3, 3)), np.zeros(3), np.eye(3), True, heard=(0.0,) * 3
    ).encode()
    with team(pki, dataset) as (port, service, station):
        with contextlib.ExitStack() as stack:
            sessions = {
                name: stack.enter_context(
                    contextlib.closing(open_session(config(pki, "tls_estimator_client.json5", port, name)))
                )
                for name in ("robot1", "station", "intruder")
            }
            for session in sessions.values():
                assert session.info.routers_zid()  # connected: what stops them below is the ACL
            robot3 = stack.enter_context(
                RobotPublisher("sec", 3, config(pki, "tls_estimator_client.json5", port, "robot3"))
            )
            assert robot3.wait_ready(5.0)
            before = service.stats.messages
            for _ in range(5):
                for session in sessions.values():  # robot 3's odometry, from everyone but robot 3
                    session.put("sec/robot/3/odom", odom)  # (a key outside the prefix: never delivered)
                    session.put("occtrack/sec/robot/3/odom", odom, encoding="application/json")
                    session.put("occtrack/sec/robot/2/estimate", fake_estimate, encoding="application/json")
            robot3.put(RobotMessage("odom", 0.01, 3, np.array([0.01, 0.0, 0.0])))  # control: the genuine robot 3
            assert wait_for(lambda: service.stats.messages > before, 5.0), "robot 3's own odometry did not arrive"
            time.sleep(0.5)  # a window for anything the ACL let through
            assert service.stats.messages == before + 1, service.stats
            assert station.get(timeout=0.0) is None and not station.errors  # no forged estimate reached the station
            # The intruder cannot even watch: it gets no token of robot 2's estimator.
            replies = list(sessions["intruder"].liveliness().get("occtrack/sec/robot/2/alive/**", timeout=1.0))
            assert [r for r in replies if r.ok is not None] == []
            assert station.alive(2, timeout=2.0)
