"""Sub-particle rearrangement of Algorithm 1: sorting (lines 16-18) and greedy swapping (19-24).

Neither step creates or destroys a sub-particle: sorting permutes each robot's column of
sub-particles, swapping permutes the object sub-particles (paper Section III-B and the
appendix's proposition that pairing descending sequences maximises the sum of products).
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.kernels import compiled


def sort_descending(robots: np.ndarray, logw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lines 16-18: sort each robot's sub-particles by descending weight, independently per robot.

    ``robots`` (M, N, 3), ``logw`` (M, N). Returns the sorted arrays and the (M, N) order used.
    The sort is stable, so a robot with equal (neutral) weights keeps its order.
    """
    order = np.argsort(-logw, axis=0, kind="stable")
    columns = np.arange(logw.shape[1])  # fancy indexing: half the cost of take_along_axis here
    return robots[order, columns], logw[order, columns], order


def greedy_swap(ll: np.ndarray) -> np.ndarray:
    """Lines 19-21: for m = 1..M swap into m the object sub-particle of [m, M] maximising line 20.

    ``ll[m, j]`` is the log of the product over observing robots of the object likelihoods when
    row m's robot sub-particles are paired with object sub-particle j (as it was before any
    swap). Returns ``perm`` with ``perm[m]`` the object sub-particle placed at row m. Ties go
    to the lowest position, as a loop with a strict ``>`` would. Compiled with numba when it is
    installed (:mod:`occtrack.pfuclt.kernels`), else :func:`greedy_swap_numpy`.
    """
    kernels = compiled()
    if kernels is not None:
        return kernels.greedy_swap(np.ascontiguousarray(ll, dtype=np.float64))
    return greedy_swap_numpy(ll)


def greedy_swap_numpy(ll: np.ndarray) -> np.ndarray:
    """:func:`greedy_swap` in numpy: one ``argmax`` per row."""
    M = ll.shape[0]
    perm = np.arange(M)
    for m in range(M):
        # perm[m:] are the object sub-particles still at positions m..M-1.
        j = m + int(ll[m].take(perm[m:]).argmax())
        perm[m], perm[j] = perm[j], perm[m]
    return perm
