"""Confidence intervals for the experiments: Student-t intervals of means and of paired
per-seed differences (two planners run with the same seed face the same target path and the
same noise draws wherever their decisions allow, so their per-seed difference is the fair
comparison)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def confidence_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean and the ``level`` Student-t interval of the mean: ``(mean, low, high)``; non-finite
    values are left out, one value gives a zero-width interval, none gives NaNs."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(x.mean())
    if x.size < 2:
        return mean, mean, mean
    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return mean, mean - half, mean + half


def paired_difference(first: Sequence[float], second: Sequence[float], level: float = 0.95) -> dict:
    """``first - second`` per seed (same order): mean, interval, and whether the interval
    excludes zero (``"lower"``: first is lower with confidence, ``"higher"``, or ``"n.s."``)."""
    if len(first) != len(second):
        raise ValueError(f"paired samples differ in length: {len(first)} and {len(second)}")
    mean, low, high = confidence_interval(np.asarray(first, float) - np.asarray(second, float), level)
    verdict = "lower" if high < 0 else "higher" if low > 0 else "n.s."
    return {"mean": mean, "ci": [low, high], "verdict": verdict, "n": len(first)}
