"""A per-robot factor on the stated observation variances, learnt from the landmarks (our choice).

A teammate's sensor can be worse than its data say (the paper's OMNI4: "poor color
segmentation calibration", Section VI). Its landmarks tell: with the stated noise right, the
normalised innovation squared (NIS, :func:`occtrack.pfuclt.robust.nis`) of a landmark
observation is chi-square with 2 degrees of freedom, above its median 1.386 half of the time.
Each robot's factor ``lambda_n`` (on every variance it states, landmarks and object) is a
quantile tracker of that: after each of its landmark observations, ``log lambda_n`` goes up by
``rate`` if the NIS (with the current factor) is above the median, down by ``rate`` if below,
kept in [0, log ``max_scale``]. It settles where half of the NIS are above the median:

- stated noise right: near 1 (it never goes below: a stated noise larger than the truth is
  only conservative);
- a fraction f of gross outliers shifts the median a little: with f = 0.2 the factor settles
  near 1.4 (std x 1.2), where the good observations' NIS exceed the median 37.5 % of the time;
- a sensor whose noise is k times the stated std: near k^2.

The median is what makes it robust: a gross outlier counts as one "above", however large.
At ``rate`` = 0.05 a factor of 15 takes about 55 observations more above than below (2-3 s
for a robot seeing 2-3 landmarks at 16.5 Hz), while a lost robot is re-localised within three
iterations: the factor does not hide a loss. ``rate`` = 0 turns it off.
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.kernels import compiled

#: Median of the chi-square distribution with 2 degrees of freedom, 2 ln 2.
CHI2_2_MEDIAN = 2.0 * np.log(2.0)


class NoiseScale:
    """The factors ``lambda_n`` (N,) on the variances robot n states."""

    def __init__(self, robots: int, rate: float, max_scale: float):
        self.rate, self.log_max = float(rate), float(np.log(max_scale))
        self._log = np.zeros(robots)
        self.scale = np.ones(robots)
        """(N,) current factors."""

    def update(self, observer: np.ndarray, nis: np.ndarray) -> None:
        """Landmark observations of robot indices ``observer`` (K,) with their NIS (K,)."""
        if self.rate <= 0.0 or not len(observer):
            return
        kernels = compiled()
        if kernels is not None:
            self._log, self.scale = kernels.noise_update(
                self._log,
                np.asarray(observer),
                np.asarray(nis, dtype=np.float64),
                self.rate,
                self.log_max,
                CHI2_2_MEDIAN,
            )
            return
        step = np.where(nis > CHI2_2_MEDIAN, self.rate, -self.rate)
        self._log = np.clip(
            self._log + np.bincount(observer, weights=step, minlength=len(self._log)), 0.0, self.log_max
        )
        self.scale = np.exp(self._log)
