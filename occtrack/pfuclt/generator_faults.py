"""Faults of the simulated datasets (``generate-dataset`` options), each off by default.

What real data have and a Gaussian, well-stated simulation lacks (paper Section VI: "the
individual robot's odometry noise and observation measurement noise were much higher for OMNI4
compared to the other robots ... noisy observation measurements are caused by poor color
segmentation calibration"; the real dataset's "intermittent outliers in the ball observation
measurements"):

- **Gross outliers** (``outlier_fraction``): that fraction of the landmark and object
  observations is replaced by a point uniform over the observer's sensing disc (its observation
  range, 5 m if unlimited) and, for the object, at a height uniform in [0, 2] m. Their stated
  variances are the nominal ones.
- **A biased teammate** (``biased_robot``): its observations get a constant offset
  ``biased_offset`` in its own frame (a miscalibrated camera) and extra noise of std
  ``biased_noise`` on x and y; its odometry noise std is ``biased_odometry_scale`` times the
  stated one. None of this is stated in the data.
- **The paper's stated variances** (``stated_noise="paper"``): the observation files state
  sigma^2 = 0.64 m^2 on x and y and 0.25 m^2 on z, the maxima of paper Section V, whatever noise
  was drawn (with the default noise, variances 70-100 times too large).
- A ball **kicked into the air** is :class:`~occtrack.pfuclt.generator_world.ObjectMotion`'s
  ``kick_horizontal_speed``.

The faults draw from their own child generator (``rng.spawn``), which does not advance the
main stream: for the same seed, a dataset with faults has the same robot and ball motion and
the same nominal observation noise as the one without, and a dataset without faults is the same
as before they existed.
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.choices import StatedNoise
from occtrack.pfuclt.generator_settings import GeneratorSettings

#: The paper's stated observation variances (Section V), m^2: x and y, and z.
PAPER_VARIANCE_XY, PAPER_VARIANCE_Z = 0.64, 0.25
#: Sensing radius, m, of an outlier when the observation range is unlimited.
UNLIMITED_OUTLIER_RANGE = 5.0
#: Height range, m, of an object outlier.
OUTLIER_HEIGHT = 2.0


class Faults:
    """Applies :class:`GeneratorSettings`' faults to one dataset's draws."""

    def __init__(self, s: GeneratorSettings, rng: np.random.Generator):
        self.s, self.rng = s, rng
        self.biased_index = None if s.biased_robot is None else s.biased_robot - 1

    def odometry_alphas(self, alphas: np.ndarray) -> np.ndarray:
        """The true alphas (N, 4), variance form: the biased robot's std scaled (not stated)."""
        out = np.array(alphas, dtype=float)
        if self.biased_index is not None:
            out[self.biased_index] *= self.s.biased_odometry_scale**2
        return out

    def _outliers(self, meas: np.ndarray, radius: float, height: bool) -> np.ndarray:
        """Replace a fraction of the rows of ``meas`` (K, 2 or 3) by uniform points in the disc."""
        if self.s.outlier_fraction <= 0 or not len(meas):
            return meas
        bad = np.flatnonzero(self.rng.random(len(meas)) < self.s.outlier_fraction)
        r = radius * np.sqrt(self.rng.random(len(bad)))
        a = self.rng.uniform(-np.pi, np.pi, len(bad))
        out = meas.copy()
        out[bad, 0], out[bad, 1] = r * np.cos(a), r * np.sin(a)
        if height:
            out[bad, 2] = self.rng.uniform(0.0, OUTLIER_HEIGHT, len(bad))
        return out

    def _biased(self, meas: np.ndarray, observer: np.ndarray) -> np.ndarray:
        if self.biased_index is None:
            return meas
        rows = np.flatnonzero(observer == self.biased_index)
        out = meas.copy()
        out[rows, :2] += np.asarray(self.s.biased_offset) + self.s.biased_noise * self.rng.standard_normal(
            (len(rows), 2)
        )
        return out

    def landmarks(self, meas: np.ndarray, observer: np.ndarray) -> np.ndarray:
        """Landmark measurements (K, 2) of robot indices ``observer`` (K,) with the faults."""
        radius = self.s.landmark_range if np.isfinite(self.s.landmark_range) else UNLIMITED_OUTLIER_RANGE
        return self._outliers(self._biased(meas, observer), radius, height=False)

    def objects(self, meas: np.ndarray, observer: np.ndarray) -> np.ndarray:
        """Object measurements (J, 3) of robot indices ``observer`` (J,) with the faults."""
        radius = self.s.target_range if np.isfinite(self.s.target_range) else UNLIMITED_OUTLIER_RANGE
        return self._outliers(self._biased(meas, observer), radius, height=True)

    def stated(self, std: np.ndarray) -> np.ndarray:
        """Variances (K, D) written for observations of true noise std ``std`` (K, D); D = 3 is x, y, z."""
        if self.s.stated_noise == StatedNoise.PAPER:
            out = np.full(std.shape, PAPER_VARIANCE_XY)
            if std.shape[1] == 3:
                out[:, 2] = PAPER_VARIANCE_Z
            return out
        return std**2
