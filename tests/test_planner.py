"""The occlusion-aware belief-space MPC planner (paper Sec. III-C, III-D) and its baselines."""

import casadi as ca
import numpy as np
import pytest

from occtrack.belief import initial_covariance
from occtrack.models import TeamModel
from occtrack.scenario import scenario_from_mapping
from occtrack.sim.run import planner_rng, simulate
from solvers import PLANNERS, make_planner
from solvers.mpc import BeliefSpacePlanner, PlannerOptions
from solvers.problem import planning_problem, spec_from_scenario, target_margin
from solvers.sampling import SamplingPlanner, lattice_directions


def _random_belief(spec, scenario, rng):
    n = spec.model.layout.n_quads
    mean = np.zeros(spec.model.layout.dim)
    mean[: 3 * n] = np.asarray(scenario.quadrotors.start_positions()).ravel() + rng.normal(0, 0.3, 3 * n)
    mean[3 * n : 3 * n + 2] = rng.normal(0, 0.5, 2)
    mean[3 * n + 2 :] = rng.normal(0, 0.3, 2)
    return mean, initial_covariance(spec.model, scenario) * rng.uniform(0.5, 3.0)


def _scenario(n):
    return scenario_from_mapping({"quadrotors": {"count": n}})


def test_gradient_matches_central_finite_differences():
    scenario = _scenario(3)
    spec = spec_from_scenario(scenario)
    problem = planning_problem(spec)
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(12):
        mean, cov = _random_belief(spec, scenario, rng)
        p = problem.parameters(mean, cov, 20.0)
        w = rng.uniform(-1, 1, problem.n_controls)
        _, gradient = problem.cost_and_gradient(w, p)
        gradient = np.asarray(gradient).ravel()
        for h in (1e-5, 1e-6):
            fd = np.array(
                [
                    (float(problem.cost(w + h * e, p)) - float(problem.cost(w - h * e, p))) / (2 * h)
                    for e in np.eye(len(w))
                ]
            )
            if np.allclose(fd, gradient, rtol=1e-4, atol=1e-3 * (1 + np.abs(gradient).max())):
                checked += 1
                break
    # A kink of the piecewise-smooth signed distance inside +-h is rare: almost every point agrees.
    assert checked >= 11


def test_sqp_matches_ipopt_on_small_problems_and_respects_bounds():
    """From the same start, the SQP's cost is no higher than IPOPT's plus 1e-4 relative."""
    scenario = _scenario(1)
    spec = spec_from_scenario(scenario)
    problem = planning_problem(spec)
    w, p, total = problem.symbols
    ipopt = ca.nlpsol(
        "ipopt",
        "ipopt",
        {"x": w, "p": p, "f": total},
        {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.tol": 1e-10,
            "ipopt.hessian_approximation": "limited-memory",
            "ipopt.sb": "yes",
        },
    )
    rng = np.random.default_rng(2)
    for _ in range(6):
        mean, cov = _random_belief(spec, scenario, rng)
        planner = BeliefSpacePlanner("ours", spec, 1.0, 20.0)
        plan = planner.plan(mean, cov, 0.0)
        reference = ipopt(x0=np.zeros(problem.n_controls), p=problem.parameters(mean, cov, 20.0), lbx=-1, ubx=1)
        assert plan.stats.cost <= float(reference["f"]) * (1 + 1e-4)
        assert np.abs(plan.controls).max() <= 1.0
        start = float(problem.cost(np.zeros(problem.n_controls), problem.parameters(mean, cov, 20.0)))
        assert plan.stats.cost <= start


@pytest.mark.parametrize("backend", ["builtin", "casadi"])
def test_plan_is_no_worse_than_its_warm_start_and_inside_the_bounds(backend):
    scenario = _scenario(3)
    spec = spec_from_scenario(scenario)
    problem = planning_problem(spec)
    planner = BeliefSpacePlanner("ours", spec, 1.0, 20.0, options=PlannerOptions(backend=backend))
    rng = np.random.default_rng(3)
    for _ in range(4):
        mean, cov = _random_belief(spec, scenario, rng)
        warm = planner.warm_start()
        plan = planner.plan(mean, cov, 0.0)
        assert np.all(np.isfinite(plan.controls)) and np.abs(plan.controls).max() <= 1.0
        assert plan.stats.cost <= float(problem.cost(warm, problem.parameters(mean, cov, 20.0))) + 1e-9
        assert plan.controls.shape == (2, 3, 3)


def test_occlusion_aware_planner_leaves_the_shadow_and_the_blind_one_does_not():
    """q1 hovers right between q0 and the target: q0 cannot see the target (paper Fig. 3)."""
    scenario = scenario_from_mapping(
        {
            "steps": 10,
            "quadrotors": {"count": 2, "initial_positions": [[0.0, 0.0, 2.5], [0.0, 0.0, 1.5]]},
            "trajectory": {"kind": "figure8", "amplitude_x": 0.0, "amplitude_y": 0.0},
        }
    )
    model = TeamModel.from_scenario(scenario)
    index = [m.label for m in model.measurements].index("q0->target")
    seen = {}
    for method in ("ours", "no-occlusion"):
        log = simulate(scenario, make_planner(method, scenario, model, planner_rng(0)), seed=0)
        seen[method] = log.visible[:, index]
    assert seen["ours"][:3].any() and seen["ours"][3:].all()  # out of the shadow within 3 steps
    assert not seen["no-occlusion"].any()


@pytest.mark.parametrize("method", ["ours", "random", "lattice"])
def test_same_seed_same_run(method):
    scenario = _scenario(3).replace(steps=8)
    model = TeamModel.from_scenario(scenario)

    def run():
        return simulate(scenario, make_planner(method, scenario, model, planner_rng(4)), seed=4)

    first, second = run(), run()
    np.testing.assert_array_equal(first.controls, second.controls)
    np.testing.assert_array_equal(first.target_est, second.target_est)


def test_deadline_returns_a_feasible_plan_and_says_so():
    scenario = _scenario(3)
    spec = spec_from_scenario(scenario)
    planner = BeliefSpacePlanner("ours", spec, 1.0, 20.0, deadline_ms=1e-6)
    mean, cov = _random_belief(spec, scenario, np.random.default_rng(5))
    plan = planner.plan(mean, cov, 0.0)
    assert plan.stats.status == "deadline" and plan.stats.iterations == 0
    assert np.all(np.isfinite(plan.controls)) and np.abs(plan.controls).max() <= 1.0


def test_non_finite_belief_falls_back_to_hover():
    scenario = _scenario(2)
    spec = spec_from_scenario(scenario)
    planner = BeliefSpacePlanner("ours", spec, 1.0, 20.0)
    mean, cov = _random_belief(spec, scenario, np.random.default_rng(6))
    cov[0, 0] = np.nan
    plan = planner.plan(mean, cov, 0.0)
    assert plan.stats.status.startswith("fallback")
    np.testing.assert_array_equal(plan.controls, 0.0)


def test_sampling_planners_pick_the_cheapest_candidate():
    scenario = _scenario(2)
    spec = spec_from_scenario(scenario)
    problem = planning_problem(spec)
    mean, cov = _random_belief(spec, scenario, np.random.default_rng(7))
    p = problem.parameters(mean, cov, 20.0)
    for kind in ("random", "lattice"):
        planner = SamplingPlanner(kind, kind, spec, 1.0, 20.0, 50, np.random.default_rng(8))
        candidates = SamplingPlanner(kind, kind, spec, 1.0, 20.0, 50, np.random.default_rng(8)).candidates()
        plan = planner.plan(mean, cov, 0.0)
        costs = [float(problem.cost(c, p)) for c in candidates.T]
        assert plan.stats.cost == pytest.approx(min(costs), rel=1e-12)
        np.testing.assert_allclose(plan.controls.ravel(), candidates[:, int(np.argmin(costs))])
        if kind == "lattice":
            np.testing.assert_allclose(np.linalg.norm(candidates.T.reshape(-1, 3), axis=1), 1.0)
        else:
            assert np.abs(candidates).max() <= 1.0
    assert len(lattice_directions()) == 26


def test_planner_names_of_the_issue_are_registered():
    assert {"ours", "no-occlusion", "random", "lattice"} <= set(PLANNERS)


@pytest.mark.parametrize("horizon", [5, 10])
def test_longer_horizons_plan(horizon):
    scenario = _scenario(3)
    spec = spec_from_scenario(scenario, horizon=horizon)
    planner = BeliefSpacePlanner("ours", spec, 1.0, 20.0)
    mean, cov = _random_belief(spec, scenario, np.random.default_rng(9))
    plan = planner.plan(mean, cov, 0.0)
    assert plan.controls.shape == (horizon, 3, 3)
    problem = planning_problem(spec)
    assert plan.stats.cost < float(problem.cost(np.zeros(problem.n_controls), problem.parameters(mean, cov, 20.0)))


def test_continuation_on_the_availability_slope_ends_at_the_last_slope():
    """Patil's continuation: the reported cost is the problem's at the final (steepest) slope."""
    scenario = scenario_from_mapping({"quadrotors": {"count": 2}, "planner": {"continuation": [5.0, 15.0, 45.0]}})
    planner = make_planner("ours", scenario, TeamModel.from_scenario(scenario), planner_rng(0))
    spec = spec_from_scenario(scenario)
    mean, cov = _random_belief(spec, scenario, np.random.default_rng(10))
    plan = planner.plan(mean, cov, 0.0)
    problem = planning_problem(spec)
    w = plan.controls.ravel()
    margin = target_margin(spec.model, mean, scenario.planner.visibility_margin_time)
    expected = float(problem.cost(w, problem.parameters(mean, cov, 45.0, margin)))
    assert plan.stats.cost == pytest.approx(expected, rel=1e-9)
    assert np.abs(w).max() <= 1.0
