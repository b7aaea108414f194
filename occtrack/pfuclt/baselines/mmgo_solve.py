"""Levenberg-Marquardt for MMG-O's least squares (paper Section VI-A: "iterative local linearization").

Each iteration solves ``(J^T J + lambda (diag J^T J + 1e-9)) dx = -J^T r`` (the problem's
``damped_step``). A step is accepted if it lowers the cost (then lambda /= 3), else lambda *= 5;
the loop stops after ``max_iterations``, when an accepted step lowers the cost by less than
``tolerance`` relatively, or when lambda exceeds 1e12.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def levenberg_marquardt(problem, x: np.ndarray, max_iterations: int, tolerance: float, progress: bool = False) -> dict:
    """Minimise ``problem.cost`` starting at ``x``.

    ``problem`` needs ``cost(x)``, ``normal_equations(x) -> (cost, D, U, g)`` and
    ``damped_step(D, U, g, lam) -> dx | None`` (``None``: singular). Returns ``x``, ``cost``,
    ``iterations``, why it stopped (``stop``: converged, damping limit, iteration limit), the
    final gradient ``2 J^T r`` norms, ``cost_history`` and the ``seconds`` spent linearising,
    solving and evaluating the cost.
    """
    lam = 1e-4
    t = time.perf_counter()
    cost, D, U, g = problem.normal_equations(x)
    seconds = {"linearise": time.perf_counter() - t, "linear_solve": 0.0, "cost_eval": 0.0}
    history = [cost]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=max_iterations, file=sys.stderr, desc="mmgo", unit="it", mininterval=0.5)
    it = 0
    stop = "iteration limit"
    try:
        while it < max_iterations:
            it += 1
            t = time.perf_counter()
            step = problem.damped_step(D, U, g, lam)
            seconds["linear_solve"] += time.perf_counter() - t
            t = time.perf_counter()
            new = problem.cost(x + step) if step is not None else np.inf
            seconds["cost_eval"] += time.perf_counter() - t
            if bar is not None:
                bar.update(1)
            if new < cost:
                x = x + step
                rel = (cost - new) / max(cost, 1e-300)
                cost = new
                history.append(cost)
                lam = max(lam / 3.0, 1e-12)
                t = time.perf_counter()
                _, D, U, g = problem.normal_equations(x)
                seconds["linearise"] += time.perf_counter() - t
                if rel < tolerance:
                    stop = "converged"
                    break
            else:
                lam *= 5.0
                if lam > 1e12:
                    stop = "damping limit"
                    break
    finally:
        if bar is not None:
            # An early stop is the normal end: the bar ends full, at the iterations run, saying why.
            bar.total = bar.n
            bar.set_postfix_str(stop, refresh=False)
            bar.refresh()
            bar.close()
    grad = 2.0 * g.ravel()
    return {
        "x": x,
        "cost": cost,
        "iterations": it,
        "stop": stop,
        "gradient_norm": float(np.linalg.norm(grad)),
        "gradient_max": float(np.max(np.abs(grad))) if len(grad) else 0.0,
        "cost_history": history,
        "seconds": seconds,
    }
