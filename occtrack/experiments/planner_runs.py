"""Running grids of closed-loop simulations (scenario variant x method x seed) in worker processes."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np

from occtrack.scenario import Scenario


@dataclass(frozen=True)
class Cell:
    """One simulation of a grid: a labelled scenario variant, a planner and a seed."""

    label: str
    scenario: Scenario
    method: str
    seed: int
    steps: int | None = None


def run_cell(cell: Cell):
    """Simulate one cell; returns its :class:`~occtrack.sim.run.RunLog` (picklable)."""
    from occtrack.models import TeamModel
    from occtrack.sim.planner_registry import make_planner
    from occtrack.sim.run import planner_rng, simulate

    model = TeamModel.from_scenario(cell.scenario)
    planner = make_planner(cell.method, cell.scenario, model, planner_rng(cell.seed))
    return simulate(cell.scenario, planner, cell.seed, cell.steps)


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def run_grid(cells: Sequence[Cell], workers: int, on_done: Callable[[Cell, Any], None] | None = None) -> list:
    """Run every cell (in ``workers`` processes when > 1); logs in the order of ``cells``."""
    logs: list = [None] * len(cells)
    if workers <= 1:
        for index, cell in enumerate(cells):
            logs[index] = run_cell(cell)
            if on_done:
                on_done(cell, logs[index])
        return logs
    # fork keeps start-up cheap; each worker builds its CasADi functions once and reuses them.
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {pool.submit(run_cell, cell): index for index, cell in enumerate(cells)}
        for future in as_completed(futures):
            index = futures[future]
            logs[index] = future.result()
            if on_done:
                on_done(cells[index], logs[index])
    return logs


def calibrate_samples(scenario: Scenario, steps: int = 25, seed: int = 0) -> tuple[int, float]:
    """Number of sampling candidates whose evaluation takes the SQP planner's median step time.

    Runs ``steps`` closed-loop steps with the SQP planner, then times a batch of 200
    candidates; returns ``(K, sqp_ms)`` (paper Sec. IV-A.2: "we chose the number of samples
    such that the execution times per one optimization step of all methods were similar").
    """
    import time

    from occtrack.models import TeamModel
    from occtrack.sim.planner_registry import make_planner
    from occtrack.sim.run import planner_rng, simulate

    model = TeamModel.from_scenario(scenario)
    log = simulate(scenario, make_planner("ours", scenario, model, planner_rng(seed)), seed, steps)
    sqp_ms = float(np.median(log.solve_ms))
    probe = with_samples(scenario, 200)
    sampler = make_planner("random", probe, model, planner_rng(seed))
    mean = np.concatenate([log.quads_est[-1].ravel(), log.target_est[-1]])
    cov = np.diag(np.full(model.layout.dim, 1e-3))
    sampler.plan(mean, cov, 0.0)
    started = time.perf_counter()
    for _ in range(3):
        sampler.plan(mean, cov, 0.0)
    per_candidate = (time.perf_counter() - started) * 1e3 / 3 / 200
    return max(1, int(round(sqp_ms / per_candidate))), sqp_ms


def with_pruning(scenario: Scenario, pruning: str | None) -> Scenario:
    """``scenario`` with ``planner.pruning`` set to ``pruning`` (unchanged for None)."""
    import dataclasses

    if pruning is None:
        return scenario
    return scenario.replace(planner=dataclasses.replace(scenario.planner, pruning=pruning))


def with_overrides(scenario, overrides):
    """``scenario`` with the dotted keys of ``overrides`` set (validated like a scenario file)."""
    from occtrack.scenario import scenario_from_mapping, scenario_to_mapping

    if not overrides:
        return scenario
    mapping = scenario_to_mapping(scenario)
    for key, value in overrides:
        table, _, name = key.rpartition(".")
        target = mapping
        for part in table.split(".") if table else []:
            target = target.setdefault(part, {})
        target[name] = value
    return scenario_from_mapping(mapping)


def with_samples(scenario: Scenario, samples: int) -> Scenario:
    """``scenario`` with ``planner.samples`` set to ``samples``."""
    import dataclasses

    return scenario.replace(planner=dataclasses.replace(scenario.planner, samples=samples))
