"""The online estimator contract: ``step(StepInput) -> StepResult``, one call per time stamp.

One call is one iteration of Algorithm 1 at one time stamp. :class:`StepInput` is what arrived
for that time (lines 1-2: whatever of the teammates' odometry and observations was received;
the estimator never assumes everything did); :class:`StepResult` is the estimate after it.
:class:`~occtrack.pfuclt.filter.PFUCLT`, :class:`~occtrack.pfuclt.baselines.ekf.JointEKF` and
:class:`~occtrack.pfuclt.baselines.independent.IndependentPFs` implement :class:`Estimator`;
:func:`occtrack.pfuclt.stepping.run_stepper` drives any of them over a dataset.

Vocabulary: a *robot id* is the dataset's id (``meta.json`` ``robots``, the CSV ``robot``
column); a *robot index* is a 0-based position in ``meta.robots``, the order of every array
here (``meta.robots[robot_index] == robot_id``). Everything in this module uses robot indices.
Frames: the *robot frame* is the observer's body frame (origin at its centre, x forward, y left,
z the height above the ground); the *world frame* is the field's (x, y on the ground). Units are
SI: m, rad, s; variances in m^2.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


def _indices() -> np.ndarray:
    return np.zeros(0, dtype=np.int64)


@dataclass
class StepInput:
    """Everything that arrived for one time stamp; robots are robot indices into ``meta.robots``.

    Rows of one kind are aligned: row k of ``landmark_observer``, ``landmark_id``, ``landmark_z``
    and ``landmark_cov`` is one landmark observation (K rows), row j of the ``object_*`` arrays
    one object observation (J rows). Either may be empty.
    """

    t: float
    """Time stamp of the iteration, s from the start of the dataset."""
    odometry: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(robot index, increment (dx m, dy m, dtheta rad)) in arrival order; the increment is the
    pose change since that robot's previous odometry row, in its body frame at the previous pose
    (Algorithm 1's u_t^{r_n}). A robot may appear several times; its rows apply in order."""
    landmark_observer: np.ndarray = field(default_factory=_indices)
    """(K,) int: robot index of each landmark observation's observer."""
    landmark_id: np.ndarray = field(default_factory=_indices)
    """(K,) int: the observed landmark's id (``landmarks.csv`` column ``id``)."""
    landmark_z: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """(K, 2): the landmark's measured (x, y) in the observer's robot frame, m (z^{r_n,l})."""
    landmark_cov: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """(K, 3): its covariance (var_x, var_y, cov_xy), m^2 (Q^{r_n,l})."""
    object_observer: np.ndarray = field(default_factory=_indices)
    """(J,) int: robot index of each object observation's observer."""
    object_z: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """(J, 3): the object's measured (x, y, z) in the observer's robot frame, m (z^{r_n,O})."""
    object_var: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """(J, 3): its variances (var_x, var_y, var_z), m^2 (the diagonal of Sigma^{r_n,O})."""

    @property
    def has_observations(self) -> bool:
        """Some landmark or object observation arrived (else the iteration only predicts)."""
        return len(self.landmark_observer) > 0 or len(self.object_observer) > 0


@dataclass(frozen=True)
class StepResult:
    """The estimate after one iteration."""

    t: float
    """Time stamp of the iteration, s."""
    robots: np.ndarray
    """(N, 3): estimated pose (x m, y m, theta rad) of every robot, world frame, by robot index."""
    object_position: np.ndarray
    """(3,): estimated object position (x, y, z), m, world frame (z: height above the ground)."""
    updated: bool
    """True when observations were processed (a full Algorithm 1 iteration), False when the
    iteration only predicted (lines 5-10)."""


@runtime_checkable
class Estimator(Protocol):
    """An online estimator of the team's poses and the object: one :meth:`step` per time stamp."""

    def step(self, inp: StepInput) -> StepResult:
        """Advance to ``inp.t`` (never earlier than the previous call's) with what arrived for it."""
        ...
