"""The simulated world of :mod:`occtrack.pfuclt.generator`: placement, occlusion, the ball, the robots.

All randomness comes from the :class:`numpy.random.Generator` passed in.
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.generator_settings import GeneratorSettings
from occtrack.pfuclt.motion import compose, wrap_angle


def place_points(rng, count, lo, hi, min_dist, others=(), other_dist=0.0, tries=20000) -> np.ndarray:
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


def occluded(obs_xy: np.ndarray, seen_xy: np.ndarray, robots_xy: np.ndarray, radius: float) -> np.ndarray:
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


def to_robot_frame(poses: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(N, T, 2): world points ``pts`` (T, 2) in each robot's frame."""
    rel = pts[None, :, :] - poses[:, None, :2]
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    return np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], axis=-1)


class ObjectMotion:
    """The object's true motion (a ball): random horizontal acceleration, walls, gravity and kicks."""

    def __init__(self, s: GeneratorSettings, rng: np.random.Generator):
        self.s, self.rng = s, rng
        x0, x1, y0, y1 = s.field
        m = s.ball_radius + 0.5
        self.pos = np.array([rng.uniform(x0 + m, x1 - m), rng.uniform(y0 + m, y1 - m), s.ball_radius])
        self.vel = np.array([*rng.normal(0.0, 0.3, 2), 0.0])
        self.flying = False
        """Kicked with a horizontal speed and not landed yet: not damped."""

    def step(self, dt: float) -> None:
        s, rng = self.s, self.rng
        self.vel[:2] += s.target_accel_std * dt * rng.standard_normal(2)
        if not self.flying and np.hypot(*self.vel[:2]) > s.target_max_speed:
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
                if s.kick_horizontal_speed[1] > 0:  # kicked into the air, not just lifted
                    speed, heading = rng.uniform(*s.kick_horizontal_speed), rng.uniform(-np.pi, np.pi)
                    self.vel[:2] = speed * np.array([np.cos(heading), np.sin(heading)])
                    self.flying = True
        else:
            self.vel[2] -= s.gravity * dt
        self.pos[2] += self.vel[2] * dt
        if self.pos[2] < s.ball_radius:
            self.pos[2] = s.ball_radius
            self.vel[2] = -s.restitution * self.vel[2]
            if abs(self.vel[2]) < 0.5:  # too slow to bounce again: it rolls
                self.vel[2] = 0.0
                self.flying = False


class Team:
    """The robots' true motion: walk forward, turn in place while blocked."""

    def __init__(self, s: GeneratorSettings, rng: np.random.Generator, landmarks: np.ndarray):
        self.s, self.rng, self.landmarks = s, rng, landmarks
        x0, x1, y0, y1 = s.field
        r = s.robot_radius
        xy = place_points(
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
