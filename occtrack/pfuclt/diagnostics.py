"""Diagnostics of one filter run, for ``summary.json["diagnostics"]`` (docs/pfuclt.md, "Outputs").

They say whether the filter's assumptions held, without ground truth:

- the effective sample size ``1 / sum w^2`` of the normalised weights before each resampling
  (line 25): near M when the observations agree with the prediction, near 1 when a few
  particles carry everything (degeneracy);
- the resets: object sub-particles redrawn after the object was lost while seen, or seen again
  after it was unseen, and robots re-localised from their landmarks;
- the normalised innovation squared (NIS) of the observations
  (:func:`occtrack.pfuclt.robust.nis`): its mean is 3 for the object and 2 for landmarks when the
  stated noise is the true one (chi-square; median 2.37 and 1.39). Larger means the stated
  variances are too small, or the motion model too tight;
- the fraction of observations treated as outliers (:mod:`occtrack.pfuclt.robust`): about the
  data's outlier rate plus the chi-square tail beyond the cut (1e-4 or less) when the stated
  noise is right; a stated noise that is too small shows as many "outliers".
"""

from __future__ import annotations

import numpy as np


def _stat(values: list, fn) -> float | None:
    return float(fn(np.concatenate(values))) if values and sum(len(v) for v in values) else None


class RunDiagnostics:
    """Accumulates the diagnostics of a filter's full iterations."""

    def __init__(self, robots: int):
        self.ess: list[float] = []
        self.object_nis: list[np.ndarray] = []
        self.object_nis_inliers: list[np.ndarray] = []
        self.landmark_nis: list[np.ndarray] = []
        self.landmark_nis_inliers: list[np.ndarray] = []
        self.object_observations = self.object_outliers = 0
        self.landmark_observations = self.landmark_outliers = 0
        self.robot_resets = np.zeros(robots, dtype=np.int64)

    def weights(self, w: np.ndarray) -> None:
        """Normalised weights (M,) of one full iteration, before resampling."""
        self.effective_sample_size(1.0 / np.dot(w, w))

    def effective_sample_size(self, ess: float) -> None:
        """``1 / sum w^2`` of one full iteration's normalised weights, before resampling."""
        self.ess.append(float(ess))

    def object(self, nis: np.ndarray, outlier: np.ndarray) -> None:
        self.object_observations += len(nis)
        self.object_outliers += int(outlier.sum())
        self.object_nis.append(nis)
        self.object_nis_inliers.append(nis[~outlier])

    def landmarks(self, nis: np.ndarray, outlier: np.ndarray) -> None:
        self.landmark_observations += len(nis)
        self.landmark_outliers += int(outlier.sum())
        self.landmark_nis.append(nis)
        self.landmark_nis_inliers.append(nis[~outlier])

    @staticmethod
    def merged(parts: list[RunDiagnostics]) -> RunDiagnostics:
        """One record of several filters' (the ``independent`` method's one filter per robot)."""
        out = RunDiagnostics(0)
        for d in parts:
            out.ess += d.ess
            for name in ("object_nis", "object_nis_inliers", "landmark_nis", "landmark_nis_inliers"):
                getattr(out, name).extend(getattr(d, name))
            out.object_observations += d.object_observations
            out.object_outliers += d.object_outliers
            out.landmark_observations += d.landmark_observations
            out.landmark_outliers += d.landmark_outliers
        out.robot_resets = np.concatenate([d.robot_resets for d in parts]) if parts else out.robot_resets
        return out

    def summary(self, robot_ids, object_resets: int, object_reacquisitions: int) -> dict:
        """The ``summary.json["diagnostics"]`` object (keys in docs/pfuclt.md)."""

        def fraction(outliers, total):
            return outliers / total if total else None

        ess = np.asarray(self.ess)
        return {
            "effective_sample_size_median": float(np.median(ess)) if len(ess) else None,
            "effective_sample_size_min": float(ess.min()) if len(ess) else None,
            "object_resets": int(object_resets),
            "object_reacquisitions": int(object_reacquisitions),
            "robot_resets": {str(r): int(n) for r, n in zip(robot_ids, self.robot_resets, strict=True)},
            "object_nis_mean": _stat(self.object_nis_inliers, np.mean),
            "object_nis_median": _stat(self.object_nis, np.median),
            "landmark_nis_mean": _stat(self.landmark_nis_inliers, np.mean),
            "landmark_nis_median": _stat(self.landmark_nis, np.median),
            "outlier_fraction": {
                "object": fraction(self.object_outliers, self.object_observations),
                "landmark": fraction(self.landmark_outliers, self.landmark_observations),
            },
            "object_observations": int(self.object_observations),
            "landmark_observations": int(self.landmark_observations),
        }
