"""Tracking metrics of the planner experiments (paper Table I) and their summaries over runs."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence

import numpy as np

from occtrack.tracking import loss_episodes


def run_metrics(log) -> dict:
    """Per-run figures: planar tracking error (mean, max), mean target covariance trace, step
    time, and the target losses by the belief's criterion (:func:`occtrack.tracking.loss_episodes`,
    over steps ``1..K``: ``lost_steps``, ``losses`` episodes, ``reacquire_s`` durations of the
    episodes that ended, ``lost_at_end``) and the factor the filter learnt on the stated
    acceleration std (``accel_std_factor_median``, ``_max``; 1 when it never adapted)."""
    errors = log.errors
    episodes = loss_episodes(log.cov_traces[1:], log.lost_std, log.found_std)
    return {
        "seed": int(log.seed),
        "steps": int(log.steps),
        "mean_error_m": float(errors.mean()) if errors.size else math.nan,
        "max_error_m": float(errors.max()) if errors.size else math.nan,
        "mean_squared_error_m2": float(np.mean(errors**2)) if errors.size else math.nan,
        "mean_target_cov_trace": float(log.cov_traces[1:].mean()) if errors.size else math.nan,
        "step_ms_median": float(np.median(log.solve_ms)) if errors.size else math.nan,
        "visible_fraction_target": float(log.visible[:, log_target_columns(log)].any(axis=1).mean())
        if errors.size
        else math.nan,
        "iterations_median": float(np.median(log.iterations)) if errors.size else math.nan,
        "statuses": dict(Counter(log.statuses)),
        "lost_steps": int(sum(e.duration_steps(len(errors)) for e in episodes)),
        "losses": len(episodes),
        "reacquire_s": [round((e.end - e.start) * log.dt, 6) for e in episodes if e.end is not None],
        "lost_at_end": bool(episodes and episodes[-1].end is None),
        # The factor the filter learnt on the stated acceleration std (occtrack.maneuver).
        "accel_std_factor_median": _accel_factor(log, np.median),
        "accel_std_factor_max": _accel_factor(log, np.max),
        **_agent_times(log),
    }


def _agent_times(log) -> dict:
    """``agent_step_ms_median`` and ``_max`` (over steps and quadrotors) of a planner whose
    quadrotors plan each for itself; nothing for the others."""
    times = getattr(log, "agent_solve_ms", None)
    finite = times[np.isfinite(times)] if times is not None else np.array([])
    if not finite.size:
        return {}
    return {"agent_step_ms_median": float(np.median(finite)), "agent_step_ms_max": float(np.max(finite))}


def _accel_factor(log, fn) -> float:
    scale = getattr(log, "accel_scale", None)
    return float(np.sqrt(fn(scale))) if scale is not None and len(scale) else 1.0


def log_target_columns(log) -> np.ndarray:
    """Indices of the measurements of the target in ``log.visible``."""
    return np.array([i for i, label in enumerate(log.measurement_labels) if label.endswith("->target")], dtype=int)


def summarize(runs: Sequence[dict]) -> dict:
    """Over-run summary: means and standard deviations of the per-run figures (paper Table I)."""

    def stat(key: str, fn) -> float:
        values = np.array([r[key] for r in runs], dtype=float)
        return float(fn(values)) if values.size else math.nan

    return {
        "mean_error_m": stat("mean_error_m", np.mean),
        "mean_error_m_std": stat("mean_error_m", np.std),
        "max_error_m": stat("max_error_m", np.mean),
        "max_error_m_std": stat("max_error_m", np.std),
        "mean_target_cov_trace": stat("mean_target_cov_trace", np.mean),
        "step_ms_median": stat("step_ms_median", np.median),
        "lost_steps": int(sum(r.get("lost_steps", 0) for r in runs)),
        "losses": int(sum(r.get("losses", 0) for r in runs)),
        "runs_with_loss": int(sum(1 for r in runs if r.get("losses", 0))),
        "permanent_losses": int(sum(1 for r in runs if r.get("lost_at_end"))),
        "reacquire_s": [s for r in runs for s in r.get("reacquire_s", [])],
    }
