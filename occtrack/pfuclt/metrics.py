"""Error metrics of the paper's Section IV-C and the run summary.

- Robots: 2-D Euclidean distance between estimated and true position, every iteration; for a
  robot whose communication was dropped, the dropped interval is left out (Section VI-B:
  "the error is calculated only for the duration which does not correspond to the
  communication failure time period").
- Object: 3-D Euclidean distance, counted only at iterations where some robot of the team
  sees the object, i.e. where the dataset (before any drop) has an object observation.

Truth is linearly interpolated to the estimate times (exact when both share time stamps, as
generated datasets do); estimate times further than ``max_gap`` s from a truth sample are
left out, as are robots or the object without truth.
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.choices import DropKind
from occtrack.pfuclt.dataset import Dataset


def _interp_truth(t_truth: np.ndarray, values: np.ndarray, t: np.ndarray, max_gap: float):
    """Truth at times ``t``: (len(t), D) values and a validity mask."""
    if len(t_truth) == 0:
        return np.full((len(t), values.shape[1]), np.nan), np.zeros(len(t), dtype=bool)
    out = np.column_stack([np.interp(t, t_truth, values[:, j]) for j in range(values.shape[1])])
    last = len(t_truth) - 1
    i = np.searchsorted(t_truth, t)
    near = np.minimum(np.abs(t - t_truth[np.clip(i - 1, 0, last)]), np.abs(t_truth[np.clip(i, 0, last)] - t))
    valid = (t >= t_truth[0] - 1e-9) & (t <= t_truth[-1] + 1e-9) & (near <= max_gap)
    return out, valid


def robot_errors(
    ds: Dataset, t: np.ndarray, robots: np.ndarray, drops=(), max_gap: float = 0.1
) -> dict[int, np.ndarray]:
    """Per robot id, the 2-D position errors at the iterations where they count.

    ``robots`` (T, N, 3) are estimated poses by robot index; ``drops`` are
    :class:`~occtrack.pfuclt.drops.Drop` (a comm drop's interval is left out for its robot).
    """
    out: dict[int, np.ndarray] = {}
    if ds.truth_robots is None:
        return out
    tr = ds.truth_robots
    for robot_index, robot_id in enumerate(ds.meta.robots):
        rows = tr["robot"] == robot_id
        if not rows.any():
            continue
        truth, valid = _interp_truth(tr["t"][rows], np.column_stack([tr["x"][rows], tr["y"][rows]]), t, max_gap)
        for d in drops:
            if d.kind == DropKind.COMM and d.robot_id == robot_id:
                valid &= ~((t >= d.t0) & (t <= d.t1))
        out[robot_id] = np.linalg.norm(robots[valid, robot_index, :2] - truth[valid], axis=1)
    return out


def object_visible(ds: Dataset, t: np.ndarray) -> np.ndarray:
    """Mask of iteration times at which some robot observes the object in ``ds``."""
    return np.isin(t, ds.object_obs["t"])


def object_errors(ds: Dataset, t: np.ndarray, object_position: np.ndarray, max_gap: float = 0.1) -> np.ndarray:
    """3-D object errors at the iterations where some robot sees the object (``object_position`` (T, 3))."""
    if ds.truth_object is None:
        return np.zeros(0)
    tt = ds.truth_object
    truth, valid = _interp_truth(tt["t"], np.column_stack([tt["x"], tt["y"], tt["z"]]), t, max_gap)
    valid &= object_visible(ds, t)
    return np.linalg.norm(object_position[valid] - truth[valid], axis=1)


def _median(x: np.ndarray):
    return float(np.median(x)) if len(x) else None


def _mean(x: np.ndarray):
    return float(np.mean(x)) if len(x) else None


def summarize(ds_full: Dataset, result, drops=(), info: dict | None = None) -> dict:
    """The ``summary.json`` content; ``ds_full`` is the dataset before drops (truth, visibility)."""
    ms = result.seconds * 1e3
    upd = result.updated
    summary = {
        "iteration_ms_median": _median(ms[upd]) if upd.any() else _median(ms),
        "iteration_ms_mean": _mean(ms[upd]) if upd.any() else _mean(ms),
        "predict_only_ms_median": _median(ms[~upd]),
        "iterations": int(len(ms)),
        "update_iterations": int(upd.sum()),
    }
    if ds_full.truth_robots is not None:
        errs = robot_errors(ds_full, result.t, result.robots, drops)
        summary["robot_error_median_m"] = {str(r): _median(e) for r, e in errs.items()}
        summary["robot_error_mean_m"] = {str(r): _mean(e) for r, e in errs.items()}
    if ds_full.truth_object is not None:
        e = object_errors(ds_full, result.t, result.object_position)
        summary["target_error_median_m"] = _median(e)
        summary["target_error_mean_m"] = _mean(e)
    vis_t = np.unique(ds_full.object_obs["t"])
    obs_t = np.unique(np.concatenate([ds_full.landmark_obs["t"], ds_full.object_obs["t"]]))
    summary["target_visible_fraction"] = float(len(vis_t) / len(obs_t)) if len(obs_t) else 0.0
    if info:
        summary.update(info)
    return summary
