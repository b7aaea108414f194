"""Figures of the PF-UCLT experiments: box plots in the style of the paper's Figs. 2, 4 and 6-9.

matplotlib runs with the Agg backend (files only, no display). Boxes show the median and the
quartiles, whiskers reach 1.5 IQR; outliers are not drawn (there are tens of thousands of
per-step errors per box). Every function writes one PNG and returns its path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

COLORS = {
    "pfuclt": "tab:blue",
    "naive": "tab:red",
    "independent": "0.2",
    "ekf": "tab:green",
    "mmgo": "tab:purple",
    "average": "tab:orange",
    "weight-sum": "tab:green",
    "inverse-trace": "tab:red",
    "best": "tab:purple",
    "best-inverse-trace": "tab:brown",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _boxes(ax, data, positions, color, dashed=False, width=0.35):
    data = [np.asarray(d, dtype=float) if len(d) else np.array([np.nan]) for d in data]
    bp = ax.boxplot(data, positions=positions, widths=width, showfliers=False, patch_artist=True, manage_ticks=False)
    style = "--" if dashed else "-"
    for key in ("boxes", "whiskers", "caps", "medians"):
        for artist in bp[key]:
            artist.set_color(color)
            artist.set_linestyle(style)
    for box in bp["boxes"]:
        box.set_facecolor("none")
    return bp


def grouped_boxes(ax, groups: list[str], series: dict[str, list], ylabel: str, dashed: tuple[str, ...] = ()):
    """One cluster of boxes per group label, one box per series inside each cluster."""
    names = list(series)
    k = len(names)
    width = 0.8 / max(k, 1)
    for i, name in enumerate(names):
        pos = np.arange(len(groups)) + (i - (k - 1) / 2) * width
        _boxes(ax, series[name], pos, COLORS.get(name, f"C{i}"), dashed=name in dashed, width=0.9 * width)
        ax.plot([], [], color=COLORS.get(name, f"C{i}"), linestyle="--" if name in dashed else "-", label=name)
    ax.set_xticks(np.arange(len(groups)))
    ax.set_xticklabels(groups)
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7)


def plot_fig2(samples: dict, robots: list[str], path: Path) -> Path:
    """Fig. 2: robot errors (independent PFs vs PF-UCLT) and object errors (each fusion vs PF-UCLT)."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [len(robots), 3]})
    rob = samples["robot"]
    grouped_boxes(
        a,
        [f"robot {r}" for r in robots],
        {"independent": [rob["independent"][r] for r in robots], "pfuclt": [rob["pfuclt"][r] for r in robots]},
        "2-D position error (m)",
        dashed=("pfuclt",),
    )
    a.set_title("robots")
    object_err = samples["object"]
    names = list(object_err)
    for i, name in enumerate(names):
        _boxes(b, [object_err[name]], [i], COLORS.get(name, f"C{i}"), dashed=(name == "pfuclt"), width=0.6)
    b.set_xticks(range(len(names)))
    b.set_xticklabels(names, rotation=30, ha="right", fontsize=8)
    b.set_ylabel("3-D object error (m)")
    b.set_title("object: fusions of independent PFs vs PF-UCLT")
    b.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_fig3(rows: list[dict], fits: dict, path: Path) -> Path:
    """Fig. 3: mean time per iteration against N, each run a point, with the linear fits."""
    plt = _plt()
    subs = sorted({r["subexperiment"] for r in rows})
    fig, axes = plt.subplots(1, len(subs), figsize=(5 * len(subs), 4), squeeze=False)
    for ax, sub in zip(axes[0], subs, strict=True):
        for i, method in enumerate(sorted({r["method"] for r in rows})):
            sel = [r for r in rows if r["subexperiment"] == sub and r["method"] == method]
            x = np.array([r["robots"] for r in sel], dtype=float)
            y = np.array([r["iteration_ms_mean"] for r in sel])
            color = COLORS.get(method, f"C{i}")
            ax.scatter(x, y, s=12, color=color, label=method)
            fit = fits.get(f"{sub}/{method}", {})
            if fit.get("slope") is not None:
                xs = np.array([x.min(), x.max()])
                ax.plot(
                    xs,
                    fit["slope"] * xs + fit["intercept"],
                    color=color,
                    linewidth=1,
                    label=f"{method}: {fit['slope']:.3f} ms/robot, R² {fit['r2']:.2f}",
                )
        occl = "with" if any(r["occlusions"] for r in rows if r["subexperiment"] == sub) else "without"
        ax.set_title(f"subexperiment {sub}: unbounded range, {occl} occlusions", fontsize=9)
        ax.set_xlabel("number of robots N")
        ax.set_ylabel("mean time per iteration (ms)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_fig4(samples: dict, robots: list[int], path: Path) -> Path:
    """Fig. 4: (a) robot and object errors and the visibility fraction against N, (b) time."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(12, 7))
    labels = [str(n) for n in robots]
    methods = list(samples["robot"])
    grouped_boxes(
        axes[0, 0], labels, {m: [samples["robot"][m][n] for n in robots] for m in methods}, "robot 2-D error (m)"
    )
    axes[0, 0].set_title("(a) robots")
    grouped_boxes(
        axes[0, 1], labels, {m: [samples["object"][m][n] for n in robots] for m in methods}, "object 3-D error (m)"
    )
    axes[0, 1].set_title("(a) object, while seen by some robot")
    vis = [samples["visible"][n] for n in robots]
    axes[1, 0].plot(labels, vis, "o-", color="k")
    axes[1, 0].set_ylim(0, 1.05)
    axes[1, 0].set_ylabel("object visibility fraction")
    axes[1, 0].grid(alpha=0.3)
    grouped_boxes(
        axes[1, 1], labels, {m: [samples["ms"][m][n] for n in robots] for m in methods}, "time per iteration (ms)"
    )
    axes[1, 1].set_title("(b) computation time")
    for ax in axes.ravel():
        ax.set_xlabel("number of robots N")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_failures(samples: dict, robots: list[str], scenario: str, path: Path) -> Path:
    """Figs. 6-9: per robot and the object, errors for 0, 1, 2, 3 failed teammates, per method."""
    plt = _plt()
    situations = sorted(samples)
    methods = list(samples[situations[0]])
    panels = [f"robot {r}" for r in robots] + ["object"]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.6), squeeze=False)
    for ax, panel, key in zip(axes[0], panels, robots + [None], strict=True):
        series = {}
        for m in methods:
            series[m] = [samples[s][m]["object"] if key is None else samples[s][m]["robot"][key] for s in situations]
        grouped_boxes(
            ax,
            [str(s) for s in situations],
            series,
            "3-D error (m)" if key is None else "2-D error (m)",
            dashed=("mmgo",),
        )
        ax.set_title(panel)
        ax.set_xlabel("failed teammates")
    fig.suptitle(f"{scenario} failure (robot 1 runs the filter)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_robustness(sweep: str, data: dict, path: Path) -> Path:
    """``pfuclt-robustness``: robot and object median errors against the sweep's value, per method
    (one row of panels per team size N)."""
    plt = _plt()
    rows = data["results"]
    sizes = sorted({r["robots"] for r in rows})
    methods = list(rows[0]["methods"])
    fig, axes = plt.subplots(len(sizes), 2, figsize=(10, 3.4 * len(sizes)), squeeze=False)
    for i, n in enumerate(sizes):
        sel = [r for r in rows if r["robots"] == n]
        labels = [f"{r['value']:g}" for r in sel]
        for ax, key, what in (
            (axes[i, 0], "robot_error_median_m", "robot 2-D error, median (m)"),
            (axes[i, 1], "target_error_median_m", "object 3-D error, median (m)"),
        ):
            for m in methods:
                values = [r["methods"][m][key] for r in sel]
                values = [np.nan if v is None else v for v in values]
                ax.plot(labels, values, "o-", color=COLORS.get(m), label=m)
            ax.set_yscale("log")
            ax.set_ylabel(what)
            ax.set_xlabel(data.get("axis", data["parameter"]))
            ax.set_title(f"{sweep}, N = {n}")
            ax.grid(alpha=0.3, which="both")
        axes[i, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
