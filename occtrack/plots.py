"""Figures of simulation runs: top views with covariance ellipses and camera footprints, and
tracking error and target covariance over time (median and 5-95 percentile bands over runs, as
paper Figs. 4-8). Altitudes and what each camera saw: :mod:`occtrack.plots_timeline`."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

#: Ellipses are drawn at this many standard deviations (a 2-D 95 % region is 2.45 sigma).
ELLIPSE_SIGMA = 2.0
#: Up to this many quadrotors the top view names each in the legend with its own matplotlib
#: cycle colour; larger teams get a colour map and a colour bar of the quadrotor index (the
#: cycle has 10 colours, and 25 legend lines would cover the plot).
LEGEND_MAX_QUADS = 10


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _ellipse(ax, centre, cov2, sigma, **style) -> None:
    from matplotlib.patches import Ellipse

    values, vectors = np.linalg.eigh(cov2)
    values = np.clip(values, 0.0, None)
    angle = np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1]))
    width, height = 2 * sigma * np.sqrt(values[1]), 2 * sigma * np.sqrt(values[0])
    ax.add_patch(Ellipse(centre, width, height, angle=angle, fill=False, **style))


def _footprint(ax, camera, depth, view, **style) -> None:
    from matplotlib.patches import Rectangle

    from occtrack.geometry.view import footprint_half_widths

    hx, hy = footprint_half_widths(view, depth)
    ax.add_patch(Rectangle((camera[0] - hx, camera[1] - hy), 2 * hx, 2 * hy, **style))


#: From this many quadrotors on, footprints are drawn at fewer instants, lightly filled, so that
#: overlapping rectangles of several quadrotors stay apart.
CROWDED_QUADS = 4


def _draw_occluders(ax, scenario) -> None:
    from matplotlib.patches import Polygon as PolygonPatch

    for index, occluder in enumerate(scenario.occluders):
        label = "occluders (height)" if index == 0 else None
        ax.add_patch(PolygonPatch(occluder.polygon, closed=True, color="0.55", alpha=0.6, lw=0, label=label))
        x, y = np.mean(np.asarray(occluder.polygon), axis=0)
        text = f"{occluder.name} {occluder.height:g} m".strip()
        ax.annotate(text, (x, y), fontsize=7, ha="center", va="center", color="0.1")


def plot_top_view(log, scenario, path: Path, instants: int = 4) -> Path:
    """Top view of a run: true and estimated target paths, true (solid) and estimated (dashed)
    quadrotor paths with their starts (triangles), target covariance ellipses
    (:data:`ELLIPSE_SIGMA` sigma, magnified x10 to be visible), static occluders, at a few
    instants each quadrotor's camera footprint on the ground (its own camera's), and once the
    global camera with its footprint at the quadrotors' mean altitude over the run."""
    plt = _pyplot()
    fig = top_view_figure(log, scenario, instants)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def top_view_figure(log, scenario, instants: int = 4):
    """The figure of :func:`plot_top_view` (matplotlib ``Figure``), not saved."""
    from occtrack.geometry.view import ViewGeometry

    plt = _pyplot()
    n = log.quads_true.shape[1]
    views = [ViewGeometry.from_camera(scenario.quad_camera(i)) for i in range(n)]
    large = n > LEGEND_MAX_QUADS
    crowded = n >= CROWDED_QUADS
    fig, ax = plt.subplots(figsize=(8.5, 6.5) if large else (7, 6.5))
    _draw_occluders(ax, scenario)
    ax.plot(log.target_true[:, 0], log.target_true[:, 1], "k-", lw=1.5, label="target (true)")
    ax.plot(log.target_est[:, 0], log.target_est[:, 1], "C3--", lw=1, label="target (estimate)")
    cmap = plt.get_cmap("viridis")
    colours = [cmap(i / max(n - 1, 1)) for i in range(n)] if large else [f"C{i % 10}" for i in range(n)]
    for i in range(n):
        label = f"q{i}" if not large else ("quadrotors (true), colour: index" if i == 0 else None)
        ax.plot(log.quads_true[:, i, 0], log.quads_true[:, i, 1], "-", color=colours[i], lw=0.7, alpha=0.6, label=label)
        ax.plot(log.quads_est[:, i, 0], log.quads_est[:, i, 1], "--", color=colours[i], lw=0.6, alpha=0.6)
        start = "start (triangle), estimate dashed" if i == 0 else None
        ax.plot(*log.quads_true[0, i, :2], "^", color=colours[i], ms=6 if not large else 4, mec="k", mew=0.5,
                label=start)  # fmt: skip
    if large:
        for i in range(n):  # the index beside each start, so that a path can be told from its neighbours
            ax.annotate(str(i), log.quads_true[0, i, :2], fontsize=6, color=colours[i], xytext=(2, 2),
                        textcoords="offset points")  # fmt: skip
    picks = np.linspace(0, log.steps, instants + 1, dtype=int)[1:]
    footprint_picks = picks[-2:] if crowded else picks
    for k in picks:
        _ellipse(ax, log.target_est[k, :2], 100.0 * log.target_pos_cov[k], ELLIPSE_SIGMA, color="C3", lw=1)
        ax.annotate(f"t={k * log.dt:.1f}s", log.target_true[k, :2], fontsize=7)
        for i in range(n):
            q = log.quads_true[k, i]
            ax.plot(q[0], q[1], "o", color=colours[i], ms=4 if not large else 3)
            if k in footprint_picks:
                style = {"fill": True, "alpha": 0.08, "lw": 0.6} if crowded else {"fill": False, "lw": 0.6, "ls": ":"}
                _footprint(ax, q, q[2], views[i], color=colours[i], **style)
    if scenario.has_global_camera:
        gcam = scenario.global_camera.position
        global_view = ViewGeometry.from_camera(scenario.global_camera_optics)
        depth = gcam[2] - float(log.quads_true[:, :, 2].mean())
        _footprint(ax, gcam, depth, global_view, fill=False, color="0.4", lw=0.8, ls="--")
        ax.plot(gcam[0], gcam[1], "kx", ms=7, label="global camera (footprint at mean altitude)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    shown = "last two instants" if crowded else f"{len(picks)} instants"
    ax.set_title(
        f"{scenario.name} / {log.method} / seed {log.seed}: ellipses {ELLIPSE_SIGMA:g} sigma x10,\n"
        f"rectangles: quadrotor footprints on the ground ({shown}), dashed: global camera",
        fontsize=9,
    )
    if large:
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        bar = fig.colorbar(ScalarMappable(Normalize(0, n - 1), cmap), ax=ax, fraction=0.04, pad=0.02)
        bar.set_label("quadrotor index")
        ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.08), ncol=3, frameon=False)
    else:
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


#: Percentiles of the band drawn over several runs (never below zero for errors and traces).
BAND_PERCENTILES = (5.0, 95.0)


def _band(ax, times, series: np.ndarray, label: str, color: str) -> None:
    """The median over runs and, with several runs, the band between :data:`BAND_PERCENTILES`."""
    ax.plot(times, np.median(series, axis=0), color=color, label=label)
    if len(series) > 1:
        low, high = np.percentile(series, BAND_PERCENTILES, axis=0)
        ax.fill_between(times, low, high, color=color, alpha=0.25)


def _band_caption(runs: int) -> str:
    low, high = BAND_PERCENTILES
    return f"{runs} run{'s' if runs > 1 else ''}" + (f", median and {low:g}-{high:g} % of runs" if runs > 1 else "")


def plot_time_series(logs: Sequence, path: Path, title: str = "") -> Path:
    """Tracking error and trace of the target position covariance over time; with several runs,
    their median and the band between the 5th and 95th percentiles of the runs (paper Figs. 4-8)."""
    plt = _pyplot()
    times = logs[0].times[1:]
    errors = np.array([log.errors for log in logs])
    traces = np.array([log.cov_traces[1:] for log in logs])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    _band(top, times, errors, "tracking error", "C0")
    top.set_ylabel("error [m]")
    _band(bottom, times, traces, "tr(Sigma_target)", "C1")
    bottom.set_ylabel("trace [m^2]")
    bottom.set_yscale("log")
    bottom.set_xlabel("t [s]")
    top.set_title(f"{title} ({_band_caption(len(logs))})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_comparison(groups: dict, path: Path, title: str = "") -> Path:
    """Tracking error (top) and trace of the target covariance (bottom) over time, one line per
    group of runs (median) with its 5-95 percentile band (as paper Figs. 4-8 compare methods)."""
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for index, (label, logs) in enumerate(groups.items()):
        color = f"C{index % 10}"
        times = logs[0].times[1:]
        _band(top, times, np.array([log.errors for log in logs]), label, color)
        _band(bottom, times, np.array([log.cov_traces[1:] for log in logs]), label, color)
    top.set_ylabel("tracking error [m]")
    bottom.set_ylabel("tr(Sigma_target) [m^2]")
    bottom.set_yscale("log")
    bottom.set_xlabel("t [s]")
    top.set_title(f"{title} ({_band_caption(len(next(iter(groups.values()))))})", fontsize=9)
    top.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
