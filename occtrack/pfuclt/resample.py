"""Resampling (Algorithm 1 line 26): low-variance (default) and multinomial."""

from __future__ import annotations

import numpy as np

RESAMPLERS = ("low-variance", "multinomial")


def _cumulative(w: np.ndarray) -> np.ndarray:
    c = np.cumsum(w)
    c /= c[-1]  # guard against round-off so the last bin always closes at 1
    return c


def low_variance(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Probabilistic Robotics Table 4.4: one uniform draw, M evenly spaced pointers.

    Particle i is copied floor(M w_i) or ceil(M w_i) times; its expected count is M w_i.
    """
    M = len(w)
    u = (rng.random() + np.arange(M)) / M
    return np.minimum(np.searchsorted(_cumulative(w), u, side="left"), M - 1)


def multinomial(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """M independent draws with probabilities ``w``."""
    M = len(w)
    return np.minimum(np.searchsorted(_cumulative(w), rng.random(M), side="right"), M - 1)


def resample(w: np.ndarray, rng: np.random.Generator, method: str = "low-variance") -> np.ndarray:
    """Indices of the particles that survive, for normalised weights ``w``."""
    if method == "low-variance":
        return low_variance(w, rng)
    if method == "multinomial":
        return multinomial(w, rng)
    raise ValueError(f"unknown resampling method {method!r}; choose one of {RESAMPLERS}")
