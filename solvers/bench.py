"""``occtrack bench planner``: time of a full MPC step against the team size, with IPOPT as reference.

For each team size a closed-loop simulation of the figure-eight scenario runs with the
occlusion-aware planner; every planning call is timed as a whole (parameters, geometry and
belief dynamics inside the compiled CasADi functions, SQP to convergence). The beliefs and
warm starts it saw are then solved again, from the same starting points, by IPOPT through
CasADi (limited-memory Hessian: exact Hessians of this problem cost seconds per evaluation
for ten quadrotors) and, optionally, by CasADi's ``sqpmethod`` with ``qpsol='osqp'``; the
table reports the time ratio and the relative cost gap (SQP minus reference, over reference).
Each backend's timing excludes the one-off symbolic construction, reported separately.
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


def _scenario(n: int, horizon: int, steps: int):
    from occtrack.scenario import scenario_from_mapping

    return scenario_from_mapping({"steps": steps, "quadrotors": {"count": n}, "planner": {"horizon": horizon}})


def record_cases(n: int, horizon: int, steps: int, seed: int) -> tuple[list[BenchCase], float]:
    """Run a closed loop with the SQP planner; returns each planning call and the build time (s)."""
    from occtrack.sim.run import simulate
    from solvers.mpc import BeliefSpacePlanner
    from solvers.problem import planning_problem, spec_from_scenario

    scenario = _scenario(n, horizon, steps)
    spec = spec_from_scenario(scenario)
    started = time.perf_counter()
    planning_problem(spec)
    build_s = time.perf_counter() - started
    planner = BeliefSpacePlanner("ours", spec, scenario.quadrotors.max_speed, scenario.planner.availability_slope)
    cases: list[BenchCase] = []
    plan = planner.plan

    def recording_plan(mean, cov, t):
        start = planner.warm_start()
        result = plan(mean, cov, t)
        cases.append(
            BenchCase(mean.copy(), cov.copy(), start, result.stats.cost, result.stats.solve_ms, result.stats.iterations)
        )
        return result

    planner.plan = recording_plan
    simulate(scenario, planner, seed)
    return cases, build_s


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


def bench_team(n: int, horizon: int, steps: int, seed: int, references: tuple[Reference, ...]) -> dict:
    from solvers.problem import planning_problem, spec_from_scenario

    cases, build_s = record_cases(n, horizon, steps, seed)
    scenario = _scenario(n, horizon, steps)
    problem = planning_problem(spec_from_scenario(scenario))
    slope = scenario.planner.availability_slope
    step_ms = np.array([c.step_ms for c in cases])
    row = {
        "quads": n,
        "horizon": horizon,
        "steps": len(cases),
        "build_s": build_s,
        "step_ms_median": float(np.median(step_ms)),
        "step_ms_p90": float(np.percentile(step_ms, 90)),
        "sqp_iterations_median": float(np.median([c.iterations for c in cases])),
    }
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


def format_row(row: dict) -> str:
    text = (
        f"quads {row['quads']:>2}  h {row['horizon']}  step median {row['step_ms_median']:7.2f} ms  p90 "
        f"{row['step_ms_p90']:7.2f} ms  "
        f"SQP iterations {row['sqp_iterations_median']:4.1f}  build {row['build_s']:.1f} s"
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
    return text
