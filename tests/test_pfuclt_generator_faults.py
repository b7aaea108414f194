"""The generator's faults: each does what its option says, and nothing when off."""

import dataclasses

import numpy as np
import pytest

from occtrack.pfuclt.generator import GeneratorSettings, generate

BASE = GeneratorSettings(robots=3, duration=20.0, target_range=float("inf"), occlusions=False)


def _landmark_residuals(ds):
    """(K, 2) landmark observation minus the true robot-frame position, and the observer ids."""
    lo, tr = ds.landmark_obs, ds.truth_robots
    lm = ds.landmark_xy()
    key = {(round(t, 9), int(r)): i for i, (t, r) in enumerate(zip(tr["t"], tr["robot"], strict=True))}
    rows = [key[(round(t, 9), int(r))] for t, r in zip(lo["t"], lo["robot"], strict=True)]
    x, y, th = tr["x"][rows], tr["y"][rows], tr["theta"][rows]
    lx = np.array([lm[int(i)][0] for i in lo["landmark"]])
    ly = np.array([lm[int(i)][1] for i in lo["landmark"]])
    c, s = np.cos(th), np.sin(th)
    true = np.column_stack([c * (lx - x) + s * (ly - y), -s * (lx - x) + c * (ly - y)])
    return np.column_stack([lo["x"], lo["y"]]) - true, lo["robot"]


@pytest.fixture(scope="module")
def clean():
    return generate(BASE, np.random.default_rng(5))


def test_outliers_replace_the_stated_fraction(clean):
    ds = generate(dataclasses.replace(BASE, outlier_fraction=0.2), np.random.default_rng(5))
    res, _ = _landmark_residuals(ds)
    far = np.hypot(res[:, 0], res[:, 1]) > 0.5  # a true observation is 0.5 m off with p < 1e-8
    # An outlier uniform in the 3.5 m disc lands within 0.5 m of the truth with p <= 0.02.
    assert 0.2 * 0.98 - 0.02 < far.mean() < 0.2 + 0.02, far.mean()
    np.testing.assert_array_equal(ds.landmark_obs["var_x"], clean.landmark_obs["var_x"])  # stated: nominal
    np.testing.assert_array_equal(ds.truth_object["x"], clean.truth_object["x"])  # the same world
    assert np.hypot(*_landmark_residuals(clean)[0].T).max() < 0.5


def test_biased_teammate_has_unstated_offset_noise_and_odometry(clean):
    s = dataclasses.replace(BASE, biased_robot=2, biased_noise=0.3, biased_offset=(0.2, -0.1), biased_odometry_scale=3)
    ds = generate(s, np.random.default_rng(5))
    res, robot = _landmark_residuals(ds)
    mine, others = res[robot == 2], res[robot != 2]
    np.testing.assert_allclose(mine.mean(axis=0), [0.2, -0.1], atol=0.02)
    nominal = np.sqrt(ds.landmark_obs["var_x"][ds.landmark_obs["robot"] == 2].mean())
    assert mine[:, 0].std() == pytest.approx(np.hypot(0.3, nominal), rel=0.1)
    assert np.abs(others.mean(axis=0)).max() < 0.01 and others.std() < 0.15
    assert ds.meta.odometry_noise == clean.meta.odometry_noise  # not stated
    np.testing.assert_array_equal(ds.landmark_obs["var_x"], clean.landmark_obs["var_x"])

    def heading_noise(d, robot_id):
        """std of the odometry's dtheta minus the true heading change."""
        rows, truth = d.odometry["robot"] == robot_id, d.truth_robots["robot"] == robot_id
        true = np.diff(d.truth_robots["theta"][truth])
        return np.std((d.odometry["dtheta"][rows] - true + np.pi) % (2 * np.pi) - np.pi)

    # The same draws (the faults' own stream leaves the main one alone), scaled by 3.
    assert heading_noise(ds, 2) == pytest.approx(3 * heading_noise(clean, 2), rel=1e-6)
    assert heading_noise(ds, 1) == pytest.approx(heading_noise(clean, 1), rel=1e-9)


def test_paper_stated_variances(clean):
    ds = generate(dataclasses.replace(BASE, stated_noise="paper"), np.random.default_rng(5))
    assert set(ds.landmark_obs["var_x"]) == {0.64} and set(ds.object_obs["var_z"]) == {0.25}
    np.testing.assert_array_equal(ds.landmark_obs["x"], clean.landmark_obs["x"])  # the noise drawn is the same


def test_ball_kicked_into_the_air_flies_fast():
    lifted = generate(dataclasses.replace(BASE, kick_rate=1.0), np.random.default_rng(6))
    kicked = generate(
        dataclasses.replace(BASE, kick_rate=1.0, kick_horizontal_speed=(4.0, 6.0)), np.random.default_rng(6)
    )

    def top_speed(ds):
        tt = ds.truth_object
        return np.max(np.hypot(np.diff(tt["x"]), np.diff(tt["y"])) / np.diff(tt["t"]))

    assert top_speed(lifted) < 1.5 and top_speed(kicked) > 3.5
    assert kicked.truth_object["z"].max() > 0.3


def test_faults_off_give_the_same_dataset(clean):
    again = generate(
        dataclasses.replace(BASE, biased_noise=1.0, kick_horizontal_speed=(0.0, 0.0)), np.random.default_rng(5)
    )
    np.testing.assert_array_equal(again.object_obs["x"], clean.object_obs["x"])


@pytest.mark.parametrize(
    "change, message",
    [
        ({"outlier_fraction": 1.5}, "outlier fraction"),
        ({"biased_robot": 4}, "biased robot 4"),
        ({"kick_horizontal_speed": (3.0, 1.0)}, "kick horizontal speed"),
        ({"stated_noise": "exact"}, "stated noise"),
    ],
)
def test_bad_fault_settings(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(BASE, **change)
