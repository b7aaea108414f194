"""Typed choices of PF-UCLT: every option that takes one of a few fixed strings.

Each :class:`enum.StrEnum` member *is* its user-facing string (the CLI option value, the value
written to ``summary.json`` and the experiment reports): ``OdometryModel.LINEAR_STD ==
"linear-std"``, and ``json.dumps`` writes it unchanged. Settings classes turn the strings they
are given into members with :func:`parse_choice`, which also gives the one error message for an
unknown value. Only the standard library is imported: :mod:`occtrack.pfuclt.commands` builds
its argparse ``choices`` from :func:`values` and must stay import-light.
"""

from __future__ import annotations

from enum import StrEnum
from typing import TypeVar


class OdometryModel(StrEnum):
    """Noise of ``sample_robot_motion_model`` (Algorithm 1 line 7; :mod:`occtrack.pfuclt.motion`)."""

    VARIANCE = "variance"
    """Probabilistic Robotics Table 5.6 in its variance form, with meta.json's alphas (the default)."""
    LINEAR_STD = "linear-std"
    """Standard deviations linear in the motion (the authors' code)."""


class ObjectModel(StrEnum):
    """``sample_object_motion_model`` (Algorithm 1 line 9); the EKF takes the first two."""

    CONSTANT_VELOCITY = "constant-velocity"
    """Constant velocity with white acceleration, the velocity in each object sub-particle
    (paper Section VI's model; the default; :mod:`occtrack.pfuclt.object_motion`)."""
    RANDOM_ACCELERATION = "random-acceleration"
    """Zero-mean Gaussian acceleration on the position, no velocity (paper Section V, simulation)."""
    REGRESSED_VELOCITY = "regressed-velocity"
    """One velocity for all sub-particles, regressed over the last estimates, plus Gaussian
    acceleration (paper Section VI's implementation; the authors' code had it once)."""


class Resampling(StrEnum):
    """``resample`` of Algorithm 1 line 26 (:mod:`occtrack.pfuclt.resample`)."""

    LOW_VARIANCE = "low-variance"
    MULTINOMIAL = "multinomial"
    KEEP_BEST_HALF = "keep-best-half"
    """The authors' code: the best half of the rows kept as is."""


class ObjectLikelihood(StrEnum):
    """How the observing robots' object likelihoods combine (Eq. 10, lines 20 and 22)."""

    PRODUCT = "product"
    """Eq. 10's product (the paper)."""
    SUM = "sum"
    """Sum of the unnormalised likelihoods (the authors' code)."""


class ObjectRecovery(StrEnum):
    """How object sub-particles are redrawn when the object is seen again (our choice)."""

    GAUSSIAN = "gaussian"
    """Around the observation with the observation's noise."""
    BOX = "box"
    """Uniform in a box around the observation (the authors' code)."""


class RobotRecovery(StrEnum):
    """Re-localising a lost robot (paper Section VI-B; :mod:`occtrack.pfuclt.relocalise`)."""

    LANDMARKS = "landmarks"
    """Redraw part of its sub-particles from its landmark observations."""
    NONE = "none"
    """Algorithm 1 only."""


class StatedNoise(StrEnum):
    """Which observation variances the generator writes (``generate-dataset --stated-noise``)."""

    TRUE = "true"
    """The variances of the noise that was drawn."""
    PAPER = "paper"
    """The paper's stated sigma^2 = 0.64 m^2 on x and y and 0.25 m^2 on z (Section V)."""


class Fusion(StrEnum):
    """Fusion of the ``independent`` filters' object estimates (paper Section V-A, methods 1-4)."""

    AVERAGE = "average"
    WEIGHT_SUM = "weight-sum"
    INVERSE_TRACE = "inverse-trace"
    BEST = "best"
    """The estimate of the robot with the largest weight-sum weight."""
    BEST_INVERSE_TRACE = "best-inverse-trace"
    """The estimate of the robot with the largest inverse-trace weight."""


class DropKind(StrEnum):
    """A failure of paper Section VI-B (``--drop-comm``, ``--drop-vision``)."""

    COMM = "comm"
    """Communication: every row of the robot is lost."""
    VISION = "vision"
    """Vision: the robot's observations are lost, its odometry still arrives."""


class FailureScenario(StrEnum):
    """The four failure experiments of paper Section VI-B (Figs. 6-9)."""

    PERMANENT_COMM = "permanent-comm"
    TEMPORARY_COMM = "temporary-comm"
    PERMANENT_VISION = "permanent-vision"
    TEMPORARY_VISION = "temporary-vision"


Choice = TypeVar("Choice", bound=StrEnum)


def values(choice: type[StrEnum]) -> tuple[str, ...]:
    """The user-facing strings of ``choice`` in declaration order (for argparse ``choices``)."""
    return tuple(member.value for member in choice)


def parse_choice(choice: type[Choice], value: object, what: str) -> Choice:
    """``value`` (a string or a member) as a member of ``choice``.

    An unknown value raises ``ValueError("unknown <what> 'x'; choose one of ('a', 'b')")``.
    """
    try:
        return choice(value)
    except ValueError:
        raise ValueError(f"unknown {what} {value!r}; choose one of {values(choice)}") from None
