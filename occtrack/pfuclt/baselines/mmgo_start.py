"""The start point of MMG-O's Levenberg-Marquardt: dead reckoning, re-anchored after odometry gaps.

Poses are composed from the prior with each robot's composed odometry; the object is placed at
each node by the first observation of it there (unseen nodes keep the previous value). Over an
interval with no odometry (a communication gap) dead reckoning cannot move the robot, which then
restarts far from its true pose and costs LM tens of iterations. So at the first node after a gap
where the robot sees two or more landmarks, its pose is re-anchored by fitting the seen landmarks
to the map (:func:`pose_from_landmarks`): the poses dead-reckoned since the gap are moved rigidly
onto that fit and the gap's nodes interpolated. Only the start point changes, not the problem.
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.baselines.mmgo_factors import Factors
from occtrack.pfuclt.motion import wrap_angle


def pose_from_landmarks(world: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """The pose ``(x, y, theta)`` with ``world_i = p + R(theta) observed_i`` in least squares.

    ``world`` (L, 2) landmark map positions, ``observed`` (L, 2) the same landmarks in the robot
    frame, L >= 2: the 2-D Kabsch / Procrustes fit (rotation from the centred cross and dot
    products, then the translation of the centroids)."""
    cw, co = world.mean(axis=0), observed.mean(axis=0)
    a, b = observed - co, world - cw
    theta = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    c, s = np.cos(theta), np.sin(theta)
    return np.array([cw[0] - (c * co[0] - s * co[1]), cw[1] - (s * co[0] + c * co[1]), theta])


def dead_reckoning(
    f: Factors, increments, odometry_present: np.ndarray, nodes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Start poses (K, N, 3) and object positions (K, 3) at the ``nodes`` (K,) s.

    ``increments`` is ``(robot index, node, composed increment)`` of every composed odometry
    factor; ``odometry_present`` (N, K) says which robot has odometry into which node.
    """
    N, K = odometry_present.shape
    poses = np.zeros((K, N, 3))
    poses[0] = f.pose0
    inc = np.zeros((K, N, 3))
    g_robot, g_node, D = increments
    inc[g_node, g_robot] = D
    for k in range(1, K):
        p = poses[k - 1]
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        poses[k, :, 0] = p[:, 0] + c * inc[k, :, 0] - s * inc[k, :, 1]
        poses[k, :, 1] = p[:, 1] + s * inc[k, :, 0] + c * inc[k, :, 1]
        poses[k, :, 2] = wrap_angle(p[:, 2] + inc[k, :, 2])
    for n in range(N):
        reanchor_after_gaps(poses[:, n], n, f, odometry_present[n], nodes)
    objects = np.full((K, 3), np.nan)
    objects[0] = f.object0
    on, ok, oz = f.object_observer, f.object_node, f.object_z
    first = np.unique(ok[::-1], return_index=True)[1]  # reversed: keep the first row per node
    rows = len(ok) - 1 - first
    for k, n, z in zip(ok[rows], on[rows], oz[rows], strict=True):
        x, y, th = poses[k, n]
        c, s = np.cos(th), np.sin(th)
        objects[k] = (x + c * z[0] - s * z[1], y + s * z[0] + c * z[1], z[2])
    for k in range(1, K):  # unseen nodes keep the last value
        if np.isnan(objects[k, 0]):
            objects[k] = objects[k - 1]
    return poses, objects


def reanchor_after_gaps(
    track: np.ndarray, robot_index: int, f: Factors, odometry_present: np.ndarray, nodes: np.ndarray
) -> None:
    """Re-anchor one robot's dead-reckoned ``track`` (K, 3) after each odometry gap, in place.

    ``odometry_present`` (K,) is that robot's row of :func:`dead_reckoning`'s mask.
    """
    K = len(nodes)
    missing = ~odometry_present
    mine = f.lm_observer == robot_index
    k = 1
    while k < K:
        if not missing[k]:
            k += 1
            continue
        gap_start = k - 1  # the last pose before the gap
        while k < K and missing[k]:
            k += 1
        anchor = next((j for j in range(k - 1, K) if np.count_nonzero(mine & (f.lm_node == j)) >= 2), None)
        if anchor is None:
            return
        rows = mine & (f.lm_node == anchor)
        fit = pose_from_landmarks(f.lm_xy[rows], f.lm_z[rows])
        # The rigid motion taking the dead-reckoned anchor pose onto the fit, applied to every
        # pose dead-reckoned after the gap (their relative motion is right).
        dth = wrap_angle(fit[2] - track[anchor, 2])
        c, s = np.cos(dth), np.sin(dth)
        rel = track[k - 1 :, :2] - track[anchor, :2]
        track[k - 1 :, 0] = fit[0] + c * rel[:, 0] - s * rel[:, 1]
        track[k - 1 :, 1] = fit[1] + s * rel[:, 0] + c * rel[:, 1]
        track[k - 1 :, 2] = wrap_angle(track[k - 1 :, 2] + dth)
        # Across the gap, move linearly from the last pose before it to the first after it.
        a, b = track[gap_start], track[k - 1]
        w = (nodes[gap_start + 1 : k - 1] - nodes[gap_start]) / (nodes[k - 1] - nodes[gap_start])
        track[gap_start + 1 : k - 1, :2] = a[:2] + w[:, None] * (b[:2] - a[:2])
        track[gap_start + 1 : k - 1, 2] = wrap_angle(a[2] + w * wrap_angle(b[2] - a[2]))
        k = anchor + 1
