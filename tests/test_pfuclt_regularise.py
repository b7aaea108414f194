"""Liu-West shrinkage of the object sub-particles (ObjectTrack.regularise): the bandwidth in
closed form, the cloud's moments kept, and, on team data of the independent writer
(tests/team_writer.py: a ball rolling with a small stated acceleration, no kicks), an object
estimate within twice the joint EKF's error, and better than without it."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from occtrack.pfuclt.dataset import read_dataset
from occtrack.pfuclt.metrics import summarize
from occtrack.pfuclt.object_track import ObjectTrack, silverman_shrinkage
from occtrack.pfuclt.runner import run_method
from occtrack.pfuclt.settings import FilterSettings

sys.path.insert(0, str(Path(__file__).resolve().parent))
from team_writer import TeamSpec, write_team_dataset  # noqa: E402


def test_silverman_shrinkage_closed_form():
    h = (4.0 / (250 * 8)) ** 0.1  # d = 6
    assert silverman_shrinkage(250, 6) == pytest.approx(math.sqrt(1 - h * h), rel=1e-12)
    assert silverman_shrinkage(250, 6) == pytest.approx(0.8435, abs=1e-4)
    assert silverman_shrinkage(250, 3) == pytest.approx(math.sqrt(1 - (4.0 / 1250) ** (2 / 7)), rel=1e-12)
    assert silverman_shrinkage(10**6, 6) > silverman_shrinkage(250, 6)  # more particles, less smoothing


class _Meta:
    initial_object = [0.0, 0.0, 0.1]
    initial_object_std = [0.5, 0.5, 0.1]
    object_accel_std = 0.3
    object_vertical_accel_std = 0.1
    field = [-5.0, 5.0, -4.0, 4.0]


def _track(particles, **settings):
    return ObjectTrack(_Meta(), FilterSettings(particles=particles, **settings), np.random.default_rng(3), 0.0)


def test_regularise_keeps_mean_and_covariance_and_spreads_the_copies():
    M = 40_000
    track = _track(M)
    rng = np.random.default_rng(4)
    cov = np.diag([0.04, 0.01, 0.0025, 0.25, 0.09, 0.01])
    cov[0, 3] = cov[3, 0] = 0.05  # position-velocity correlation
    cloud = rng.multivariate_normal(np.array([1.0, -2.0, 0.1, 0.5, 0.0, 0.0]), cov, size=M)
    rows = rng.integers(M // 20, size=M)  # resampling that kept 2000 distinct rows, each about 20 times
    track.position, track.velocity = cloud[rows, :3].copy(), cloud[rows, 3:].copy()
    before = np.hstack([track.position, track.velocity])
    track.regularise(rows)
    after = np.hstack([track.position, track.velocity])
    assert len(np.unique(before[:, 0])) <= M // 20 and len(np.unique(after[:, 0])) == M
    se = np.sqrt(np.diag(np.cov(before, rowvar=False)) / M)
    np.testing.assert_array_less(np.abs(after.mean(axis=0) - before.mean(axis=0)), 5 * se)
    np.testing.assert_allclose(np.cov(after, rowvar=False), np.cov(before, rowvar=False), rtol=0.05, atol=2e-3)


def test_no_copies_or_shrinkage_one_leaves_the_cloud_alone():
    track = _track(200)
    before = track.position.copy(), track.velocity.copy()
    track.regularise(np.arange(200)[::-1])  # a permutation: nothing was copied
    np.testing.assert_array_equal(track.position, before[0])
    off = _track(200, object_shrinkage=1.0)
    kept = off.position.copy()
    off.regularise(np.zeros(200, dtype=int))
    np.testing.assert_array_equal(off.position, kept)


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5])
def test_object_shrinkage_outside_0_1_is_refused(bad):
    with pytest.raises(ValueError, match="object_shrinkage"):
        FilterSettings(object_shrinkage=bad)


def test_cli_names_the_option_on_a_bad_value(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "occtrack", "estimate", str(tmp_path), "--object-shrinkage", "0"],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 2 and "--object-shrinkage" in run.stderr and "Traceback" not in run.stderr


def _object_error(ds, method, seed, **options):
    return summarize(ds, run_method(ds, method, seed, filter_options=options))["target_error_median_m"]


@pytest.mark.parametrize("data_seed", [5, 6])
def test_a_slowly_accelerating_ball_is_tracked_within_twice_the_joint_ekf_error(tmp_path, data_seed):
    spec = TeamSpec(robots=3, duration=20.0, seed=data_seed, accel_std=0.3, kick_rate=0.0)
    ds = read_dataset(write_team_dataset(spec, tmp_path / "team"))
    ekf = _object_error(ds, "ekf", 0)
    regularised = np.median([_object_error(ds, "pfuclt", seed) for seed in (0, 1, 2)])
    plain = np.median([_object_error(ds, "pfuclt", seed, object_shrinkage=1.0) for seed in (0, 1, 2)])
    # Measured on data seeds 5-9 (filter seeds 0-2): regularised 1.0-1.6x the EKF, plain 1.9-3.4x.
    assert regularised <= 2.0 * ekf, (regularised, ekf)
    assert regularised < plain, (regularised, plain)
