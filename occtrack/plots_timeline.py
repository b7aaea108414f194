"""Figures of one run over time: the quadrotors' altitudes, and per camera what it saw and when
an occluder hid it (the point of an occlusion-aware planner: a body in a camera's frustum that
an other quadrotor or a static occluder hides)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occtrack.plots import _pyplot


@dataclass(frozen=True)
class CameraTimeline:
    """What one camera saw in a run: per observed body (``"target"``, ``"q1"``, ...) whether it
    was seen at each step ``k = 1..K`` and whether it was in the frustum but hidden."""

    camera: str
    bodies: tuple[str, ...]
    seen: np.ndarray  # (bodies, K) bool
    occluded: np.ndarray  # (bodies, K) bool


def visibility_timeline(log) -> list[CameraTimeline]:
    """The :class:`CameraTimeline` of every camera of ``log`` (global first, then q0, q1, ...),
    from its ``visible`` and ``in_view`` columns; the target is each camera's first body."""
    labels = list(log.measurement_labels)
    in_view = log.in_view if log.in_view is not None else log.visible
    cameras = list(dict.fromkeys(label.split("->")[0] for label in labels))
    timelines = []
    for camera in cameras:
        columns = [i for i, label in enumerate(labels) if label.split("->")[0] == camera]
        columns.sort(key=lambda i: (labels[i].split("->")[1] != "target", i))  # the target first
        bodies = tuple(labels[i].split("->")[1] for i in columns)
        seen = log.visible[:, columns].T.copy()
        occluded = (in_view[:, columns] & ~log.visible[:, columns]).T
        timelines.append(CameraTimeline(camera, bodies, seen, occluded))
    return timelines


def _runs(mask: np.ndarray, dt: float) -> list[tuple[float, float]]:
    """``(start, length)`` in s of every run of true values of ``mask`` (step ``k`` is at ``(k + 1) dt``)."""
    padded = np.concatenate([[False], mask, [False]]).astype(int)
    edges = np.flatnonzero(np.diff(padded))
    return [((start + 0.5) * dt, (stop - start) * dt) for start, stop in zip(edges[::2], edges[1::2], strict=True)]


#: Above this many cameras the timeline keeps only the target: one panel, one row per camera.
COMPACT_CAMERAS = 11


def plot_visibility_timeline(log, path: Path) -> Path:
    """One panel per camera, one row per body it can observe (the target on top): green where it
    saw it, red where the body was in its frustum but hidden by an occluder. Teams with more
    than :data:`COMPACT_CAMERAS` cameras get one panel of the target's rows, one per camera."""
    plt = _pyplot()
    timelines = visibility_timeline(log)
    if len(timelines) > COMPACT_CAMERAS:
        rows = [t for t in timelines if t.bodies and t.bodies[0] == "target"]
        timelines = [
            CameraTimeline(
                "target seen by",
                tuple(t.camera for t in rows),
                np.array([t.seen[0] for t in rows]),
                np.array([t.occluded[0] for t in rows]),
            )
        ]
    heights = [max(len(t.bodies), 1) for t in timelines]
    fig, axes = plt.subplots(
        len(timelines), 1, figsize=(8, 0.9 + 0.22 * sum(heights) + 0.25 * len(timelines)), sharex=True,
        gridspec_kw={"height_ratios": heights}, squeeze=False,
    )  # fmt: skip
    for ax, timeline in zip(axes[:, 0], timelines, strict=True):
        for row, body in enumerate(timeline.bodies):
            y = len(timeline.bodies) - 1 - row
            colour = "C2" if body == "target" or timeline.camera == "target seen by" else "C0"
            ax.broken_barh(_runs(timeline.seen[row], log.dt), (y - 0.35, 0.7), color=colour)
            ax.broken_barh(_runs(timeline.occluded[row], log.dt), (y - 0.35, 0.7), color="C3")
        ax.set_yticks(range(len(timeline.bodies)), list(reversed(timeline.bodies)), fontsize=6)
        ax.set_ylim(-0.6, len(timeline.bodies) - 0.4)
        ax.set_ylabel(timeline.camera, rotation=0, ha="right", va="center", fontsize=8)
    axes[-1, 0].set_xlim(0.0, log.steps * log.dt)
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(
        f"{log.method} / seed {log.seed}: what each camera saw (green: target, blue: quadrotor) "
        "and what an occluder hid in its view (red)",
        fontsize=8,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_altitude(log, scenario, path: Path) -> Path:
    """Each quadrotor's true (solid) and estimated (dashed) altitude over time, with the ground
    clearance and ceiling (dotted) and the global camera's height."""
    plt = _pyplot()
    n = log.quads_true.shape[1]
    fig, ax = plt.subplots(figsize=(8, 3.6))
    colours = [plt.get_cmap("viridis")(i / max(n - 1, 1)) for i in range(n)] if n > 10 else None
    for i in range(n):
        colour = colours[i] if colours else f"C{i % 10}"
        ax.plot(log.times, log.quads_true[:, i, 2], "-", color=colour, lw=0.9, label=f"q{i}" if n <= 10 else None)
        ax.plot(log.times, log.quads_est[:, i, 2], "--", color=colour, lw=0.6)
    floor, ceiling = scenario.altitude_bounds
    ax.axhline(floor, color="k", ls=":", lw=0.8, label="clearance, ceiling")
    ax.axhline(ceiling, color="k", ls=":", lw=0.8)
    if scenario.has_global_camera:
        ax.axhline(scenario.global_camera.position[2], color="0.4", ls="-.", lw=0.8, label="global camera")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("altitude [m]")
    ax.set_title(f"{scenario.name} / {log.method} / seed {log.seed}: altitude (dashed: estimate)", fontsize=9)
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
