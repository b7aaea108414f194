"""An estimator that joins a running stream or restarts mid-stream: it starts each robot's
stream at its next message, estimates live within 2 s and converges back to the accuracy of
an instance that ran all along. Plus the stream-order rules behind it (:mod:`server.stream_order`)."""

import threading
import time

import numpy as np

from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.metrics import robot_errors
from server.estimator_client import EstimatorClient, RobotPublisher, play_dataset
from server.estimator_service import EstimatorService, EstimatorSettings
from server.keys import RobotLeaf
from server.stream_order import StreamOrder, merge_rows
from server.testing import hub_client, running_router, wait_for

PARTICLES = 100
RATE = 1.0  # data s per wall s (real time)
RESTART_AT = 4.0  # data s at which the second instance is restarted
SETTLE = 10.0  # data s after the restart from which accuracy is compared


def test_a_stream_whose_first_message_was_overtaken_is_not_restarted():
    order = StreamOrder(gap_s=5.0)
    order.add(1, 0.03, now=0.0)  # landmarks at 0.03 overtook the odometry at 0.03 (seq 0)
    order.add(0, 0.03, now=0.0)
    order.add(2, 0.06, now=0.0)
    assert order.watermark == 0.06 and len(order) == 0
    fresh = StreamOrder(gap_s=5.0)
    fresh.add(2, 0.03, now=0.0)  # one of the first messages: the stream starts at 0 and waits
    assert fresh.watermark == -np.inf and len(fresh) == 1
    fresh.add(0, 0.03, now=0.0)
    fresh.add(3, 0.06, now=0.0)
    assert fresh.watermark == 0.03  # seq 1 still missing: 2 and 3 wait behind it
    fresh.add(1, 0.03, now=0.0)
    assert fresh.watermark == 0.06 and len(fresh) == 0


def test_stream_starts_at_the_first_message_and_skips_gaps():
    order = StreamOrder(gap_s=0.5, max_ahead=4)
    order.add(500, 10.0, now=0.0)  # joined mid-stream: no waiting for seq 0
    assert order.watermark == 10.0
    order.add(499, 9.9, now=0.0)  # overtaken straggler: data, not progress
    assert order.watermark == 10.0
    order.add(502, 10.2, now=0.1)  # 501 missing
    assert order.watermark == 10.0 and len(order) == 1
    order.add(501, 10.1, now=0.2)
    assert order.watermark == 10.2 and len(order) == 0
    order.add(504, 10.4, now=1.0)  # 503 lost for good
    order.expire(now=1.4)
    assert order.watermark == 10.2
    order.expire(now=1.5)  # open for gap_s: skipped
    assert order.watermark == 10.4 and order.skipped == 1
    for seq in range(506, 512):  # more than max_ahead behind a gap: bounded, skipped at once
        order.add(seq, seq / 10, now=2.0)
    assert len(order) == 0 and order.watermark == 51.1 and order.skipped == 2
    order.add(0, 0.05, now=3.0)  # the robot restarted its counter
    order.add(1, 0.1, now=3.0)
    assert order.watermark == 51.1  # progress never goes back
    assert len(order) == 0


def test_merged_iterations_keep_every_odometry_row_and_the_newest_observations():
    odom, lm, tg = RobotLeaf.ODOM, RobotLeaf.LANDMARKS, RobotLeaf.TARGET
    groups = [
        [(0, odom, "o0a"), (0, lm, "l0a"), (1, tg, "t1a")],
        [(0, odom, "o0b"), (1, odom, "o1b"), (1, tg, "t1b")],
        [(1, lm, "l1c")],
    ]
    rows, _ = merge_rows(groups)
    assert [m for *_, m in rows] == ["o0a", "l0a", "o0b", "o1b", "t1b", "l1c"]
    assert merge_rows(groups[:1])[0] == groups[0]


def _errors(ds, estimates, t_from):
    rows = [e for e in estimates if e.t >= t_from]
    t = np.array([e.t for e in rows])
    poses = np.array([e.poses for e in rows])
    return float(np.mean(np.concatenate(list(robot_errors(ds, t, poses).values()))))


def test_restarted_estimator_estimates_live_and_converges():
    ds = generate(GeneratorSettings(robots=3, duration=22.0, landmarks=16), np.random.default_rng(11))
    meta, landmarks = ds.meta, ds.landmark_xy()

    def settings(robot, seed):
        return EstimatorSettings(team="rj", robot=robot, particles=PARTICLES, seed=seed, latency_s=0.5)

    with running_router() as hub:
        reference = EstimatorService(hub_client(hub), settings(1, 3), meta, landmarks).start()
        second = EstimatorService(hub_client(hub), settings(2, 4), meta, landmarks).start()
        try:
            with (
                EstimatorClient("rj", 1, hub_client(hub)) as ref_client,
                EstimatorClient("rj", 2, hub_client(hub)) as new_client,
            ):
                pubs = {r: RobotPublisher("rj", r, hub_client(hub)) for r in meta.robots}
                try:
                    assert all(p.wait_ready(10.0) for p in pubs.values())
                    start = time.monotonic()
                    player = threading.Thread(target=play_dataset, args=(ds, pubs, RATE), daemon=True)
                    player.start()
                    assert wait_for(lambda: time.monotonic() - start >= RESTART_AT / RATE, timeout=60.0)
                    second.close()  # the instance goes away mid-stream ...
                    while new_client.get(timeout=0.2) is not None:
                        pass
                    restarted = time.monotonic()  # ... and comes back, joining the running stream
                    second = EstimatorService(hub_client(hub), settings(2, 4), meta, landmarks).start()
                    arrivals = []
                    while player.is_alive() or len(arrivals) == 0 or arrivals[-1][1].t < ds.odometry["t"][-1]:
                        estimate = new_client.get(timeout=5.0)
                        assert estimate is not None, f"no estimate after {len(arrivals)}"
                        arrivals.append((time.monotonic(), estimate))
                    player.join(60.0)
                finally:
                    for p in pubs.values():
                        p.close()
                references = []
                while (estimate := ref_client.get(timeout=1.0)) is not None:
                    references.append(estimate)
        finally:
            reference.close()
            second.close()
    # Live within 2 s: an estimate whose time is less than 0.5 wall s behind the stream.
    live = [w - restarted for w, e in arrivals if (w - start) * RATE - e.t < 0.5 * RATE]
    assert live and live[0] < 2.0, (live[:3], arrivals[0][0] - restarted, arrivals[0][1].t)
    assert not second.stats.errors and second.stats.refused == 0
    assert second.stats.joined_from == 1  # started from the running instance's estimate
    mine = [e for _, e in arrivals]
    t_settled = (restarted - start) * RATE + SETTLE
    ref_error, new_error = _errors(ds, references, t_settled), _errors(ds, mine, t_settled)
    assert new_error <= 2 * ref_error, (new_error, ref_error)
