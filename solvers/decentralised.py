"""Decentralised belief-space planning: each quadrotor plans its own controls (Hausman et al. 2016, Sec. V).

The paper's first item of future work: "extend our centralized planning approach to fully
decentralized, distributed planning". Here every quadrotor ``i`` minimises the same cost, Eq. 6
over the team's joint belief, over its own controls ``u^(i)_0..h-1`` only, holding its
teammates' controls at the plans they last announced (a best response), in ``rounds`` rounds
per MPC step:

* ``gauss-seidel`` (default): quadrotors 0, 1, ..., n-1 in turn, each seeing the plans announced
  before it in the same round (with ``plan_delay = 0``). Without losses every agent sees the
  same joint plan, each best response starts from it and only accepts decreasing steps, so the
  joint cost never increases from one agent, and one round, to the next (block-coordinate
  descent); a round takes ``n`` sequential solves.
* ``jacobi``: all at once, each seeing the plans of the previous round; a round takes one
  solve's time if the agents run in parallel, but simultaneous best responses can raise the
  joint cost.

Each best response is the SQP of :mod:`solvers.sqp` over the agent's ``3 h`` controls,
warm-started from its own previous plan shifted by one step, with the cost of
:class:`solvers.mpc.BeliefSpacePlanner` (same continuation, margin and pruning). Teammates'
controls enter as constants of the joint cost (``Subproblem.EMBED``; the alternative,
``BOUNDS``, solves the joint problem with their controls fixed by ``lower = upper``: the same
iterates with a QP ``n`` times larger, kept to measure the difference, docs/planner.md).

Beliefs: every agent plans on the same joint belief, the output of one joint EKF fed by the
whole team's measurements (the simulator's); each agent thus assumes its teammates hold the
same belief it does. Plans travel over :class:`solvers.plan_exchange.PlanExchange` (simulated
loss and delay); a lost or late plan is replaced by the sender's last one shifted one step, a
teammate never heard from is assumed to hover, so an agent that hears nobody keeps tracking on
its own, as the best response to teammates standing still.

Per-agent time (``PlanStats.agent_solve_ms``): the agent's share of the belief's setup (margin,
active set and the structured cost, which every agent would build for itself; counted in full
for each) plus its own best responses in every round.
"""

from __future__ import annotations

import dataclasses
import enum
import time
from dataclasses import dataclass, field

import numpy as np

from solvers.base import Plan, PlanStats, PlanStatus
from solvers.blas import single_blas_thread
from solvers.mpc import BeliefSpacePlanner, PlannerOptions
from solvers.plan_exchange import ExchangeSettings, PlanExchange, shifted
from solvers.problem import ProblemSpec
from solvers.sqp import QPSolver, box_qp, solve_box_sqp


class RoundOrder(enum.StrEnum):
    """Who sees whose plan within a round (see the module doc)."""

    GAUSS_SEIDEL = "gauss-seidel"
    JACOBI = "jacobi"


class Subproblem(enum.StrEnum):
    """How an agent's best response holds its teammates' controls."""

    #: The agent's ``3 h`` controls are the variables; teammates' enter as constants.
    EMBED = "embed"
    #: The joint ``3 n h`` variables, teammates' fixed by equal lower and upper bounds.
    BOUNDS = "bounds"


@dataclass(frozen=True)
class DecentralisedOptions:
    """Settings of :class:`DecentralisedPlanner` beyond those of the centralised planner."""

    rounds: int = field(default=2, metadata={"doc": "best-response rounds K per MPC step"})
    order: RoundOrder = field(default=RoundOrder.GAUSS_SEIDEL, metadata={"doc": "order within a round"})
    exchange: ExchangeSettings = field(default_factory=ExchangeSettings)
    subproblem: Subproblem = field(default=Subproblem.EMBED, metadata={"doc": "how teammates are held"})
    #: Evaluate the joint cost after every round into ``round_costs`` (tests, diagnostics).
    record_rounds: bool = False
    #: Start each best response's quasi-Newton matrix from the agent's last one (shifted by one
    #: step at a new MPC step) rather than afresh from ``2 gamma I`` (measured: more SQP
    #: iterations, the carried curvature is that of the teammates' old plans).
    carry_hessian: bool = False
    #: SQP iterations of one best response (None: the SQP settings' ``max_iterations``); fewer
    #: make each round an inexact best response, cheaper per agent.
    max_iterations: int | None = None

    def __post_init__(self) -> None:
        if self.rounds < 1:
            raise ValueError(f"rounds: must be >= 1, got {self.rounds}")
        if self.max_iterations is not None and self.max_iterations < 1:
            raise ValueError(f"max_iterations: must be >= 1, got {self.max_iterations}")
        RoundOrder(self.order)  # ValueError naming the value for anything else
        Subproblem(self.subproblem)

    @classmethod
    def from_settings(cls, planner) -> DecentralisedOptions:
        """From a scenario's ``[planner]`` table (``rounds``, ``round_order``, ``plan_loss``, ``plan_delay``,
        ``best_response_iterations``)."""
        return cls(
            rounds=planner.rounds,
            order=RoundOrder(planner.round_order),
            exchange=ExchangeSettings(loss=planner.plan_loss, delay=planner.plan_delay),
            max_iterations=planner.best_response_iterations or None,
        )


#: Priority of a status when the agents' best responses of the last round are summed up in one.
_SEVERITY = [
    PlanStatus.NON_FINITE,
    PlanStatus.FAILED,
    PlanStatus.FALLBACK_HOVER,
    PlanStatus.FALLBACK_WARM_START,
    PlanStatus.QP_FAILED,
    PlanStatus.DEADLINE,
    PlanStatus.MAX_ITER,
    PlanStatus.SMALL_STEP,
    PlanStatus.CONVERGED,
    PlanStatus.OK,
]


def _shift_hessian(B: np.ndarray, block: int) -> np.ndarray:
    """``B`` of controls stacked step by step, moved one step of ``block`` variables earlier; the
    last step keeps its block (as the controls' warm start holds the last control)."""
    size = len(B)
    if size == block:
        return B
    shifted_B = np.zeros_like(B)
    shifted_B[: size - block, : size - block] = B[block:, block:]
    shifted_B[size - block :, size - block :] = B[size - block :, size - block :]
    return shifted_B


class _AgentCost:
    """Eq. 6 as a function of agent ``index``'s controls only, the rest of ``joint`` held."""

    def __init__(self, cost_of, joint: np.ndarray, index: np.ndarray) -> None:
        self.cost_of, self.joint, self.index = cost_of, joint.copy(), index

    def _embed(self, v: np.ndarray) -> np.ndarray:
        w = self.joint.copy()
        w[self.index] = v
        return w

    def __call__(self, v: np.ndarray) -> float:
        return float(self.cost_of(self._embed(v)))

    def cost_and_gradient(self, v: np.ndarray) -> tuple[float, np.ndarray]:
        f, g = self.cost_of.cost_and_gradient(self._embed(v))
        return f, g[self.index]


@dataclass
class _Response:
    controls: np.ndarray  # (horizon, 3)
    status: PlanStatus
    iterations: int
    qp_iterations: int


class DecentralisedPlanner:
    """Every quadrotor's best response to its teammates' announced plans (see the module doc)."""

    #: The simulator records ``PlanStats.agent_solve_ms`` (``solve_ms_q<i>`` columns).
    reports_agent_times = True

    def __init__(
        self,
        name: str,
        spec: ProblemSpec,
        max_speed: float,
        slope: float,
        deadline_ms: float,
        options: PlannerOptions,
        decentralised: DecentralisedOptions,
        rng: np.random.Generator,
    ) -> None:
        self.name = name
        self.core = BeliefSpacePlanner(name, spec, max_speed, slope, 0.0, options)
        self.spec, self.max_speed, self.deadline_ms = spec, max_speed, deadline_ms
        self.settings = decentralised
        self.order = RoundOrder(decentralised.order)
        self.subproblem = Subproblem(decentralised.subproblem)
        self.n, self.horizon = spec.model.layout.n_quads, spec.horizon
        n, h = self.n, self.horizon
        # w stacks u_k = [u_k^(1); ...; u_k^(n)] step by step (solvers.problem).
        self._index = [np.array([3 * n * k + 3 * i + c for k in range(h) for c in range(3)]) for i in range(n)]
        size = 3 * h if self.subproblem is Subproblem.EMBED else 3 * n * h
        qp_settings = options.sqp
        if QPSolver(qp_settings.qp_solver) is QPSolver.AUTO:
            # DAQP even on an agent's few variables: measured a fifth less CPU per step than OSQP.
            qp_settings = dataclasses.replace(qp_settings, qp_solver=QPSolver.DAQP)
        self._qp = [box_qp(size, qp_settings) for _ in range(n)]
        self._gamma = max(2.0 * spec.weights.gamma, 1e-6)
        sqp = options.sqp
        if decentralised.max_iterations is not None:
            sqp = dataclasses.replace(sqp, max_iterations=decentralised.max_iterations)
        self._sqp = sqp
        self.exchange = PlanExchange(n, h, decentralised.exchange, rng)
        self.reset()

    def reset(self) -> None:
        self._own = np.zeros((self.n, self.horizon, 3))
        self._own_step = 0
        self._hessians: list[np.ndarray | None] = [None] * self.n
        self.exchange.reset()
        #: Joint cost (Eq. 6 at the last slope) at the start and after each round of the last plan,
        #: with ``record_rounds``.
        self.round_costs: list[float] = []
        #: Each agent's CPU time (ms, this thread) in the last plan, alongside the wall times of
        #: ``PlanStats.agent_solve_ms``: on a loaded machine the wall time includes waiting for a core.
        self.last_agent_cpu_ms = np.zeros(self.n)

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        with single_blas_thread():
            return self._plan(np.asarray(mean, float), np.asarray(cov, float), t)

    def _view(self, agent: int, step: int, own: np.ndarray) -> np.ndarray:
        """The joint controls ``(horizon, n, 3)`` as ``agent`` sees them: its own, its teammates' announced."""
        view = np.empty((self.horizon, self.n, 3))
        for j in range(self.n):
            view[:, j] = own[agent] if j == agent else self.exchange.assumed(agent, j, step)
        return np.clip(view, -self.max_speed, self.max_speed)

    def step_costs(self, mean: np.ndarray, cov: np.ndarray) -> list:
        """Eq. 6 at this belief, one cost per slope of the continuation (what every agent builds)."""
        margin, active = self.core.prepare(mean, cov)
        return [self.core.cost_function(mean, cov, slope, margin, active) for slope in self.core.slopes]

    def best_response(self, agent: int, view: np.ndarray, costs: list, deadline: float | None = None):
        """Agent ``agent``'s controls ``(horizon, 3)`` minimising ``costs`` with the rest of the joint
        controls ``view`` ``(horizon, n, 3)`` held (its own row is the warm start); ``deadline`` is a
        ``time.perf_counter`` value. Returns the response (``controls``, ``status``, ``iterations``)."""
        view = np.clip(np.asarray(view, float), -self.max_speed, self.max_speed)
        return self._best_response(agent, view.reshape(-1), costs, deadline)

    def _plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        started, cpu_started = time.perf_counter(), time.thread_time()
        step = int(round(t / self.spec.model.dt))
        self.exchange.deliver(step)
        costs = self.step_costs(mean, cov)
        agent_ms = np.full(self.n, (time.perf_counter() - started) * 1e3)
        agent_cpu = np.full(self.n, (time.thread_time() - cpu_started) * 1e3)
        own = np.clip(shifted(self._own.swapaxes(0, 1), step - self._own_step), -self.max_speed, self.max_speed)
        own = own.swapaxes(0, 1).copy()
        if step != self._own_step:
            self._hessians = [None if B is None else _shift_hessian(B, 3) for B in self._hessians]
        iterations, qp_iterations = np.zeros(self.n, int), np.zeros(self.n, int)
        statuses: list[PlanStatus] = []
        record = self.settings.record_rounds
        self.round_costs = [float(costs[-1](self._joint(own)))] if record else []
        for round_ in range(self.settings.rounds):
            views = [self._view(i, step, own) for i in range(self.n)] if self.order is RoundOrder.JACOBI else None
            responses = []
            statuses = []
            for i in range(self.n):
                view = views[i] if views is not None else self._view(i, step, own)
                clock, cpu_clock = time.perf_counter(), time.thread_time()
                deadline = None
                if self.deadline_ms > 0:
                    deadline = clock + max(self.deadline_ms - agent_ms[i], 0.0) / 1e3
                response = self._best_response(i, view.reshape(-1), costs, deadline)
                agent_ms[i] += (time.perf_counter() - clock) * 1e3
                agent_cpu[i] += (time.thread_time() - cpu_clock) * 1e3
                iterations[i] += response.iterations
                qp_iterations[i] += response.qp_iterations
                statuses.append(response.status)
                if views is None:  # Gauss-Seidel: announced before the next agent plans
                    own[i] = response.controls
                    self.exchange.announce(i, step, round_, response.controls)
                else:
                    responses.append(response.controls)
            if views is not None:
                for i, controls in enumerate(responses):
                    own[i] = controls
                    self.exchange.announce(i, step, round_, controls)
            if record:
                self.round_costs.append(float(costs[-1](self._joint(own))))
        self._own, self._own_step = own, step
        self.last_agent_cpu_ms = agent_cpu
        joint = self._joint(own)
        cost = self.round_costs[-1] if record else float(costs[-1](joint))
        status = min(statuses, key=_SEVERITY.index)
        stats = PlanStats(
            status,
            int(iterations.max()),
            int(qp_iterations.max()),
            (time.perf_counter() - started) * 1e3,
            cost,
            tuple(float(v) for v in agent_ms),
        )
        return Plan(joint.reshape(self.horizon, self.n, 3), stats)

    def _joint(self, own: np.ndarray) -> np.ndarray:
        """The agents' own plans ``(n, horizon, 3)`` as the joint ``w`` of :mod:`solvers.problem`."""
        return own.swapaxes(0, 1).reshape(-1).copy()

    def _best_response(self, agent: int, joint: np.ndarray, costs, deadline: float | None) -> _Response:
        """Agent ``agent``'s controls minimising Eq. 6 with the rest of ``joint`` held."""
        index = self._index[agent]
        embed = self.subproblem is Subproblem.EMBED
        w = joint[index].copy() if embed else joint.copy()
        lower, upper = -self.max_speed * np.ones(len(w)), self.max_speed * np.ones(len(w))
        if not embed:
            fixed = np.ones(len(w), bool)
            fixed[index] = False
            lower[fixed] = upper[fixed] = joint[fixed]
        hessian = self._hessians[agent] if embed and self.settings.carry_hessian else None
        hessian = self._gamma * np.eye(len(w)) if hessian is None else hessian
        status, iterations, qp_iterations = PlanStatus.OK, 0, 0
        cost_of = None
        for cost_full in costs:
            cost_of = _AgentCost(cost_full, joint, index) if embed else cost_full
            result = solve_box_sqp(
                cost_of.cost_and_gradient, w, lower, upper, self._sqp, self._qp[agent], hessian, deadline
            )
            status = result.status
            iterations += result.iterations
            qp_iterations += result.qp_iterations
            if status is PlanStatus.NON_FINITE or not np.all(np.isfinite(result.w)):
                break
            w, hessian = result.w, result.hessian
            if status is PlanStatus.DEADLINE:
                break
        if status is PlanStatus.NON_FINITE:
            if np.all(np.isfinite(w)) and np.isfinite(cost_of(w)):
                status = PlanStatus.FALLBACK_WARM_START
            else:
                w, status = np.zeros_like(w), PlanStatus.FALLBACK_HOVER
        w = np.clip(w, lower, upper)
        if embed and self.settings.carry_hessian:
            fallback = status in (PlanStatus.FALLBACK_HOVER, PlanStatus.FALLBACK_WARM_START)
            self._hessians[agent] = None if fallback else hessian
        mine = w if embed else w[index]
        return _Response(mine.reshape(self.horizon, 3), status, iterations, qp_iterations)
