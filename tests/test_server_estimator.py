"""The estimation service: a generated dataset streamed through one publisher per robot gives
the in-process ``occtrack estimate`` result (same seed), also with a lost teammate."""

import contextlib

import numpy as np
import pytest

from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.runner import Drop, apply_drops, run_method, step_times
from server.config import service_settings
from server.estimator_client import EstimatorClient, RobotPublisher, play_dataset
from server.estimator_schema import decode_robot_message
from server.estimator_service import EstimatorService, EstimatorSettings
from server.schema import SchemaError
from server.testing import loopback_endpoint

PARTICLES = 100


@pytest.fixture(scope="module")
def dataset():
    return generate(GeneratorSettings(robots=3, duration=1.5, landmarks=6), np.random.default_rng(4))


@contextlib.contextmanager
def estimator(ds, robot, seed=0, latency_s=5.0):
    endpoint = loopback_endpoint()
    settings = EstimatorSettings(
        team="est", robot=robot, particles=PARTICLES, seed=seed, latency_s=latency_s, catch_up_s=None
    )
    with EstimatorService(service_settings(None, [endpoint]), settings, ds.meta, ds.landmark_xy()) as service:
        yield service, endpoint


def stream_and_collect(ds, received, robot, endpoint, robots):
    with contextlib.ExitStack() as stack:
        client = stack.enter_context(EstimatorClient("est", robot, endpoint))
        pubs = {r: stack.enter_context(RobotPublisher("est", r, endpoint)) for r in robots}
        assert all(p.wait_ready(5.0) for p in pubs.values())
        play_dataset(received, pubs)
        estimates = []
        expected = len(step_times(received))
        while len(estimates) < expected:
            estimate = client.get(timeout=10.0)
            assert estimate is not None, f"{len(estimates)} of {expected} estimates; errors {list(client.errors)}"
            estimates.append(estimate)
        assert not client.errors
        return estimates


def check_same(estimates, result, robot):
    assert [e.t for e in estimates] == result.t.tolist()
    # Same seed, same rows in the same order, doubles carried exactly by JSON: the particle
    # filter draws the same numbers, so the runs agree to rounding (1e-9 m allows for BLAS).
    np.testing.assert_allclose(np.array([e.poses for e in estimates]), result.robots, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array([e.target for e in estimates]), result.object_position, rtol=0, atol=1e-9)
    assert [e.updated for e in estimates] == result.updated.tolist()
    last = estimates[-1]
    assert last.robot == robot and np.allclose(last.pose, result.robots[-1][list(last.robot_ids).index(robot)])
    assert np.all(np.linalg.eigvalsh(last.target_cov) >= -1e-12)


def test_streamed_dataset_matches_in_process_estimate(dataset):
    expected = run_method(dataset, "pfuclt", seed=5, particles=PARTICLES)
    with estimator(dataset, robot=1, seed=5) as (service, endpoint):
        estimates = stream_and_collect(dataset, dataset, 1, endpoint, dataset.meta.robots)
        assert service.stats.late == 0 and not service.stats.errors, service.stats
    check_same(estimates, expected, 1)


def test_lost_teammate_is_missing_messages(dataset):
    received = apply_drops(dataset, [Drop("comm", 3, 0.5, 1.0)])
    expected = run_method(received, "pfuclt", seed=2, particles=PARTICLES)
    with estimator(dataset, robot=2, seed=2) as (service, endpoint):
        estimates = stream_and_collect(dataset, received, 2, endpoint, dataset.meta.robots)
    check_same(estimates, expected, 2)
    assert estimates[-1].heard[2] == pytest.approx(dataset.odometry["t"][-1], abs=1e-6)  # robot 3 came back


def test_bad_robot_messages_are_refused(dataset):
    with pytest.raises(SchemaError) as info:
        decode_robot_message(
            "target",
            b'{"version": 1, "t": 0.1, "robot": 1, "x": 0, "y": 0, "z": 0, "var_x": 0, "var_y": 1, "var_z": 1}',
        )
    assert info.value.code == "out_of_range"
    with estimator(dataset, robot=1) as (service, endpoint):
        with EstimatorClient("est", 1, endpoint) as client, RobotPublisher("est", 9, endpoint) as stranger:
            assert stranger.wait_ready(5.0)
            stranger.odom(0.1, 0.01, 0.0, 0.0)  # robot 9 is not in the team
            deadline = 100
            while not client.errors and deadline:
                client.get(timeout=0.05)
                deadline -= 1
            assert client.errors and client.errors[0][0] == "out_of_range"
            assert client.alive(1)
        assert service.stats.iterations == 0
