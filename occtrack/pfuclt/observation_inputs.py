"""What an iteration's observations need before they are weighed: map positions, the stated noise
times the learnt factor (:mod:`occtrack.pfuclt.noise_scale`), and the outlier mixture's cuts
(:class:`occtrack.pfuclt.robust.OutlierModel`). One compiled call each with numba
(:mod:`occtrack.pfuclt.kernels`), else the numpy versions."""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.kernels import compiled
from occtrack.pfuclt.robust import LOG_2PI

_MISSING = "landmark observation of a landmark that is not in the map"


def landmark_inputs(
    lm_ids: np.ndarray,
    lm_xy: np.ndarray,
    landmark_id: np.ndarray,
    observer: np.ndarray,
    cov: np.ndarray,
    scale: np.ndarray,
    log_odds: float | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """For K landmark observations: the map positions (K, 2) of their ids ``landmark_id`` in the
    map ``lm_ids`` (L,) sorted, ``lm_xy`` (L, 2); their covariances ``cov`` (K, 3) times the
    factor ``scale`` (N,) of their observer; the cuts (K,) of the mixture with ``log_odds``
    (:meth:`~occtrack.pfuclt.robust.OutlierModel.landmark_cut`; ``None``: no mixture, no cuts).
    An id that is not in the map raises ``ValueError``."""
    kernels = compiled()
    if kernels is None:
        return landmark_inputs_numpy(lm_ids, lm_xy, landmark_id, observer, cov, scale, log_odds)
    asarray = np.asarray
    xy, c, cut, found = kernels.landmark_inputs(
        lm_ids,
        lm_xy,
        asarray(landmark_id),
        asarray(observer),
        asarray(cov, dtype=np.float64),
        scale,
        0.0 if log_odds is None else float(log_odds),
    )
    if not found:
        raise ValueError(_MISSING)
    return xy, c, None if log_odds is None else cut


def landmark_inputs_numpy(lm_ids, lm_xy, landmark_id, observer, cov, scale, log_odds):
    """:func:`landmark_inputs` in numpy."""
    pos = np.minimum(np.searchsorted(lm_ids, landmark_id), len(lm_ids) - 1)
    if len(landmark_id) and (len(lm_ids) == 0 or np.any(lm_ids[pos] != landmark_id)):
        raise ValueError(_MISSING)
    cov = cov * scale[observer][:, None]
    if log_odds is None:
        return lm_xy[pos], cov, None
    det = cov[:, 0] * cov[:, 1] - cov[:, 2] ** 2
    return lm_xy[pos], cov, log_odds - LOG_2PI - 0.5 * np.log(det)


def object_inputs(
    observer: np.ndarray, var: np.ndarray, scale: np.ndarray, log_odds: float | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """For J object observations: their variances ``var`` (J, 3) times the factor ``scale`` (N,)
    of their observer, and the cuts (J,) of the mixture with ``log_odds``
    (:meth:`~occtrack.pfuclt.robust.OutlierModel.object_cut`; ``None``: no mixture, no cuts)."""
    kernels = compiled()
    if kernels is None:
        return object_inputs_numpy(observer, var, scale, log_odds)
    v, cut = kernels.object_inputs(
        np.asarray(observer), np.asarray(var, dtype=np.float64), scale, 0.0 if log_odds is None else float(log_odds)
    )
    return v, None if log_odds is None else cut


def object_inputs_numpy(observer, var, scale, log_odds):
    """:func:`object_inputs` in numpy."""
    var = var * scale[observer][:, None]
    if log_odds is None:
        return var, None
    return var, log_odds - 1.5 * LOG_2PI - 0.5 * np.log(var.prod(axis=1))
