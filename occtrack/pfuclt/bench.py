"""``occtrack bench pfuclt``: time per iteration and peak memory against the number of robots.

For each N a dataset is generated (fixed seed, occlusions on, the generator's defaults) and
the estimator runs over it twice: once for time (median over the full Algorithm 1 iterations,
those with observations) and once under :mod:`tracemalloc` for the peak memory of a short run
(tracing slows numpy down, so the two are kept apart). :mod:`tracemalloc` sees numpy's arrays,
not those made inside the compiled kernels (:mod:`occtrack.pfuclt.kernels`), whose largest are
(M, 8), (M, N, 3) and (M, K). A least-squares line is fitted to the medians against N.
"""

from __future__ import annotations

import tracemalloc

import numpy as np

from occtrack.errors import InputError
from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.runner import run_method


def linear_fit(x, y) -> dict:
    """Slope, intercept and R^2 of the least-squares line y = slope x + intercept."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(x) < 2:
        return {"slope": None, "intercept": None, "r2": None}
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    ss_tot = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - float((resid**2).sum()) / ss_tot if ss_tot > 0 else 1.0
    return {"slope": float(slope), "intercept": float(intercept), "r2": r2}


def format_linear_fit(fit: dict, y: str = "ms", x: str = "N") -> str:
    """``fit`` (from :func:`linear_fit`) as ``ms = 0.5207 N - 0.4854, R^2 = 0.987``: the sign of
    the intercept is printed as the operator, never as ``+ -``."""
    intercept = fit["intercept"]
    sign = "-" if intercept < 0 else "+"
    return f"{y} = {fit['slope']:.4f} {x} {sign} {abs(intercept):.4f}, R^2 = {fit['r2']:.3f}"


def bench(
    robots: list[int],
    particles: int,
    *,
    method: str = "pfuclt",
    duration: float = 20.0,
    seed: int = 0,
    memory_duration: float = 2.0,
) -> dict:
    datasets = {}
    for n in robots:  # every dataset first: a team the field cannot hold fails before any timing
        try:
            datasets[n] = tuple(
                generate(GeneratorSettings(robots=n, duration=d), np.random.default_rng(seed + n))
                for d in (duration, memory_duration)
            )
        except ValueError as exc:
            raise InputError(f"--robots {n}: {exc}") from None
    rows = []
    for n in robots:
        ds, short = datasets[n]
        res = run_method(ds, method, seed, particles=particles)
        ms = res.seconds[res.updated] * 1e3
        tracemalloc.start()
        try:
            run_method(short, method, seed, particles=particles)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        rows.append(
            {"robots": n, "particles": particles, "iteration_ms_median": float(np.median(ms)), "peak_mb": peak / 1e6}
        )
    fit = linear_fit([r["robots"] for r in rows], [r["iteration_ms_median"] for r in rows])
    return {"method": method, "results": rows, "fit": fit}
