"""Settings of one PF-UCLT instance (Ahmad et al. 2017, Sec. V; SI units), validated on creation."""

from __future__ import annotations

from dataclasses import dataclass

from occtrack.pfuclt.choices import (
    ObjectLikelihood,
    ObjectModel,
    ObjectRecovery,
    OdometryModel,
    Resampling,
    RobotRecovery,
    parse_choice,
    values,
)

RECOVERY_MODES = values(ObjectRecovery)
ROBOT_RECOVERY_MODES = values(RobotRecovery)
#: The typed fields of :class:`FilterSettings`: name, type, what the error message calls it.
_CHOICE_FIELDS = (
    ("odometry_model", OdometryModel, "odometry model"),
    ("object_model", ObjectModel, "object model"),
    ("resampling", Resampling, "resampling"),
    ("recovery", ObjectRecovery, "recovery"),
    ("robot_recovery", RobotRecovery, "robot recovery"),
    ("object_likelihood", ObjectLikelihood, "object likelihood"),
)


@dataclass(frozen=True)
class FilterSettings:
    """Settings of one PF-UCLT instance (SI units).

    The choice fields accept their strings (``"linear-std"``) and hold the
    :mod:`~occtrack.pfuclt.choices` member; the field names and values are written to
    ``summary.json`` as they are.
    """

    particles: int = 250
    """M, number of particles (the paper: 250 in simulation, 200 on real data)."""
    odometry_model: OdometryModel = OdometryModel.VARIANCE
    """``variance`` (Table 5.6, the dataset's alphas) or ``linear-std`` (the authors' code)."""
    odometry_alphas: tuple[float, float, float, float] | None = None
    """Alphas for every robot instead of meta.json's; required meaning depends on the model.
    ``None`` with ``linear-std`` uses the authors' (0.015, 0.1, 0.5, 0.001)."""
    object_model: ObjectModel = ObjectModel.CONSTANT_VELOCITY
    """``constant-velocity`` (velocity in each object sub-particle, the default),
    ``random-acceleration`` (paper V, no velocity) or ``regressed-velocity`` (paper VI's
    regression over past estimates)."""
    accel_std: float | None = None
    """Object acceleration std, m/s^2, instead of meta.json's ``target_accel_std``: horizontal for
    ``constant-velocity`` and ``regressed-velocity``, every axis for ``random-acceleration``
    (where it must cover the object's travel per iteration, not its acceleration)."""
    vertical_accel_std: float | None = None
    """Vertical acceleration std, m/s^2, instead of meta.json's ``target_vertical_accel_std``
    (absent there: 20, about 2 g; ``constant-velocity`` only)."""
    object_velocity_std: float = 1.0
    """std of an unknown object velocity, m/s: the prior, and sub-particles redrawn from an observation."""
    object_in_field: bool = True
    """Mirror object sub-particles that leave meta.json's field, or go below the ground or above
    ``object_max_height``, back inside (``constant-velocity``)."""
    object_max_height: float = 3.0
    """The highest the object goes, m (a ball kicked at 7 m/s rises 2.5 m)."""
    object_shrinkage: float | None = None
    """Liu-West kernel shrinkage ``a`` of the object sub-particles after each resampling
    (:meth:`~occtrack.pfuclt.object_track.ObjectTrack.regularise`), in (0, 1]; 1: none (the
    paper's Algorithm 1); None: from Silverman's bandwidth for the particle count and the object
    state's dimension (:func:`~occtrack.pfuclt.object_track.silverman_shrinkage`, 0.84 for 250
    particles and a 6-D state)."""
    velocity_window: int = 10
    """Number of recent object estimates in the velocity regression (``regressed-velocity``)."""
    outlier_probability: float = 0.05
    """Prior probability that a landmark or object observation is a gross outlier
    (:mod:`occtrack.pfuclt.robust`); 0 gives the Gaussian likelihoods of Algorithm 1."""
    outlier_range: float = 4.0
    """Outliers are uniform within this distance of the observer, m."""
    outlier_height: float = 2.0
    """An object outlier's height is uniform in [0, this], m."""
    noise_scale_rate: float = 0.05
    """Step, in log, of the per-robot factor on the stated variances learnt from the landmarks'
    NIS (:mod:`occtrack.pfuclt.noise_scale`); 0: the stated variances as they are."""
    noise_scale_max: float = 100.0
    """Largest factor on a robot's stated variances (10 times the stated std)."""
    resampling: Resampling = Resampling.LOW_VARIANCE
    """``low-variance`` (paper's suggestion), ``multinomial``, or ``keep-best-half`` (authors'
    code: the best half of the rows is kept as is, the other half drawn multinomially)."""
    object_likelihood: ObjectLikelihood = ObjectLikelihood.PRODUCT
    """``product`` over the observing robots (Eq. 10, the paper) or ``sum`` (authors' code)."""
    reuse_messages: bool = False
    """Reuse a robot's latest observations while nothing newer arrived (authors' code)."""
    rearrange: bool = True
    """Sort and swap sub-particles (PF-UCLT); ``False`` gives the naive joint PF."""
    object_lost_after: float = 0.5
    """Time, s, without an object observation that passed the outlier gate (unseen, or seen but
    every observation an outlier) after which an object observation triggers the recovery redraw."""
    object_lost_iterations: int = 2
    """The object is also lost, and redrawn, after this many consecutive iterations in which it
    was observed and every observation was an outlier (0: only ``object_lost_after``)."""
    recovery_fraction: float = 0.5
    """Fraction of object sub-particles redrawn on recovery (the authors' code: half)."""
    recovery: ObjectRecovery = ObjectRecovery.GAUSSIAN
    """Redraw ``gaussian`` with the observation's covariance, or in a ``box`` (authors' code)."""
    recovery_box: float = 1.0
    """Half-width, m, of the ``box`` recovery around the observation."""
    robot_lost_after: float = 1.0
    """Odometry gap, s, after which a returning robot's sub-particles are spread."""
    robot_max_speed: float = 0.5
    """Assumed top speed, m/s, for that spread (std = speed x gap)."""
    robot_max_turn_rate: float = 1.0
    """Assumed top turn rate, rad/s, for that spread."""
    robot_recovery: RobotRecovery = RobotRecovery.LANDMARKS
    """``landmarks``: redraw part of a lost robot's sub-particles from its landmark
    observations (sensor resetting, our choice for paper VI-B's recovery); ``none``: off."""
    robot_lost_maha: float = 13.8
    """A robot may be lost when half or more of its landmark observations are farther than this
    Mahalanobis distance squared from its best sub-particle (13.8: the chi-square 99.9 % point
    with 2 degrees of freedom)."""
    robot_lost_iterations: int = 3
    """... at this many consecutive iterations in which it observed landmarks."""
    robot_reset_margin: float = 2.0
    """It is re-localised when poses drawn from its observations beat that sub-particle's log
    likelihood by more than this (2: a likelihood ratio of e^2 = 7.4)."""
    robot_recovery_fraction: float = 0.5
    """Fraction of a lost robot's sub-particles redrawn (as for the object: half)."""
    robot_recovery_heading_std: float = 0.05
    """Heading noise, rad, of a reset from a single landmark (which keeps each row's heading)."""

    def __post_init__(self):
        if self.particles < 1:
            raise ValueError("particles must be >= 1")
        for name, choice, what in _CHOICE_FIELDS:
            object.__setattr__(self, name, parse_choice(choice, getattr(self, name), what))
        for name in ("recovery_fraction", "robot_recovery_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.outlier_probability < 1.0:
            raise ValueError(f"outlier_probability must be in [0, 1), got {self.outlier_probability}")
        for name in ("outlier_range", "outlier_height"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("accel_std", "vertical_accel_std"):
            if getattr(self, name) is not None and not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")
        if not (self.noise_scale_rate >= 0.0 and self.noise_scale_max >= 1.0):
            raise ValueError("noise_scale_rate must be >= 0 and noise_scale_max >= 1")
        if self.object_lost_iterations < 0:
            raise ValueError(f"object_lost_iterations must be >= 0, got {self.object_lost_iterations}")
        if self.object_shrinkage is not None and not 0.0 < self.object_shrinkage <= 1.0:
            raise ValueError(f"object_shrinkage must be in (0, 1], got {self.object_shrinkage}")
        if not self.object_velocity_std >= 0.0:
            raise ValueError(f"object_velocity_std must be non-negative, got {self.object_velocity_std}")
        if not self.robot_lost_maha > 0.0:
            raise ValueError(f"robot_lost_maha must be positive, got {self.robot_lost_maha}")
