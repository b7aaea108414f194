"""A trust-region SQP for box-constrained problems, with DAQP (or OSQP) solving the QPs.

The planning problem has only bounds on the controls (paper Sec. IV, ``-1 <= u <= 1``), so
every iterate is feasible and the merit function is the cost itself. Each iteration solves

    min_d  g^T d + 1/2 d^T B d   s.t.  max(lower - w, -r) <= d <= min(upper - w, r)

with DAQP (:class:`DaqpBoxQP`, a dual active-set method: exact, and 3-5 times faster on these
dense QPs; the default from 60 variables) or OSQP (:class:`BoxQP`, set up once, then only its
vectors and Hessian values are updated; ``SQPSettings.qp_solver``), accepts the
step when the actual decrease is at least ``improve_ratio`` of the predicted one, and grows or
shrinks the trust box ``r`` (Patil et al.'s penalty SQP, as in the authors' public
belief-space planning code; docs/planner.md gives the values). ``B`` is a damped BFGS approximation
(Powell's damping keeps it positive definite, so each QP is convex): exact Hessians of the
belief dynamics cost ``O(n_controls)`` gradients each and are indefinite.

Why not CasADi's ``sqpmethod``: this loop honours a wall-clock deadline, keeps the best
feasible iterate at every moment, carries the quasi-Newton matrix over from one MPC step to
the next, and returns per-iteration statistics. ``solvers.mpc`` can use either;
``occtrack bench planner`` compares them.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sparse

from solvers.base import PlanStatus

#: ``auto`` uses DAQP from this many variables on (10 quadrotors at horizon 2) and OSQP below,
#: so the plans of the shipped 3-quadrotor scenarios stay those of the earlier releases.
DAQP_MIN_VARIABLES = 60
#: ``auto`` uses the projected Newton method up to this many variables (20 quadrotors at horizon
#: 3): measured on recorded SQP subproblems, 2.7 times faster than warm-started DAQP at 60
#: variables and as fast at 150, where its dense solves on the free variables catch up.
NEWTON_MAX_VARIABLES = 120
#: Iterations of the projected Newton method before a QP goes to DAQP (median 5-7 on recorded
#: SQP subproblems; one in a thousand needs DAQP).
NEWTON_MAX_ITERATIONS = 30


class QPSolver(enum.StrEnum):
    """Which solver the SQP's box-constrained QPs go to."""

    #: DAQP (Arnström et al.'s dual active-set method, exact): 3-5 times faster than OSQP on this
    #: planner's QPs of 60-150 variables (docs/planner.md, "Large teams").
    DAQP = "daqp"
    #: OSQP (ADMM) followed by an exact polish on its active set.
    OSQP = "osqp"
    #: Bertsekas's projected Newton method compiled with numba (:mod:`solvers.box_qp_numba`),
    #: exact at its KKT point; DAQP where it does not reach one within its iterations.
    NEWTON = "newton"
    #: OSQP below :data:`DAQP_MIN_VARIABLES` variables, projected Newton up to
    #: :data:`NEWTON_MAX_VARIABLES`, DAQP above.
    AUTO = "auto"


@dataclass(frozen=True)
class SQPSettings:
    """Settings of :func:`solve_box_sqp` (controls in m/s)."""

    max_iterations: int = 40
    #: Stop when the projected gradient's infinity norm is below ``tolerance * (1 + |f|)``.
    tolerance: float = 1e-7
    #: Stop when an accepted step decreased the cost by less than this fraction of ``|f|``: the
    #: cost is only piecewise smooth (the active pieces of the signed distances change), and
    #: past this point BFGS creeps along kinks for little gain (measured: 1e-5 reaches 0.1 %
    #: of the 40-iteration cost in a third of the time).
    cost_tolerance: float = 1e-5
    trust_radius: float = 1.0
    trust_shrink: float = 0.3
    trust_expand: float = 1.5
    min_trust_radius: float = 1e-3
    improve_ratio: float = 0.1
    #: Rescale the initial identity Hessian by y^T y / s^T y after the first step (Nocedal &
    #: Wright 6.20); only when no initial Hessian is given.
    rescale_initial: bool = True
    qp_tolerance: float = 1e-4
    qp_max_iterations: int = 400
    qp_solver: QPSolver = QPSolver.AUTO


@dataclass
class SQPResult:
    w: np.ndarray
    cost: float
    status: PlanStatus
    iterations: int
    qp_iterations: int
    evaluations: int
    hessian: np.ndarray


#: Above this estimate of the quasi-Newton matrix's condition number the QP is solved scaled
#: (see :meth:`BoxQP.solve`).
MAX_CONDITION = 1e10


def _badly_conditioned(B: np.ndarray) -> bool:
    """Whether ``B``'s condition number exceeds :data:`MAX_CONDITION`, estimated from the squared
    ratio of its Cholesky factor's extreme pivots (a failed factorisation counts as bad)."""
    try:
        pivots = np.abs(np.diag(np.linalg.cholesky(B)))
    except np.linalg.LinAlgError:
        return True
    return float(pivots.max() / max(float(pivots.min()), 1e-300)) ** 2 > MAX_CONDITION


class BoxQP:
    """OSQP for ``min g^T d + 1/2 d^T B d`` over a box, set up once for dense ``B``."""

    def __init__(self, size: int, tolerance: float, max_iter: int = 400) -> None:
        self.size, self.tolerance = size, tolerance
        self._upper = np.triu_indices(size)
        pattern = sparse.triu(np.ones((size, size)), format="csc")
        self._order = self._csc_order(pattern)
        self.solver = osqp.OSQP()
        self.solver.setup(
            P=pattern.astype(float),
            q=np.zeros(size),
            A=sparse.identity(size, format="csc"),
            l=-np.ones(size),
            u=np.ones(size),
            verbose=False,
            eps_abs=tolerance,
            eps_rel=tolerance,
            polishing=False,  # see _polish; OSQP's own prints to stdout even when not verbose
            max_iter=max_iter,
        )

    @staticmethod
    def _csc_order(pattern) -> tuple[np.ndarray, np.ndarray]:
        rows = pattern.indices
        cols = np.repeat(np.arange(pattern.shape[1]), np.diff(pattern.indptr))
        return rows, cols

    def solve(self, B: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, int, bool]:
        rows, cols = self._order
        if _badly_conditioned(B):
            # OSQP factors [[P + sigma I, A^T], [A, -I / rho]]; a quasi-Newton matrix spanning 14
            # orders of magnitude (a lost target's trace weighted by alpha = 1e6) makes that
            # factor fail ("not quasidefinite") and OSQP would keep the old matrix. Then solve
            # the same QP scaled to unit largest curvature, with a 1e-10 ridge and the dual
            # tolerance scaled alike.
            scale = float(np.max(np.abs(np.diag(B))))
            P, q = B / scale + 1e-10 * np.eye(self.size), g / scale
            self.solver.update_settings(eps_abs=self.tolerance / scale)
        else:
            P, q, scale = B, g, 1.0
        self.solver.update(Px=P[rows, cols], q=q, l=lower, u=upper)
        result = self.solver.solve(raise_error=False)
        if scale != 1.0:
            self.solver.update_settings(eps_abs=self.tolerance)
        # An inexact step (OSQP's iteration limit) is still feasible once clipped to the box, and
        # the trust-region ratio test judges it like any other; only a non-finite one fails.
        ok = result.x is not None and bool(np.all(np.isfinite(result.x)))
        d = self._polish(B, g, np.clip(result.x, lower, upper), lower, upper) if ok else np.zeros(self.size)
        return d, int(result.info.iter), ok

    @staticmethod
    def _polish(B: np.ndarray, g: np.ndarray, d: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Exact solution on OSQP's active set: bounds it reached are fixed, the rest solves
        ``B_FF d_F = -(g_F + B_FA d_A)``; kept only if it is feasible and no worse."""
        span = np.maximum(upper - lower, 1e-12)
        active = (d - lower <= 1e-6 * span) | (upper - d <= 1e-6 * span)
        free = ~active
        if not free.any():
            return d
        polished = d.copy()
        polished[active] = np.where(
            d[active] - lower[active] <= upper[active] - d[active], lower[active], upper[active]
        )
        rhs = -(g[free] + B[np.ix_(free, active)] @ polished[active])
        try:
            polished[free] = np.linalg.solve(B[np.ix_(free, free)], rhs)
        except np.linalg.LinAlgError:
            return d
        if np.any(polished < lower - 1e-12) or np.any(polished > upper + 1e-12):
            return d

        def model(x: np.ndarray) -> float:
            return float(g @ x + 0.5 * x @ B @ x)

        return polished if model(polished) <= model(d) else d


class DaqpBoxQP:
    """DAQP for ``min g^T d + 1/2 d^T B d`` over a box (same interface as :class:`BoxQP`).

    A dual active-set method factorises ``B`` once per QP and changes the active set one bound
    at a time with rank-one updates, so it ends at the exact minimiser. Should DAQP report a
    failure (cycling, its iteration limit), the QP goes to OSQP instead."""

    def __init__(self, size: int, tolerance: float, max_iter: int = 400) -> None:
        import daqp

        self.size, self._daqp = size, daqp
        self._no_rows = np.zeros((0, size))
        self._sense = np.zeros(size, dtype=np.intc)
        self._fallback: BoxQP | None = None
        self._tolerance, self._max_iter = tolerance, max_iter

    def solve(self, B: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, int, bool]:
        # The same ridge as BoxQP's: B stays positive definite when BFGS leaves it badly conditioned.
        B = B.copy()
        B.flat[:: self.size + 1] += 1e-10 * max(float(np.max(np.abs(np.diag(B)))), 1e-12)
        # Warm start: the bounds active at the previous QP's solution (DAQP's sense bits: 1
        # active, 2 lower). Consecutive SQP subproblems share most of them: a third of the
        # iterations on recorded 10-quadrotor QPs, the same minimiser to 1e-9.
        for sense in (self._sense.copy(), np.zeros(self.size, dtype=np.intc)):  # warm, then cold
            x, _, flag, info = self._daqp.solve(B, g, self._no_rows, upper, lower, sense)
            if flag >= 1 and np.all(np.isfinite(x)):
                span = 1e-9 * (1.0 + np.abs(upper - lower))
                self._sense[:] = np.where(x >= upper - span, 1, np.where(x <= lower + span, 3, 0))
                return np.clip(x, lower, upper), int(info["iterations"]), True
        self._sense[:] = 0
        if self._fallback is None:
            self._fallback = BoxQP(self.size, self._tolerance, self._max_iter)
        return self._fallback.solve(B, g, lower, upper)


def _compiled_qp():
    """:mod:`solvers.box_qp_numba`, or None without numba or with ``OCCTRACK_NO_NUMBA`` set."""
    from solvers.covariance_adjoint import numba_module

    if numba_module() is None:
        return None
    from solvers import box_qp_numba

    return box_qp_numba


class NewtonBoxQP:
    """:func:`solvers.box_qp_numba.solve_box_qp` (same interface as :class:`BoxQP`), from
    ``d = 0``; a QP it does not solve to a KKT point within :data:`NEWTON_MAX_ITERATIONS`
    (``kkt_residual <= 1e-10 (1 + |g|_inf)``) goes to :class:`DaqpBoxQP`."""

    def __init__(self, size: int, tolerance: float, max_iter: int = 400) -> None:
        from solvers import box_qp_numba

        self.size, self._kernel = size, box_qp_numba.solve_box_qp
        self._zero = np.zeros(size)
        self._fallback = DaqpBoxQP(size, tolerance, max_iter)
        self.fallbacks = 0  # QPs sent to DAQP

    def solve(self, B: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, int, bool]:
        tolerance = 1e-10 * (1.0 + float(np.max(np.abs(g), initial=0.0)))
        d, iterations, converged = self._kernel(
            np.ascontiguousarray(B), g, lower, upper, self._zero, tolerance, NEWTON_MAX_ITERATIONS
        )
        if converged and np.all(np.isfinite(d)):
            return d, int(iterations), True
        self.fallbacks += 1
        d, more, ok = self._fallback.solve(B, g, lower, upper)
        return d, int(iterations) + more, ok


def box_qp(size: int, settings: SQPSettings):
    """The QP solver of ``settings`` for ``size`` variables."""
    kind = QPSolver(settings.qp_solver)
    if kind is QPSolver.AUTO:
        if size < DAQP_MIN_VARIABLES:
            kind = QPSolver.OSQP
        else:
            kind = QPSolver.NEWTON if size <= NEWTON_MAX_VARIABLES else QPSolver.DAQP
    if kind is QPSolver.NEWTON and _compiled_qp() is None:
        kind = QPSolver.DAQP  # numba missing or disabled
    if kind is QPSolver.NEWTON:
        return NewtonBoxQP(size, settings.qp_tolerance, settings.qp_max_iterations)
    if kind is QPSolver.DAQP:
        return DaqpBoxQP(size, settings.qp_tolerance, settings.qp_max_iterations)
    return BoxQP(size, settings.qp_tolerance, settings.qp_max_iterations)


def _projected_gradient(w: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    return float(np.max(np.abs(w - np.clip(w - g, lower, upper)), initial=0.0))


def damped_bfgs(B: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Powell-damped BFGS update; stays symmetric positive definite (compiled from 60
    variables on, where the four dense temporaries here cost more than the arithmetic)."""
    if len(s) >= DAQP_MIN_VARIABLES:
        compiled = _compiled_qp()
        if compiled is not None:
            return compiled.damped_bfgs(np.ascontiguousarray(B), s, y)
    Bs = B @ s
    sBs = float(s @ Bs)
    if sBs <= 1e-300:
        return B
    sy = float(s @ y)
    if sy < 0.2 * sBs:
        theta = 0.8 * sBs / (sBs - sy)
        y = theta * y + (1.0 - theta) * Bs
        sy = float(s @ y)
    return B + np.outer(y, y) / sy - np.outer(Bs, Bs) / sBs


def solve_box_sqp(
    cost_and_gradient,
    w0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    settings: SQPSettings,
    qp: BoxQP,
    hessian: np.ndarray | None = None,
    deadline: float | None = None,
) -> SQPResult:
    """Minimise over ``lower <= w <= upper`` from ``w0``; returns the best feasible iterate.

    ``cost_and_gradient(w) -> (f, g)`` is a numeric callable (a rejected trial point costs a
    gradient too, but accepted steps, the common case, need it anyway);
    ``deadline`` is a :func:`time.perf_counter` value after which no new iteration starts.
    Status: ``converged``, ``small_step`` (trust box collapsed or progress stalled),
    ``max_iter``, ``deadline``, ``qp_failed`` or ``non_finite`` (cost not finite at ``w0``).
    """
    w = np.clip(np.asarray(w0, float), lower, upper)
    f, g = cost_and_gradient(w)
    evaluations = 1
    size = len(w)
    B = np.eye(size) if hessian is None else hessian.copy()
    if not (np.isfinite(f) and np.all(np.isfinite(g))):
        return SQPResult(w, f, PlanStatus.NON_FINITE, 0, 0, evaluations, B)
    radius = settings.trust_radius
    qp_iterations = 0
    status = PlanStatus.MAX_ITER
    first_update = hessian is None and settings.rescale_initial
    iteration = 0
    for iteration in range(1, settings.max_iterations + 1):
        if _projected_gradient(w, g, lower, upper) <= settings.tolerance * (1.0 + abs(f)):
            status, iteration = PlanStatus.CONVERGED, iteration - 1
            break
        if deadline is not None and time.perf_counter() > deadline:
            status, iteration = PlanStatus.DEADLINE, iteration - 1
            break
        d, its, ok = qp.solve(B, g, np.maximum(lower - w, -radius), np.minimum(upper - w, radius))
        qp_iterations += its
        if not ok:
            status = PlanStatus.QP_FAILED
            break
        predicted = -(g @ d + 0.5 * d @ B @ d)
        if predicted <= 1e-14 * (1.0 + abs(f)):
            status = PlanStatus.CONVERGED
            break
        w_new = np.clip(w + d, lower, upper)
        f_new, g_new = cost_and_gradient(w_new)
        evaluations += 1
        ratio = (f - f_new) / predicted if np.isfinite(f_new) else -np.inf
        if ratio >= settings.improve_ratio:
            s, y = w_new - w, g_new - g
            if first_update and s @ y > 0:
                B = (y @ y) / (s @ y) * np.eye(size)  # Nocedal & Wright (6.20) scaling
                first_update = False
            B = damped_bfgs(B, s, y)
            decrease = f - f_new
            w, f, g = w_new, f_new, g_new
            radius = max(radius * settings.trust_expand, settings.min_trust_radius) if ratio > 0.75 else radius
            if decrease <= settings.cost_tolerance * (1.0 + abs(f)):
                status = PlanStatus.CONVERGED
                break
        else:
            radius *= settings.trust_shrink
            if radius < settings.min_trust_radius:
                status = PlanStatus.SMALL_STEP
                break
    return SQPResult(w, float(f), status, iteration, qp_iterations, evaluations, B)
