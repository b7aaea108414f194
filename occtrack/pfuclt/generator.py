"""Simulated team datasets for PF-UCLT (paper Section V; the authors' random dataset generator).

What is simulated (defaults from the paper and from the authors' public dataset generator):

- a 12 m x 9 m field ([-6, 6] x [-4.5, 4.5], the paper's 9 x 12 m; the authors' code used
  7 x 10 m) with 10 point landmarks placed at random, at least 1.5 m apart;
- robots of radius 0.5 m that walk forward 1.0-1.5 cm per odometry step with a slight random
  wander, and turn in place while the next step would hit a wall, a landmark or a robot;
- odometry at 33 Hz with Table 5.6 noise (variance form);
- an object (a ball of radius 0.11 m) with random horizontal acceleration N(0, 2^2) m/s^2,
  damped above 1 m/s, bouncing off the walls, with gravity, bounces and random kicks upward;
- observations at 16.5 Hz (every second odometry step), in the robot frame, of landmarks and
  of the object within 3.5 m, and not hidden by another robot (the 2-D line of sight must not
  pass within a robot radius of another robot's centre) when occlusions are on. Noise std per
  axis c: landmarks max(0.08, 0.02 sqrt|c|); object max(0.08, 0.05 sqrt|c|) for x, y and
  max(0.05, 0.02 sqrt|z|) for z.

Randomness comes only from the seeded :class:`numpy.random.Generator` passed in.

The :class:`GeneratorSettings` field names are written as they are to meta.json's
``generator`` object, so the object's fields keep the user-facing ``target_*`` / ``ball_radius``
names there; everywhere else in Python the tracked body is the *object*.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from occtrack.pfuclt.choices import OdometryModel
from occtrack.pfuclt.dataset import Dataset, DatasetMeta, Table
from occtrack.pfuclt.motion import compose, noisy_increment, wrap_angle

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

    def __post_init__(self):
        if self.robots < 1:
            raise ValueError("robots must be >= 1")
        if self.duration <= 0 or self.odom_rate <= 0 or self.obs_every < 1:
            raise ValueError("duration, odom_rate and obs_every must be positive")
        fx0, fx1, fy0, fy1 = self.field
        if not (fx0 < fx1 and fy0 < fy1):
            raise ValueError("field must satisfy xmin < xmax and ymin < ymax")


def _place_points(rng, count, lo, hi, min_dist, others=(), other_dist=0.0, tries=20000) -> np.ndarray:
    """Rejection-sample ``count`` points in the box [lo, hi] at least ``min_dist`` apart."""
    pts: list[np.ndarray] = []
    others = np.asarray(others, dtype=float).reshape(-1, 2)
    for _ in range(tries):
        if len(pts) == count:
            break
        p = rng.uniform(lo, hi)
        if pts and np.min(np.linalg.norm(np.asarray(pts) - p, axis=1)) < min_dist:
            continue
        if len(others) and np.min(np.linalg.norm(others - p, axis=1)) < other_dist:
            continue
        pts.append(p)
    if len(pts) < count:
        raise ValueError(f"could not place {count} points in the field: it is too crowded")
    return np.asarray(pts).reshape(-1, 2)


def _occluded(obs_xy: np.ndarray, seen_xy: np.ndarray, robots_xy: np.ndarray, radius: float) -> np.ndarray:
    """(N, T) mask: the segment robot n -> point t passes within ``radius`` of another robot."""
    N = len(obs_xy)
    if N < 2 or len(seen_xy) == 0:
        return np.zeros((N, len(seen_xy)), dtype=bool)
    a = obs_xy[:, None, None, :]  # (N, 1, 1, 2) segment start
    d = seen_xy[None, :, None, :] - a  # (N, T, 1, 2) segment direction
    c = robots_xy[None, None, :, :] - a  # (N, 1, N, 2) occluder centres
    dd = np.maximum((d * d).sum(-1), 1e-12)
    s = np.clip((c * d).sum(-1) / dd, 0.0, 1.0)
    dist = np.linalg.norm(c - s[..., None] * d, axis=-1)  # (N, T, N)
    dist[np.arange(N), :, np.arange(N)] = np.inf  # a robot does not hide things from itself
    return (dist < radius).any(axis=-1)


def _to_robot_frame(poses: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(N, T, 2): world points ``pts`` (T, 2) in each robot's frame."""
    rel = pts[None, :, :] - poses[:, None, :2]
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    return np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], axis=-1)


class _ObjectMotion:
    """The object's true motion (a ball): random horizontal acceleration, walls, gravity and kicks."""

    def __init__(self, s: GeneratorSettings, rng: np.random.Generator):
        self.s, self.rng = s, rng
        x0, x1, y0, y1 = s.field
        m = s.ball_radius + 0.5
        self.pos = np.array([rng.uniform(x0 + m, x1 - m), rng.uniform(y0 + m, y1 - m), s.ball_radius])
        self.vel = np.array([*rng.normal(0.0, 0.3, 2), 0.0])

    def step(self, dt: float) -> None:
        s, rng = self.s, self.rng
        self.vel[:2] += s.target_accel_std * dt * rng.standard_normal(2)
        if np.hypot(*self.vel[:2]) > s.target_max_speed:
            self.vel[:2] *= s.target_damping
        self.pos[:2] += self.vel[:2] * dt
        lo = np.array([s.field[0], s.field[2]]) + s.ball_radius
        hi = np.array([s.field[1], s.field[3]]) - s.ball_radius
        for axis in range(2):  # bounce off the walls
            if self.pos[axis] < lo[axis] or self.pos[axis] > hi[axis]:
                self.pos[axis] = np.clip(
                    2 * np.clip(self.pos[axis], lo[axis], hi[axis]) - self.pos[axis], lo[axis], hi[axis]
                )
                self.vel[axis] = -self.vel[axis]
        on_ground = self.pos[2] <= s.ball_radius + 1e-9 and self.vel[2] == 0.0
        if on_ground:
            if rng.random() < s.kick_rate * dt:
                self.vel[2] = rng.uniform(*s.kick_speed)
        else:
            self.vel[2] -= s.gravity * dt
        self.pos[2] += self.vel[2] * dt
        if self.pos[2] < s.ball_radius:
            self.pos[2] = s.ball_radius
            self.vel[2] = -s.restitution * self.vel[2]
            if abs(self.vel[2]) < 0.5:  # too slow to bounce again: it rolls
                self.vel[2] = 0.0


class _Team:
    """The robots' true motion: walk forward, turn in place while blocked."""

    def __init__(self, s: GeneratorSettings, rng: np.random.Generator, landmarks: np.ndarray):
        self.s, self.rng, self.landmarks = s, rng, landmarks
        x0, x1, y0, y1 = s.field
        r = s.robot_radius
        xy = _place_points(
            rng,
            s.robots,
            [x0 + r + 0.1, y0 + r + 0.1],
            [x1 - r - 0.1, y1 - r - 0.1],
            2 * r + 0.3,
            others=landmarks,
            other_dist=r + s.landmark_radius + 0.2,
        )
        self.poses = np.column_stack([xy, rng.uniform(-np.pi, np.pi, s.robots)])
        self.turn_sign = rng.choice([-1.0, 1.0], s.robots)
        self.blocked = np.zeros(s.robots, dtype=bool)

    def _blocked(self, new_xy: np.ndarray) -> np.ndarray:
        s = self.s
        x0, x1, y0, y1 = s.field
        r = s.robot_radius
        walls = (new_xy[:, 0] < x0 + r) | (new_xy[:, 0] > x1 - r) | (new_xy[:, 1] < y0 + r) | (new_xy[:, 1] > y1 - r)
        hit = walls
        if len(self.landmarks):
            dl = np.linalg.norm(new_xy[:, None, :] - self.landmarks[None], axis=-1)
            hit = hit | (dl < r + s.landmark_radius).any(axis=1)
        if len(new_xy) > 1:
            # Compare with the others' current positions, with a margin of one step each.
            dr = np.linalg.norm(new_xy[:, None, :] - self.poses[None, :, :2], axis=-1)
            np.fill_diagonal(dr, np.inf)
            hit = hit | (dr < 2 * r + 2 * s.step_max).any(axis=1)
        return hit

    def step(self) -> np.ndarray:
        """Move one odometry step; returns the true body-frame increments (N, 3)."""
        s, rng = self.s, self.rng
        N = len(self.poses)
        turn = rng.normal(0.0, s.wander_std, N)
        dist = rng.uniform(s.step_min, s.step_max, N)
        heading = self.poses[:, 2] + turn
        new_xy = self.poses[:, :2] + dist[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
        blocked = self._blocked(new_xy)
        # A robot that just got blocked picks a turning direction and keeps it until free.
        newly = blocked & ~self.blocked
        self.turn_sign[newly] = rng.choice([-1.0, 1.0], int(newly.sum()))
        self.blocked = blocked
        rot1 = np.where(blocked, 0.0, turn)
        trans = np.where(blocked, 0.0, dist)
        rot2 = np.where(blocked, self.turn_sign * s.turn_step, 0.0)
        inc = compose(rot1, trans, rot2)
        self.poses[:, 0] += trans * np.cos(self.poses[:, 2] + rot1)
        self.poses[:, 1] += trans * np.sin(self.poses[:, 2] + rot1)
        self.poses[:, 2] = wrap_angle(self.poses[:, 2] + rot1 + rot2)
        return inc


def _obs_std(values: np.ndarray, floor: float, k: float, scale: float) -> np.ndarray:
    return scale * np.maximum(floor, k * np.sqrt(np.abs(values)))


def generate(settings: GeneratorSettings, rng: np.random.Generator) -> Dataset:
    """Simulate one dataset; all randomness from ``rng``."""
    s = settings
    x0, x1, y0, y1 = s.field
    lm_xy = _place_points(rng, s.landmarks, [x0 + 0.5, y0 + 0.5], [x1 - 0.5, y1 - 0.5], 1.5)
    team = _Team(s, rng, lm_xy)
    true_object = _ObjectMotion(s, rng)
    ids = list(range(1, s.robots + 1))
    robot_ids = np.asarray(ids)
    dt = 1.0 / s.odom_rate
    steps = int(round(s.duration * s.odom_rate))
    alphas = np.tile(np.asarray(s.odometry_alphas, dtype=float), (s.robots, 1))
    initial_poses, initial_object = team.poses.copy(), true_object.pos.copy()

    odo, tr_r, tr_o, lmo, object_rows = [], [], [], [], []
    tr_r.append(np.column_stack([np.zeros(s.robots), robot_ids, team.poses]))
    tr_o.append(np.concatenate([[0.0], true_object.pos])[None])
    for k in range(1, steps + 1):
        t = k * dt
        inc = team.step()
        true_object.step(dt)
        # Odometry reports the true increment with Table 5.6 noise. A negative noisy translation
        # is reported as it is, a small step backwards (motion.decompose reads it as one).
        rtr = noisy_increment(inc, alphas, OdometryModel.VARIANCE, rng)
        odo.append(np.column_stack([np.full(s.robots, t), robot_ids, compose(rtr[:, 0], rtr[:, 1], rtr[:, 2])]))
        tr_r.append(np.column_stack([np.full(s.robots, t), robot_ids, team.poses]))
        tr_o.append(np.concatenate([[t], true_object.pos])[None])
        if k % s.obs_every:
            continue
        poses = team.poses
        # Landmarks.
        rel = _to_robot_frame(poses, lm_xy)  # (N, L, 2)
        vis = np.linalg.norm(rel, axis=-1) <= s.landmark_range
        if s.occlusions:
            vis &= ~_occluded(poses[:, :2], lm_xy, poses[:, :2], s.robot_radius)
        lm_observer, l_idx = np.nonzero(vis)  # robot indices, landmark ids
        if len(lm_observer):
            true = rel[lm_observer, l_idx]
            std = _obs_std(true, 0.08, 0.02, s.noise_scale)
            meas = true + std * rng.standard_normal(true.shape)
            lmo.append(
                np.column_stack(
                    [
                        np.full(len(lm_observer), t),
                        robot_ids[lm_observer],
                        l_idx,
                        meas,
                        std**2,
                        np.zeros(len(lm_observer)),
                    ]
                )
            )
        # Object.
        rel_object = _to_robot_frame(poses, true_object.pos[None, :2])[:, 0]  # (N, 2)
        sees_object = np.linalg.norm(rel_object, axis=-1) <= s.target_range
        if s.occlusions:
            sees_object &= ~_occluded(poses[:, :2], true_object.pos[None, :2], poses[:, :2], s.robot_radius)[:, 0]
        observer = np.nonzero(sees_object)[0]  # robot indices
        if len(observer):
            true = np.column_stack([rel_object[observer], np.full(len(observer), true_object.pos[2])])
            std = np.column_stack(
                [_obs_std(true[:, :2], 0.08, 0.05, s.noise_scale), _obs_std(true[:, 2], 0.05, 0.02, s.noise_scale)]
            )
            meas = true + std * rng.standard_normal(true.shape)
            object_rows.append(np.column_stack([np.full(len(observer), t), robot_ids[observer], meas, std**2]))

    def stack(rows, width):
        return np.concatenate(rows) if rows else np.zeros((0, width))

    odo_a, trr, tro, lm_a, ob_a = stack(odo, 5), stack(tr_r, 5), stack(tr_o, 4), stack(lmo, 8), stack(object_rows, 8)
    pose_std = np.asarray(s.initial_pose_std)
    object_std = np.asarray(s.initial_target_std)
    prior_poses = initial_poses + pose_std * rng.standard_normal(initial_poses.shape)
    prior_object = initial_object + object_std * rng.standard_normal(3)
    meta = DatasetMeta(
        robots=tuple(ids),
        field=tuple(float(v) for v in s.field),
        odometry_noise={r: tuple(float(a) for a in s.odometry_alphas) for r in ids},
        initial_poses={
            r: (float(p[0]), float(p[1]), float(wrap_angle(p[2]))) for r, p in zip(ids, prior_poses, strict=True)
        },
        initial_pose_std=tuple(float(v) for v in s.initial_pose_std),
        initial_object=tuple(float(v) for v in prior_object),
        initial_object_std=tuple(float(v) for v in s.initial_target_std),
        object_accel_std=float(s.target_accel_std if s.filter_accel_std is None else s.filter_accel_std),
        extra={"generator": _settings_json(s)},
    )
    lm_ids = np.arange(s.landmarks)
    return Dataset(
        meta=meta,
        landmarks=Table.from_columns("landmarks.csv", id=lm_ids, x=lm_xy[:, 0], y=lm_xy[:, 1]),
        odometry=Table.from_columns(
            "odometry.csv", t=odo_a[:, 0], robot=odo_a[:, 1], dx=odo_a[:, 2], dy=odo_a[:, 3], dtheta=odo_a[:, 4]
        ),
        landmark_obs=Table.from_columns(
            "landmark_obs.csv",
            t=lm_a[:, 0],
            robot=lm_a[:, 1],
            landmark=lm_a[:, 2],
            x=lm_a[:, 3],
            y=lm_a[:, 4],
            var_x=lm_a[:, 5],
            var_y=lm_a[:, 6],
            cov_xy=lm_a[:, 7],
        ),
        object_obs=Table.from_columns(
            "target_obs.csv",
            t=ob_a[:, 0],
            robot=ob_a[:, 1],
            x=ob_a[:, 2],
            y=ob_a[:, 3],
            z=ob_a[:, 4],
            var_x=ob_a[:, 5],
            var_y=ob_a[:, 6],
            var_z=ob_a[:, 7],
        ),
        truth_robots=Table.from_columns(
            "truth_robots.csv", t=trr[:, 0], robot=trr[:, 1], x=trr[:, 2], y=trr[:, 3], theta=trr[:, 4]
        ),
        truth_object=Table.from_columns("truth_target.csv", t=tro[:, 0], x=tro[:, 1], y=tro[:, 2], z=tro[:, 3]),
    )


def _settings_json(s: GeneratorSettings) -> dict:
    out = {}
    for f in dataclasses.fields(s):
        v = getattr(s, f.name)
        if isinstance(v, float) and not np.isfinite(v):
            v = str(v)  # JSON has no infinity
        elif isinstance(v, tuple):
            v = list(v)
        out[f.name] = v
    return out
