"""Compiled loops of the filter's hot path (numba, ``cache=True``), with the numpy fallback.

At M = 250 a filter iteration is mostly small array operations, each costing more in numpy's
per-call overhead than in arithmetic, plus one Python loop (the greedy swap of Algorithm 1
lines 19-21). Each step of an iteration is therefore one compiled call: the robot and object
predictions after their noise draws, line 13's landmark terms and the checks made on them, the
object gate, the swap, line 22, the sort, the weights, low-variance resampling and the estimate
(:mod:`occtrack.pfuclt.kernels_numba`, :mod:`occtrack.pfuclt.kernels_numba_obs`). The random
draws stay with the caller's ``numpy.random.Generator``, in the numpy versions' order, so a
seeded run gives the same particles either way (to rounding). numba is imported on the first
call, so importing the filter stays cheap, and its compiled code is cached on disk
(``__pycache__``), so later processes load it instead of compiling again. Without numba (or with
``OCCTRACK_NO_NUMBA=1``) the numpy versions run; ``tests/test_pfuclt_kernels.py`` and
``tests/test_pfuclt_kernels_fused.py`` check that the two agree, kernel by kernel and over a run.
"""

from __future__ import annotations

import os

_compiled = None  # the kernels module, False once numba was found missing or disabled


def compiled():
    """The numba kernels module, or ``None`` if numba is unavailable or disabled."""
    global _compiled
    if _compiled is None:
        if os.environ.get("OCCTRACK_NO_NUMBA"):
            _compiled = False
        else:
            try:
                from occtrack.pfuclt import kernels_numba
            except ImportError:
                _compiled = False
            else:
                _compiled = kernels_numba
    return _compiled or None


def object_kernel_arguments(kernels, robots, trig, object_particles, observer, z, var) -> tuple:
    """The leading arguments, as contiguous arrays of the kernels' dtypes, of the compiled
    kernels over J object observations (gate, swap, line 22): robots (M, N, 3), the headings'
    cosine and sine (computed if ``trig`` is None), object particles (M, 3), observer (J,),
    z (J, 3), var (J, 3)."""
    import numpy as np

    robots = np.ascontiguousarray(robots, dtype=np.float64)
    return (
        robots,
        kernels.heading_trig(robots) if trig is None else trig,
        np.ascontiguousarray(object_particles, dtype=np.float64),
        np.ascontiguousarray(observer, dtype=np.int64),
        np.ascontiguousarray(z, dtype=np.float64),
        np.ascontiguousarray(var, dtype=np.float64),
    )
