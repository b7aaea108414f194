"""``occtrack experiment decentralised``: each quadrotor planning for itself against the centralised planner.

The paper's first item of future work (Hausman et al. 2016, Sec. V). On the three paper
trajectories (figure eight, spiral, random walk) with 3 and 10 quadrotors, every variant runs
the same seeds as the centralised ``ours`` (run ``k`` uses seed ``seed + k``, so a variant and
``ours`` face the same target path and the same noise draws wherever their decisions allow):

* ``decentralised`` at K = 1, 2 and 4 best-response rounds per MPC step, no plan loss;
* ``decentralised`` at K = 2 with 10, 30 and 50 % of the announced plans lost.

Per cell: mean and max tracking error (mean over runs with a 95 % Student-t interval), the
paired per-seed difference to ``ours`` with its interval, the ratio of the mean errors, the
median step time of the whole team (all agents in one process) and of one agent. Writes
``decentralised.json``, ``decentralised.md``, ``decentralised_errors.png`` (error ratio to ``ours``
per variant) and ``decentralised_loss.png`` (the ratio against the plan loss).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occtrack.experiments.planner_runs import Cell, run_grid
from occtrack.experiments.statistics import confidence_interval, paired_difference
from occtrack.metrics import run_metrics
from occtrack.scenario import load_scenario, scenario_from_mapping, scenario_to_mapping

TRAJECTORIES = ("figure8", "spiral", "random_walk")
TEAMS = (3, 10)
ROUNDS = (1, 2, 4)
LOSSES = (0.1, 0.3, 0.5)
#: K of the plan-loss variants.
LOSS_ROUNDS = 2
CENTRALISED = "ours"
#: Goals of issue 13 at K = 2, 3 quadrotors: mean error at most this factor of ``ours``'s.
GOAL_NO_LOSS, GOAL_LOSS_30 = 1.15, 1.25


@dataclass(frozen=True)
class Variant:
    """One planner set-up of the grid: ``ours``, or ``decentralised`` with ``rounds`` and ``loss``."""

    label: str
    method: str
    rounds: int = LOSS_ROUNDS
    loss: float = 0.0


def variants(rounds=ROUNDS, losses=LOSSES) -> tuple[Variant, ...]:
    out = [Variant(CENTRALISED, CENTRALISED)]
    out += [Variant(f"K={k}", "decentralised", k) for k in rounds]
    out += [Variant(f"K={LOSS_ROUNDS}, loss {round(100 * p)} %", "decentralised", LOSS_ROUNDS, p) for p in losses]
    return tuple(out)


@dataclass(frozen=True)
class DecentralisedExperimentOptions:
    runs: int = 10
    seed: int = 0
    steps: int | None = None
    workers: int = 2
    quiet: bool = False
    trajectories: tuple[str, ...] = TRAJECTORIES
    teams: tuple[int, ...] = TEAMS


def scenario_for(trajectory: str, team: int, variant: Variant):
    """The shipped ``trajectory`` scenario with ``team`` quadrotors (the default start layout when
    it differs from the file's) and ``variant``'s planner keys."""
    mapping = scenario_to_mapping(load_scenario(trajectory))
    if team != mapping["quadrotors"]["count"]:
        mapping["quadrotors"].update(count=team, initial_positions=[])
    mapping["planner"].update(rounds=variant.rounds, plan_loss=variant.loss)
    return scenario_from_mapping(mapping)


def _cells(options: DecentralisedExperimentOptions, grid: tuple[Variant, ...]) -> list[Cell]:
    return [
        Cell(
            f"{trajectory}/n={team}/{variant.label}",
            scenario_for(trajectory, team, variant),
            variant.method,
            options.seed + k,
            options.steps,
        )
        for trajectory in options.trajectories
        for team in options.teams
        for variant in grid
        for k in range(options.runs)
    ]


def cell_summary(runs: list[dict], reference: list[dict]) -> dict:
    """Over-run figures of one cell and its paired comparison with ``reference`` (``ours``, same seeds)."""
    mean_error = confidence_interval([r["mean_error_m"] for r in runs])
    max_error = confidence_interval([r["max_error_m"] for r in runs])
    ours = float(np.mean([r["mean_error_m"] for r in reference]))
    agents = [r["agent_step_ms_median"] for r in runs if "agent_step_ms_median" in r]
    return {
        "runs": len(runs),
        "mean_error_m": mean_error[0],
        "mean_error_m_ci95": [mean_error[1], mean_error[2]],
        "max_error_m": max_error[0],
        "max_error_m_ci95": [max_error[1], max_error[2]],
        "mean_error_vs_ours": paired_difference(
            [r["mean_error_m"] for r in runs], [r["mean_error_m"] for r in reference]
        ),
        "max_error_vs_ours": paired_difference([r["max_error_m"] for r in runs], [r["max_error_m"] for r in reference]),
        "mean_error_ratio": mean_error[0] / ours if ours > 0 else math.nan,
        "step_ms_median": float(np.median([r["step_ms_median"] for r in runs])),
        "agent_step_ms_median": float(np.median(agents)) if agents else None,
        "runs_with_loss": sum(1 for r in runs if r["losses"]),
    }


def run_decentralised_experiment(out: Path, options: DecentralisedExperimentOptions) -> dict:
    """Run the grid, write the JSON, the Markdown table and the figures; returns the payload."""
    from tqdm import tqdm

    grid = variants()
    cells = _cells(options, grid)
    with tqdm(total=len(cells), unit="run", disable=options.quiet, file=sys.stderr) as bar:
        logs = run_grid(cells, options.workers, lambda cell, log: bar.update())
    metrics: dict[str, list[dict]] = {}
    for cell, log in zip(cells, logs, strict=True):
        metrics.setdefault(cell.label, []).append(run_metrics(log))
    summary = {}
    for trajectory in options.trajectories:
        for team in options.teams:
            prefix = f"{trajectory}/n={team}"
            reference = metrics[f"{prefix}/{CENTRALISED}"]
            for variant in grid:
                runs = metrics[f"{prefix}/{variant.label}"]
                summary[f"{prefix}/{variant.label}"] = {
                    "trajectory": trajectory,
                    "team": team,
                    "method": variant.method,
                    "rounds": variant.rounds if variant.method != CENTRALISED else None,
                    "plan_loss": variant.loss,
                    **cell_summary(runs, reference),
                    "per_run": runs,
                }
    out.mkdir(parents=True, exist_ok=True)
    figures = [str(plot_ratios(summary, options, grid, out / "decentralised_errors.png"))]
    figures.append(str(plot_loss(summary, options, out / "decentralised_loss.png")))
    payload = {
        "experiment": "decentralised",
        "runs": options.runs,
        "seeds": [options.seed, options.seed + options.runs - 1],
        "goals": goals(summary, options),
        "cells": summary,
        "figures": figures,
    }
    (out / "decentralised.json").write_text(json.dumps(payload, indent=2, allow_nan=True) + "\n")
    (out / "decentralised.md").write_text(markdown_table(summary, options, payload["goals"]))
    return payload


def goals(summary: dict, options: DecentralisedExperimentOptions) -> dict:
    """Issue 13's error goals on every trajectory with 3 quadrotors (absent teams are skipped)."""
    if 3 not in options.teams:
        return {}
    result = {}
    for trajectory in options.trajectories:
        no_loss = summary[f"{trajectory}/n=3/K={LOSS_ROUNDS}"]["mean_error_ratio"]
        lossy = summary.get(f"{trajectory}/n=3/K={LOSS_ROUNDS}, loss 30 %", {}).get("mean_error_ratio", math.nan)
        result[trajectory] = {
            "ratio_k2": no_loss,
            "met_k2": bool(no_loss <= GOAL_NO_LOSS),
            "ratio_k2_loss30": lossy,
            "met_k2_loss30": bool(lossy <= GOAL_LOSS_30),
        }
    return result


def _interval(cell: dict, key: str) -> str:
    low, high = cell[f"{key}_ci95"]
    return f"{cell[key]:.4f} [{low:.4f}, {high:.4f}]"


def _paired(result: dict) -> str:
    low, high = result["ci"]
    return f"{result['mean']:+.4f} [{low:+.4f}, {high:+.4f}] ({result['verdict']})"


def markdown_table(summary: dict, options: DecentralisedExperimentOptions, goal: dict) -> str:
    lines = [
        "# Decentralised planning against the centralised planner",
        "",
        f"{options.runs} runs per cell, seeds {options.seed}..{options.seed + options.runs - 1}, the same for "
        "every variant. Errors in m: mean over runs [95 % interval]; vs ours: paired per-seed difference "
        "[95 % interval] (lower / higher / n.s.); ratio: mean error over ours's. Step: median wall time of one "
        "MPC step of the whole team in one process; agent: of one quadrotor (its set-up and best responses).",
        "",
        "| trajectory | n | variant | mean error | vs ours | ratio | max error | vs ours | step (ms) | agent (ms) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label, cell in summary.items():
        trajectory, team, variant = label.split("/", 2)
        agent = "-" if cell["agent_step_ms_median"] is None else f"{cell['agent_step_ms_median']:.1f}"
        lines.append(
            f"| {trajectory} | {team[2:]} | {variant} | {_interval(cell, 'mean_error_m')} | "
            f"{_paired(cell['mean_error_vs_ours'])} | {cell['mean_error_ratio']:.3f} | "
            f"{_interval(cell, 'max_error_m')} | {_paired(cell['max_error_vs_ours'])} | "
            f"{cell['step_ms_median']:.1f} | {agent} |"
        )
    if goal:
        lines += ["", f"Goals (3 quadrotors, K = {LOSS_ROUNDS}): mean error ratio <= {GOAL_NO_LOSS} without loss, "]
        lines[-1] += f"<= {GOAL_LOSS_30} with 30 % plan loss."
        lines += [
            "",
            "| trajectory | ratio, no loss | met | ratio, 30 % loss | met |",
            "| --- | --- | --- | --- | --- |",
        ]
        for trajectory, g in goal.items():
            lines.append(
                f"| {trajectory} | {g['ratio_k2']:.3f} | {'yes' if g['met_k2'] else 'no'} | "
                f"{g['ratio_k2_loss30']:.3f} | {'yes' if g['met_k2_loss30'] else 'no'} |"
            )
    return "\n".join(lines) + "\n"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_ratios(summary: dict, options: DecentralisedExperimentOptions, grid, path: Path) -> Path:
    """Mean error over ours's per variant, one panel per team size, a bar group per trajectory."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(options.teams), figsize=(5.5 * len(options.teams), 3.8), squeeze=False)
    decentralised = [v for v in grid if v.method != CENTRALISED]
    width = 0.8 / max(len(options.trajectories), 1)
    x = np.arange(len(decentralised))
    for ax, team in zip(axes[0], options.teams, strict=True):
        for j, trajectory in enumerate(options.trajectories):
            ratios = [summary[f"{trajectory}/n={team}/{v.label}"]["mean_error_ratio"] for v in decentralised]
            ax.bar(x + (j - (len(options.trajectories) - 1) / 2) * width, ratios, width, label=trajectory)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.axhline(GOAL_NO_LOSS, color="tab:red", lw=0.8, ls="--")
        ax.set_xticks(x, [v.label for v in decentralised], rotation=30, ha="right")
        ax.set_title(f"{team} quadrotors")
        ax.set_ylabel("mean error / ours's")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_loss(summary: dict, options: DecentralisedExperimentOptions, path: Path) -> Path:
    """Mean error over ours's against the plan loss (K = 2), one line per trajectory and team."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    losses = (0.0, *LOSSES)
    for trajectory in options.trajectories:
        for team in options.teams:
            labels = [f"K={LOSS_ROUNDS}"] + [f"K={LOSS_ROUNDS}, loss {round(100 * p)} %" for p in LOSSES]
            ratios = [summary[f"{trajectory}/n={team}/{label}"]["mean_error_ratio"] for label in labels]
            ax.plot([100 * p for p in losses], ratios, marker="o", label=f"{trajectory}, n={team}")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(GOAL_LOSS_30, color="tab:red", lw=0.8, ls="--")
    ax.set_xlabel("plan loss (%)")
    ax.set_ylabel("mean error / ours's")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
