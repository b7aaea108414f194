"""Feeding a dataset to an estimator time stamp by time stamp, and what a run returns.

Every distinct ``t`` of odometry.csv, landmark_obs.csv and target_obs.csv is one iteration;
whatever rows carry that ``t`` are what "arrived" for it (Algorithm 1 lines 1-2). This module is
shared by :mod:`occtrack.pfuclt.runner` and the baselines, and imports neither.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from occtrack.pfuclt.dataset import Dataset
from occtrack.pfuclt.estimator import Estimator, StepInput, StepResult


def step_times(ds: Dataset) -> np.ndarray:
    """All distinct time stamps carrying odometry or observations, ascending, s."""
    return np.unique(np.concatenate([ds.odometry["t"], ds.landmark_obs["t"], ds.object_obs["t"]]))


def start_time(ds: Dataset) -> float:
    """Time of the prior (the estimators' ``t0``), s: 0, or the first time stamp if earlier."""
    times = step_times(ds)
    return min(0.0, float(times[0]) if len(times) else 0.0)


def iterate_steps(ds: Dataset, times: np.ndarray | None = None) -> Iterator[StepInput]:
    """One :class:`StepInput` per time stamp, the CSV robot ids turned into robot indices."""
    if times is None:
        times = step_times(ds)
    robot_ids = np.asarray(ds.meta.robots)
    order = np.argsort(robot_ids)

    def robot_index(robot_id):
        return order[np.searchsorted(robot_ids[order], robot_id)]

    def bounds(t):
        return np.searchsorted(t, times, "left"), np.searchsorted(t, times, "right")

    od, lo, oo = ds.odometry, ds.landmark_obs, ds.object_obs
    od_robot, od_d = robot_index(od["robot"]), np.column_stack([od["dx"], od["dy"], od["dtheta"]])
    lo_robot, lo_id = robot_index(lo["robot"]), lo["landmark"]
    lo_z, lo_c = np.column_stack([lo["x"], lo["y"]]), np.column_stack([lo["var_x"], lo["var_y"], lo["cov_xy"]])
    oo_robot = robot_index(oo["robot"])
    oo_z, oo_v = np.column_stack([oo["x"], oo["y"], oo["z"]]), np.column_stack([oo["var_x"], oo["var_y"], oo["var_z"]])
    (oa, ob), (la, lb), (ja, jb) = bounds(od["t"]), bounds(lo["t"]), bounds(oo["t"])
    for i, t in enumerate(times):
        yield StepInput(
            t=float(t),
            odometry=list(zip(od_robot[oa[i] : ob[i]].tolist(), od_d[oa[i] : ob[i]], strict=True)),
            landmark_observer=lo_robot[la[i] : lb[i]],
            landmark_id=lo_id[la[i] : lb[i]],
            landmark_z=lo_z[la[i] : lb[i]],
            landmark_cov=lo_c[la[i] : lb[i]],
            object_observer=oo_robot[ja[i] : jb[i]],
            object_z=oo_z[ja[i] : jb[i]],
            object_var=oo_v[ja[i] : jb[i]],
        )


@dataclass
class RunResult:
    """Estimates of one run: one entry per time stamp of :func:`step_times`."""

    robot_ids: tuple[int, ...]
    """The dataset's robot ids, in robot-index order (``meta.robots``)."""
    t: np.ndarray
    """(T,) time stamps, s."""
    robots: np.ndarray
    """(T, N, 3) estimated poses (x m, y m, theta rad), world frame."""
    object_position: np.ndarray
    """(T, 3) estimated object position (x, y, z), m, world frame."""
    updated: np.ndarray
    """(T,) bool: the iteration processed observations."""
    seconds: np.ndarray
    """(T,) wall time of each ``step`` call, s."""
    info: dict = field(default_factory=dict)
    """Method-specific extras (e.g. the ``independent`` filters' per-robot estimates); with
    ``"diagnostics"`` the estimator's ``summary_diagnostics()`` (summary.json's ``diagnostics``)."""


#: ``on_step(index, result, seconds, estimator)`` after each iteration (``estimator`` is ``None`` when a
#: batch method's result is replayed); it must only read, e.g. to record the run.
StepObserver = Callable[[int, StepResult, float, Estimator | None], None]


def run_stepper(
    ds: Dataset,
    estimator: Estimator,
    *,
    progress: bool = False,
    desc: str = "estimate",
    on_step: StepObserver | None = None,
) -> RunResult:
    """Feed every time stamp of ``ds`` to ``estimator.step`` and collect the estimates."""
    times = step_times(ds)
    T, N = len(times), len(ds.meta.robots)
    robots, object_position = np.empty((T, N, 3)), np.empty((T, 3))
    updated, seconds = np.zeros(T, dtype=bool), np.empty(T)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=T, file=sys.stderr, unit="it", desc=desc, mininterval=0.5)
    try:
        for i, inp in enumerate(iterate_steps(ds, times)):
            start = time.perf_counter()
            res = estimator.step(inp)
            seconds[i] = time.perf_counter() - start
            robots[i], object_position[i], updated[i] = res.robots, res.object_position, res.updated
            if on_step is not None:
                on_step(i, res, seconds[i], estimator)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    result = RunResult(tuple(ds.meta.robots), times, robots, object_position, updated, seconds)
    diagnostics = getattr(estimator, "summary_diagnostics", None)
    if diagnostics is not None:
        result.info["diagnostics"] = diagnostics()
    return result


def replay(result: RunResult, on_step: StepObserver) -> None:
    """Call ``on_step`` for every iteration of a finished run (batch methods), without an estimator."""
    for i, t in enumerate(result.t):
        res = StepResult(float(t), result.robots[i], result.object_position[i], bool(result.updated[i]))
        on_step(i, res, float(result.seconds[i]), None)
