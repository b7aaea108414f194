"""Altitude bounds of the quadrotors: settings, the planners' penalty, the simulator's hold and clip."""

import numpy as np
import pytest

from occtrack.belief import initial_covariance
from occtrack.errors import InputError
from occtrack.models import TeamModel
from occtrack.objective import altitude_penalty
from occtrack.scenario import load_scenario, scenario_from_mapping
from occtrack.sim.run import planner_rng, simulate
from solvers import make_planner
from solvers.problem import planning_problem, spec_from_scenario
from solvers.pruning import full_active_set
from solvers.structured import StructuredProblem


def test_defaults_are_the_near_depth_and_the_global_camera_less_its_near_depth():
    scenario = scenario_from_mapping({})
    assert scenario.altitude_bounds == (0.05, pytest.approx(3.95))
    custom = scenario_from_mapping({"quadrotors": {"min_altitude": 0.3, "max_altitude": 3.0}})
    assert custom.altitude_bounds == (0.3, 3.0)
    model = TeamModel.from_scenario(custom)
    assert (model.min_altitude, model.max_altitude) == (0.3, 3.0)


@pytest.mark.parametrize(
    "quadrotors,field",
    [
        ({"max_altitude": 4.0}, "quadrotors.max_altitude"),
        ({"min_altitude": 3.0, "max_altitude": 2.5}, "quadrotors.min_altitude"),
        ({"min_altitude": 1.5}, "quadrotors.initial_positions[2]"),  # the ring's lowest starts at 1.4 m
        ({"max_altitude": 2.0}, "quadrotors.initial_positions[0]"),  # and its highest at 2.6 m
        ({"min_altitude": -0.1}, "quadrotors.min_altitude"),
    ],
)
def test_bad_bounds_are_one_line_errors_naming_the_field(quadrotors, field):
    with pytest.raises(InputError) as caught:
        scenario_from_mapping({"quadrotors": quadrotors})
    message = str(caught.value)
    assert message.startswith(field) and "\n" not in message


def test_penalty_is_zero_inside_and_quadratic_outside():
    scenario = scenario_from_mapping({"quadrotors": {"min_altitude": 0.5, "max_altitude": 3.0}})
    model = TeamModel.from_scenario(scenario)
    mean = np.zeros(model.layout.dim)
    mean[2::3][:3] = [1.0, 0.5, 3.0]
    assert altitude_penalty(model, mean) == 0.0
    mean[2::3][:3] = [0.2, 3.4, 1.0]
    assert altitude_penalty(model, mean) == pytest.approx(0.3**2 + 0.4**2)


def _low_belief(scenario, model):
    """The target right below quadrotor 0, which flies 0.9 m up: the cost of Eq. 6 pulls it down
    at full speed (its noise grows with d^4; below about 0.7 m the footprint gets too small)."""
    n = model.layout.n_quads
    mean = np.zeros(model.layout.dim)
    mean[: 3 * n] = [0.0, 0.0, 0.9, 1.5, 1.5, 2.0, -1.5, -1.5, 2.5]
    return mean, initial_covariance(model, scenario)


def test_the_structured_cost_has_the_same_penalty_and_gradient_as_the_full_problem():
    scenario = scenario_from_mapping({"quadrotors": {"min_altitude": 1.2}})
    spec = spec_from_scenario(scenario)
    mean, cov = _low_belief(scenario, spec.model)
    problem = planning_problem(spec)
    structured = StructuredProblem(spec, mean, cov, 5.0, 0.0, full_active_set(spec.model))
    rng = np.random.default_rng(4)
    for _ in range(3):
        w = rng.uniform(-1, 1, problem.n_controls)
        f, g = problem.cost_and_gradient(w, problem.parameters(mean, cov, 5.0))
        f2, g2 = structured.cost_and_gradient(w)
        assert f2 == pytest.approx(float(f), rel=1e-10)
        np.testing.assert_allclose(g2, np.asarray(g).ravel(), rtol=1e-8, atol=1e-8 * np.abs(g2).max())
    # The penalty is active here: at zero controls quadrotor 0 stays 0.3 m below the clearance.
    terms = problem.terms(np.zeros(problem.n_controls), problem.parameters(mean, cov, 5.0))
    assert float(problem.cost(np.zeros(problem.n_controls), problem.parameters(mean, cov, 5.0))) > float(
        1e6 * np.sum(np.asarray(terms[0]))
    )


@pytest.mark.parametrize("floor", [0.0, 0.8])
def test_the_planner_keeps_its_plan_above_the_clearance(floor):
    """Without a clearance the plan dives to 0.7 m; with 0.8 m it stays above (within 2 mm).
    Eq. 6 without the guard term, which would hold a camera high for the target's sake."""
    scenario = scenario_from_mapping({"quadrotors": {"min_altitude": floor}, "planner": {"guard_time": 0.0}})
    model = TeamModel.from_scenario(scenario)
    planner = make_planner("ours", scenario, model, planner_rng(0))
    mean, cov = _low_belief(scenario, model)
    plan = planner.plan(mean, cov, 0.0)
    altitudes = 0.9 + np.cumsum(plan.controls[:, 0, 2]) * scenario.dt
    if floor == 0.0:
        assert altitudes.min() < 0.75
    else:
        assert altitudes.min() >= floor - 2e-3


def test_hold_altitude_limits_the_vertical_control_only():
    scenario = scenario_from_mapping({"quadrotors": {"min_altitude": 0.5, "max_altitude": 3.0}})
    model = TeamModel.from_scenario(scenario)
    u = np.array([[0.3, -0.2, -1.0], [0.1, 0.2, 1.0], [0.0, 0.0, -1.0]])
    held = model.hold_altitude(np.array([0.55, 2.95, 0.3]), u)
    np.testing.assert_allclose(held[:, :2], u[:, :2])
    # 0.05 m above the floor: at most 0.5 m/s down; 0.05 m below the ceiling: 0.5 m/s up;
    # 0.2 m below the floor: climbs back at full speed.
    np.testing.assert_allclose(held[:, 2], [-0.5, 0.5, 1.0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_true_altitude_of_a_run_stays_within_the_bounds(seed):
    """figure8 took a quadrotor down to 0.18 m (seed 1) and up to 3.42 m; with a clearance of
    0.5 m and a ceiling of 3.0 m no step of a run leaves them, and the planner, not the clip,
    does the work: the estimated altitudes stay within 3 cm of the bounds."""
    base = load_scenario("figure8")
    scenario = base.replace(quadrotors=base.quadrotors.__class__(**{
        **base.quadrotors.__dict__, "min_altitude": 0.5, "max_altitude": 3.0}))  # fmt: skip
    model = TeamModel.from_scenario(scenario)
    log = simulate(scenario, make_planner("ours", scenario, model, planner_rng(seed)), seed, steps=150)
    z = log.quads_true[:, :, 2]
    assert z.min() >= 0.5 and z.max() <= 3.0
    assert log.quads_est[:, :, 2].min() >= 0.47 and log.quads_est[:, :, 2].max() <= 3.03
    assert log.errors.mean() < 0.1
