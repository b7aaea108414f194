"""PF-UCLT behaviour: one robot without object is MCL and converges; missing data is handled."""

import dataclasses

import numpy as np
import pytest

from occtrack.pfuclt import filter as flt
from occtrack.pfuclt.dataset import DatasetMeta, Table
from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.metrics import robot_errors
from occtrack.pfuclt.runner import Drop, apply_drops, make_settings, run_filter


def _empty(name):
    from occtrack.pfuclt.dataset import SCHEMAS

    return Table.from_columns(name, **{c: [] for c, _ in SCHEMAS[name]})


@pytest.fixture(scope="module")
def one_robot():
    ds = generate(GeneratorSettings(robots=1, duration=40.0, landmark_range=4.0), np.random.default_rng(21))
    # No object: PF-UCLT reduces to Monte Carlo localisation. Start from a wrong, wide prior.
    truth0 = np.array(ds.meta.initial_poses[1])
    meta = dataclasses.replace(
        ds.meta, initial_poses={1: tuple(truth0 + [0.4, -0.3, 0.2])}, initial_pose_std=(0.5, 0.5, 0.3)
    )
    return dataclasses.replace(ds, meta=meta, object_obs=_empty("target_obs.csv"))


def test_one_robot_no_object_is_mcl_and_converges(one_robot):
    res = run_filter(one_robot, make_settings("pfuclt", 250), seed=3)
    err = robot_errors(one_robot, res.t, res.robots)[1]
    assert err[0] > 0.2  # it starts wrong ...
    late = err[len(err) // 2 :]
    assert np.median(late) < 0.08  # ... and localises on the landmarks
    assert np.max(late) < 0.3
    # Without landmarks (odometry only) the same filter keeps its initial error.
    blind = dataclasses.replace(one_robot, landmark_obs=_empty("landmark_obs.csv"))
    res_blind = run_filter(blind, make_settings("pfuclt", 250), seed=3)
    err_blind = robot_errors(blind, res_blind.t, res_blind.robots)[1]
    assert np.median(err_blind[len(err_blind) // 2 :]) > 3 * np.median(late)


def _meta(n=3, accel=0.0):
    ids = tuple(range(1, n + 1))
    return DatasetMeta(
        robots=ids,
        field=(-6, 6, -4.5, 4.5),
        odometry_noise={r: (0.01, 0.01, 0.01, 0.01) for r in ids},
        initial_poses={r: (float(r), 0.0, 0.0) for r in ids},
        initial_pose_std=(0.05, 0.05, 0.02),
        initial_object=(0.0, 2.0, 0.2),
        initial_object_std=(0.05, 0.05, 0.05),
        object_accel_std=accel,
    )


def test_teammate_without_odometry_is_not_moved():
    pf = flt.PFUCLT(_meta(), {}, flt.FilterSettings(particles=50), np.random.default_rng(1))
    before = pf.robots.copy()
    res = pf.step(flt.StepInput(t=0.03, odometry=[(0, np.array([0.01, 0.0, 0.0]))]))
    assert not res.updated
    assert not np.array_equal(pf.robots[:, 0], before[:, 0])
    np.testing.assert_array_equal(pf.robots[:, 1:], before[:, 1:])


def test_nobody_sees_the_object_no_swap(monkeypatch):
    monkeypatch.setattr(flt, "resample", lambda w, rng, method: np.arange(len(w)))
    settings = flt.FilterSettings(particles=50, object_model="random-acceleration")
    pf = flt.PFUCLT(_meta(), {0: (3.0, 3.0)}, settings, np.random.default_rng(2))
    before = pf.object_particles.copy()
    res = pf.step(
        flt.StepInput(
            t=0.06,
            landmark_observer=np.array([1]),
            landmark_id=np.array([0]),
            landmark_z=np.array([[1.0, 3.0]]),
            landmark_cov=np.array([[0.01, 0.01, 0.0]]),
        )
    )
    assert res.updated
    np.testing.assert_array_equal(pf.object_particles, before)  # accel 0 and no object step: untouched


def _seen(t, z=(0.0, 2.5, 0.3)):
    return flt.StepInput(
        t=t, object_observer=np.array([0]), object_z=np.array([z]), object_var=np.array([[0.01, 0.01, 0.005]])
    )


@pytest.mark.parametrize("recovery", ["gaussian", "box"])
def test_object_recovers_when_seen_again(recovery):
    """After 2 s unseen, an observation far from the object sub-particles pulls them back.

    The box (+-1 m, the authors' code) puts only a few of its 100 sub-particles within the
    observation's 0.1 m noise, so its first estimate is coarser than the Gaussian redraw's.
    """
    settings = flt.FilterSettings(particles=200, recovery=recovery)
    pf = flt.PFUCLT(_meta(), {}, settings, np.random.default_rng(3))
    res = pf.step(_seen(2.0))  # robot 1 at (1, 0, 0) sees the object at (1, 2.5, 0.3)
    assert np.linalg.norm(res.object_position - [1.0, 2.5, 0.3]) < (0.3 if recovery == "gaussian" else 0.4)
    no_recovery = flt.PFUCLT(
        _meta(), {}, dataclasses.replace(settings, recovery_fraction=0.0), np.random.default_rng(3)
    )
    res = no_recovery.step(_seen(2.0))
    assert np.linalg.norm(res.object_position - [1.0, 2.5, 0.3]) > 0.8


def test_no_recovery_redraw_while_tracked(monkeypatch):
    calls = []
    pf = flt.PFUCLT(_meta(), {}, flt.FilterSettings(particles=50), np.random.default_rng(4))
    monkeypatch.setattr(pf, "_redraw_object", lambda inp: calls.append(inp.t))
    pf.step(_seen(0.1, (-1.0, 2.0, 0.2)))
    pf.step(_seen(0.2, (-1.0, 2.0, 0.2)))
    assert calls == []
    pf.step(_seen(1.5, (-1.0, 2.0, 0.2)))
    assert calls == [1.5]


def test_returning_teammate_is_spread():
    settings = flt.FilterSettings(particles=400)
    pf = flt.PFUCLT(_meta(), {}, settings, np.random.default_rng(5))
    pf.step(flt.StepInput(t=4.0, odometry=[(1, np.array([0.01, 0.0, 0.0]))]))
    spread = pf.robots[:, 1, :2].std(axis=0)
    assert np.all(spread > 1.0)  # 0.5 m/s x 4 s, clipped to the field
    assert np.all(pf.robots[:, 0, :2].std(axis=0) < 0.1)  # robot 0 was not heard from: unchanged


def test_drops_remove_the_right_rows():
    ds = generate(GeneratorSettings(robots=3, duration=4.0, target_range=float("inf")), np.random.default_rng(6))
    got = apply_drops(ds, [Drop.parse("comm", "2:1-2"), Drop.parse("vision", "3:3-end")])

    def rows(table, robot, t0, t1):
        return int(((table["robot"] == robot) & (table["t"] >= t0) & (table["t"] <= t1)).sum())

    assert rows(ds.odometry, 2, 1, 2) > 0 and rows(got.odometry, 2, 1, 2) == 0
    assert rows(got.landmark_obs, 2, 1, 2) == 0 and rows(got.object_obs, 2, 1, 2) == 0
    assert rows(got.odometry, 3, 3, 9) == rows(ds.odometry, 3, 3, 9) > 0  # vision loss keeps odometry
    assert rows(got.object_obs, 3, 3, 9) == 0 and rows(got.landmark_obs, 3, 3, 9) == 0
    assert len(got.odometry) == len(ds.odometry) - rows(ds.odometry, 2, 1, 2)


@pytest.mark.parametrize("text", ["2", "2:5", "a:1-2", "2:5-1"])
def test_bad_drop_specs(text):
    from occtrack.errors import InputError

    with pytest.raises(InputError, match="--drop-comm"):
        Drop.parse("comm", text)
