"""Array operations shared by the numeric (numpy) and symbolic (CasADi) forms of one model.

The EKF and the visibility geometry are written once against these operations, so the
planner optimises exactly the belief dynamics that the simulator's estimator runs
(a test evaluates both forms on the same inputs). Pick the namespace with :func:`ops_for`.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class NumpyOps:
    """numpy: floats and arrays, broadcasting elementwise."""

    symbolic = False
    sqrt = staticmethod(np.sqrt)
    exp = staticmethod(np.exp)
    tanh = staticmethod(np.tanh)
    abs = staticmethod(np.abs)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    where = staticmethod(np.where)

    @staticmethod
    def solve(a: Any, b: Any) -> Any:
        return np.linalg.solve(a, b)

    @staticmethod
    def mm(a: Any, b: Any) -> Any:
        return a @ b

    @staticmethod
    def constant(matrix: np.ndarray) -> Any:
        return matrix

    @staticmethod
    def eye(n: int) -> Any:
        return np.eye(n)


class CasadiOps:
    """CasADi SX/MX/DM expressions, elementwise on scalars."""

    symbolic = True

    def __init__(self) -> None:
        import casadi

        self._ca = casadi
        self.sqrt = casadi.sqrt
        self.exp = casadi.exp
        self.tanh = casadi.tanh
        self.abs = casadi.fabs
        self.minimum = casadi.fmin
        self.maximum = casadi.fmax

    def where(self, condition: Any, if_true: Any, if_false: Any) -> Any:
        return self._ca.if_else(condition, if_true, if_false)

    def solve(self, a: Any, b: Any) -> Any:
        if a.shape == (3, 3):  # the innovation covariance: a closed-form inverse keeps SX small
            return self._ca.mtimes(self._ca.inv(a), b)
        return self._ca.solve(a, b)

    def mm(self, a: Any, b: Any) -> Any:
        return self._ca.mtimes(a, b)

    def constant(self, matrix: np.ndarray) -> Any:
        # Structural zeros keep products with the sparse H, A and B matrices cheap.
        return self._ca.sparsify(self._ca.DM(matrix))

    def eye(self, n: int) -> Any:
        return self._ca.DM.eye(n)


NUMPY = NumpyOps()
_CASADI: CasadiOps | None = None


def casadi_ops() -> CasadiOps:
    global _CASADI
    if _CASADI is None:
        _CASADI = CasadiOps()
    return _CASADI


def is_symbolic(value: Any) -> bool:
    return type(value).__module__.startswith("casadi")


def ops_for(*values: Any) -> NumpyOps | CasadiOps:
    """CasADi operations if any value is a CasADi object, numpy ones otherwise."""
    if any(is_symbolic(v) for v in values):
        return casadi_ops()
    return NUMPY
