"""What ``occtrack estimate`` shows a person: the errors in words and, with ``--plot``, figures.

- :func:`error_lines`: the robot and object errors of ``summary.json`` as text ("object never
  seen" when no robot observed it, rather than ``null``).
- :class:`Snapshots`: a step observer that keeps the particle clouds at a few instants.
- :func:`plot_estimate`: ``paths.png`` (estimated against true paths, with the clouds) and
  ``errors.png`` (errors over time, the object's visibility shaded); matplotlib's Agg backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from occtrack.pfuclt.dataset import Dataset
from occtrack.pfuclt.metrics import object_visible, robot_errors
from occtrack.pfuclt.stepping import RunResult

#: Figures ``--plot`` writes, in the output folder.
FIGURES = ("paths.png", "errors.png")


def _cm(value: float | None) -> str:
    return "n/a" if value is None else f"{100 * value:.1f} cm"


def error_lines(summary: dict, ds: Dataset) -> list[str]:
    """The errors of a run summary (:func:`occtrack.pfuclt.metrics.summarize`) as printable lines."""
    lines = []
    medians = summary.get("robot_error_median_m")
    if medians is None:
        lines.append("robot error: no truth_robots.csv, not measured")
    else:
        means = summary["robot_error_mean_m"]
        parts = [f"{r}: {_cm(medians[r])} median, {_cm(means[r])} mean" for r in medians]
        lines.append("robot error (2-D): " + "; ".join(parts) if parts else "robot error: no truth for these robots")
    if len(ds.object_obs) == 0:
        lines.append("object error: object never seen (no target_obs.csv rows)")
    elif ds.truth_object is None:
        lines.append("object error: no truth_target.csv, not measured")
    elif summary.get("target_error_median_m") is None:
        lines.append("object error: no truth where the object was seen")
    else:
        lines.append(
            f"object error (3-D, where seen): {_cm(summary['target_error_median_m'])} median, "
            f"{_cm(summary['target_error_mean_m'])} mean; seen at "
            f"{100 * summary['target_visible_fraction']:.0f} % of the observation times"
        )
    return lines


class Snapshots:
    """Step observer keeping copies of the particle clouds at ``count`` evenly spaced iterations
    (particle filters only; other estimators leave it empty)."""

    def __init__(self, iterations: int, count: int = 4):
        self.wanted = set(np.linspace(0, max(iterations - 1, 0), count).round().astype(int).tolist())
        self.clouds: list[tuple[float, np.ndarray, np.ndarray]] = []

    def __call__(self, index, res, seconds, estimator) -> None:
        if index in self.wanted and estimator is not None and hasattr(estimator, "object_particles"):
            self.clouds.append((res.t, np.array(estimator.robots), np.array(estimator.object_particles)))


def chain(*observers):
    """One step observer calling each of ``observers`` that is not ``None`` (``None`` if none is)."""
    live = [o for o in observers if o is not None]
    if not live:
        return None

    def on_step(*args) -> None:
        for observer in live:
            observer(*args)

    return on_step


def plot_estimate(ds: Dataset, result: RunResult, snapshots: Snapshots, out: Path, drops=()) -> list[Path]:
    """Write :data:`FIGURES` in ``out``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, ax = plt.subplots(figsize=(8, 6.5))
    x0, x1, y0, y1 = ds.meta.field
    ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, color="0.6", lw=1))
    ax.scatter(ds.landmarks["x"], ds.landmarks["y"], marker="s", color="0.3", s=25, label="landmarks")
    for k, (t, robots, objects) in enumerate(snapshots.clouds):
        alpha = 0.08 + 0.12 * k / max(len(snapshots.clouds) - 1, 1)
        for n in range(robots.shape[1]):
            ax.scatter(robots[:, n, 0], robots[:, n, 1], s=2, color=colours[n % len(colours)], alpha=alpha, lw=0)
        ax.scatter(objects[:, 0], objects[:, 1], s=2, color="k", alpha=alpha, lw=0)
        ax.annotate(f"t={t:.1f} s", objects[:, :2].mean(axis=0), fontsize=7, color="0.3")
    for n, rid in enumerate(result.robot_ids):
        c = colours[n % len(colours)]
        ax.plot(result.robots[:, n, 0], result.robots[:, n, 1], color=c, lw=1.2, label=f"robot {rid} estimate")
        ax.plot(*result.robots[0, n, :2], "o", color=c, ms=5)
        if ds.truth_robots is not None:
            rows = ds.truth_robots["robot"] == rid
            ax.plot(ds.truth_robots["x"][rows], ds.truth_robots["y"][rows], "--", color=c, lw=0.8)
    seen = object_visible(ds, result.t)
    if seen.any():
        ax.plot(*result.object_position[seen, :2].T, ".", color="k", ms=2, label="object estimate (seen)")
    if ds.truth_object is not None:
        ax.plot(ds.truth_object["x"], ds.truth_object["y"], "--", color="k", lw=0.8, label="truth (dashed)")
    ax.set(xlabel="x (m)", ylabel="y (m)", title="Estimated (solid) and true (dashed) paths; particle clouds")
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="best", ncol=2, framealpha=0.6)
    paths = out / FIGURES[0]
    fig.savefig(paths, dpi=120, bbox_inches="tight")
    plt.close(fig)

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    errors = robot_errors(ds, result.t, result.robots, drops)
    for n, rid in enumerate(result.robot_ids):
        if rid in errors:
            t, e = _robot_error_series(ds, result, n, rid)
            top.plot(t, e, color=colours[n % len(colours)], lw=0.8, label=f"robot {rid}")
    top.set(ylabel="robot error (m)", title="Errors over time")
    if errors:
        top.legend(fontsize=7)
    else:
        top.text(0.5, 0.5, "no truth_robots.csv", transform=top.transAxes, ha="center")
    # visibility is a property of the observation iterations: between them nothing arrives
    at = np.flatnonzero(result.updated) if result.updated.any() else np.arange(len(result.t))
    _shade(bottom, result.t[at], seen[at])
    if ds.truth_object is not None and len(ds.truth_object):
        tt = ds.truth_object
        truth = np.column_stack([np.interp(result.t[at], tt["t"], tt[c]) for c in ("x", "y", "z")])
        err = np.linalg.norm(result.object_position[at] - truth, axis=1)
        bottom.plot(result.t[at], err, color="0.55", lw=0.7, label="object error")
        bottom.plot(result.t[at][seen[at]], err[seen[at]], ".", color="k", ms=2, label="while seen")
        bottom.legend(fontsize=7)
    else:
        bottom.text(0.5, 0.5, "no truth_target.csv", transform=bottom.transAxes, ha="center")
    bottom.set(xlabel="t (s)", ylabel="object error (m)")
    errs = out / FIGURES[1]
    fig.savefig(errs, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return [paths, errs]


def _robot_error_series(ds: Dataset, result: RunResult, n: int, rid: int) -> tuple[np.ndarray, np.ndarray]:
    tr = ds.truth_robots
    rows = tr["robot"] == rid
    truth = np.column_stack([np.interp(result.t, tr["t"][rows], tr[c][rows]) for c in ("x", "y")])
    return result.t, np.linalg.norm(result.robots[:, n, :2] - truth, axis=1)


def _shade(ax, t: np.ndarray, seen: np.ndarray) -> None:
    """Shade the spans of ``t`` where ``seen`` holds (the object is observed by some robot)."""
    if not seen.any():
        ax.text(0.5, 0.85, "object never seen", transform=ax.transAxes, ha="center")
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], seen.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):  # a span runs to the next unseen iteration
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color="tab:green", alpha=0.15, lw=0)
    ax.plot([], [], color="tab:green", alpha=0.3, lw=6, label="object seen")
