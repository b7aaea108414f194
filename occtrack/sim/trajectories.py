"""True target trajectories of the paper's experiments (Sec. IV): figure eight, spiral, random walk."""

from __future__ import annotations

import numpy as np

from occtrack.scenario import Figure8Trajectory, RandomWalkTrajectory, SpiralTrajectory, Trajectory, WaypointsTrajectory
from occtrack.tracking import Workspace


def reflect_into(values: np.ndarray, low: float, high: float) -> np.ndarray:
    """``values`` folded into ``[low, high]`` as by mirrors at both ends (a walk reflected at walls)."""
    span = high - low
    folded = np.mod(np.asarray(values, dtype=float) - low, 2.0 * span)
    return low + np.where(folded > span, 2.0 * span - folded, folded)


def random_walk_headings(trajectory: RandomWalkTrajectory, steps: int, rng: np.random.Generator) -> np.ndarray:
    """Heading of every step (rad): uniform (persistence 0, paper Sec. IV) or a turning walk."""
    if trajectory.persistence == 0.0:
        return rng.uniform(0.0, 2.0 * np.pi, size=steps)
    turn = (1.0 - trajectory.persistence) * np.pi
    first = rng.uniform(0.0, 2.0 * np.pi)
    return first + np.concatenate([[0.0], np.cumsum(rng.uniform(-turn, turn, size=max(steps - 1, 0)))])[:steps]


def target_positions(
    trajectory: Trajectory, steps: int, dt: float, rng: np.random.Generator, workspace: Workspace | None = None
) -> np.ndarray:
    """Planar target positions at ``t = k dt`` for ``k = 0..steps``, shape ``(steps + 1, 2)`` (m).

    A random walk is reflected at the walls of ``workspace`` (the other paths are checked to
    lie inside it when the scenario is read)."""
    t = np.arange(steps + 1) * dt
    if isinstance(trajectory, Figure8Trajectory):
        omega = 2.0 * np.pi / trajectory.period
        x = trajectory.amplitude_x * np.sin(omega * t)
        y = trajectory.amplitude_y * np.sin(2.0 * omega * t)
        return np.column_stack([x, y]) + np.asarray(trajectory.center)
    if isinstance(trajectory, SpiralTrajectory):
        radius = trajectory.max_radius * np.minimum(t / trajectory.growth_time, 1.0)
        angle = 2.0 * np.pi * t / trajectory.period
        return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)]) + np.asarray(trajectory.center)
    if isinstance(trajectory, RandomWalkTrajectory):
        heading = random_walk_headings(trajectory, steps, rng)
        steps_xy = trajectory.step_length * np.column_stack([np.cos(heading), np.sin(heading)])
        walk = np.vstack([np.zeros((1, 2)), np.cumsum(steps_xy, axis=0)]) + np.asarray(trajectory.start)
        if workspace is not None:
            walk[:, 0] = reflect_into(walk[:, 0], workspace.x_min, workspace.x_max)
            walk[:, 1] = reflect_into(walk[:, 1], workspace.y_min, workspace.y_max)
        return walk
    if isinstance(trajectory, WaypointsTrajectory):
        points = np.asarray(trajectory.points, dtype=float)
        times = t % points[-1, 0] if trajectory.repeat else t
        return np.column_stack(
            [np.interp(times, points[:, 0], points[:, 1]), np.interp(times, points[:, 0], points[:, 2])]
        )
    raise TypeError(f"unknown trajectory {trajectory!r}")


def target_states(
    trajectory: Trajectory, steps: int, dt: float, rng: np.random.Generator, workspace: Workspace | None = None
) -> np.ndarray:
    """Target states ``[x, y, vx, vy]`` for ``k = 0..steps`` (m, m/s); velocities by central differences."""
    positions = target_positions(trajectory, steps, dt, rng, workspace)
    velocities = np.gradient(positions, dt, axis=0) if steps > 0 else np.zeros_like(positions)
    return np.hstack([positions, velocities])
