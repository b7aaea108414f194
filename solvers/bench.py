"""``occtrack bench planner``: time of a full MPC step against the team size, with IPOPT as reference.

For each team size a closed-loop simulation of the figure-eight scenario runs with the
occlusion-aware planner; every planning call is timed as a whole (parameters, geometry and
belief dynamics inside the compiled CasADi functions, SQP to convergence). The beliefs and
warm starts it saw are then solved again, from the same starting points, by IPOPT through
CasADi (limited-memory Hessian: exact Hessians of this problem cost seconds per evaluation
for ten quadrotors) and, optionally, by CasADi's ``sqpmethod`` with ``qpsol='osqp'``; the
table reports the time ratio and the relative cost gap (SQP minus reference, over reference).
Each backend's timing excludes the one-off symbolic construction, reported separately.

Decentralised planning (issue 13, ``--decentralised``): the same team, seed and pruning
planned by :class:`solvers.decentralised.DecentralisedPlanner`; the rows add each quadrotor's
own step time and its ratio to the centralised step, in wall time
(``decentralised_agent_time_ratio``) and in CPU time (``decentralised_agent_cpu_ratio``, the
fair one on a loaded machine).

Pair pruning (issue 12, :mod:`solvers.pruning`): ``--pruning on`` plans with the pruned
problem; every planning call's belief and warm start is then also solved without pruning (the
structured evaluation over every measurement and occluder, equal to the full CasADi problem to
rounding, without its build), and the rows report ``pruned_fraction`` (the median share of
measurements pruned) and ``pruning_cost_gap_rel``, the median over steps of
``(f(w_pruned) - f(w_full)) / |f(w_full)|`` with ``f`` the full problem's cost.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BenchCase:
    mean: np.ndarray
    cov: np.ndarray
    start: np.ndarray
    cost: float
    step_ms: float
    iterations: int
    plan: np.ndarray | None = None
    cpu_ms: float = float("nan")


#: Team sizes up to this use the ring layout under ``--layout auto`` (the rows reported before
#: issue 12); larger teams start on the grid, where a 0.4 m ring could not hold them.
AUTO_RING_MAX = 10


class Layout(enum.StrEnum):
    """The team's start layout (``quadrotors.layout`` of the scenario)."""

    AUTO = "auto"
    RING = "ring"
    GRID = "grid"

    def resolve(self, n: int) -> str:
        if self is Layout.AUTO:
            return "ring" if n <= AUTO_RING_MAX else "grid"
        return self.value


def _scenario(n: int, horizon: int, steps: int, layout: Layout = Layout.AUTO):
    from occtrack.scenario import scenario_from_mapping

    return scenario_from_mapping(
        {
            "steps": steps,
            "quadrotors": {"count": n, "layout": Layout(layout).resolve(n)},
            "planner": {"horizon": horizon},
        }
    )


def record_cases(
    n: int, horizon: int, steps: int, seed: int, pruning="off", layout: Layout = Layout.AUTO
) -> tuple[list[BenchCase], float, list[float]]:
    """Run a closed loop with the SQP planner; returns each planning call, the build time (s)
    and, with pruning on, each call's share of pruned measurements."""
    from occtrack.sim.run import simulate
    from solvers.mpc import BeliefSpacePlanner, PlannerOptions

    scenario = _scenario(n, horizon, steps, layout)
    spec = _spec(scenario)
    started = time.perf_counter()
    planner = BeliefSpacePlanner(
        "ours",
        spec,
        scenario.quadrotors.max_speed,
        scenario.planner.availability_slope,
        options=PlannerOptions(pruning=pruning),
    )
    build_s = time.perf_counter() - started
    cases: list[BenchCase] = []
    fractions: list[float] = []
    plan = planner.plan

    def recording_plan(mean, cov, t):
        start = planner.warm_start()
        cpu = time.process_time()
        result = plan(mean, cov, t)
        cpu_ms = (time.process_time() - cpu) * 1e3
        cases.append(
            BenchCase(
                mean.copy(),
                cov.copy(),
                start,
                result.stats.cost,
                result.stats.solve_ms,
                result.stats.iterations,
                np.asarray(result.controls, float).ravel(),
                cpu_ms,
            )
        )
        if planner.last_active is not None:
            fractions.append(planner.last_active.pruned_fraction)
        return result

    planner.plan = recording_plan
    simulate(scenario, planner, seed)
    return cases, build_s, fractions


def _spec(scenario):
    from solvers.problem import spec_from_scenario

    return spec_from_scenario(scenario)


def pruning_gaps(scenario, cases: list[BenchCase]) -> list[float]:
    """``(f(w_pruned) - f(w_full)) / |f(w_full)|`` per case: ``w_pruned`` the pruned plan of the
    closed loop, ``w_full`` the same SQP's plan of the unpruned problem from the same belief and
    warm start, ``f`` the unpruned cost (the structured evaluation over every measurement)."""
    from solvers.blas import single_blas_thread
    from solvers.pruning import full_active_set
    from solvers.sqp import SQPSettings, box_qp, solve_box_sqp
    from solvers.structured import StructuredProblem

    spec = _spec(scenario)
    slope = scenario.planner.availability_slope
    full = full_active_set(spec.model, spec.occlusions)
    settings = SQPSettings()
    size = 3 * spec.model.layout.n_quads * spec.horizon
    qp = box_qp(size, settings)
    bound = scenario.quadrotors.max_speed * np.ones(size)
    gaps = []
    with single_blas_thread():
        for case in cases:
            problem = StructuredProblem(spec, case.mean, case.cov, slope, 0.0, full)
            hessian = max(2.0 * spec.weights.gamma, 1e-6) * np.eye(size)
            result = solve_box_sqp(problem.cost_and_gradient, case.start, -bound, bound, settings, qp, hessian)
            w_pruned = case.plan
            reference = result.cost
            gaps.append((problem.cost(w_pruned) - reference) / abs(reference))
    return gaps


class Reference(enum.StrEnum):
    """A solver that solves the same problems from the same starts, for comparison."""

    IPOPT = "ipopt"
    CASADI_SQP = "casadi-sqp"

    @property
    def key_prefix(self) -> str:
        """Prefix of this reference's keys in the JSON rows."""
        return "ipopt" if self is Reference.IPOPT else "casadi_sqp"

    @property
    def gap_key(self) -> str:
        return "cost_gap_rel" if self is Reference.IPOPT else "casadi_sqp_cost_gap_rel"


def reference_solver(problem, kind: Reference):
    import casadi as ca

    w, p, total = problem.symbols
    nlp = {"x": w, "p": p, "f": total}
    if kind is Reference.IPOPT:
        options = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-8,
            "ipopt.hessian_approximation": "limited-memory",
            "ipopt.max_iter": 300,
        }
        return ca.nlpsol("ipopt_reference", "ipopt", nlp, options)
    from solvers.mpc import casadi_sqp_solver
    from solvers.sqp import SQPSettings

    return casadi_sqp_solver(problem, SQPSettings())


def bench_team(
    n: int,
    horizon: int,
    steps: int,
    seed: int,
    references: tuple[Reference, ...],
    pruning="off",
    layout: Layout = Layout.AUTO,
) -> dict:
    from solvers.problem import planning_problem
    from solvers.pruning import Pruning

    resolved = Pruning(pruning).resolve(n)
    cases, build_s, fractions = record_cases(n, horizon, steps, seed, resolved, layout)
    scenario = _scenario(n, horizon, steps, layout)
    slope = scenario.planner.availability_slope
    step_ms = np.array([c.step_ms for c in cases])
    row = {
        "quads": n,
        "horizon": horizon,
        "steps": len(cases),
        "layout": Layout(layout).resolve(n),
        "pruning": resolved.value,
        "build_s": build_s,
        "step_ms_median": float(np.median(step_ms)),
        "step_ms_p90": float(np.percentile(step_ms, 90)),
        # CPU time of the planning process per step: what the step costs without the other jobs
        # that share the machine's cores (the wall time above includes waiting for a core).
        "step_cpu_ms_median": float(np.median([c.cpu_ms for c in cases])),
        "sqp_iterations_median": float(np.median([c.iterations for c in cases])),
        "pruned_fraction": float(np.median(fractions)) if fractions else 0.0,
        "pruning_cost_gap_rel": 0.0,
        "pruning_cost_gap_rel_max": 0.0,
    }
    if resolved is Pruning.ON:
        gaps = pruning_gaps(scenario, cases)
        row["pruning_cost_gap_rel"] = float(np.median(gaps))
        row["pruning_cost_gap_rel_max"] = float(np.max(gaps))
    problem = planning_problem(_spec(scenario)) if references else None
    for kind in map(Reference, references):
        solver = reference_solver(problem, kind)
        times, gaps = [], []
        for case in cases:
            p = problem.parameters(case.mean, case.cov, slope)
            started = time.perf_counter()
            result = solver(x0=case.start, p=p, lbx=-1.0, ubx=1.0)
            times.append((time.perf_counter() - started) * 1e3)
            reference = float(result["f"])
            gaps.append((case.cost - reference) / abs(reference))
        row[f"{kind.key_prefix}_ms_median"] = float(np.median(times))
        row[f"{kind.key_prefix}_time_ratio"] = float(np.median(times) / max(row["step_ms_median"], 1e-9))
        row[kind.gap_key] = float(np.median(gaps))
        row[kind.gap_key + "_max"] = float(np.max(gaps))
    return row


def bench_decentralised(
    n: int,
    horizon: int,
    steps: int,
    seed: int,
    rounds: int,
    pruning="off",
    layout: Layout = Layout.AUTO,
    subproblem: str = "embed",
    iterations: int | None = None,
) -> dict:
    """The same closed loop as :func:`record_cases` with :class:`solvers.decentralised.DecentralisedPlanner`
    (``rounds`` Gauss-Seidel rounds, no plan loss): each quadrotor's own planning time per step
    (its set-up and best responses, ``PlanStats.agent_solve_ms``; its CPU time too), over all steps and agents
    (median) and of the slowest agent per step (median over steps), and the whole team's step
    when all agents run in one process. ``iterations``: most SQP iterations of one best response
    (0: the SQP's limit; None: the scenario's ``planner.best_response_iterations``)."""
    from occtrack.sim.run import planner_rng, simulate
    from solvers.decentralised import DecentralisedOptions, DecentralisedPlanner
    from solvers.mpc import PlannerOptions

    scenario = _scenario(n, horizon, steps, layout)
    planner = DecentralisedPlanner(
        "decentralised",
        _spec(scenario),
        scenario.quadrotors.max_speed,
        scenario.planner.availability_slope,
        0.0,
        PlannerOptions(pruning=pruning),
        DecentralisedOptions(
            rounds=rounds,
            subproblem=subproblem,
            max_iterations=(scenario.planner.best_response_iterations if iterations is None else iterations) or None,
        ),
        planner_rng(seed),
    )
    cpu: list[np.ndarray] = []
    plan = planner.plan

    def recording_plan(mean, cov, t):
        result = plan(mean, cov, t)
        cpu.append(planner.last_agent_cpu_ms.copy())
        return result

    planner.plan = recording_plan
    log = simulate(scenario, planner, seed)
    agents = log.agent_solve_ms
    return {
        "decentralised_agent_cpu_ms_median": float(np.median(cpu)),
        "decentralised_rounds": rounds,
        "decentralised_best_response_iterations": planner.settings.max_iterations or 0,
        "decentralised_subproblem": str(subproblem),
        "decentralised_agent_ms_median": float(np.median(agents)),
        "decentralised_slowest_agent_ms_median": float(np.median(agents.max(axis=1))),
        "decentralised_team_step_ms_median": float(np.median(log.solve_ms)),
    }


def format_row(row: dict) -> str:
    text = (
        f"quads {row['quads']:>2}  h {row['horizon']}  step median {row['step_ms_median']:7.2f} ms  p90 "
        f"{row['step_ms_p90']:7.2f} ms  cpu {row['step_cpu_ms_median']:7.2f} ms  "
        f"SQP iterations {row['sqp_iterations_median']:4.1f}  build {row['build_s']:.1f} s"
    )
    if row.get("pruning") == "on":
        text += (
            f"\n          pruning on ({row['layout']}): {100 * row['pruned_fraction']:.0f} % of measurements pruned, "
            f"cost gap median {row['pruning_cost_gap_rel']:+.2e}, max {row['pruning_cost_gap_rel_max']:+.2e}"
        )
    if "ipopt_ms_median" in row:
        text += (
            f"\n          IPOPT {row['ipopt_ms_median']:8.2f} ms (x{row['ipopt_time_ratio']:.1f} slower)  "
            f"cost gap median {row['cost_gap_rel']:+.2e}, max {row['cost_gap_rel_max']:+.2e}"
        )
    if "casadi_sqp_ms_median" in row:
        text += (
            f"\n          CasADi sqpmethod+OSQP {row['casadi_sqp_ms_median']:8.2f} ms "
            f"(x{row['casadi_sqp_time_ratio']:.1f})  "
            f"cost gap median {row['casadi_sqp_cost_gap_rel']:+.2e}"
        )
    if "decentralised_agent_ms_median" in row:
        text += (
            f"\n          decentralised K={row['decentralised_rounds']}, "
            f"{row.get('decentralised_best_response_iterations') or 'up to the SQP limit of'} iterations: per agent "
            f"{row['decentralised_agent_ms_median']:8.2f} ms (x{row['decentralised_agent_time_ratio']:.2f} of the "
            f"centralised step), cpu {row['decentralised_agent_cpu_ms_median']:8.2f} ms "
            f"(x{row['decentralised_agent_cpu_ratio']:.2f}), slowest agent "
            f"{row['decentralised_slowest_agent_ms_median']:8.2f} ms, whole team in one process "
            f"{row['decentralised_team_step_ms_median']:8.2f} ms"
        )
    return text
