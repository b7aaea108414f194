"""``serve estimator --state PATH``: an estimator that restarts mid-stream, alone (no other
instance to start from), resumes from its stored particle set, estimates live within 2 s and
stays within 2x of the uninterrupted in-process run's robot error."""

import threading
import time

import numpy as np

from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.metrics import robot_errors
from occtrack.pfuclt.runner import run_method
from server.estimator_client import EstimatorClient, RobotPublisher, play_dataset
from server.estimator_service import EstimatorService, EstimatorSettings
from server.testing import hub_client, running_router, wait_for

PARTICLES = 100
RESTART_AT = 4.0  # data s (streamed in real time)


def mean_error(ds, t, poses, t_from):
    keep = t >= t_from
    return float(np.mean(np.concatenate(list(robot_errors(ds, t[keep], poses[keep]).values()))))


def test_a_lone_estimator_resumes_from_its_stored_particles(tmp_path):
    ds = generate(GeneratorSettings(robots=3, duration=22.0, landmarks=16), np.random.default_rng(11))
    # The uninterrupted run, in process; it also loads the compiled kernels (numba's cache, seconds
    # on a loaded machine), which the service would otherwise do in its first iteration.
    reference = run_method(ds, "pfuclt", seed=3, particles=PARTICLES)
    settings = EstimatorSettings(
        team="st", robot=1, particles=PARTICLES, seed=3, latency_s=0.5, state_path=tmp_path / "est.db"
    )
    with running_router() as hub:
        first = EstimatorService(hub_client(hub), settings, ds.meta, ds.landmark_xy()).start()
        second = None
        try:
            with EstimatorClient("st", 1, hub_client(hub)) as client:
                pubs = {r: RobotPublisher("st", r, hub_client(hub)) for r in ds.meta.robots}
                try:
                    assert all(p.wait_ready(10.0) for p in pubs.values())
                    start = time.monotonic()
                    player = threading.Thread(target=play_dataset, args=(ds, pubs, 1.0), daemon=True)
                    player.start()
                    assert wait_for(lambda: time.monotonic() - start >= RESTART_AT, timeout=60.0)
                    first.close()  # stops (and writes its state) mid-stream ...
                    while client.get(timeout=0.2) is not None:
                        pass
                    restarted = time.monotonic()
                    second = EstimatorService(hub_client(hub), settings, ds.meta, ds.landmark_xy()).start()
                    arrivals = []
                    while player.is_alive() or not arrivals or arrivals[-1][1].t < ds.odometry["t"][-1]:
                        estimate = client.get(timeout=5.0)
                        assert estimate is not None, f"no estimate after {len(arrivals)}"
                        arrivals.append((time.monotonic(), estimate))
                    player.join(60.0)
                finally:
                    for p in pubs.values():
                        p.close()
        finally:
            first.close()
            if second is not None:
                second.close()
    assert second.stats.resumed_at is not None and second.stats.resumed_at > 1.0  # ... and resumes there
    assert second.stats.joined_from is None and not second.stats.errors
    live = [w - restarted for w, e in arrivals if (w - start) - e.t < 0.5]
    assert live and live[0] < 2.0, live[:3]
    t_settled = (restarted - start) + 10.0
    mine = mean_error(ds, np.array([e.t for _, e in arrivals]), np.array([e.poses for _, e in arrivals]), t_settled)
    ref = mean_error(ds, reference.t, reference.robots, t_settled)
    assert mine <= 2 * ref, (mine, ref)
