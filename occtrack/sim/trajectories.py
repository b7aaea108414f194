"""True target trajectories of the paper's experiments (Sec. IV): figure eight, spiral, random walk."""

from __future__ import annotations

import numpy as np

from occtrack.scenario import Figure8Trajectory, RandomWalkTrajectory, SpiralTrajectory, Trajectory, WaypointsTrajectory


def target_positions(trajectory: Trajectory, steps: int, dt: float, rng: np.random.Generator) -> np.ndarray:
    """Planar target positions at ``t = k dt`` for ``k = 0..steps``, shape ``(steps + 1, 2)`` (m)."""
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
        heading = rng.uniform(0.0, 2.0 * np.pi, size=steps)
        steps_xy = trajectory.step_length * np.column_stack([np.cos(heading), np.sin(heading)])
        return np.vstack([np.zeros((1, 2)), np.cumsum(steps_xy, axis=0)]) + np.asarray(trajectory.start)
    if isinstance(trajectory, WaypointsTrajectory):
        points = np.asarray(trajectory.points, dtype=float)
        times = t % points[-1, 0] if trajectory.repeat else t
        return np.column_stack([np.interp(times, points[:, 0], points[:, 1]), np.interp(times, points[:, 0], points[:, 2])])
    raise TypeError(f"unknown trajectory {trajectory!r}")


def target_states(trajectory: Trajectory, steps: int, dt: float, rng: np.random.Generator) -> np.ndarray:
    """Target states ``[x, y, vx, vy]`` for ``k = 0..steps`` (m, m/s); velocities by central differences."""
    positions = target_positions(trajectory, steps, dt, rng)
    velocities = np.gradient(positions, dt, axis=0) if steps > 0 else np.zeros_like(positions)
    return np.hstack([positions, velocities])
