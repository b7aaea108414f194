"""Settings of the simulated datasets (:mod:`occtrack.pfuclt.generator`), SI units.

The field names are written as they are to meta.json's ``generator`` object, so the object's
fields keep the user-facing ``target_*`` / ``ball_radius`` names there.
"""

from __future__ import annotations

from dataclasses import dataclass

from occtrack.pfuclt.choices import StatedNoise, parse_choice

# Odometry alphas, variance form: the squares of the authors' linear-std alphas
# (0.015, 0.1, 0.5, 0.001), so each term matches theirs when the other motion terms vanish.
DEFAULT_ALPHAS = (0.015**2, 0.1**2, 0.5**2, 0.001**2)


@dataclass(frozen=True)
class GeneratorSettings:
    """Dataset generator settings (SI units)."""

    robots: int = 4
    duration: float = 60.0
    """Length of the dataset, s."""
    field: tuple[float, float, float, float] = (-6.0, 6.0, -4.5, 4.5)
    """[xmin, xmax, ymin, ymax], m."""
    landmarks: int = 10
    landmark_range: float = 3.5
    """Landmarks are seen up to this 2-D distance, m (inf: unlimited)."""
    target_range: float = 3.5
    """The object is seen up to this 2-D distance, m (inf: unlimited)."""
    occlusions: bool = True
    """Robots hide landmarks and the object from each other."""
    odom_rate: float = 33.0
    """Odometry rate, Hz."""
    obs_every: int = 2
    """Observations every this many odometry steps (33 / 2 = 16.5 Hz)."""
    odometry_alphas: tuple[float, float, float, float] = DEFAULT_ALPHAS
    """Table 5.6 alphas (variance form) for every robot."""
    noise_scale: float = 1.0
    """Multiplies every observation noise standard deviation."""
    robot_radius: float = 0.5
    step_min: float = 0.010
    step_max: float = 0.015
    """Forward walk per odometry step, m."""
    wander_std: float = 0.02
    """Random heading change per step while walking, rad."""
    turn_step: float = 0.05
    """Rotation per step while blocked, rad."""
    landmark_radius: float = 0.1
    ball_radius: float = 0.11
    target_accel_std: float = 2.0
    """True object horizontal acceleration std, m/s^2."""
    target_max_speed: float = 1.0
    """Above this horizontal speed, m/s, the object is damped."""
    target_damping: float = 0.9
    """Speed factor per step while above the maximum speed."""
    kick_rate: float = 0.2
    """Upward kicks per second while the object rolls on the ground."""
    kick_speed: tuple[float, float] = (2.0, 4.0)
    """Range of vertical kick speeds, m/s."""
    restitution: float = 0.6
    gravity: float = 9.81
    initial_pose_std: tuple[float, float, float] = (0.1, 0.1, 0.05)
    initial_target_std: tuple[float, float, float] = (0.1, 0.1, 0.1)
    filter_accel_std: float | None = None
    """``target_accel_std`` written to meta.json, m/s^2; ``None`` (the default) writes the true
    ``target_accel_std``. Deprecated: a filter-side value belongs to ``estimate --accel-std``,
    not to the data."""
    kick_horizontal_speed: tuple[float, float] = (0.0, 0.0)
    """Range of the horizontal speed a kick gives, m/s, in a random direction; the ball is not
    damped until it lands. (0, 0): kicks only lift the ball (the default)."""
    # Faults (generator_faults.py), all off by default.
    outlier_fraction: float = 0.0
    """Fraction of landmark and object observations replaced by gross outliers, uniform within the
    observation range of the observer (5 m if unlimited) and, for the object, 0-2 m high."""
    biased_robot: int | None = None
    """Robot id whose observations and odometry are worse than stated (like the paper's OMNI4)."""
    biased_noise: float = 0.3
    """Extra noise std on that robot's observations (x and y), m, not in the stated variances."""
    biased_offset: tuple[float, float] = (0.1, 0.0)
    """Constant offset of that robot's observations in its own frame (x, y), m: a miscalibrated camera."""
    biased_odometry_scale: float = 2.0
    """Factor on that robot's odometry noise std, not in meta.json's alphas."""
    stated_noise: StatedNoise = StatedNoise.TRUE
    """Variances written with the observations: ``true`` ones, or ``paper``: the paper's stated
    sigma^2 = 0.64 m^2 on x and y and 0.25 m^2 on z (Section V), whatever the true noise."""

    def __post_init__(self):
        if self.robots < 1:
            raise ValueError("robots must be >= 1")
        if self.duration <= 0 or self.odom_rate <= 0 or self.obs_every < 1:
            raise ValueError("duration, odom_rate and obs_every must be positive")
        fx0, fx1, fy0, fy1 = self.field
        if not (fx0 < fx1 and fy0 < fy1):
            raise ValueError("field must satisfy xmin < xmax and ymin < ymax")
        object.__setattr__(self, "stated_noise", parse_choice(StatedNoise, self.stated_noise, "stated noise"))
        if not 0.0 <= self.outlier_fraction <= 1.0:
            raise ValueError(f"outlier fraction must be in [0, 1], got {self.outlier_fraction:g}")
        if self.biased_robot is not None and not 1 <= self.biased_robot <= self.robots:
            raise ValueError(f"biased robot {self.biased_robot} is not a robot id (1..{self.robots})")
        if self.biased_noise < 0 or self.biased_odometry_scale < 0 or self.kick_rate < 0:
            raise ValueError("biased noise, biased odometry scale and kick rate must be non-negative")
        for name in ("kick_speed", "kick_horizontal_speed"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name.replace('_', ' ')} must be MIN,MAX with 0 <= MIN <= MAX, got {lo:g},{hi:g}")
