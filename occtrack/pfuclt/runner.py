"""Running a named method over a dataset and writing its estimates (``occtrack estimate``).

:func:`run_method` is the one entry point: it builds the method from the registry
(:mod:`occtrack.pfuclt.methods`) and steps it over the dataset (:mod:`occtrack.pfuclt.stepping`);
``--drop-comm`` / ``--drop-vision`` are applied before, by :mod:`occtrack.pfuclt.drops`.

The names in ``__all__`` that are defined elsewhere are imported here for the importers outside
this package that take them from the runner (the estimator service and its tests).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from occtrack.pfuclt.choices import Fusion
from occtrack.pfuclt.dataset import Dataset
from occtrack.pfuclt.drops import Drop, apply_drops
from occtrack.pfuclt.filter import FilterSettings
from occtrack.pfuclt.methods import METHODS, PF_METHODS, MethodOptions, make_settings, particle_filter, registered
from occtrack.pfuclt.stepping import RunResult, StepObserver, replay, run_stepper, start_time, step_times

__all__ = [
    "METHODS",
    "PF_METHODS",
    "Drop",
    "RunResult",
    "apply_drops",
    "make_settings",
    "run_filter",
    "run_method",
    "start_time",
    "step_times",
    "write_estimates",
]


def run_filter(ds: Dataset, settings: FilterSettings, seed: int, *, progress: bool = False) -> RunResult:
    """Run one PF-UCLT (or naive) instance over a dataset (already filtered by :func:`apply_drops`)."""
    return run_stepper(ds, particle_filter(ds, settings, seed), progress=progress)


def run_method(
    ds: Dataset,
    method: str,
    seed: int,
    *,
    particles: int = 250,
    progress: bool = False,
    filter_options: dict | None = None,
    fusion: Fusion | str = Fusion.AVERAGE,
    ekf_options: dict | None = None,
    mmgo_options: dict | None = None,
    on_step: StepObserver | None = None,
) -> RunResult:
    """Run any method of :data:`METHODS` on the received dataset ``ds``; one entry per time stamp.

    ``filter_options`` go to :class:`FilterSettings` (PF methods), ``ekf_options`` to
    :class:`~occtrack.pfuclt.baselines.ekf.EKFSettings`, ``mmgo_options`` to
    :class:`~occtrack.pfuclt.baselines.mmgo.MMGOSettings`. For ``independent`` the returned
    object position is fused with ``fusion``; ``result.info`` carries what the other fusions need.
    ``on_step`` sees every iteration (:data:`~occtrack.pfuclt.stepping.StepObserver`; for a batch
    method, replayed once the run is over).
    """
    entry = registered(method)
    options = MethodOptions(
        particles=particles,
        filter_options=dict(filter_options or {}),
        fusion=fusion,
        ekf_options=dict(ekf_options or {}),
        mmgo_options=dict(mmgo_options or {}),
    )
    built = entry.factory(ds, seed, options)
    if entry.batch:
        result = built(progress)
        if on_step is not None:
            replay(result, on_step)
        return result
    return run_stepper(ds, built, progress=progress, desc=entry.progress_label, on_step=on_step)


def write_estimates(result: RunResult, out: Path) -> None:
    """``est_robots.csv`` (t,robot,x,y,theta; one row per robot per iteration) and ``est_target.csv``
    (t,x,y,z: the object)."""
    out.mkdir(parents=True, exist_ok=True)
    T, N = len(result.t), len(result.robot_ids)
    rows = np.column_stack([np.repeat(result.t, N), np.tile(result.robot_ids, T), result.robots.reshape(T * N, 3)])
    with open(out / "est_robots.csv", "w", encoding="utf-8", newline="\n") as fh:
        fh.write("t,robot,x,y,theta\n")
        np.savetxt(fh, rows, fmt=["%.10g", "%d", "%.10g", "%.10g", "%.10g"], delimiter=",")
    with open(out / "est_target.csv", "w", encoding="utf-8", newline="\n") as fh:
        fh.write("t,x,y,z\n")
        np.savetxt(fh, np.column_stack([result.t, result.object_position]), fmt="%.10g", delimiter=",")
