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

Faults that real data have are options, off by default (:mod:`occtrack.pfuclt.generator_faults`):
gross outliers, a teammate worse than stated, the paper's stated variances, a ball kicked into
the air. meta.json states the true values that were simulated.

Randomness comes only from the seeded :class:`numpy.random.Generator` passed in. The settings
are in :mod:`occtrack.pfuclt.generator_settings`, the simulated world (robots, ball, occlusion) in
:mod:`occtrack.pfuclt.generator_world`.

The :class:`GeneratorSettings` field names are written as they are to meta.json's
``generator`` object, so the object's fields keep the user-facing ``target_*`` / ``ball_radius``
names there; everywhere else in Python the tracked body is the *object*.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from occtrack.pfuclt.choices import OdometryModel
from occtrack.pfuclt.dataset import Dataset, DatasetMeta, Table
from occtrack.pfuclt.generator_faults import Faults
from occtrack.pfuclt.generator_settings import DEFAULT_ALPHAS, GeneratorSettings
from occtrack.pfuclt.generator_world import ObjectMotion, Team, occluded, place_points, to_robot_frame
from occtrack.pfuclt.motion import compose, noisy_increment, wrap_angle

__all__ = ["DEFAULT_ALPHAS", "GeneratorSettings", "generate"]


def _obs_std(values: np.ndarray, floor: float, k: float, scale: float) -> np.ndarray:
    return scale * np.maximum(floor, k * np.sqrt(np.abs(values)))


def generate(settings: GeneratorSettings, rng: np.random.Generator) -> Dataset:
    """Simulate one dataset; all randomness from ``rng``."""
    s = settings
    x0, x1, y0, y1 = s.field
    lm_xy = place_points(rng, s.landmarks, [x0 + 0.5, y0 + 0.5], [x1 - 0.5, y1 - 0.5], 1.5)
    team = Team(s, rng, lm_xy)
    true_object = ObjectMotion(s, rng)
    ids = list(range(1, s.robots + 1))
    robot_ids = np.asarray(ids)
    dt = 1.0 / s.odom_rate
    steps = int(round(s.duration * s.odom_rate))
    faults = Faults(s, rng.spawn(1)[0])  # its own stream: the same seed moves robots and ball the same way
    alphas = faults.odometry_alphas(np.tile(np.asarray(s.odometry_alphas, dtype=float), (s.robots, 1)))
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
        rel = to_robot_frame(poses, lm_xy)  # (N, L, 2)
        vis = np.linalg.norm(rel, axis=-1) <= s.landmark_range
        if s.occlusions:
            vis &= ~occluded(poses[:, :2], lm_xy, poses[:, :2], s.robot_radius)
        lm_observer, l_idx = np.nonzero(vis)  # robot indices, landmark ids
        if len(lm_observer):
            true = rel[lm_observer, l_idx]
            std = _obs_std(true, 0.08, 0.02, s.noise_scale)
            meas = faults.landmarks(true + std * rng.standard_normal(true.shape), lm_observer)
            lmo.append(
                np.column_stack(
                    [
                        np.full(len(lm_observer), t),
                        robot_ids[lm_observer],
                        l_idx,
                        meas,
                        faults.stated(std),
                        np.zeros(len(lm_observer)),
                    ]
                )
            )
        # Object.
        rel_object = to_robot_frame(poses, true_object.pos[None, :2])[:, 0]  # (N, 2)
        sees_object = np.linalg.norm(rel_object, axis=-1) <= s.target_range
        if s.occlusions:
            sees_object &= ~occluded(poses[:, :2], true_object.pos[None, :2], poses[:, :2], s.robot_radius)[:, 0]
        observer = np.nonzero(sees_object)[0]  # robot indices
        if len(observer):
            true = np.column_stack([rel_object[observer], np.full(len(observer), true_object.pos[2])])
            std = np.column_stack(
                [_obs_std(true[:, :2], 0.08, 0.05, s.noise_scale), _obs_std(true[:, 2], 0.05, 0.02, s.noise_scale)]
            )
            meas = faults.objects(true + std * rng.standard_normal(true.shape), observer)
            object_rows.append(
                np.column_stack([np.full(len(observer), t), robot_ids[observer], meas, faults.stated(std)])
            )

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
