"""Feeding a dataset to an estimator, time stamp by time stamp, and writing the estimates.

Every distinct ``t`` of odometry.csv, landmark_obs.csv and target_obs.csv is one filter
iteration; whatever rows carry that ``t`` are what "arrived" for it. ``--drop-comm`` and
``--drop-vision`` remove rows before the run (paper Section VI-B): a communication failure
removes all of a teammate's rows in the interval, a vision failure only its observations.
"""

from __future__ import annotations

import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from occtrack.errors import InputError
from occtrack.pfuclt.dataset import Dataset
from occtrack.pfuclt.filter import PFUCLT, FilterSettings, StepInput

#: Particle-filter methods built by :func:`make_settings`.
PF_METHODS = ("pfuclt", "naive")
#: Every method of ``estimate --method`` (the baselines live in :mod:`occtrack.pfuclt.baselines`).
METHODS = ("pfuclt", "naive", "independent", "ekf", "mmgo")
_NUM = r"(?:\d+(?:\.\d*)?|\.\d+)"
_DROP = re.compile(rf"^\s*(-?\d+)\s*:\s*({_NUM})\s*-\s*({_NUM}|end|inf)\s*$")


@dataclass(frozen=True)
class Drop:
    """Data of ``robot`` removed for ``t0 <= t <= t1`` s: all of it (comm) or observations (vision)."""

    kind: str
    robot: int
    t0: float
    t1: float

    @staticmethod
    def parse(kind: str, text: str) -> "Drop":
        """Parse ``ROBOT:T0-T1`` (T1 may be ``end``)."""
        m = _DROP.match(text)
        if not m:
            raise InputError(f"--drop-{kind} {text!r}: expected ROBOT:T0-T1, e.g. 2:80-120 or 2:80-end")
        t1 = float("inf") if m.group(3) in ("end", "inf") else float(m.group(3))
        t0 = float(m.group(2))
        if not t0 <= t1:
            raise InputError(f"--drop-{kind} {text!r}: T0 must not exceed T1")
        return Drop(kind, int(m.group(1)), t0, t1)


def apply_drops(ds: Dataset, drops: list[Drop]) -> Dataset:
    """The dataset as received by the running robot under the given failures."""
    if not drops:
        return ds

    def keep(table, kinds):
        mask = np.ones(len(table), dtype=bool)
        for d in drops:
            if d.kind in kinds:
                mask &= ~((table["robot"] == d.robot) & (table["t"] >= d.t0) & (table["t"] <= d.t1))
        return table.select(mask)

    return Dataset(ds.meta, ds.landmarks, keep(ds.odometry, ("comm",)), keep(ds.landmark_obs, ("comm", "vision")),
                   keep(ds.target_obs, ("comm", "vision")), ds.truth_robots, ds.truth_target)


def step_times(ds: Dataset) -> np.ndarray:
    """All distinct time stamps carrying odometry or observations, ascending."""
    return np.unique(np.concatenate([ds.odometry["t"], ds.landmark_obs["t"], ds.target_obs["t"]]))


def iterate_steps(ds: Dataset, times: np.ndarray | None = None) -> Iterator[StepInput]:
    """One :class:`StepInput` per time stamp, robots as indices into ``meta.robots``."""
    if times is None:
        times = step_times(ds)
    ids = np.asarray(ds.meta.robots)
    order = np.argsort(ids)

    def index(robot):
        return order[np.searchsorted(ids[order], robot)]

    def bounds(t):
        return np.searchsorted(t, times, "left"), np.searchsorted(t, times, "right")

    od, lo, to = ds.odometry, ds.landmark_obs, ds.target_obs
    od_n, od_d = index(od["robot"]), np.column_stack([od["dx"], od["dy"], od["dtheta"]])
    lo_n, lo_id = index(lo["robot"]), lo["landmark"]
    lo_z, lo_c = np.column_stack([lo["x"], lo["y"]]), np.column_stack([lo["var_x"], lo["var_y"], lo["cov_xy"]])
    to_n = index(to["robot"])
    to_z, to_v = np.column_stack([to["x"], to["y"], to["z"]]), np.column_stack([to["var_x"], to["var_y"], to["var_z"]])
    (oa, ob), (la, lb), (ta, tb) = bounds(od["t"]), bounds(lo["t"]), bounds(to["t"])
    for i, t in enumerate(times):
        yield StepInput(
            t=float(t),
            odometry=list(zip(od_n[oa[i]:ob[i]].tolist(), od_d[oa[i]:ob[i]])),
            lm_robot=lo_n[la[i]:lb[i]], lm_id=lo_id[la[i]:lb[i]], lm_z=lo_z[la[i]:lb[i]], lm_cov=lo_c[la[i]:lb[i]],
            tg_robot=to_n[ta[i]:tb[i]], tg_z=to_z[ta[i]:tb[i]], tg_var=to_v[ta[i]:tb[i]],
        )


@dataclass
class RunResult:
    """Estimates of one run: one entry per iteration."""

    robot_ids: tuple[int, ...]
    t: np.ndarray
    robots: np.ndarray
    """(T, N, 3)."""
    target: np.ndarray
    """(T, 3)."""
    updated: np.ndarray
    """(T,) bool: the iteration processed observations."""
    seconds: np.ndarray
    """(T,) wall time of each ``step`` call, s."""
    info: dict = field(default_factory=dict)


def make_settings(method: str, particles: int, **options) -> FilterSettings:
    """Particle-filter settings for ``pfuclt``, ``naive`` and ``independent`` (one PF per robot)."""
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    return FilterSettings(particles=particles, rearrange=(method == "pfuclt"), **options)


def run_stepper(ds: Dataset, estimator, *, progress: bool = False, desc: str = "estimate") -> RunResult:
    """Feed every time stamp of ``ds`` to ``estimator.step`` (a :class:`StepInput` -> StepResult)."""
    times = step_times(ds)
    T, N = len(times), len(ds.meta.robots)
    robots, target = np.empty((T, N, 3)), np.empty((T, 3))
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
            robots[i], target[i], updated[i] = res.robots, res.target, res.updated
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return RunResult(tuple(ds.meta.robots), times, robots, target, updated, seconds)


def start_time(ds: Dataset) -> float:
    times = step_times(ds)
    return min(0.0, float(times[0]) if len(times) else 0.0)


def run_filter(ds: Dataset, settings: FilterSettings, seed: int, *, progress: bool = False) -> RunResult:
    """Run one PF-UCLT (or naive) instance over a dataset (already filtered by :func:`apply_drops`)."""
    rng = np.random.default_rng(seed)
    est = PFUCLT(ds.meta, ds.landmark_xy(), settings, rng, t0=start_time(ds))
    return run_stepper(ds, est, progress=progress)


def run_method(ds: Dataset, method: str, seed: int, *, particles: int = 250, progress: bool = False,
               filter_options: dict | None = None, fusion: str = "average", ekf_options: dict | None = None,
               mmgo_options: dict | None = None) -> RunResult:
    """Run any method of :data:`METHODS` on the received dataset ``ds``; one entry per time stamp.

    ``filter_options`` go to :class:`FilterSettings` (PF methods), ``ekf_options`` to
    :class:`~occtrack.pfuclt.baselines.ekf.EKFSettings`, ``mmgo_options`` to
    :class:`~occtrack.pfuclt.baselines.mmgo.MMGOSettings`. For ``independent`` the returned
    target is fused with ``fusion``; ``result.info`` carries what the other fusions need.
    """
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if method in PF_METHODS:
        return run_filter(ds, make_settings(method, particles, **(filter_options or {})), seed, progress=progress)
    if method == "independent":
        from occtrack.pfuclt.baselines.independent import run_independent

        return run_independent(ds, make_settings("naive", particles, **(filter_options or {})), seed, fusion,
                               progress=progress)
    if method == "ekf":
        from occtrack.pfuclt.baselines.ekf import EKFSettings, JointEKF

        est = JointEKF(ds.meta, ds.landmark_xy(), EKFSettings(**(ekf_options or {})), t0=start_time(ds))
        return run_stepper(ds, est, progress=progress, desc="ekf")
    from occtrack.pfuclt.baselines.mmgo import MMGOSettings, run_mmgo

    return run_mmgo(ds, MMGOSettings(**(mmgo_options or {})), progress=progress)


def write_estimates(result: RunResult, out: Path) -> None:
    """``est_robots.csv`` (t,robot,x,y,theta; one row per robot per iteration) and ``est_target.csv``."""
    out.mkdir(parents=True, exist_ok=True)
    T, N = len(result.t), len(result.robot_ids)
    rows = np.column_stack([np.repeat(result.t, N), np.tile(result.robot_ids, T), result.robots.reshape(T * N, 3)])
    with open(out / "est_robots.csv", "w", encoding="utf-8", newline="\n") as fh:
        fh.write("t,robot,x,y,theta\n")
        np.savetxt(fh, rows, fmt=["%.10g", "%d", "%.10g", "%.10g", "%.10g"], delimiter=",")
    with open(out / "est_target.csv", "w", encoding="utf-8", newline="\n") as fh:
        fh.write("t,x,y,z\n")
        np.savetxt(fh, np.column_stack([result.t, result.target]), fmt="%.10g", delimiter=",")
