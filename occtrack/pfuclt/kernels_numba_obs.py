"""numba versions of the observation steps' array code (imported only through :mod:`occtrack.pfuclt.kernels`).

Each kernel is one call for what the numpy version does in tens of small array operations;
``tests/test_pfuclt_kernels_fused.py`` checks each against its numpy version. The object kernels
take ``trig`` (M, N, 2), the cosine and sine of every robot sub-particle's heading
(:func:`heading_trig`), computed once per iteration and shared: the headings do not change
between the sort of lines 16-18 and the estimate.
"""

from __future__ import annotations

import numba
import numpy as np

LOG_2PI = np.log(2.0 * np.pi)


@numba.njit(cache=True)
def _logaddexp(a: float, b: float) -> float:
    """``log(exp(a) + exp(b))`` as numpy's ``logaddexp``."""
    hi, lo = (a, b) if a > b else (b, a)
    e = np.exp(lo - hi)
    # log1p(e) rounds to e below 2^-54: skip the call (most far sub-particles)
    return hi + (e if e < 5.5e-17 else np.log1p(e))


@numba.njit(cache=True)
def heading_trig(robots):
    """(M, N, 2): cosine and sine of the headings of robot sub-particles (M, N, 3)."""
    M, N = robots.shape[0], robots.shape[1]
    out = np.empty((M, N, 2))
    for m in range(M):
        for n in range(N):
            out[m, n, 0], out[m, n, 1] = np.cos(robots[m, n, 2]), np.sin(robots[m, n, 2])
    return out


@numba.njit(cache=True)
def landmark_checks(d2, logw, mean, spread, observer, z, cov, log_odds, threshold):
    """What line 13's terms tell about the observations, as in :func:`occtrack.pfuclt.robust.landmark_checks_numpy`:
    the NIS (K,), the observations that are outliers by their moments (K,) and the suspect
    robots (N,) of :func:`occtrack.pfuclt.relocalise.suspect_robots`."""
    M, N = logw.shape
    K = observer.shape[0]
    best = np.empty(N, dtype=np.int64)
    for n in range(N):
        b, j = logw[0, n], 0
        for m in range(1, M):
            if logw[m, n] > b:  # strict: the first maximum, as argmax
                b, j = logw[m, n], m
        best[n] = j
    counts, far_counts = np.zeros(N), np.zeros(N)
    nis, far = np.empty(K), np.empty(K, dtype=np.bool_)
    for k in range(K):
        n = observer[k]
        counts[n] += 1.0
        if d2[best[n], k] > threshold:
            far_counts[n] += 1.0
        a = spread[k, 0, 0] + cov[k, 0]
        c = spread[k, 1, 1] + cov[k, 1]
        b = spread[k, 0, 1] + cov[k, 2]
        x, y = z[k, 0] - mean[k, 0], z[k, 1] - mean[k, 1]
        det = a * c - b * b
        q = (c * x * x - 2.0 * b * x * y + a * y * y) / det
        nis[k] = q
        far[k] = 0.5 * q + 0.5 * (2.0 * LOG_2PI + np.log(det)) > log_odds
    suspect = np.empty(N, dtype=np.bool_)
    for n in range(N):
        suspect[n] = counts[n] > 0 and far_counts[n] >= 0.5 * counts[n]
    return nis, far, suspect


@numba.njit(cache=True)
def object_gate(robots, trig, position, observer, z, var, log_odds):
    """:func:`occtrack.pfuclt.robust.object_gate_numpy`: (outliers by their moments (J,), NIS (J,))
    of J object observations, from the innovations of :func:`occtrack.pfuclt.robust.object_innovations`."""
    M, J = robots.shape[0], observer.shape[0]
    om = np.zeros(3)
    for m in range(M):
        for i in range(3):
            om[i] += position[m, i]
    om /= M
    oc = np.zeros((3, 3))
    for m in range(M):
        for i in range(3):
            di = position[m, i] - om[i]
            for k in range(3):
                oc[i, k] += di * (position[m, k] - om[k])
    oc /= M
    far, nis = np.empty(J, dtype=np.bool_), np.empty(J)
    q = np.empty((M, 2))
    for j in range(J):
        n = observer[j]
        zx, zy = z[j, 0], z[j, 1]
        qm0 = qm1 = sc = cc = 0.0
        for m in range(M):
            c, s = trig[m, n, 0], trig[m, n, 1]
            q[m, 0] = robots[m, n, 0] + c * zx - s * zy
            q[m, 1] = robots[m, n, 1] + s * zx + c * zy
            qm0 += q[m, 0]
            qm1 += q[m, 1]
            sc += s
            cc += c
        qm0, qm1 = qm0 / M, qm1 / M
        q00 = q01 = q11 = 0.0
        for m in range(M):
            a, b = q[m, 0] - qm0, q[m, 1] - qm1
            q00 += a * a
            q01 += a * b
            q11 += b * b
        heading = np.arctan2(sc / M, cc / M)
        ch, sh = np.cos(heading), np.sin(heading)
        S = oc.copy()
        S[0, 0] += q00 / M + ch * ch * var[j, 0] + sh * sh * var[j, 1]
        S[1, 1] += q11 / M + sh * sh * var[j, 0] + ch * ch * var[j, 1]
        cross = q01 / M + ch * sh * (var[j, 0] - var[j, 1])
        S[0, 1] += cross
        S[1, 0] += cross
        S[2, 2] += var[j, 2]
        nu = np.array([qm0 - om[0], qm1 - om[1], z[j, 2] - om[2]])
        # Cholesky S = L L^T: NIS = |L^-1 nu|^2, log det S = 2 sum log L_ii.
        l00 = np.sqrt(S[0, 0])
        l10, l20 = S[1, 0] / l00, S[2, 0] / l00
        l11 = np.sqrt(S[1, 1] - l10 * l10)
        l21 = (S[2, 1] - l20 * l10) / l11
        l22 = np.sqrt(S[2, 2] - l20 * l20 - l21 * l21)
        y0 = nu[0] / l00
        y1 = (nu[1] - l10 * y0) / l11
        y2 = (nu[2] - l20 * y0 - l21 * y1) / l22
        d2 = y0 * y0 + y1 * y1 + y2 * y2
        nis[j] = d2
        logdet = 2.0 * (np.log(l00) + np.log(l11) + np.log(l22))
        far[j] = 0.5 * d2 + 0.5 * (3.0 * LOG_2PI + logdet) > log_odds
    return far, nis


@numba.njit(cache=True)
def object_swap(robots, trig, position, observer, z, var):
    """Lines 19-21 with Eq. 10's product: :func:`occtrack.pfuclt.rearrange.object_swap_numpy`'s
    permutation. The matrix of :func:`occtrack.pfuclt.likelihood.object_loglik_matrix` is
    ``G F^T``; it is never stored: row m is formed when the swap reaches it."""
    M, J = robots.shape[0], observer.shape[0]
    centre = np.zeros(3)
    for m in range(M):
        for i in range(3):
            centre[i] += position[m, i]
    centre /= M
    G = np.zeros((M, 8))
    for j in range(J):
        n = observer[j]
        zx, zy, zz = z[j, 0], z[j, 1], z[j, 2]
        ivx, ivy, ivz = 1.0 / var[j, 0], 1.0 / var[j, 1], 1.0 / var[j, 2]
        dz = zz - centre[2]
        for m in range(M):
            c, s = trig[m, n, 0], trig[m, n, 1]
            qx = robots[m, n, 0] + c * zx - s * zy - centre[0]
            qy = robots[m, n, 1] + s * zx + c * zy - centre[1]
            a11 = c * c * ivx + s * s * ivy
            a22 = s * s * ivx + c * c * ivy
            a12 = c * s * (ivx - ivy)
            aqx = a11 * qx + a12 * qy
            aqy = a12 * qx + a22 * qy
            G[m, 0] += qx * aqx + qy * aqy + dz * dz * ivz
            G[m, 1] -= 2.0 * aqx
            G[m, 2] -= 2.0 * aqy
            G[m, 3] += a11
            G[m, 4] += 2.0 * a12
            G[m, 5] += a22
            G[m, 6] -= 2.0 * dz * ivz
            G[m, 7] += ivz
    G *= -0.5
    W = np.empty((8, M))  # F^T
    for m in range(M):
        ox, oy, oz = position[m, 0] - centre[0], position[m, 1] - centre[1], position[m, 2] - centre[2]
        W[0, m], W[1, m], W[2, m], W[3, m] = 1.0, ox, oy, ox * ox
        W[4, m], W[5, m], W[6, m], W[7, m] = ox * oy, oy * oy, oz, oz * oz
    perm = np.arange(M)
    acc = np.empty(M)
    w0, w1, w2, w3, w4, w5, w6, w7 = W[0], W[1], W[2], W[3], W[4], W[5], W[6], W[7]
    for m in range(M):
        # Row m of G F^T over every column: one contiguous loop that vectorises.
        g0, g1, g2, g3, g4, g5, g6, g7 = G[m, 0], G[m, 1], G[m, 2], G[m, 3], G[m, 4], G[m, 5], G[m, 6], G[m, 7]
        for k in range(M):
            acc[k] = (
                g0 * w0[k] + g1 * w1[k] + g2 * w2[k] + g3 * w3[k] + g4 * w4[k] + g5 * w5[k] + g6 * w6[k] + g7 * w7[k]
            )
        best, j = acc[perm[m]], m
        for k in range(m + 1, M):
            v = acc[perm[k]]
            better = v > best  # strict: ties go to the lowest position, as argmax does
            j = k if better else j  # selects, not branches: a third faster here
            best = v if better else best
        perm[m], perm[j] = perm[j], perm[m]
    return perm


@numba.njit(cache=True)
def object_pairs(robots, trig, position, observer, z, var, cut, robust):
    """Line 22 with Eq. 10's product, :func:`occtrack.pfuclt.likelihood.object_loglik_pairs`: (M,)."""
    M, J = robots.shape[0], observer.shape[0]
    out = np.zeros(M)
    for m in range(M):
        total = 0.0
        for j in range(J):
            n = observer[j]
            c, s = trig[m, n, 0], trig[m, n, 1]
            rx, ry = position[m, 0] - robots[m, n, 0], position[m, 1] - robots[m, n, 1]
            ex = z[j, 0] - (c * rx + s * ry)
            ey = z[j, 1] - (c * ry - s * rx)
            ez = z[j, 2] - position[m, 2]
            a = -0.5 * (ex * ex / var[j, 0] + ey * ey / var[j, 1] + ez * ez / var[j, 2])
            total += _logaddexp(a, -cut[j]) if robust else a
        out[m] = total
    return out


@numba.njit(cache=True)
def landmark_inputs(lm_ids, lm_map, landmark_id, observer, cov, scale, log_odds):
    """:func:`occtrack.pfuclt.observation_inputs.landmark_inputs_numpy`: map positions (K, 2), scaled
    covariances (K, 3), the mixture's cuts (K,), and whether every id is in the (sorted) map."""
    K, L = landmark_id.shape[0], lm_ids.shape[0]
    xy, c, cut = np.empty((K, 2)), np.empty((K, 3)), np.empty(K)
    found = True
    for k in range(K):
        i = np.searchsorted(lm_ids, landmark_id[k]) if L else 0
        if i >= L or lm_ids[i] != landmark_id[k]:
            found = False
            i = 0
        if L:
            xy[k, 0], xy[k, 1] = lm_map[i, 0], lm_map[i, 1]
        f = scale[observer[k]]
        c[k, 0], c[k, 1], c[k, 2] = cov[k, 0] * f, cov[k, 1] * f, cov[k, 2] * f
        det = c[k, 0] * c[k, 1] - c[k, 2] * c[k, 2]
        cut[k] = log_odds - LOG_2PI - 0.5 * np.log(det)
    return xy, c, cut, found


@numba.njit(cache=True)
def object_inputs(observer, var, scale, log_odds):
    """:func:`occtrack.pfuclt.observation_inputs.object_inputs_numpy`: scaled variances (J, 3) and cuts (J,)."""
    J = observer.shape[0]
    v, cut = np.empty((J, 3)), np.empty(J)
    for j in range(J):
        f = scale[observer[j]]
        v[j, 0], v[j, 1], v[j, 2] = var[j, 0] * f, var[j, 1] * f, var[j, 2] * f
        cut[j] = log_odds - 1.5 * LOG_2PI - 0.5 * np.log(v[j, 0] * v[j, 1] * v[j, 2])
    return v, cut


@numba.njit(cache=True)
def noise_update(log_scale, observer, nis, rate, log_max, median):
    """:meth:`occtrack.pfuclt.noise_scale.NoiseScale.update`: the new log factors (N,) and factors (N,)."""
    N = log_scale.shape[0]
    total = np.zeros(N)
    for k in range(observer.shape[0]):
        total[observer[k]] += rate if nis[k] > median else -rate
    new = np.empty(N)
    for n in range(N):
        new[n] = min(max(log_scale[n] + total[n], 0.0), log_max)
    return new, np.exp(new)
