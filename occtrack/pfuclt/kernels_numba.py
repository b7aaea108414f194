"""numba versions of :mod:`occtrack.pfuclt.kernels`' loops (imported only through it).

The motion, sorting, estimate and resampling kernels are here, the observation kernels in
:mod:`occtrack.pfuclt.kernels_numba_obs` (re-exported, so one module holds every kernel)."""

from __future__ import annotations

import numba
import numpy as np

from occtrack.pfuclt.kernels_numba_obs import (
    _logaddexp,
    heading_trig,
    landmark_checks,
    landmark_inputs,
    noise_update,
    object_gate,
    object_inputs,
    object_pairs,
    object_swap,
)

__all__ = [
    "heading_trig",
    "landmark_checks",
    "landmark_inputs",
    "noise_update",
    "object_gate",
    "object_inputs",
    "object_pairs",
    "object_swap",
]


@numba.njit(cache=True)
def greedy_swap(ll: np.ndarray) -> np.ndarray:
    """:func:`occtrack.pfuclt.rearrange.greedy_swap`, compiled: the same permutation, ties included."""
    M = ll.shape[0]
    perm = np.arange(M)
    for m in range(M):
        row = ll[m]
        best, j = row[perm[m]], m
        for k in range(m + 1, M):
            v = row[perm[k]]
            better = v > best  # strict: ties go to the lowest position, as argmax does
            j = k if better else j  # selects, not branches: a third faster here
            best = v if better else best
        perm[m], perm[j] = perm[j], perm[m]
    return perm


TWO_PI = 2.0 * np.pi


@numba.njit(cache=True)
def _wrap(a: float) -> float:
    """:func:`occtrack.pfuclt.motion.wrap_angle`, bit for bit: fmod returns an argument already in
    [0, 2 pi) unchanged, so only the others pay for it."""
    x = a + np.pi
    if 0.0 <= x < TWO_PI:
        return x - np.pi
    return x % TWO_PI - np.pi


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
def landmark_terms(robots, cs, observer, lm_xy, z, cov, cut, robust, N):
    """:func:`occtrack.pfuclt.likelihood.landmark_terms` in one pass: d2 (M, K), logw (M, N) and the
    mean (K, 2) and covariance (K, 2, 2) over the sub-particles of the predicted observations.
    ``cs`` (M, N, 2) are the headings' cosine and sine (:func:`heading_trig`)."""
    M, K = robots.shape[0], observer.shape[0]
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
            if robust:
                a = _logaddexp(a, -cut[k])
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


@numba.njit(cache=True)
def predict_robots(robots, idx, d, alphas, linear_std, min_trans, e):
    """:func:`occtrack.pfuclt.motion.predict_robots_numpy` in one pass, in place: robot column
    ``idx[k]`` of ``robots`` (M, N, 3) moved by the increment ``d[k]`` with alphas ``alphas[k]``
    and the normals ``e`` (3, M, K); the decomposition and the standard deviations of
    :mod:`occtrack.pfuclt.motion` per robot."""
    M = robots.shape[0]
    for k in range(idx.shape[0]):
        dx, dy = d[k, 0], d[k, 1]
        sign = -1.0 if dx < 0.0 else 1.0
        length = np.hypot(dx, dy)
        rot1 = np.arctan2(sign * dy, sign * dx) if length >= min_trans else 0.0
        rot2 = _wrap(d[k, 2] - rot1)
        trans = sign * length
        a1, a2, a3, a4 = alphas[k, 0], alphas[k, 1], alphas[k, 2], alphas[k, 3]
        if linear_std:
            s1 = a1 * abs(rot1) + a2 * length
            st = a3 * length + a4 * abs(rot1 + rot2)
            s2 = a1 * abs(rot2) + a2 * length
        else:
            s1 = np.sqrt(a1 * (rot1 * rot1) + a2 * (length * length))
            st = np.sqrt(a3 * (length * length) + a4 * (rot1 * rot1 + rot2 * rot2))
            s2 = np.sqrt(a1 * (rot2 * rot2) + a2 * (length * length))
        n = idx[k]
        for m in range(M):
            heading = robots[m, n, 2] + (rot1 + s1 * e[0, m, k])
            tr = trans + st * e[1, m, k]
            robots[m, n, 0] += tr * np.cos(heading)
            robots[m, n, 1] += tr * np.sin(heading)
            robots[m, n, 2] = _wrap(heading + (rot2 + s2 * e[2, m, k]))


@numba.njit(cache=True)
def predict_constant_velocity(position, velocity, a, dt, horizontal, vertical, lo, hi):
    """:func:`occtrack.pfuclt.object_motion.predict_constant_velocity` after the draw ``a`` (M, 3)
    of standard normals: new positions and velocities, mirrored into the box [lo, hi]."""
    M = position.shape[0]
    p, v = np.empty_like(position), np.empty_like(velocity)
    half = 0.5 * dt * dt
    for m in range(M):
        for i in range(3):
            acc = a[m, i] * (horizontal if i < 2 else vertical)
            x = position[m, i] + velocity[m, i] * dt + half * acc
            u = velocity[m, i] + acc * dt
            if x < lo[i]:
                x, u = 2.0 * lo[i] - x, -u
            elif x > hi[i]:
                x, u = 2.0 * hi[i] - x, -u
            p[m, i] = min(max(x, lo[i]), hi[i])
            v[m, i] = u
    return p, v


@numba.njit(cache=True)
def estimate(robots, trig, position):
    """Mean poses (N, 3), circular for theta, and mean object position (3,) of equally weighted
    particles (the filter's estimate); ``trig`` (M, N, 2) the headings' cosine and sine."""
    M, N = robots.shape[0], robots.shape[1]
    est = np.zeros((N, 3))
    sc = np.zeros((N, 2))
    obj = np.zeros(3)
    for m in range(M):
        for n in range(N):
            est[n, 0] += robots[m, n, 0]
            est[n, 1] += robots[m, n, 1]
            sc[n, 0] += trig[m, n, 1]
            sc[n, 1] += trig[m, n, 0]
        for i in range(3):
            obj[i] += position[m, i]
    for n in range(N):
        est[n, 0] /= M
        est[n, 1] /= M
        est[n, 2] = np.arctan2(sc[n, 0], sc[n, 1])
    return est, obj / M


@numba.njit(cache=True)
def sort_descending(robots, logw):
    """:func:`occtrack.pfuclt.rearrange.sort_descending`: each robot's column by descending
    weight, stable (a merge sort), into new arrays; also the (M, N) order."""
    M, N = logw.shape
    out, out_w = np.empty_like(robots), np.empty_like(logw)
    order = np.empty((M, N), dtype=np.int64)
    for n in range(N):
        o = np.argsort(-logw[:, n], kind="mergesort")
        for m in range(M):
            j = o[m]
            order[m, n] = j
            out_w[m, n] = logw[j, n]
            out[m, n, 0], out[m, n, 1], out[m, n, 2] = robots[j, n, 0], robots[j, n, 1], robots[j, n, 2]
    return out, out_w, order


@numba.njit(cache=True)
def combine_weights(logw, logw_object):
    """Lines 23-25: the normalised weights (M,) of the robots' log weights (M, N) and the object's
    (M,), the log of their mean before normalising and the effective sample size ``1 / sum w^2``."""
    M, N = logw.shape
    lw = np.empty(M)
    for m in range(M):
        s = 0.0
        for n in range(N):
            s += logw[m, n]
        lw[m] = logw_object[m] + s
    w = np.exp(lw - lw.max())
    total = w.sum()
    w /= total
    sq = 0.0
    for m in range(M):
        sq += w[m] * w[m]
    return w, lw.max() + np.log(total / M), 1.0 / sq


@numba.njit(cache=True)
def low_variance(w, u):
    """:func:`occtrack.pfuclt.resample.low_variance` after the one uniform draw ``u``."""
    M = w.shape[0]
    c = np.cumsum(w)
    c /= c[-1]
    idx = np.empty(M, dtype=np.int64)
    j = 0
    for i in range(M):  # searchsorted(c, (u + i) / M, "left"), the pointers ascending
        p = (u + i) / M
        while j < M - 1 and c[j] < p:
            j += 1
        idx[i] = j
    return idx
