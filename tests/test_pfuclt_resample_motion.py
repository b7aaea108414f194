"""Resampling is unbiased; motion models match their closed forms."""

import numpy as np
import pytest

from occtrack.pfuclt.motion import (
    VelocityRegressor,
    compose,
    decompose,
    noisy_increment,
    odometry_std,
    random_acceleration,
    sample_odometry,
)
from occtrack.pfuclt.resample import low_variance, multinomial, resample

WEIGHTS = np.array([0.31, 0.002, 0.15, 0.0, 0.2, 0.05, 0.188, 0.1])


@pytest.mark.parametrize("method", ["low-variance", "multinomial"])
def test_resampling_is_unbiased(method):
    """Mean copy counts over many draws match M w_i within 5 standard errors."""
    rng = np.random.default_rng(123)
    M, R = len(WEIGHTS), 4000
    counts = np.zeros((R, M))
    for r in range(R):
        counts[r] = np.bincount(resample(WEIGHTS, rng, method), minlength=M)
    expected = M * WEIGHTS
    if method == "multinomial":
        se = np.sqrt(M * WEIGHTS * (1 - WEIGHTS) / R)
    else:
        se = np.full(M, 0.5 / np.sqrt(R))  # counts take two adjacent values: variance <= 1/4
    assert np.all(np.abs(counts.mean(axis=0) - expected) <= 5 * se + 1e-12)
    assert counts[:, 3].max() == 0  # a zero-weight particle never survives


def test_low_variance_copies_floor_or_ceil():
    rng = np.random.default_rng(5)
    for _ in range(200):
        w = rng.dirichlet(np.ones(50) * 0.3)
        c = np.bincount(low_variance(w, rng), minlength=50)
        assert c.sum() == 50
        assert np.all(c >= np.floor(50 * w) - 1e-9) and np.all(c <= np.ceil(50 * w) + 1e-9)


def test_multinomial_is_not_systematic():
    # Multinomial can copy a particle more than ceil(M w) times; low-variance never does.
    rng = np.random.default_rng(6)
    w = np.full(10, 0.1)
    assert max(np.bincount(multinomial(w, rng), minlength=10).max() for _ in range(50)) > 1


def test_decompose_compose_round_trip():
    rng = np.random.default_rng(1)
    d = np.column_stack([rng.uniform(0.01, 0.2, 100), rng.uniform(-0.1, 0.1, 100), rng.uniform(-1, 1, 100)])
    np.testing.assert_allclose(compose(*decompose(d)), d, atol=1e-12)


def test_backward_steps_round_trip_with_a_negative_translation():
    rng = np.random.default_rng(7)
    d = np.column_stack([rng.uniform(-0.2, -0.01, 100), rng.uniform(-0.1, 0.1, 100), rng.uniform(-1, 1, 100)])
    rot1, trans, rot2 = decompose(d)
    assert np.all(trans < 0) and np.all(np.abs(rot1) <= np.pi / 2)
    np.testing.assert_allclose(compose(rot1, trans, rot2), d, atol=1e-12)
    # A step straight back is a negative translation, not a half turn and a half turn back.
    r1, tr, r2 = decompose(np.array([[-0.01, 0.0, 0.002]]))
    assert r1[0] == 0.0 and tr[0] == pytest.approx(-0.01) and r2[0] == pytest.approx(0.002)


@pytest.mark.parametrize("model", ["variance", "linear-std"])
def test_backward_step_has_the_noise_of_its_mirror_image(model):
    """Table 5.6's noise depends on the step's length and turns, not on its direction of travel."""
    a = np.array([0.015**2, 0.1**2, 0.5**2, 0.001**2]) if model == "variance" else np.array([0.015, 0.1, 0.5, 0.001])
    forward, backward = decompose(np.array([[0.012, 0.001, 0.003]])), decompose(np.array([[-0.012, -0.001, 0.003]]))
    np.testing.assert_allclose(odometry_std(*backward, a, model), odometry_std(*forward, a, model), rtol=1e-12)


def test_particle_spread_matches_the_real_drift_when_noise_exceeds_the_step():
    """Steps of 5 mm (turning 0.02 rad) with 10 mm translation noise: a third of the rows step back.

    Reference: the spread of dead reckoning over 300 independent noisy odometry records of the
    same true path (the real drift). The filter's sub-particles, predicted with the same alphas
    over one record, must spread about as much in heading. With atan2 of a backward step (rot1
    near pi, the earlier decomposition) they spread about 1.5 rad instead of 0.06. The position
    spread may be larger than the real one, by up to sqrt(1 + (10/5)^2) = 2.2: the noise is
    evaluated at the measured step length, whose mean square is the true one plus the noise's.
    """
    rng = np.random.default_rng(11)
    alphas = np.array([[0.1**2, 0.001**2, 2.0**2, 0.001**2]])  # trans std = 2 x 5 mm = 10 mm
    steps, true = 400, np.array([[0.005, 0.0, 0.02]])
    records = noisy_increment(np.repeat(true, steps, axis=0), alphas, "variance", rng, size=(300,))
    odometry = compose(records[..., 0], records[..., 1], records[..., 2])  # (300, steps, 3)
    assert 0.25 < np.mean(odometry[..., 0] < 0) < 0.45
    real = np.zeros((1, 300, 3))  # the 300 records as 300 "robots" of one noiseless particle
    particles = np.zeros((2000, 1, 3))
    for k in range(steps):
        real = sample_odometry(real, odometry[:, k], np.zeros((300, 4)), "variance", rng)
        particles = sample_odometry(particles, odometry[0, k][None], alphas, "variance", rng)
    ratio_heading = particles[:, 0, 2].std() / real[0, :, 2].std()
    ratio_position = np.sqrt(particles[:, 0, :2].var(axis=0).sum() / real[0, :, :2].var(axis=0).sum())
    assert 0.6 < ratio_heading < 1.6, ratio_heading
    assert 0.6 < ratio_position < 2.5, ratio_position


def test_in_place_rotation_is_all_rot2():
    rot1, trans, rot2 = decompose(np.array([[1e-5, -2e-5, 0.05]]))
    assert rot1[0] == 0.0 and rot2[0] == pytest.approx(0.05)


@pytest.mark.parametrize("model", ["variance", "linear-std"])
def test_odometry_noise_matches_closed_form(model):
    """Sample std of noisy (rot1, trans, rot2) equals Table 5.6 (or the authors' linear form)."""
    rng = np.random.default_rng(2)
    d = np.array([[0.1, 0.02, 0.3]])
    a = np.array([[0.05, 0.02, 0.1, 0.01]])
    rot1, trans, rot2 = decompose(d)
    draws = noisy_increment(d, a, model, rng, size=(40000,))[:, 0, :]
    if model == "variance":
        ref = np.sqrt(
            [
                a[0, 0] * rot1[0] ** 2 + a[0, 1] * trans[0] ** 2,
                a[0, 2] * trans[0] ** 2 + a[0, 3] * (rot1[0] ** 2 + rot2[0] ** 2),
                a[0, 0] * rot2[0] ** 2 + a[0, 1] * trans[0] ** 2,
            ]
        )
    else:
        ref = np.array(
            [
                a[0, 0] * abs(rot1[0]) + a[0, 1] * trans[0],
                a[0, 2] * trans[0] + a[0, 3] * abs(rot1[0] + rot2[0]),
                a[0, 0] * abs(rot2[0]) + a[0, 1] * trans[0],
            ]
        )
    np.testing.assert_allclose(np.column_stack(odometry_std(rot1, trans, rot2, a, model))[0], ref, rtol=1e-12)
    np.testing.assert_allclose(draws.mean(axis=0), [rot1[0], trans[0], rot2[0]], atol=4 * ref.max() / np.sqrt(40000))
    np.testing.assert_allclose(draws.std(axis=0), ref, rtol=0.03)


def test_sample_odometry_without_noise_is_dead_reckoning():
    rng = np.random.default_rng(3)
    poses = np.array([[[1.0, 2.0, np.pi / 2], [0.0, 0.0, 0.0]]])
    d = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, np.pi / 2]])
    out = sample_odometry(poses, d, np.zeros((2, 4)), "variance", rng)
    np.testing.assert_allclose(out[0, 0], [1.0, 2.1, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(out[0, 1], [0.0, 0.2, np.pi / 2], atol=1e-12)


def test_random_acceleration_spread():
    rng = np.random.default_rng(4)
    obj = np.zeros((50000, 3))
    out = random_acceleration(obj, 0.1, 20.0, rng, velocity=np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(out.std(axis=0), 0.5 * 20.0 * 0.01, rtol=0.02)
    np.testing.assert_allclose(out.mean(axis=0), [0.1, 0.0, 0.0], atol=0.003)


def test_velocity_regression_recovers_a_line_and_forgets_old_estimates():
    v = VelocityRegressor(window=5, max_age=0.5)
    for k in range(8):
        t = 0.1 * k
        v.add(t, np.array([1.0 + 2.0 * t, -t, 0.5]))
    np.testing.assert_allclose(v.velocity(0.75), [2.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(v.velocity(5.0), np.zeros(3))
