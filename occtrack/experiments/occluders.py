"""``occtrack experiment occluders``: does a planner route around the static occluders?

One scenario with ``[[occluders]]`` (default ``scenarios/wall_loop.toml``) and the same scenario
without them, each with every method over ``runs`` seeds (run ``k`` uses seed ``seed + k``).
Per run, from the true positions of the simulator and the scenario's occluders (also in the
runs without them, where they say what the same positions would have lost):

* ``target_behind_occluder``: per quadrotor, the fraction of steps ``1..K`` on which the target
  is inside its camera's frustum and in an occluder's shadow (the simulator's truth test,
  :func:`occluder_shadows`);
* ``across_occluder``: per quadrotor, the fraction of steps on which the ground segment from the
  quadrotor to the target crosses an occluder's footprint (it is on the other side of a wall);
* ``quads_behind_occluder_global``: the fraction of (step, quadrotor) pairs on which the
  quadrotor is inside the global camera's frustum but in an occluder's shadow;
* ``target_seen``: the fraction of steps on which some quadrotor truly saw the target;
* the tracking error (mean, max) and losses, with per-seed paired differences of the mean error.

Writes ``occluders.json``, ``occluders.md``, ``occluders_timeline.png`` (seed ``seed``: per
quadrotor, when it saw the target, when the wall hid it, when it was across the wall) and
``occluders_top_<variant>_<method>.png`` (top views of seed ``seed``).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occtrack.experiments.statistics import confidence_interval, paired_difference

VARIANTS = ("occluders", "none")


@dataclass(frozen=True)
class OccluderOptions:
    scenario: str = "wall_loop"
    runs: int = 10
    seed: int = 0
    steps: int | None = None
    workers: int = 2
    quiet: bool = False
    methods: tuple[str, ...] = ("ours", "no-occlusion")


def occluder_shadows(model, log) -> tuple[np.ndarray, np.ndarray]:
    """``(in_view, hidden)``, each ``(K, n_measurements)`` bool at steps ``1..K``: the body inside
    its camera's frustum, and inside it but in the shadow of one of ``model.prisms`` (the
    quadrotors' own shadows left out), at the run's true positions."""
    from occtrack.geometry.view import signed_distance_to_view
    from occtrack.models import GLOBAL_CAMERA, TARGET

    quads = log.quads_true[1:]  # (K, n, 3)
    target = np.concatenate([log.target_true[1:, :2], np.zeros((len(quads), 1))], axis=1)
    in_view = np.zeros((len(quads), len(model.measurements)), dtype=bool)
    hidden = np.zeros_like(in_view)
    for column, m in enumerate(model.measurements):
        camera = (
            np.broadcast_to(model.global_camera, quads[:, 0].shape) if m.camera == GLOBAL_CAMERA else quads[:, m.camera]
        )
        body = target if m.body == TARGET else quads[:, m.body]
        view = model.camera_model(m.camera).view
        frustum = signed_distance_to_view(list(camera.T), list(body.T), [], view, model.body_radius)
        shadowed = signed_distance_to_view(list(camera.T), list(body.T), [], view, model.body_radius, model.prisms)
        in_view[:, column] = np.asarray(frustum) < 0.0
        hidden[:, column] = in_view[:, column] & (np.asarray(shadowed) >= 0.0)
    return in_view, hidden


def across_occluders(scenario, log) -> np.ndarray:
    """``(K, n)`` bool: the ground segment from each quadrotor to the target at steps ``1..K``
    crosses the footprint of one of ``scenario.occluders`` (shapely)."""
    import shapely

    quads = log.quads_true[1:, :, :2]
    target = np.broadcast_to(log.target_true[1:, None, :2], quads.shape)
    lines = shapely.linestrings(np.stack([quads, target], axis=2).reshape(-1, 2, 2))
    crossed = np.zeros(len(lines), dtype=bool)
    for occluder in scenario.occluders:
        crossed |= shapely.intersects(lines, shapely.Polygon(occluder.polygon))
    return crossed.reshape(quads.shape[:2])


def run_one(task: tuple) -> dict:
    """Simulate one (variant, method, seed); its metrics, the per-step flags of the timeline and,
    for the first seed, its log."""
    from occtrack.metrics import run_metrics
    from occtrack.models import GLOBAL_CAMERA, TARGET, TeamModel
    from occtrack.scenario import load_scenario
    from occtrack.sim.planner_registry import make_planner
    from occtrack.sim.run import planner_rng, simulate

    scenario_name, variant, method, seed, steps, first_seed = task
    walled = load_scenario(scenario_name)
    scenario = walled if variant == "occluders" else walled.replace(occluders=())
    planner = make_planner(method, scenario, TeamModel.from_scenario(scenario), planner_rng(seed))
    log = simulate(scenario, planner, seed, steps)
    walled_model = TeamModel.from_scenario(walled)
    in_view, hidden = occluder_shadows(walled_model, log)
    n = log.quads_true.shape[1]
    target_columns = [i for i, m in enumerate(walled_model.measurements) if m.body == TARGET and m.camera >= 0]
    global_columns = [i for i, m in enumerate(walled_model.measurements) if m.camera == GLOBAL_CAMERA and m.body >= 0]
    across = across_occluders(walled, log)
    metrics = run_metrics(log)
    seen = log.visible[:, [log.measurement_labels.index(f"q{i}->target") for i in range(n)]]
    return {
        "variant": variant,
        "method": method,
        "seed": seed,
        "mean_error_m": metrics["mean_error_m"],
        "max_error_m": metrics["max_error_m"],
        "losses": metrics["losses"],
        "lost_at_end": metrics["lost_at_end"],
        "step_ms_median": metrics["step_ms_median"],
        "target_seen": float(seen.any(axis=1).mean()),
        "target_behind_occluder": hidden[:, target_columns].mean(axis=0).tolist(),
        "across_occluder": across.mean(axis=0).tolist(),
        "quads_behind_occluder_global": float(hidden[:, global_columns].mean()) if global_columns else 0.0,
        "altitude_median_m": np.median(log.quads_true[1:, :, 2], axis=0).tolist(),
        "timeline": {
            "seen": seen.T.tolist(),
            "hidden": hidden[:, target_columns].T.tolist(),
            "across": across.T.tolist(),
        },
        "log": log if seed == first_seed else None,  # for the top views
    }


def _pool_map(function, tasks: list, workers: int, quiet: bool) -> list:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    results = []
    with tqdm(total=len(tasks), unit="run", disable=quiet, file=sys.stderr) as bar:
        if workers <= 1:
            for task in tasks:
                results.append(function(task))
                bar.update()
        else:
            with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
                for result in pool.map(function, tasks, chunksize=1):
                    results.append(result)
                    bar.update()
    return results


def cell_summary(runs: list[dict]) -> dict:
    error = confidence_interval([r["mean_error_m"] for r in runs])
    return {
        "runs": len(runs),
        "mean_error_m": error[0],
        "mean_error_m_ci95": [error[1], error[2]],
        "max_error_m": float(np.mean([r["max_error_m"] for r in runs])),
        "runs_with_loss": sum(1 for r in runs if r["losses"]),
        "target_seen": float(np.mean([r["target_seen"] for r in runs])),
        "target_behind_occluder": np.mean([r["target_behind_occluder"] for r in runs], axis=0).tolist(),
        "across_occluder": np.mean([r["across_occluder"] for r in runs], axis=0).tolist(),
        "quads_behind_occluder_global": float(np.mean([r["quads_behind_occluder_global"] for r in runs])),
        "altitude_median_m": float(np.median([r["altitude_median_m"] for r in runs])),
        "step_ms_median": float(np.median([r["step_ms_median"] for r in runs])),
    }


def run_occluder_experiment(out: Path, options: OccluderOptions) -> dict:
    """Run the grid, write the JSON, the Markdown table and the figures; returns the payload."""
    from occtrack.scenario import load_scenario

    scenario = load_scenario(options.scenario)
    tasks = [
        (options.scenario, variant, method, options.seed + k, options.steps, options.seed)
        for variant in VARIANTS
        for method in options.methods
        for k in range(options.runs)
    ]
    results = _pool_map(run_one, tasks, options.workers, options.quiet)
    first = {(r["variant"], r["method"]): r for r in results if r["seed"] == options.seed}
    cells, differences = {}, {}
    for variant in VARIANTS:
        for method in options.methods:
            runs = [r for r in results if r["variant"] == variant and r["method"] == method]
            per_run = [{k: v for k, v in r.items() if k not in ("timeline", "log")} for r in runs]
            cells[f"{variant}/{method}"] = {**cell_summary(runs), "per_run": per_run}
        base = options.methods[0]
        for method in options.methods[1:]:
            pair = [cells[f"{variant}/{m}"]["per_run"] for m in (base, method)]
            differences[f"{variant}/{base}-{method}"] = paired_difference(
                [r["mean_error_m"] for r in pair[0]], [r["mean_error_m"] for r in pair[1]]
            )
    out.mkdir(parents=True, exist_ok=True)
    from occtrack.experiments.occluder_plots import plot_timelines, plot_top_views

    figures = [str(plot_timelines(first, options, out / "occluders_timeline.png"))]
    figures += [str(p) for p in plot_top_views(first, scenario, out)]
    payload = {
        "experiment": "occluders",
        "scenario": scenario.name,
        "runs": options.runs,
        "seeds": [options.seed, options.seed + options.runs - 1],
        "cells": cells,
        "paired_mean_error_m": differences,
        "figures": figures,
    }
    (out / "occluders.json").write_text(json.dumps(payload, indent=2, allow_nan=True) + "\n")
    (out / "occluders.md").write_text(markdown_table(payload, options))
    return payload


def _fractions(values: list[float]) -> str:
    return " / ".join(f"{v:.2f}" for v in values)


def markdown_table(payload: dict, options: OccluderOptions) -> str:
    lines = [
        f"# Static occluders: {payload['scenario']} with and without its occluders",
        "",
        f"{options.runs} runs per cell, seeds {payload['seeds'][0]}..{payload['seeds'][1]}. Per quadrotor "
        "(q0 / q1 / ...), fractions of steps: the target in its view but behind an occluder, and the "
        "quadrotor across an occluder from the target (in the runs without occluders: where they would "
        "have stood). Mean error: mean over runs [95 % interval].",
        "",
        "| occluders | method | mean error (m) | max error (m) | runs with a loss | target seen "
        "| target behind an occluder | across an occluder | quadrotors hidden from the global camera "
        "| median altitude (m) | step (ms) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label, cell in payload["cells"].items():
        variant, method = label.split("/", 1)
        low, high = cell["mean_error_m_ci95"]
        lines.append(
            f"| {'yes' if variant == 'occluders' else 'no'} | {method} | {cell['mean_error_m']:.4f} "
            f"[{low:.4f}, {high:.4f}] | {cell['max_error_m']:.3f} | {cell['runs_with_loss']}/{cell['runs']} | "
            f"{cell['target_seen']:.3f} | {_fractions(cell['target_behind_occluder'])} | "
            f"{_fractions(cell['across_occluder'])} | {cell['quads_behind_occluder_global']:.3f} | "
            f"{cell['altitude_median_m']:.2f} | {cell['step_ms_median']:.0f} |"
        )
    lines += ["", "Paired per-seed differences of the mean error (m), 95 % interval:", ""]
    for label, d in payload["paired_mean_error_m"].items():
        variant, pair = label.split("/", 1)
        where = "with occluders" if variant == "occluders" else "without occluders"
        lines.append(f"* {pair}, {where}: {d['mean']:+.4f} [{d['ci'][0]:+.4f}, {d['ci'][1]:+.4f}] ({d['verdict']})")
    return "\n".join(lines) + "\n"
