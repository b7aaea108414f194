"""Sub-particle rearrangement of Algorithm 1: sorting (lines 16-18) and greedy swapping (19-24).

Neither step creates or destroys a sub-particle: sorting permutes each robot's column of
sub-particles, swapping permutes the object sub-particles (paper Section III-B and the
appendix's proposition that pairing descending sequences maximises the sum of products).
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.choices import ObjectLikelihood
from occtrack.pfuclt.kernels import compiled, object_kernel_arguments
from occtrack.pfuclt.likelihood import object_loglik_matrix


def sort_descending(robots: np.ndarray, logw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lines 16-18: sort each robot's sub-particles by descending weight, independently per robot.

    ``robots`` (M, N, 3), ``logw`` (M, N). Returns the sorted arrays and the (M, N) order used.
    The sort is stable, so a robot with equal (neutral) weights keeps its order. Compiled with
    numba when it is installed (:mod:`occtrack.pfuclt.kernels`), else :func:`sort_descending_numpy`.
    """
    kernels = compiled()
    if kernels is None:
        return sort_descending_numpy(robots, logw)
    return kernels.sort_descending(
        np.ascontiguousarray(robots, dtype=np.float64), np.ascontiguousarray(logw, dtype=np.float64)
    )


def sort_descending_numpy(robots: np.ndarray, logw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`sort_descending` in numpy."""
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


def object_swap(
    robots: np.ndarray,
    object_particles: np.ndarray,
    observer: np.ndarray,
    z: np.ndarray,
    var: np.ndarray,
    combine: ObjectLikelihood = ObjectLikelihood.PRODUCT,
    trig: np.ndarray | None = None,
) -> np.ndarray:
    """Lines 19-21 for J object observations: :func:`greedy_swap` on the matrix of
    :func:`~occtrack.pfuclt.likelihood.object_loglik_matrix` (arguments as there). With numba and
    Eq. 10's product this is one compiled pass that forms only the part of the matrix the swap
    reads (:mod:`occtrack.pfuclt.kernels`; ``trig`` as in
    :func:`~occtrack.pfuclt.likelihood.landmark_terms`), else :func:`object_swap_numpy`."""
    kernels = compiled()
    if kernels is None or combine != ObjectLikelihood.PRODUCT:
        return greedy_swap(object_loglik_matrix(robots, object_particles, observer, z, var, combine))
    return kernels.object_swap(*object_kernel_arguments(kernels, robots, trig, object_particles, observer, z, var))


def object_swap_numpy(robots, object_particles, observer, z, var, combine=ObjectLikelihood.PRODUCT) -> np.ndarray:
    """:func:`object_swap` in numpy."""
    return greedy_swap_numpy(object_loglik_matrix(robots, object_particles, observer, z, var, combine))
