"""``occtrack experiment robustness``: how often each planner loses the target, and for how long.

Trajectories: the paper's figure eight and spiral, a faster figure eight (period 10 s, the
target outruns the quadrotors' 1 m/s per axis at its peaks) and an evasive zig-zag of straight
legs at 0.78-1.37 m/s (``scenarios/figure8_fast.toml``, ``scenarios/zigzag.toml``). For every
trajectory and method, ``runs`` seeded runs (run ``k`` uses seed ``seed + k``); losses by the
belief's criterion (:mod:`occtrack.tracking`), the same for every method:

* ``runs_with_loss``, ``permanent_losses`` (runs that end lost), ``losses`` (episodes),
  ``reacquire_s`` (median and maximum of the episodes that ended);
* ``lost_for_good_truth``: runs whose estimate is more than 0.5 m from the truth over the last
  2 s (the truth's view of a permanent loss);
* mean and max tracking error: the mean over runs with its 95 % confidence interval (Student t).

Writes ``robustness.json``, ``robustness.md`` and ``robustness_losses.png`` (runs with a loss and
permanent losses per method and trajectory) and ``robustness_errors.png`` (mean error with its
95 % interval).
"""

from __future__ import annotations

import json
import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occtrack.experiments.planner_runs import with_overrides
from occtrack.experiments.statistics import confidence_interval

ROBUSTNESS_TRAJECTORIES = ("figure8", "spiral", "figure8_fast", "zigzag")
ROBUSTNESS_METHODS = ("ours", "no-occlusion", "random", "lattice", "level-based", "chain", "hover")
#: Final-error threshold of a loss seen from the truth (m), over the last ``TRUTH_WINDOW_S``.
TRUTH_LOST_M = 0.5
TRUTH_WINDOW_S = 2.0


@dataclass(frozen=True)
class RobustnessOptions:
    runs: int = 30
    seed: int = 0
    steps: int | None = None
    workers: int = 2
    quiet: bool = False
    trajectories: tuple[str, ...] = ROBUSTNESS_TRAJECTORIES
    methods: tuple[str, ...] = ROBUSTNESS_METHODS
    #: Scenario keys set in every scenario: ``(("planner.visibility_margin_time", 0.3), ...)``.
    overrides: tuple[tuple[str, object], ...] = ()


def run_one(task: tuple) -> dict:
    """Simulate one (trajectory, method, seed) and return its metrics (no per-step arrays)."""
    from occtrack.metrics import run_metrics
    from occtrack.models import TeamModel
    from occtrack.scenario import load_scenario
    from occtrack.sim.planner_registry import make_planner
    from occtrack.sim.run import planner_rng, simulate

    trajectory, method, seed, steps, overrides = task
    scenario = with_overrides(load_scenario(trajectory), overrides)
    planner = make_planner(method, scenario, TeamModel.from_scenario(scenario), planner_rng(seed))
    log = simulate(scenario, planner, seed, steps)
    metrics = run_metrics(log)
    window = max(1, int(round(TRUTH_WINDOW_S / log.dt)))
    metrics["final_error_m"] = float(log.errors[-window:].mean())
    metrics["lost_for_good_truth"] = metrics["final_error_m"] > TRUTH_LOST_M
    metrics["statuses"] = {str(k): v for k, v in metrics["statuses"].items()}
    return {"trajectory": trajectory, "method": method, **metrics}


def cell_summary(runs: list[dict]) -> dict:
    reacquire = [s for r in runs for s in r["reacquire_s"]]
    mean_error = confidence_interval([r["mean_error_m"] for r in runs])
    max_error = confidence_interval([r["max_error_m"] for r in runs])
    return {
        "runs": len(runs),
        "runs_with_loss": sum(1 for r in runs if r["losses"]),
        "permanent_losses": sum(1 for r in runs if r["lost_at_end"]),
        "losses": sum(r["losses"] for r in runs),
        "lost_steps": sum(r["lost_steps"] for r in runs),
        "reacquire_s_median": float(np.median(reacquire)) if reacquire else None,
        "reacquire_s_max": float(np.max(reacquire)) if reacquire else None,
        "lost_for_good_truth": sum(1 for r in runs if r["lost_for_good_truth"]),
        "mean_error_m": mean_error[0],
        "mean_error_m_ci95": [mean_error[1], mean_error[2]],
        "mean_error_m_median": float(np.median([r["mean_error_m"] for r in runs])),
        "max_error_m": max_error[0],
        "max_error_m_ci95": [max_error[1], max_error[2]],
        "step_ms_median": float(np.median([r["step_ms_median"] for r in runs])),
    }


def run_robustness(out: Path, options: RobustnessOptions) -> dict:
    """Run the grid, write the JSON, the Markdown table and the figures; returns the payload."""
    from tqdm import tqdm

    tasks = [
        (trajectory, method, options.seed + k, options.steps, options.overrides)
        for trajectory in options.trajectories
        for method in options.methods
        for k in range(options.runs)
    ]
    results: list[dict] = []
    with tqdm(total=len(tasks), unit="run", disable=options.quiet, file=sys.stderr) as bar:
        if options.workers <= 1:
            for task in tasks:
                results.append(run_one(task))
                bar.update()
        else:
            context = multiprocessing.get_context("fork")
            with ProcessPoolExecutor(max_workers=options.workers, mp_context=context) as pool:
                for result in pool.map(run_one, tasks, chunksize=1):
                    results.append(result)
                    bar.update()
    cells = {}
    for trajectory in options.trajectories:
        for method in options.methods:
            runs = [r for r in results if r["trajectory"] == trajectory and r["method"] == method]
            cells[f"{trajectory}/{method}"] = {**cell_summary(runs), "per_run": runs}
    out.mkdir(parents=True, exist_ok=True)
    figures = [str(plot_losses(cells, options, out / "robustness_losses.png"))]
    figures.append(str(plot_errors(cells, options, out / "robustness_errors.png")))
    payload = {
        "experiment": "robustness",
        "runs": options.runs,
        "seeds": [options.seed, options.seed + options.runs - 1],
        "truth_lost_m": TRUTH_LOST_M,
        "overrides": dict(options.overrides),
        "cells": cells,
        "figures": figures,
    }
    (out / "robustness.json").write_text(json.dumps(payload, indent=2, allow_nan=True) + "\n")
    (out / "robustness.md").write_text(markdown_table(cells, options))
    return payload


def _interval(cell: dict, key: str) -> str:
    low, high = cell[f"{key}_ci95"]
    return f"{cell[key]:.3f} [{low:.3f}, {high:.3f}]"


def markdown_table(cells: dict, options: RobustnessOptions) -> str:
    lines = [
        "# Robustness: target losses per planner",
        "",
        f"{options.runs} runs per cell, seeds {options.seed}..{options.seed + options.runs - 1}, "
        "300 steps of 0.1 s unless the scenario says otherwise. A loss: the target's position std "
        "above `tracking.lost_std` until it falls below `found_std`; permanent: the run ends lost; "
        f"truth: the estimate more than {TRUTH_LOST_M} m off over the last {TRUTH_WINDOW_S:g} s. "
        "Errors: mean over runs [95 % confidence interval].",
        "",
        "| trajectory | method | runs with a loss | permanent | truth: lost | episodes "
        "| re-acquisition median / max (s) | mean error (m) | max error (m) | step (ms) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label, cell in cells.items():
        trajectory, method = label.rsplit("/", 1)  # a trajectory may be a scenario file's path
        trajectory = _trajectory_label(trajectory)
        reacquire = (
            f"{cell['reacquire_s_median']:.1f} / {cell['reacquire_s_max']:.1f}"
            if cell["reacquire_s_median"] is not None
            else "-"
        )
        lines.append(
            f"| {trajectory} | {method} | {cell['runs_with_loss']}/{cell['runs']} | {cell['permanent_losses']} | "
            f"{cell['lost_for_good_truth']} | {cell['losses']} | {reacquire} | {_interval(cell, 'mean_error_m')} | "
            f"{_interval(cell, 'max_error_m')} | {cell['step_ms_median']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def _trajectory_label(trajectory: str) -> str:
    """A scenario's name, or a scenario file's stem."""
    return Path(trajectory).stem if trajectory.endswith(".toml") else trajectory


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_losses(cells: dict, options: RobustnessOptions, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(1, len(options.trajectories), figsize=(4.2 * len(options.trajectories), 3.6), sharey=True)
    axes = np.atleast_1d(axes)
    x = np.arange(len(options.methods))
    for ax, trajectory in zip(axes, options.trajectories, strict=True):
        cell = [cells[f"{trajectory}/{m}"] for m in options.methods]
        ax.bar(x - 0.2, [c["runs_with_loss"] / c["runs"] for c in cell], 0.4, label="runs with a loss")
        ax.bar(x + 0.2, [c["permanent_losses"] / c["runs"] for c in cell], 0.4, label="ended lost")
        ax.set_xticks(x, options.methods, rotation=45, ha="right")
        ax.set_title(_trajectory_label(trajectory))
        ax.set_ylim(0, 1)
    axes[0].set_ylabel(f"fraction of {options.runs} runs")
    axes[0].legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_errors(cells: dict, options: RobustnessOptions, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(1, len(options.trajectories), figsize=(4.2 * len(options.trajectories), 3.6))
    axes = np.atleast_1d(axes)
    x = np.arange(len(options.methods))
    for ax, trajectory in zip(axes, options.trajectories, strict=True):
        cell = [cells[f"{trajectory}/{m}"] for m in options.methods]
        means = np.array([c["mean_error_m"] for c in cell])
        low = means - np.array([c["mean_error_m_ci95"][0] for c in cell])
        high = np.array([c["mean_error_m_ci95"][1] for c in cell]) - means
        ax.bar(x, means, 0.6, yerr=[low, high], capsize=3)
        ax.set_yscale("log")
        ax.set_xticks(x, options.methods, rotation=45, ha="right")
        ax.set_title(_trajectory_label(trajectory))
    axes[0].set_ylabel("mean tracking error (m), 95 % CI")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
