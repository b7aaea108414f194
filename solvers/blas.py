"""One BLAS thread while planning.

The planner's dense algebra is small (at most a few hundred rows) and runs on machines whose
cores other jobs share. OpenBLAS's worker threads spin while they wait for work: on the
2-core machine under load a 150 x 150 Cholesky factorisation took 177 ms with two threads and
0.11 ms with one (docs/planner.md, "Large teams"), so plans run with one thread.
"""

from __future__ import annotations

import contextlib
import functools


@functools.lru_cache(maxsize=1)
def _controller():
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency; without it, no limit
        return None
    return ThreadpoolController()


def single_blas_thread():
    """A context manager that limits BLAS to one thread (about 50 us to enter)."""
    controller = _controller()
    return controller.limit(limits=1, user_api="blas") if controller is not None else contextlib.nullcontext()
