"""numba versions of :mod:`occtrack.pfuclt.kernels`' loops (imported only through it)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def greedy_swap(ll: np.ndarray) -> np.ndarray:
    """:func:`occtrack.pfuclt.rearrange.greedy_swap`, compiled: the same permutation, ties included."""
    M = ll.shape[0]
    perm = np.arange(M)
    for m in range(M):
        best, j = ll[m, perm[m]], m
        for k in range(m + 1, M):
            v = ll[m, perm[k]]
            if v > best:  # strict: ties go to the lowest position, as argmax does
                best, j = v, k
        perm[m], perm[j] = perm[j], perm[m]
    return perm


@numba.njit(cache=True)
def _wrap(a: float) -> float:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@numba.njit(cache=True)
def odometry_step(poses, rot1, trans, rot2, s1, st, s2, e):
    """:func:`occtrack.pfuclt.motion.sample_odometry` after the noise draw: poses (M, K, 3) moved by
    (rot1 + s1 e0, trans + st e1, rot2 + s2 e2) with the normals ``e`` (3, M, K)."""
    M, K = poses.shape[0], poses.shape[1]
    out = np.empty_like(poses)
    for m in range(M):
        for k in range(K):
            heading = poses[m, k, 2] + (rot1[k] + s1[k] * e[0, m, k])
            tr = trans[k] + st[k] * e[1, m, k]
            out[m, k, 0] = poses[m, k, 0] + tr * np.cos(heading)
            out[m, k, 1] = poses[m, k, 1] + tr * np.sin(heading)
            out[m, k, 2] = _wrap(heading + (rot2[k] + s2[k] * e[2, m, k]))
    return out


@numba.njit(cache=True)
def landmark_terms(robots, observer, lm_xy, z, cov, cut, robust, N):
    """:func:`occtrack.pfuclt.likelihood.landmark_terms` in one pass: d2 (M, K), logw (M, N) and the
    mean (K, 2) and covariance (K, 2, 2) over the sub-particles of the predicted observations.
    The heading's cosine and sine are taken once per sub-particle."""
    M, K = robots.shape[0], observer.shape[0]
    cs = np.empty((M, N, 2))
    for m in range(M):
        for n in range(N):
            cs[m, n, 0], cs[m, n, 1] = np.cos(robots[m, n, 2]), np.sin(robots[m, n, 2])
    d2 = np.empty((M, K))
    logw = np.zeros((M, N))
    sums = np.zeros((K, 5))  # hx, hy, hx^2, hx hy, hy^2
    for m in range(M):
        for k in range(K):
            n = observer[k]
            c, s = cs[m, n, 0], cs[m, n, 1]
            rx, ry = lm_xy[k, 0] - robots[m, n, 0], lm_xy[k, 1] - robots[m, n, 1]
            hx, hy = c * rx + s * ry, c * ry - s * rx
            sums[k, 0] += hx
            sums[k, 1] += hy
            sums[k, 2] += hx * hx
            sums[k, 3] += hx * hy
            sums[k, 4] += hy * hy
            ex, ey = z[k, 0] - hx, z[k, 1] - hy
            vx, vy, cxy = cov[k, 0], cov[k, 1], cov[k, 2]
            q = (vy * ex * ex - 2.0 * cxy * ex * ey + vx * ey * ey) / (vx * vy - cxy * cxy)
            d2[m, k] = q
            a = -0.5 * q
            if robust:  # logaddexp(a, -cut)
                b = -cut[k]
                hi, lo = (a, b) if a > b else (b, a)
                a = hi + np.log1p(np.exp(lo - hi))
            logw[m, n] += a
    mean = np.empty((K, 2))
    spread = np.empty((K, 2, 2))
    for k in range(K):
        mx, my = sums[k, 0] / M, sums[k, 1] / M
        mean[k, 0], mean[k, 1] = mx, my
        spread[k, 0, 0] = sums[k, 2] / M - mx * mx
        spread[k, 0, 1] = spread[k, 1, 0] = sums[k, 3] / M - mx * my
        spread[k, 1, 1] = sums[k, 4] / M - my * my
    return d2, logw, mean, spread
