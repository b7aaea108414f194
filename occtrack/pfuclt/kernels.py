"""Compiled loops of the filter's hot path (numba, ``cache=True``), with the numpy fallback.

Only the greedy swap of Algorithm 1 lines 19-21 is a Python loop in numpy (M iterations of an
``argmax`` over a shrinking row, a third of an iteration's time at N = 4, M = 250). Compiled, it
is about a hundred times faster. numba is imported on the first call, so importing the filter
stays cheap, and its compiled code is cached on disk (``__pycache__``), so later processes
load it instead of compiling again. Without numba (or with ``OCCTRACK_NO_NUMBA=1``) the numpy
version in :mod:`occtrack.pfuclt.rearrange` runs; ``tests/test_pfuclt_kernels.py`` checks that
the two give the same permutation.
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
