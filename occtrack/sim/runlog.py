"""Files written by ``occtrack simulate``: ``run_<seed>.csv`` per run and ``summary.json``."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from occtrack.sim.run import RunLog


def run_csv_columns(n_quads: int, per_agent: bool = False) -> list[str]:
    """Columns of ``run_<seed>.csv`` (positions in m, controls in m/s, times in s and ms); with
    ``per_agent`` (a planner whose quadrotors plan each for itself) also ``solve_ms_q<i>``."""
    columns = ["t", "target_x", "target_y", "target_est_x", "target_est_y", "target_cov_trace"]
    for i in range(n_quads):
        columns += [f"q{i}_x", f"q{i}_y", f"q{i}_z", f"q{i}_est_x", f"q{i}_est_y", f"q{i}_est_z"]
        columns += [f"u{i}_x", f"u{i}_y", f"u{i}_z"]
    return columns + ["solve_ms"] + ([f"solve_ms_q{i}" for i in range(n_quads)] if per_agent else [])


def write_run_csv(log: RunLog, path: Path) -> None:
    """One row per step ``k = 1..K``: the state after the step and the control that led to it."""
    n = log.quads_true.shape[1]
    traces = log.cov_traces
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        agents = log.agent_solve_ms
        writer.writerow(run_csv_columns(n, agents is not None))
        for k in range(1, log.steps + 1):
            row = [k * log.dt, *log.target_true[k, :2], *log.target_est[k, :2], traces[k]]
            for i in range(n):
                row += [*log.quads_true[k, i], *log.quads_est[k, i], *log.controls[k - 1, i]]
            row.append(log.solve_ms[k - 1])
            if agents is not None:
                row += list(agents[k - 1])
            writer.writerow([f"{v:.9g}" for v in row])


def write_summary(path: Path, summary: dict) -> None:
    path.write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n", encoding="utf-8")


def read_run_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a ``run_<seed>.csv`` as float arrays."""
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.reader(handle)
        header = next(reader)
        rows = np.array([[float(v) for v in row] for row in reader])
    return {name: rows[:, i] if rows.size else np.array([]) for i, name in enumerate(header)}
