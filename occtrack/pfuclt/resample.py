"""Resampling (Algorithm 1 line 26): low-variance (default), multinomial, and the authors' variant.

``keep-best-half`` is the authors' code (``modifiedMultinomialResampler``): the best half of the
rows is kept as it is and only the other half is drawn multinomially over the whole set. It is
not unbiased (the kept half survives whatever its weight) and is offered for comparison only.
The authors keep the first M/2 rows, which after sorting are those of the best robot
sub-particles; here the rows are ranked by their combined weight (line 23), which is the same
order in PF-UCLT up to the object's factor and is also defined for the naive PF.
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.choices import Resampling, values
from occtrack.pfuclt.kernels import compiled

RESAMPLERS = values(Resampling)


def _cumulative(w: np.ndarray) -> np.ndarray:
    c = np.cumsum(w)
    c /= c[-1]  # guard against round-off so the last bin always closes at 1
    return c


def low_variance(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Probabilistic Robotics Table 4.4: one uniform draw, M evenly spaced pointers.

    Particle i is copied floor(M w_i) or ceil(M w_i) times; its expected count is M w_i.
    Compiled with numba (:mod:`occtrack.pfuclt.kernels`), else :func:`low_variance_numpy`.
    """
    kernels = compiled()
    if kernels is None:
        return low_variance_numpy(w, rng)
    return kernels.low_variance(np.ascontiguousarray(w, dtype=np.float64), rng.random())


def low_variance_numpy(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """:func:`low_variance` in numpy."""
    M = len(w)
    u = (rng.random() + np.arange(M)) / M
    return np.minimum(np.searchsorted(_cumulative(w), u, side="left"), M - 1)


def multinomial(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """M independent draws with probabilities ``w``."""
    M = len(w)
    return np.minimum(np.searchsorted(_cumulative(w), rng.random(M), side="right"), M - 1)


def keep_best_half(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The floor(M/2) heaviest particles once each, then M - floor(M/2) multinomial draws."""
    M = len(w)
    half = M // 2
    best = np.argsort(-w, kind="stable")[:half]
    drawn = np.minimum(np.searchsorted(_cumulative(w), rng.random(M - half), side="right"), M - 1)
    return np.concatenate([best, drawn])


def resample(w: np.ndarray, rng: np.random.Generator, method: Resampling = Resampling.LOW_VARIANCE) -> np.ndarray:
    """Line 26: indices of the particles that survive, for normalised weights ``w``."""
    if method == Resampling.LOW_VARIANCE:
        return low_variance(w, rng)
    if method == Resampling.MULTINOMIAL:
        return multinomial(w, rng)
    if method == Resampling.KEEP_BEST_HALF:
        return keep_best_half(w, rng)
    raise ValueError(f"unknown resampling method {method!r}; choose one of {RESAMPLERS}")


def combine_weights(logw: np.ndarray, logw_object: np.ndarray | float) -> tuple[np.ndarray, float, float]:
    """Lines 23-25: the normalised weights (M,) of the robots' log weights ``logw`` (M, N) and the
    object's ``logw_object`` ((M,) or a scalar); also the log of the mean unnormalised weight
    (paper V-A's W / M) and the effective sample size ``1 / sum w^2``. One compiled call with
    numba (:mod:`occtrack.pfuclt.kernels`), else :func:`combine_weights_numpy`."""
    kernels = compiled()
    if kernels is None:
        return combine_weights_numpy(logw, logw_object)
    if np.ndim(logw_object) == 0:
        logw_object = np.full(logw.shape[0], float(logw_object))
    w, log_mean, ess = kernels.combine_weights(
        np.ascontiguousarray(logw, dtype=np.float64), np.ascontiguousarray(logw_object, dtype=np.float64)
    )
    return w, float(log_mean), float(ess)


def combine_weights_numpy(logw, logw_object):
    """:func:`combine_weights` in numpy."""
    logwbar = logw_object + logw.sum(axis=1)  # line 23
    top = logwbar.max()
    w = np.exp(logwbar - top)
    log_mean = float(top + np.log(w.mean()))
    w /= w.sum()  # line 25
    return w, log_mean, float(1.0 / np.dot(w, w))
