"""An independent writer of team datasets in the documented format (docs/pfuclt.md, "Dataset format").

Written from the documentation alone, with its own simple physics and none of
``occtrack.pfuclt.generator``: it stands for "other people's data". It writes CSV files and
``meta.json`` by hand (no occtrack writer), so the readers are tested too.

- Robots: unicycles at 0.2-0.45 m/s on an 8 x 6 m field whose turn rate is a random walk; they
  steer back towards the centre near the walls. Odometry at ``odom_rate`` Hz: the true motion
  since the previous row as (rot1, trans, rot2), corrupted with the documented Table 5.6 noise
  (variance form) and written as a body-frame (dx, dy, dtheta), whatever the sign of the noisy
  translation.
- Ball: simulated at 200 Hz. Horizontal white acceleration of std ``accel_std`` per physics
  step, walls that reflect it, a rolling friction that keeps it near 1 m/s; vertical motion
  under gravity with bounces (restitution 0.7) and kicks into the air (vz 2-5 m/s) at
  ``kick_rate`` per second.
- Observations at ``obs_rate`` Hz, at time stamps offset from the odometry's (so iterations
  are irregular), of landmarks within ``landmark_range`` and of the ball within
  ``ball_range``, with range-dependent noise whose true variances are written. A fraction
  ``outliers`` of them is replaced by a point uniform in the sensor's disc (and, for the ball,
  height 0-2 m), with the nominal variances.
- ``meta.json`` states the true values: alphas, priors, ``target_accel_std`` = ``accel_std``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class TeamSpec:
    robots: int = 4
    duration: float = 40.0
    seed: int = 0
    odom_rate: float = 30.0
    obs_rate: float = 12.0
    accel_std: float = 2.0
    kick_rate: float = 0.15
    landmarks: int = 8
    landmark_range: float = 3.0
    ball_range: float = 4.0
    alphas: tuple[float, float, float, float] = (0.02**2, 0.05**2, 0.1**2, 0.002**2)
    outliers: float = 0.0
    field: tuple[float, float, float, float] = (-4.0, 4.0, -3.0, 3.0)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def write_team_dataset(spec: TeamSpec, folder: Path) -> Path:
    rng = np.random.default_rng(spec.seed)
    x0, x1, y0, y1 = spec.field
    folder.mkdir(parents=True, exist_ok=True)
    lms = np.column_stack(
        [rng.uniform(x0 + 0.3, x1 - 0.3, spec.landmarks), rng.uniform(y0 + 0.3, y1 - 0.3, spec.landmarks)]
    )
    N = spec.robots
    pose = np.column_stack(
        [rng.uniform(x0 + 1, x1 - 1, N), rng.uniform(y0 + 1, y1 - 1, N), rng.uniform(-np.pi, np.pi, N)]
    )
    speed, omega = rng.uniform(0.2, 0.45, N), np.zeros(N)
    ball = np.array([rng.uniform(x0 + 1, x1 - 1), rng.uniform(y0 + 1, y1 - 1), 0.6])
    bvel = np.array([*rng.normal(0, 0.5, 2), 0.0])
    prior_pose = pose + np.array([0.05, 0.05, 0.02]) * rng.standard_normal((N, 3))
    prior_ball = ball + 0.1 * rng.standard_normal(3)
    a1, a2, a3, a4 = spec.alphas
    physics_dt = 1.0 / 200.0
    odo, lmo, bo, tr, tb = [], [], [], [], []
    last_odom_pose = pose.copy()
    t, next_odom, next_obs = 0.0, 1.0 / spec.odom_rate, 0.5 / spec.obs_rate + 0.013
    tr.extend((0.0, i + 1, *pose[i]) for i in range(N))
    tb.append((0.0, *ball))
    while t < spec.duration - 1e-9:
        t = round(t + physics_dt, 9)
        # Robots: unicycles, turn rate a random walk, steered to the centre near the walls.
        omega = np.clip(omega + rng.normal(0, 0.05, N), -0.8, 0.8)
        near = (pose[:, 0] < x0 + 0.8) | (pose[:, 0] > x1 - 0.8) | (pose[:, 1] < y0 + 0.8) | (pose[:, 1] > y1 - 0.8)
        to_centre = _wrap(np.arctan2(-pose[:, 1], -pose[:, 0]) - pose[:, 2])
        omega = np.where(near, np.clip(2.0 * to_centre, -1.5, 1.5), omega)
        pose[:, 0] += speed * physics_dt * np.cos(pose[:, 2])
        pose[:, 1] += speed * physics_dt * np.sin(pose[:, 2])
        pose[:, 2] = _wrap(pose[:, 2] + omega * physics_dt)
        # Ball.
        bvel[:2] += spec.accel_std * physics_dt * rng.standard_normal(2)
        on_ground = ball[2] <= 0.11 + 1e-9 and abs(bvel[2]) < 1e-9
        if on_ground:
            bvel[:2] *= 1.0 - 0.4 * physics_dt * max(0.0, np.hypot(*bvel[:2]) - 0.8)
            if rng.random() < spec.kick_rate * physics_dt:
                bvel[2] = rng.uniform(2.0, 5.0)
        else:
            bvel[2] -= 9.81 * physics_dt
        ball += bvel * physics_dt
        for axis, (lo, hi) in enumerate(((x0 + 0.11, x1 - 0.11), (y0 + 0.11, y1 - 0.11))):
            if ball[axis] < lo or ball[axis] > hi:
                ball[axis] = np.clip(ball[axis], lo, hi)
                bvel[axis] = -bvel[axis]
        if ball[2] < 0.11:
            ball[2] = 0.11
            bvel[2] = -0.7 * bvel[2] if abs(bvel[2]) > 0.6 else 0.0
        if t + 1e-9 >= next_odom:
            next_odom += 1.0 / spec.odom_rate
            # True (rot1, trans, rot2) since the previous row, then Table 5.6 noise (variance form).
            d = pose[:, :2] - last_odom_pose[:, :2]
            trans = np.hypot(d[:, 0], d[:, 1])
            rot1 = _wrap(np.arctan2(d[:, 1], d[:, 0]) - last_odom_pose[:, 2])
            rot2 = _wrap(pose[:, 2] - last_odom_pose[:, 2] - rot1)
            n1 = rot1 + np.sqrt(a1 * rot1**2 + a2 * trans**2) * rng.standard_normal(N)
            nt = trans + np.sqrt(a3 * trans**2 + a4 * (rot1**2 + rot2**2)) * rng.standard_normal(N)
            n2 = rot2 + np.sqrt(a1 * rot2**2 + a2 * trans**2) * rng.standard_normal(N)
            for i in range(N):
                odo.append((t, i + 1, nt[i] * np.cos(n1[i]), nt[i] * np.sin(n1[i]), _wrap(n1[i] + n2[i])))
            last_odom_pose = pose.copy()
            if tb[-1][0] != t:
                tr.extend((t, i + 1, *pose[i]) for i in range(N))
                tb.append((t, *ball))
        if t + 1e-9 >= next_obs:
            next_obs += 1.0 / spec.obs_rate
            if tb[-1][0] != t:
                tr.extend((t, i + 1, *pose[i]) for i in range(N))
                tb.append((t, *ball))
            for i in range(N):
                c, s = np.cos(pose[i, 2]), np.sin(pose[i, 2])
                for lid, (lx, ly) in enumerate(lms):
                    rx, ry = lx - pose[i, 0], ly - pose[i, 1]
                    zx, zy = c * rx + s * ry, -s * rx + c * ry
                    dist = np.hypot(zx, zy)
                    if dist > spec.landmark_range:
                        continue
                    std = 0.05 + 0.02 * dist
                    if rng.random() < spec.outliers:
                        r, a = spec.landmark_range * np.sqrt(rng.random()), rng.uniform(-np.pi, np.pi)
                        zx, zy = r * np.cos(a), r * np.sin(a)
                    else:
                        zx, zy = zx + std * rng.standard_normal(), zy + std * rng.standard_normal()
                    lmo.append((t, i + 1, lid, zx, zy, std**2, std**2, 0.0))
                rx, ry = ball[0] - pose[i, 0], ball[1] - pose[i, 1]
                zx, zy = c * rx + s * ry, -s * rx + c * ry
                dist = np.hypot(zx, zy)
                if dist > spec.ball_range:
                    continue
                std, std_z = 0.06 + 0.03 * dist, 0.04 + 0.01 * dist
                if rng.random() < spec.outliers:
                    r, a = spec.ball_range * np.sqrt(rng.random()), rng.uniform(-np.pi, np.pi)
                    z = (r * np.cos(a), r * np.sin(a), rng.uniform(0.0, 2.0))
                else:
                    z = (
                        zx + std * rng.standard_normal(),
                        zy + std * rng.standard_normal(),
                        ball[2] + std_z * rng.standard_normal(),
                    )
                bo.append((t, i + 1, *z, std**2, std**2, std_z**2))

    def write(name, header, rows, int_cols=()):
        with open(folder / name, "w") as fh:
            fh.write(header + "\n")
            for row in rows:
                fh.write(",".join(str(int(v)) if j in int_cols else repr(float(v)) for j, v in enumerate(row)) + "\n")

    write("landmarks.csv", "id,x,y", [(i, *p) for i, p in enumerate(lms)], (0,))
    write("odometry.csv", "t,robot,dx,dy,dtheta", odo, (1,))
    write("landmark_obs.csv", "t,robot,landmark,x,y,var_x,var_y,cov_xy", lmo, (1, 2))
    write("target_obs.csv", "t,robot,x,y,z,var_x,var_y,var_z", bo, (1,))
    tr.sort(key=lambda r: (r[0], r[1]))
    write("truth_robots.csv", "t,robot,x,y,theta", tr, (1,))
    write("truth_target.csv", "t,x,y,z", tb)
    meta = {
        "robots": list(range(1, N + 1)),
        "field": list(spec.field),
        "odometry_noise": {str(i + 1): list(spec.alphas) for i in range(N)},
        "initial_poses": {str(i + 1): [float(v) for v in prior_pose[i]] for i in range(N)},
        "initial_pose_std": [0.05, 0.05, 0.02],
        "initial_target": [float(v) for v in prior_ball],
        "initial_target_std": [0.1, 0.1, 0.1],
        "target_accel_std": spec.accel_std,
        "writer": "tests/team_writer.py",
    }
    (folder / "meta.json").write_text(json.dumps(meta, indent=1))
    return folder
