"""The planner experiments of Hausman et al. 2016, Sec. IV-A: Table I and Figs. 4, 6 and 7.

Each experiment runs a grid of seeded closed-loop simulations (run ``k`` of a cell uses
seed ``seed + k``) and writes ``DIR/<name>.json`` (per cell: per-run metrics and the
over-run summary), ``DIR/<name>.md`` (a table; for Table I beside the paper's values and
relative factors) and figures: error and target covariance over time with 95 % bands per
method, and the top view of run 0 of each cell.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from occtrack.experiments.paper_values import TABLE1
from occtrack.experiments.planner_runs import (
    Cell,
    calibrate_samples,
    run_grid,
    with_overrides,
    with_pruning,
    with_samples,
)
from occtrack.experiments.statistics import confidence_interval, paired_difference
from occtrack.metrics import run_metrics, summarize
from occtrack.scenario import load_scenario, scenario_from_mapping, scenario_to_mapping

TRAJECTORIES = ("figure8", "spiral", "random_walk")
TABLE1_TRAJECTORIES = (*TRAJECTORIES, "random_walk_persistent")
TABLE1_METHODS = ("ours", "no-occlusion", "random", "lattice", "level-based", "hover")


@dataclass(frozen=True)
class ExperimentOptions:
    runs: int = 10
    seed: int = 0
    steps: int | None = None
    workers: int = 2
    samples: int | None = None  # None: calibrated to the SQP's step time
    quiet: bool = False
    pruning: str | None = None  # planner.pruning of every scenario (on, off, auto); None: the scenario's
    #: Dotted scenario keys set in every scenario (``--set``), e.g. ``("planner.guard_time", 0.0)``.
    overrides: tuple[tuple[str, object], ...] = ()


def _scenario(name: str, options: ExperimentOptions):
    """The shipped scenario ``name`` with ``options``' pruning and ``--set`` overrides."""
    return with_overrides(with_pruning(load_scenario(name), options.pruning), options.overrides)


def _settings_line(options: ExperimentOptions) -> list[str]:
    """A Markdown line naming the ``--set`` overrides, if any."""
    if not options.overrides:
        return []
    return ["", "Scenario keys set in every cell: " + ", ".join(f"`{k} = {v!r}`" for k, v in options.overrides) + "."]


def _grid(groups: dict[str, tuple], options: ExperimentOptions) -> dict[str, list]:
    """``groups``: label -> (scenario, method). Returns label -> list of run logs."""
    from tqdm import tqdm

    cells = [
        Cell(label, scenario, method, options.seed + k, options.steps)
        for label, (scenario, method) in groups.items()
        for k in range(options.runs)
    ]
    with tqdm(total=len(cells), unit="run", disable=options.quiet, file=sys.stderr) as bar:

        def done(cell, log):
            metrics = run_metrics(log)
            bar.write(
                f"{cell.label} seed {cell.seed}: mean error {metrics['mean_error_m']:.4f} m, max "
                f"{metrics['max_error_m']:.4f} m"
            )
            bar.update()

        logs = run_grid(cells, options.workers, done)
    grouped: dict[str, list] = {label: [] for label in groups}
    for cell, log in zip(cells, logs, strict=True):
        grouped[cell.label].append(log)
    return grouped


def _summaries(grouped: dict[str, list]) -> dict[str, dict]:
    result = {}
    for label, logs in grouped.items():
        runs = [run_metrics(log) for log in logs]
        result[label] = {"runs": runs, **summarize(runs)}
    return result


def _write(out: Path, name: str, payload: dict, markdown: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(payload, indent=2, allow_nan=True) + "\n")
    (out / f"{name}.md").write_text(markdown)


def _figures(
    out: Path, name: str, grouped: dict[str, list], scenarios: dict, panels: dict[str, list[str]]
) -> list[str]:
    from occtrack.plots import plot_comparison, plot_top_view

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for panel, labels in panels.items():
        path = out / f"{name}_{panel}.png"
        plot_comparison({label: grouped[label] for label in labels}, path, f"{name}: {panel}")
        paths.append(str(path))
    for label, logs in grouped.items():
        path = out / f"{name}_top_{label.replace('/', '_')}.png"
        plot_top_view(logs[0], scenarios[label], path)
        paths.append(str(path))
    return paths


def _fmt(mean: float, std: float) -> str:
    return f"{mean:.2g} ± {std:.2g}"


def _per_seed(grouped: dict[str, list], label: str, key: str) -> list[float]:
    return [run_metrics(log)[key] for log in sorted(grouped[label], key=lambda log: log.seed)]


def _ci(values) -> str:
    mean, low, high = confidence_interval(values)
    return f"{mean:.3g} [{low:.3g}, {high:.3g}]"


def table1(out: Path, options: ExperimentOptions, methods=TABLE1_METHODS, trajectories=TABLE1_TRAJECTORIES) -> dict:
    """Table I: 3 quadrotors x trajectories x methods: mean and max tracking error with 95 %
    intervals, mean squared error, mean target covariance trace, the paper's values, and the
    paired per-seed difference of ``ours`` against every other method."""
    scenarios = {name: _scenario(name, options) for name in trajectories}
    samples = options.samples
    sqp_ms = None
    if samples is None and any(m in ("random", "lattice") for m in methods):
        samples, sqp_ms = calibrate_samples(scenarios[trajectories[0]])
    groups, labelled = {}, {}
    for trajectory, scenario in scenarios.items():
        if samples is not None:
            scenario = with_samples(scenario, samples)
        for method in methods:
            label = f"{trajectory}/{method}"
            groups[label] = (scenario, method)
            labelled[label] = scenario
    grouped = _grid(groups, options)
    summary = _summaries(grouped)
    keys = (
        ("mean error (m)", "mean_error_m"),
        ("max error (m)", "max_error_m"),
        ("mean squared error (m²)", "mean_squared_error_m2"),
        ("mean tr(Σ_target) (m²)", "mean_target_cov_trace"),
    )
    lines = [
        "# Table I: 3 quadrotors, tracking error: mean over runs [95 % confidence interval]",
        "",
        f"{options.runs} runs per cell, seeds {options.seed}..{options.seed + options.runs - 1}; sampling "
        f"planners use K = {samples} candidates"
        + (f" (calibrated to the SQP's median step of {sqp_ms:.1f} ms)" if sqp_ms else "")
        + ". `hover` (no control) shows how hard each trajectory is; `random_walk_persistent` is not in "
        "the paper. Paper values are mean ± std over its 10 runs.",
        *_settings_line(options),
        "",
        "| trajectory | metric | " + " | ".join(methods) + " |",
        "| --- | --- | " + " | ".join("---" for _ in methods) + " |",
    ]
    paired: dict[str, dict] = {}
    for trajectory in trajectories:
        for metric, key in keys:
            cells = [_ci(_per_seed(grouped, f"{trajectory}/{m}", key)) for m in methods]
            lines.append(f"| {trajectory} | {metric} | " + " | ".join(cells) + " |")
            paper_key = {"mean_error_m": "mean", "max_error_m": "max"}.get(key)
            if paper_key and trajectory in TABLE1:
                paper = TABLE1[trajectory]
                row = [_fmt(*paper[m][paper_key]) if m in paper else "n/a" for m in methods]
                lines.append(f"| {trajectory} | {metric}, paper | " + " | ".join(row) + " |")
        if "ours" in methods:
            ours = _per_seed(grouped, f"{trajectory}/ours", "mean_error_m")
            for method in methods:
                if method == "ours":
                    continue
                paired[f"{trajectory}/ours-{method}"] = paired_difference(
                    ours, _per_seed(grouped, f"{trajectory}/{method}", "mean_error_m")
                )
            row = ["-" if m == "ours" else _paired_text(paired[f"{trajectory}/ours-{m}"]) for m in methods]
            lines.append(f"| {trajectory} | ours − method, mean error (m) | " + " | ".join(row) + " |")
    lines += ["", PAPER_SCALE_NOTE]
    figures = _figures(out, "table1", grouped, labelled, {t: [f"{t}/{m}" for m in methods] for t in trajectories})
    if "level-based" in methods and "figure8" in trajectories:
        figures.append(
            str(plot_level_topology(labelled["figure8/level-based"], options.seed, out / "fig8_topology.png"))
        )
    payload = {
        "experiment": "table1",
        "samples": samples,
        "sqp_ms_calibration": sqp_ms,
        "cells": summary,
        "paired_mean_error_m": paired,
        "overrides": dict(options.overrides),
        "paper": TABLE1,
        "figures": figures,
    }
    _write(out, "table1", payload, "\n".join(lines) + "\n")
    return payload


def _paired_text(result: dict) -> str:
    low, high = result["ci"]
    mark = {"lower": " (ours lower)", "higher": " (ours higher)", "n.s.": " (n.s.)"}[result["verdict"]]
    return f"{result['mean']:+.3g} [{low:+.3g}, {high:+.3g}]{mark}"


#: Why the paper's millimetre values are below ours, stated as a hypothesis.
PAPER_SCALE_NOTE = (
    "The paper's errors (0.5-3.7 mm) are below what a Kalman filter can reach with its stated noise: "
    "with σ = 2 cm growing with d⁴ and three observers at 10 Hz, an idealised filter with perfectly "
    "known observer positions gives 10-16 mm on these paths. A hypothesis, not a fact: the paper's "
    "values may be a squared error or a covariance trace labelled in metres; compare them with the "
    "mean squared error and mean trace rows above."
)


def plot_level_topology(scenario, seed: int, path: Path) -> Path:
    """Paper Fig. 8: the level of every quadrotor over time for the level-based method (one run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from occtrack.models import TeamModel
    from occtrack.sim.planner_registry import make_planner
    from occtrack.sim.run import planner_rng, simulate

    planner = make_planner("level-based", scenario, TeamModel.from_scenario(scenario), planner_rng(seed))
    simulate(scenario, planner, seed)
    history = planner.topology_history
    n = scenario.n_quads
    levels = np.array([[next(k for k, level in enumerate(top) if q in level) for q in range(n)] for top in history])
    t = np.arange(len(history)) * scenario.dt
    fig, ax = plt.subplots(figsize=(7, 3))
    for q in range(n):
        ax.step(t, levels[:, q] + 0.06 * (q - (n - 1) / 2), where="post", label=f"q{q}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("level (0: top)")
    ax.invert_yaxis()
    ax.set_yticks(range(n))
    ax.set_title(f"{scenario.name}: level-based topology over time (paper Fig. 8), seed {seed}")
    ax.legend(loc="upper right", ncol=n, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _simple_table(title: str, summary: dict, options: ExperimentOptions) -> str:
    lines = [
        f"# {title}",
        *_settings_line(options),
        "",
        "| cell | mean error (m) | max error (m) | mean tr(Sigma_target) (m^2) | step (ms) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for label, cell in summary.items():
        lines.append(
            f"| {label} | {_fmt(cell['mean_error_m'], cell['mean_error_m_std'])} | "
            f"{_fmt(cell['max_error_m'], cell['max_error_m_std'])} | {cell['mean_target_cov_trace']:.3g} | "
            f"{cell['step_ms_median']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def paired_cells(summary: dict, pairs: list[tuple[str, str]]) -> dict[str, dict]:
    """Per pair ``(a, b)`` of cells, the paired per-seed difference of their mean errors, ``a - b``."""

    def per_seed(label):
        return [r["mean_error_m"] for r in sorted(summary[label]["runs"], key=lambda r: r["seed"])]

    return {f"{a} − {b}": paired_difference(per_seed(a), per_seed(b)) for a, b in pairs}


def _paired_lines(paired: dict[str, dict]) -> list[str]:
    lines = ["", "| comparison | mean error, paired per seed (m) [95 % interval] |", "| --- | --- |"]
    return lines + [f"| {label} | {_paired_text(result)} |" for label, result in paired.items()]


def _variants(
    name: str,
    base: str,
    variants: dict[str, dict],
    method: str,
    out: Path,
    options: ExperimentOptions,
    title: str,
    pairs: list[tuple[str, str]],
) -> dict:
    base_mapping = scenario_to_mapping(_scenario(base, options))
    groups, labelled = {}, {}
    for label, change in variants.items():
        mapping = _merge(base_mapping, change)
        scenario = scenario_from_mapping(mapping)
        groups[label] = (scenario, method)
        labelled[label] = scenario
    grouped = _grid(groups, options)
    summary = _summaries(grouped)
    figures = _figures(out, name, grouped, labelled, {"all": list(variants)})
    paired = paired_cells(summary, pairs)
    payload = {
        "experiment": name,
        "method": method,
        "cells": summary,
        "paired_mean_error_m": paired,
        "figures": figures,
        "overrides": dict(options.overrides),
    }
    markdown = _simple_table(title, summary, options) + "\n".join(_paired_lines(paired)) + "\n"
    _write(out, name, payload, markdown)
    return payload


def _merge(base: dict, change: dict) -> dict:
    merged = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for key, value in change.items():
        if isinstance(value, dict):
            merged[key] = {**merged.get(key, {}), **value}
        else:
            merged[key] = value
    return merged


def fig4(out: Path, options: ExperimentOptions, horizons=(2, 5, 10)) -> dict:
    """Fig. 4: horizons 2, 5 and 10 on the figure eight with 3 quadrotors; each horizon against
    the first, paired per seed."""
    variants = {f"h={h}": {"planner": {"horizon": h}} for h in horizons}
    labels = list(variants)
    pairs = [(label, labels[0]) for label in labels[1:]]
    title = "Fig. 4: time horizons, figure eight, 3 quadrotors"
    return _variants("fig4", "figure8", variants, "ours", out, options, title, pairs)


def fig6(out: Path, options: ExperimentOptions, teams=(1, 3, 5)) -> dict:
    """Fig. 6: 1, 3 and 5 quadrotors on the figure eight (default start layout); each team against
    the next smaller, paired per seed."""
    variants = {f"n={n}": {"quadrotors": {"count": n, "initial_positions": []}} for n in teams}
    labels = list(variants)
    pairs = list(zip(labels[1:], labels[:-1], strict=True))
    title = "Fig. 6: number of quadrotors, figure eight"
    return _variants("fig6", "figure8", variants, "ours", out, options, title, pairs)


def fig7(out: Path, options: ExperimentOptions, trajectories=TRAJECTORIES) -> dict:
    """Fig. 7: with and without occlusion reasoning on the three trajectories."""
    scenarios = {name: _scenario(name, options) for name in trajectories}
    groups = {f"{t}/{m}": (scenarios[t], m) for t in trajectories for m in ("no-occlusion", "ours")}
    grouped = _grid(groups, options)
    summary = _summaries(grouped)
    figures = _figures(
        out,
        "fig7",
        grouped,
        {label: scenarios[label.split("/")[0]] for label in groups},
        {t: [f"{t}/no-occlusion", f"{t}/ours"] for t in trajectories},
    )
    paired = paired_cells(summary, [(f"{t}/ours", f"{t}/no-occlusion") for t in trajectories])
    payload = {
        "experiment": "fig7",
        "cells": summary,
        "paired_mean_error_m": paired,
        "figures": figures,
        "overrides": dict(options.overrides),
    }
    title = "Fig. 7: with and without occlusion reasoning, 3 quadrotors"
    _write(out, "fig7", payload, _simple_table(title, summary, options) + "\n".join(_paired_lines(paired)) + "\n")
    return payload


EXPERIMENTS = {"table1": table1, "fig4": fig4, "fig6": fig6, "fig7": fig7}
#: The shipped scenarios each experiment starts from.
EXPERIMENT_SCENARIOS = {
    "table1": TABLE1_TRAJECTORIES,
    "fig4": ("figure8",),
    "fig6": ("figure8",),
    "fig7": TRAJECTORIES,
}


def check_overrides(name: str, options: ExperimentOptions) -> None:
    """Apply ``options``' overrides to every scenario of experiment ``name``: an
    :class:`occtrack.errors.InputError` naming the key for a bad one, before any run."""
    for scenario in EXPERIMENT_SCENARIOS[name]:
        _scenario(scenario, options)
