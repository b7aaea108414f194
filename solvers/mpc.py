"""The occlusion-aware belief-space MPC planner of Hausman et al. 2016 (Sec. III-C, III-D).

Every call plans the controls of all quadrotors over the horizon by SQP on the CasADi
problem of :mod:`solvers.problem`, warm-started from the previous plan shifted by one step
(the built-in SQP's quasi-Newton matrix starts afresh from ``2 gamma I`` unless
``PlannerOptions.carry_hessian``; the CasADi backend also reuses the bound multipliers); the
caller executes the first control and plans again (MPC).

Guarantees: the returned controls are finite and inside the bounds. If the cost is not
finite at the warm start, or the solver fails, the planner returns the best feasible plan it
has (the warm start, clipped) or, failing that, zero velocity (hover), and says so in
``status`` (``fallback``). With ``deadline_ms`` > 0, no SQP iteration starts after the budget
and the best iterate so far is returned with status ``deadline``.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field

import numpy as np

from occtrack.objective import guard_margin_of
from solvers.base import Plan, PlanStats, PlanStatus
from solvers.blas import single_blas_thread
from solvers.problem import ProblemSpec, planning_problem, target_margin
from solvers.pruning import ActiveSet, Pruning, PruningSettings, active_set
from solvers.sensing_kernels import prebuild_kernels
from solvers.sqp import SQPSettings, box_qp, solve_box_sqp
from solvers.structured import StructuredProblem


class SolverBackend(enum.StrEnum):
    """Which SQP solves the planning problem."""

    #: :mod:`solvers.sqp`: trust-region SQP with OSQP subproblems and a wall-clock deadline.
    BUILTIN = "builtin"
    #: CasADi's ``sqpmethod`` with ``qpsol='osqp'`` (for comparison: no wall-clock limit).
    CASADI = "casadi"


@dataclass(frozen=True)
class PlannerOptions:
    """Options of :class:`BeliefSpacePlanner` beyond the scenario's cost and horizon."""

    #: Availability slopes solved in turn, each warm-started from the last (Patil's continuation);
    #: empty means the scenario's ``planner.availability_slope`` alone.
    continuation: tuple[float, ...] = ()
    #: s; the target counts as visible only that far inside a view, the distance it covers in
    #: this time at its estimated speed (:func:`solvers.problem.target_margin`; 0: paper's Eq. 7).
    margin_time: float = 0.0
    #: The SQP (:class:`SolverBackend`; ``deadline_ms`` only bounds the builtin one).
    backend: SolverBackend = SolverBackend.BUILTIN
    sqp: SQPSettings = field(default_factory=SQPSettings)
    #: Start each MPC step's quasi-Newton matrix from the last one, shifted (True), or afresh
    #: from the exact Hessian of the control-effort term, 2 gamma I (False).
    carry_hessian: bool = False
    #: Drop, before each plan, the measurements and occluders that cannot matter within the
    #: horizon's reach (:mod:`solvers.pruning`) and evaluate the rest in the structured form of
    #: :mod:`solvers.structured` (builtin backend only); ``off`` solves the full CasADi problem;
    #: ``auto`` prunes from :data:`solvers.pruning.AUTO_MIN_QUADS` quadrotors on.
    pruning: Pruning = Pruning.AUTO
    pruning_settings: PruningSettings = field(default_factory=PruningSettings)
    #: With pruning, run the sensing kernels compiled to C (:mod:`solvers.kernel_cache`) rather
    #: than in CasADi's interpreter.
    compiled_kernels: bool = True


class BeliefSpacePlanner:
    """Plans by minimising the expected target uncertainty (Eq. 6) over the horizon."""

    def __init__(
        self,
        name: str,
        spec: ProblemSpec,
        max_speed: float,
        slope: float,
        deadline_ms: float = 0.0,
        options: PlannerOptions = PlannerOptions(),
    ) -> None:
        self.name = name
        self.spec = spec
        self.n_controls = 3 * spec.model.layout.n_quads * spec.horizon
        self.max_speed = max_speed
        self.slopes = options.continuation or (slope,)
        self.deadline_ms = deadline_ms
        self.options = options
        size = self.n_controls
        self.lower, self.upper = -max_speed * np.ones(size), max_speed * np.ones(size)
        self._block = 3 * spec.model.layout.n_quads
        try:
            self.backend = SolverBackend(options.backend)
        except ValueError:
            raise ValueError(f"backend: unknown {options.backend!r} ({', '.join(SolverBackend)})") from None
        try:
            pruning = Pruning(options.pruning)
        except ValueError:
            raise ValueError(f"pruning: unknown {options.pruning!r} ({', '.join(Pruning)})") from None
        if pruning is Pruning.AUTO and self.backend is not SolverBackend.BUILTIN:
            pruning = Pruning.OFF
        self.pruning = pruning.resolve(spec.model.layout.n_quads)
        if self.pruning is Pruning.ON and self.backend is not SolverBackend.BUILTIN:
            raise ValueError("pruning: 'on' needs the builtin backend")
        if self.pruning is Pruning.OFF:
            planning_problem(spec)  # build the full problem now, not during the first plan
        else:
            prebuild_kernels(spec.model, options.compiled_kernels, spec.occlusions, bool(spec.weights.guard))
        #: The active set of the last plan with pruning on (None otherwise).
        self.last_active: ActiveSet | None = None
        if self.backend is SolverBackend.BUILTIN:
            self._qp = box_qp(size, options.sqp)
        else:
            self._casadi = casadi_sqp_solver(self.problem, options.sqp)
        self.reset()

    @property
    def problem(self):
        """The full CasADi problem (:func:`solvers.problem.planning_problem`), built on first use:
        with pruning on it is only needed by the CasADi backend and never built otherwise."""
        return planning_problem(self.spec)

    def reset(self) -> None:
        self._w = np.zeros(self.n_controls)
        self._hessian = None
        self._lam_x = np.zeros(self.n_controls)

    def _shift(self, values: np.ndarray) -> np.ndarray:
        b = self._block
        return np.concatenate([values[b:], values[-b:]]) if len(values) > b else values.copy()

    def _shift_hessian(self, B: np.ndarray) -> np.ndarray:
        b, size = self._block, len(B)
        if size == b:
            return B
        shifted = np.empty_like(B)
        shifted[: size - b, : size - b] = B[b:, b:]
        shifted[size - b :, :] = 0.0
        shifted[:, size - b :] = 0.0
        shifted[size - b :, size - b :] = B[size - b :, size - b :]
        return shifted

    def resume_from(self, controls: np.ndarray) -> None:
        """Start the next plan from ``controls`` (h, n, 3) m/s, a plan made for this team before
        (by another instance, or before a restart: ``serve planner --state``), as if this planner
        had made it: the next plan starts from it shifted by one step."""
        controls = np.asarray(controls, dtype=float)
        shape = (self.spec.horizon, self.spec.model.layout.n_quads, 3)
        if controls.shape != shape:
            raise ValueError(f"plan: expected controls of shape {shape}, got {controls.shape}")
        self._w = np.clip(controls.ravel(), self.lower, self.upper)
        self._hessian = None
        self._lam_x = np.zeros(self.n_controls)

    def warm_start(self) -> np.ndarray:
        """The starting point of the next plan: the previous plan shifted by one step."""
        return np.clip(self._shift(self._w), self.lower, self.upper)

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        with single_blas_thread():
            return self._plan(mean, cov, t)

    def _plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        started = time.perf_counter()
        deadline = started + self.deadline_ms / 1e3 if self.deadline_ms > 0 else None
        w = self.warm_start()
        if self.options.carry_hessian and self._hessian is not None:
            hessian = self._shift_hessian(self._hessian)
        else:
            hessian = max(2.0 * self.spec.weights.gamma, 1e-6) * np.eye(self.n_controls)
        iterations = qp_iterations = 0
        status = PlanStatus.OK
        cost = np.nan
        margin, active = self.prepare(mean, cov)
        self.last_active = active
        for slope in self.slopes:
            cost_of = self.cost_function(mean, cov, slope, margin, active)
            if self.backend is SolverBackend.BUILTIN:
                result = solve_box_sqp(
                    cost_of.cost_and_gradient,
                    w,
                    self.lower,
                    self.upper,
                    self.options.sqp,
                    self._qp,
                    hessian,
                    deadline,
                )
                w_next, cost, status, hessian = result.w, result.cost, result.status, result.hessian
                iterations += result.iterations
                qp_iterations += result.qp_iterations
            else:
                w_next, cost, status, its, self._lam_x = self._solve_casadi(
                    w, self.problem.parameters(mean, cov, slope, margin)
                )
                iterations += its
            if status is PlanStatus.NON_FINITE or not np.all(np.isfinite(w_next)):
                break
            w = w_next
            if status is PlanStatus.DEADLINE:
                break
        if status is PlanStatus.NON_FINITE or not np.isfinite(cost):
            w, status = self._fallback(w, cost_of)
            cost = cost_of(w)
            hessian = None
        w = np.clip(w, self.lower, self.upper)
        self._w, self._hessian = w, hessian
        elapsed = (time.perf_counter() - started) * 1e3
        controls = w.reshape(self.spec.horizon, self.spec.model.layout.n_quads, 3)
        return Plan(controls, PlanStats(status, iterations, qp_iterations, elapsed, float(cost)))

    def prepare(self, mean: np.ndarray, cov: np.ndarray) -> tuple[float, ActiveSet | None]:
        """The target's visibility margin (m) at this belief and, with pruning on, its active set."""
        margin = target_margin(self.spec.model, mean, self.options.margin_time)
        if self.pruning is not Pruning.ON:
            return margin, None
        weights = self.spec.weights
        # The smaller of the two target margins bounds the guard's availabilities too.
        smallest = (
            min(margin, float(guard_margin_of(self.spec.model, mean, weights.guard_time))) if weights.guard else margin
        )
        # The softest slope of the continuation bounds the availability of every slope.
        active = active_set(
            self.spec.model,
            mean,
            cov,
            self.spec.horizon,
            min(self.slopes),
            smallest,
            self.options.pruning_settings,
            self.spec.occlusions,
        )
        return margin, active

    def cost_function(self, mean, cov, slope: float, margin: float, active: ActiveSet | None):
        """Eq. 6 at this belief and slope: the structured form over ``active``, or the full problem."""
        if active is not None:
            return StructuredProblem(self.spec, mean, cov, slope, margin, active, self.options.compiled_kernels)
        p = self.problem.parameters(mean, cov, slope, margin)
        return _FullCost(self.problem, p)

    def _fallback(self, w: np.ndarray, cost_of) -> tuple[np.ndarray, PlanStatus]:
        if np.all(np.isfinite(w)) and np.isfinite(cost_of(w)):
            return w, PlanStatus.FALLBACK_WARM_START
        return np.zeros_like(w), PlanStatus.FALLBACK_HOVER

    def _solve_casadi(self, w: np.ndarray, p: np.ndarray):
        solver = self._casadi
        result = solver(x0=w, p=p, lbx=self.lower, ubx=self.upper, lam_x0=self._lam_x)
        stats = solver.stats()
        status = _casadi_status(stats)
        return (
            np.asarray(result["x"]).ravel(),
            float(result["f"]),
            status,
            int(stats.get("iter_count", 0)),
            np.asarray(result["lam_x"]).ravel(),
        )


class _FullCost:
    """``cost(w)`` of the full CasADi problem at parameters ``p``."""

    def __init__(self, problem, p: np.ndarray) -> None:
        self.problem, self.p = problem, p

    def __call__(self, w: np.ndarray) -> float:
        return float(self.problem.cost(w, self.p))

    def cost_and_gradient(self, w: np.ndarray) -> tuple[float, np.ndarray]:
        return _numeric(self.problem.cost_and_gradient(w, self.p))


def _casadi_status(stats: dict) -> PlanStatus:
    """A CasADi ``sqpmethod`` outcome as a :class:`PlanStatus`."""
    if stats.get("success"):
        return PlanStatus.CONVERGED
    text = str(stats.get("return_status", "")).lower()
    return PlanStatus.MAX_ITER if "maximum" in text and "iter" in text else PlanStatus.FAILED


def _numeric(values) -> tuple[float, np.ndarray]:
    f, g = values
    return float(f), np.asarray(g).ravel()


def casadi_sqp_solver(problem, settings: SQPSettings):
    """CasADi's ``sqpmethod`` with ``qpsol='osqp'`` and a limited-memory Hessian on ``problem``."""
    import casadi as ca

    w, p, total = problem.symbols
    options = {
        "qpsol": "osqp",
        "hessian_approximation": "limited-memory",
        "max_iter": settings.max_iterations,
        "print_header": False,
        "print_iteration": False,
        "print_time": False,
        "print_status": False,
        "error_on_fail": False,
        "qpsol_options": {
            "osqp": {
                "verbose": False,
                "eps_abs": settings.qp_tolerance,
                "eps_rel": settings.qp_tolerance,
                "polishing": False,
            },
            "error_on_fail": False,
            "print_problem": False,
        },
    }
    return ca.nlpsol("sqp", "sqpmethod", {"x": w, "p": p, "f": total}, options)
