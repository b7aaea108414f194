"""Figures of ``occtrack experiment occluders``: per quadrotor, over one run, when it saw the
target, when an occluder hid the target inside its view, and when it stood across an occluder
from the target; and top views of the same runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from occtrack.plots import _pyplot
from occtrack.plots_timeline import _runs

#: Rows of each quadrotor in the timeline: (flag, colour, label).
ROWS = (("seen", "tab:green", "saw the target"), ("hidden", "tab:red", "target in view, behind an occluder"))
ACROSS = ("across", "tab:orange", "across an occluder from the target")


def plot_timelines(first: dict, options, path: Path) -> Path:
    """One panel per (variant, method) of seed ``options.seed`` (``first``: its results by
    ``(variant, method)``), one band per quadrotor."""
    plt = _pyplot()
    keys = [(v, m) for v in ("occluders", "none") for m in options.methods if (v, m) in first]
    fig, axes = plt.subplots(len(keys), 1, figsize=(9.0, 1.0 + 1.1 * len(keys) * 1.0), sharex=True, squeeze=False)
    for ax, key in zip(axes[:, 0], keys, strict=True):
        result = first[key]
        timeline = {name: np.asarray(rows, dtype=bool) for name, rows in result["timeline"].items()}
        log = result["log"]
        n = timeline["seen"].shape[0]
        for i in range(n):
            base = n - 1 - i
            for offset, (name, colour, label) in zip((0.55, 0.3), ROWS, strict=True):
                spans = _runs(timeline[name][i], log.dt)
                ax.broken_barh(spans, (base + offset, 0.22), color=colour, label=label if i == 0 else None)
            spans = _runs(timeline[ACROSS[0]][i], log.dt)
            ax.broken_barh(spans, (base + 0.05, 0.2), color=ACROSS[1], label=ACROSS[2] if i == 0 else None)
        ax.set_yticks([n - 1 - i + 0.5 for i in range(n)], [f"q{i}" for i in range(n)])
        ax.set_ylim(0, n)
        variant, method = key
        where = "with the occluders" if variant == "occluders" else "without them (red: would have hidden it)"
        ax.set_title(f"{method}, {where}, seed {result['seed']}", fontsize=9)
    axes[-1, 0].set_xlabel("time (s)")
    axes[0, 0].legend(loc="upper center", bbox_to_anchor=(0.5, 1.9), ncol=3, fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_top_views(first: dict, scenario, out: Path) -> list[Path]:
    """:func:`occtrack.plots.plot_top_view` of each run of ``first``, the occluders drawn in all."""
    from occtrack.plots import plot_top_view

    paths = []
    for (variant, method), result in first.items():
        path = out / f"occluders_top_{variant}_{method}.png"
        paths.append(plot_top_view(result["log"], scenario, path))
    return paths
