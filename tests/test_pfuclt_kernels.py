"""The numba kernels give what their numpy versions give (occtrack/pfuclt/kernels.py)."""

import numpy as np
import pytest

from occtrack.pfuclt import kernels
from occtrack.pfuclt.likelihood import landmark_terms, landmark_terms_numpy
from occtrack.pfuclt.motion import sample_odometry, sample_odometry_numpy
from occtrack.pfuclt.rearrange import greedy_swap, greedy_swap_numpy
from occtrack.pfuclt.robust import OutlierModel

pytestmark = pytest.mark.skipif(kernels.compiled() is None, reason="numba is not installed")


def test_greedy_swap_equals_numpy_ties_included():
    rng = np.random.default_rng(0)
    for M in (1, 2, 7, 250):
        ll = rng.normal(size=(M, M))
        np.testing.assert_array_equal(greedy_swap(ll), greedy_swap_numpy(ll))
        ties = np.round(ll)  # many equal values: ties go to the lowest position in both
        np.testing.assert_array_equal(greedy_swap(ties), greedy_swap_numpy(ties))
    flat = np.zeros((50, 50))
    np.testing.assert_array_equal(greedy_swap(flat), np.arange(50))


@pytest.mark.parametrize("robust", [True, False])
def test_landmark_terms_equal_numpy(robust):
    rng = np.random.default_rng(1)
    M, N, K = 120, 4, 9
    robots = rng.normal(size=(M, N, 3)) * [2.0, 2.0, 3.0]
    observer = rng.integers(0, N - 1, K)  # robot N-1 sees nothing: neutral
    lm, z = rng.normal(size=(K, 2)) * 3, rng.normal(size=(K, 2)) * 2
    cov = np.column_stack([rng.uniform(0.01, 0.1, K), rng.uniform(0.01, 0.1, K), rng.uniform(-0.005, 0.005, K)])
    cut = OutlierModel().landmark_cut(cov) if robust else None
    for got, want in zip(
        landmark_terms(robots, observer, lm, z, cov, cut),
        landmark_terms_numpy(robots, observer, lm, z, cov, cut),
        strict=True,
    ):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("model", ["variance", "linear-std"])
def test_odometry_sampler_equals_numpy_on_the_same_draws(model):
    poses = np.random.default_rng(2).normal(size=(200, 3, 3))
    d = np.array([[0.012, 0.001, 0.01], [-0.01, 0.0, -0.02], [0.0, 0.0, 0.05]])  # forward, backward, turn
    alphas = np.tile([0.02, 0.05, 0.3, 0.001], (3, 1))
    got = sample_odometry(poses, d, alphas, model, np.random.default_rng(3))
    want = sample_odometry_numpy(poses, d, alphas, model, np.random.default_rng(3))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
