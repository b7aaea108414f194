"""Eq. 6 (:func:`occtrack.objective.belief_space_cost`) against a plain numpy transcription of the
paper, and the planner's CasADi cost against the numeric function.

The transcription below is written from Hausman et al. 2016 alone (Sec. III-B, III-C, IV):
sequential EKF updates with maximum-likelihood observations (Eqs. 5b, 5c with the
availability matrix, 5d), the camera noise sigma^2 (1 + k^2 d^4) of Sec. IV and the cost of
Eq. 6. It shares no helper with the code it checks. Availability (Eq. 7) is an input of
both: here it comes from shapely's exact occlusion-clipped field of view.
"""

import math

import numpy as np
import pytest

from occtrack.belief import initial_covariance
from occtrack.geometry.reference import signed_distance_in_plane_exact
from occtrack.models import GLOBAL_CAMERA, TARGET, TeamModel
from occtrack.objective import CostWeights, availability_sensing, belief_space_cost, guard_margin_of, guard_miss
from occtrack.scenario import scenario_from_mapping
from occtrack.visibility import availabilities, guard_availabilities
from solvers.problem import planning_problem, spec_from_scenario

SLOPE = 5.0  # 1/m


def _scenario(n, **planner):
    return scenario_from_mapping({"quadrotors": {"count": n}, "planner": planner})


def _pairs(n):
    """(camera, body) with camera None for the global one and body None for the target."""
    pairs = [(None, j) for j in range(n)] + [(i, j) for i in range(n) for j in range(n) if i != j]
    return pairs + [(i, None) for i in range(n)] + [(None, None)]


def _positions(scenario, x, n):
    quads = [x[3 * i : 3 * i + 3] for i in range(n)]
    target = np.array([x[3 * n], x[3 * n + 1], 0.0])
    return quads, target


def shapely_availability(scenario, n):
    """delta = 1 / (1 + exp(slope sd)) per (camera, body) pair of :func:`_pairs`, sd from shapely
    (negative inside the frustum clipped by the other quadrotors' shadows, paper Sec. III-D)."""
    camera_settings = scenario.camera
    from occtrack.geometry.view import ViewGeometry

    view = ViewGeometry.from_camera(camera_settings)
    radius = scenario.quadrotors.body_radius
    glob = np.asarray(scenario.global_camera.position, float)

    def availability(x):
        quads, target = _positions(scenario, x, n)
        deltas = []
        for camera, body in _pairs(n):
            c = glob if camera is None else quads[camera]
            b = target if body is None else quads[body]
            occluders = [quads[k] for k in range(n) if k not in (camera, body)]
            depth = c[2] - b[2]
            sd = max(signed_distance_in_plane_exact(c, b, occluders, view, radius), view.near - depth, depth - view.far)
            deltas.append(0.0 if math.isinf(sd) else 1.0 / (1.0 + math.exp(min(SLOPE * sd, 700.0))))
        return deltas

    return availability


def transcribed_cost(scenario, n, mean, cov, controls, availability, weights):
    """Eq. 6 along the ML belief trajectory, one measurement at a time (Eqs. 5b-5d)."""
    dt = scenario.dt
    dim = 3 * n + 4
    sigma, k = scenario.camera.noise_std, scenario.camera.noise_growth
    A = np.eye(dim)
    A[3 * n, 3 * n + 2] = A[3 * n + 1, 3 * n + 3] = dt  # constant-velocity target
    Q = np.zeros((dim, dim))
    Q[: 3 * n, : 3 * n] = (scenario.quadrotors.motion_noise_std * dt) ** 2 * np.eye(3 * n)
    G = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]])  # white acceleration
    Q[3 * n :, 3 * n :] = scenario.target.accel_std**2 * G @ G.T
    glob = np.asarray(scenario.global_camera.position, float)
    total = 0.0
    for u in controls:
        mean = A @ mean + np.concatenate([dt * u, np.zeros(4)])
        cov = A @ cov @ A.T + Q  # Eq. 5d
        deltas = availability(mean)
        quads, target = _positions(scenario, mean, n)
        for (camera, body), delta in zip(_pairs(n), deltas, strict=True):
            H = np.zeros((3, dim))
            if body is None:
                H[0, 3 * n] = H[1, 3 * n + 1] = 1.0
            else:
                H[:, 3 * body : 3 * body + 3] = np.eye(3)
            if camera is not None:
                H[:, 3 * camera : 3 * camera + 3] -= np.eye(3)
            d = np.linalg.norm((target if body is None else quads[body]) - (glob if camera is None else quads[camera]))
            R = sigma**2 * (1 + k**2 * d**4) * np.eye(3)
            D = delta * np.eye(3)
            K = cov @ H.T @ D @ np.linalg.inv(D @ H @ cov @ H.T @ D + R) @ D  # Eq. 5c
            cov = (np.eye(dim) - K @ H) @ cov  # Eq. 5b
        collision = sum(
            max(weights.collision_distance_sq - np.sum((quads[j] - quads[i]) ** 2), 0.0)
            for i in range(n)
            for j in range(i + 1, n)
        )
        total += (
            weights.alpha * (cov[3 * n, 3 * n] + cov[3 * n + 1, 3 * n + 1])
            + weights.beta * collision
            + weights.gamma * u @ u
        )
    return total


def _belief(scenario, model, rng, spread=0.3):
    n = model.layout.n_quads
    mean = np.zeros(model.layout.dim)
    mean[: 3 * n] = np.asarray(scenario.quadrotors.start_positions()).ravel() + rng.normal(0, spread, 3 * n)
    mean[3 * n : 3 * n + 2] = rng.normal(0, 0.5, 2)
    mean[3 * n + 2 :] = rng.normal(0, 0.3, 2)
    return mean, initial_covariance(model, scenario) * rng.uniform(0.5, 3.0)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_belief_space_cost_matches_the_papers_sequential_updates(n):
    scenario = _scenario(n)
    model = TeamModel.from_scenario(scenario)
    weights = CostWeights.from_settings(scenario.planner)
    availability = shapely_availability(scenario, n)
    rng = np.random.default_rng(10 + n)
    partial = 0
    for _ in range(6):
        mean, cov = _belief(scenario, model, rng)
        controls = list(rng.uniform(-1, 1, (3, 3 * n)))
        partial += any(0.05 < d < 0.95 for d in availability(mean))
        expected = transcribed_cost(scenario, n, mean, cov, controls, availability, weights)
        terms = belief_space_cost(
            model, weights, mean, cov, controls, availability_sensing(model, weights, availability)
        )
        assert float(terms.total) == pytest.approx(expected, rel=1e-9)
        assert len(terms.traces) == 3 and all(t > 0 for t in terms.traces)
    assert partial >= 1  # some bodies were on the soft edge of a view, not only fully in or out


def test_no_measurement_means_the_prediction_alone():
    """With every availability 0 the trace grows by the process noise alone (Eq. 5d)."""
    scenario = _scenario(2)
    model = TeamModel.from_scenario(scenario)
    weights = CostWeights(alpha=1.0, beta=0.0, gamma=0.0)
    mean, cov = _belief(scenario, model, np.random.default_rng(0))
    terms = belief_space_cost(
        model,
        weights,
        mean,
        cov,
        [np.zeros(6)],
        availability_sensing(model, weights, lambda x: [0.0] * len(model.measurements)),
    )
    dt, var = scenario.dt, scenario.target.accel_std**2
    t = 6
    expected = sum(
        cov[t + a, t + a] + 2 * dt * cov[t + a, t + 2 + a] + dt**2 * cov[t + 2 + a, t + 2 + a] + var * dt**4 / 4
        for a in range(2)
    )
    assert float(terms.total) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("horizon", [1, 2, 4])
def test_the_planners_casadi_cost_is_the_numeric_belief_space_cost(horizon):
    scenario = _scenario(3, horizon=horizon)
    spec = spec_from_scenario(scenario)
    problem = planning_problem(spec)
    model = spec.model
    rng = np.random.default_rng(horizon)
    for _ in range(4):
        mean, cov = _belief(scenario, model, rng)
        w = rng.uniform(-1, 1, problem.n_controls)
        controls = list(w.reshape(horizon, -1))
        terms = belief_space_cost(
            model,
            spec.weights,
            mean,
            cov,
            controls,
            availability_sensing(model, spec.weights, lambda x: availabilities(model, x, 20.0)),
            lambda x: guard_miss(model, guard_availabilities(model, x, 20.0, guard_margin_of(model, x, 0.5))),
        )
        weights = spec.weights
        assert weights.guard == pytest.approx(1e6 * 0.0045) and weights.guard_time == 0.5  # defaults
        assert weights.guard_occlusions is True
        p = problem.parameters(mean, cov, 20.0)
        assert float(problem.cost(w, p)) == pytest.approx(float(terms.total), rel=1e-10)
        traces, collision, effort = problem.terms(w, p)
        np.testing.assert_allclose(np.asarray(traces).ravel(), [float(t) for t in terms.traces], rtol=1e-10)
        assert float(effort) == pytest.approx(float(w @ w), rel=1e-12)


def test_the_guard_term_in_closed_form():
    """``guard_margin_of``: the distance covered in guard_time at the estimated speed, capped at
    the widest view's half-width at its far plane; ``guard_miss``: the product of 1 - delta;
    the weight alpha * guard_weight, off with guard_time 0."""
    from dataclasses import replace

    from occtrack.objective import GUARD_MAX_SHARE

    scenario = _scenario(3, horizon=2)
    model = spec_from_scenario(scenario).model
    mean = np.zeros(model.layout.dim)
    t = model.layout.target.start
    mean[t + 2 : t + 4] = [0.6, 0.8]  # 1 m/s
    assert float(guard_margin_of(model, mean, 0.5)) == pytest.approx(0.5)
    cap = GUARD_MAX_SHARE * max(v.far * min(v.tan_half_x, v.tan_half_y) for v in model.quad_views)
    assert float(guard_margin_of(model, mean, 10.0)) == pytest.approx(cap)
    assert guard_miss(model, [0.2, 0.5, 0.9]) == pytest.approx(0.8 * 0.5 * 0.1)
    weights = CostWeights.from_settings(scenario.planner)
    assert weights.guard == pytest.approx(scenario.planner.alpha * scenario.planner.guard_weight)
    off = CostWeights.from_settings(replace(scenario.planner, guard_time=0.0))
    assert off.guard == 0.0 and off.guard_time == 0.0
    # A camera right above a target at rest, low enough that its footprint is narrow: the guard
    # availability is the Eq. 7 availability with the margin, the product over the three cameras.
    mean[t + 2 : t + 4] = 0.0
    deltas = guard_availabilities(model, mean, 5.0, 0.3)
    assert len(deltas) == model.layout.n_quads
    shifted = availabilities(model, mean, 5.0, target_margin=0.3)
    target_rows = [k for k, m in enumerate(model.measurements) if m.body == TARGET and m.camera != GLOBAL_CAMERA]
    np.testing.assert_allclose([float(d) for d in deltas], [float(shifted[k]) for k in target_rows], rtol=1e-12)


def test_the_guard_through_the_frusta_alone():
    """``planner.guard_occlusions = false``: the CasADi cost is Eq. 6 with the guard's
    availabilities through the frusta alone (computed here numerically, independently), it
    differs from the guard through the shadows where a teammate hides the target, and the
    structured evaluation has the same cost and gradient."""
    from solvers.pruning import full_active_set
    from solvers.structured import StructuredProblem

    # Quadrotor 1 right above the target, quadrotor 0 above it: 0 sees the target only past 1's shadow.
    scenario = scenario_from_mapping(
        {
            "quadrotors": {"count": 3, "initial_positions": [[0.0, 0.0, 2.6], [0.0, 0.02, 1.2], [1.5, -1.0, 2.0]]},
            "planner": {"guard_occlusions": False},
        }
    )
    spec = spec_from_scenario(scenario)
    assert spec.weights.guard_occlusions is False
    problem = planning_problem(spec)
    model = spec.model
    mean = np.zeros(model.layout.dim)
    mean[:9] = np.asarray(scenario.quadrotors.start_positions()).ravel()
    mean[9:13] = [0.0, 0.0, 0.4, 0.1]
    cov = initial_covariance(model, scenario)
    w = np.zeros(problem.n_controls)
    controls = list(w.reshape(spec.horizon, -1))
    sensing = availability_sensing(model, spec.weights, lambda x: availabilities(model, x, 5.0))

    def guard(occlusions):
        return lambda x: guard_miss(
            model, guard_availabilities(model, x, 5.0, guard_margin_of(model, x, 0.5), occlusions=occlusions)
        )

    frusta = belief_space_cost(model, spec.weights, mean, cov, controls, sensing, guard(False))
    shadows = belief_space_cost(model, spec.weights, mean, cov, controls, sensing, guard(True))
    p = problem.parameters(mean, cov, 5.0)
    assert float(problem.cost(w, p)) == pytest.approx(float(frusta.total), rel=1e-10)
    assert float(shadows.total) > float(frusta.total) * (1 + 1e-3)  # the shadow hides it from camera 0
    structured = StructuredProblem(spec, mean, cov, 5.0, 0.0, full_active_set(model))
    rng = np.random.default_rng(11)
    for trial in [w, *rng.uniform(-1, 1, (2, problem.n_controls))]:
        f, g = problem.cost_and_gradient(trial, p)
        f2, g2 = structured.cost_and_gradient(trial)
        assert f2 == pytest.approx(float(f), rel=1e-10)
        np.testing.assert_allclose(g2, np.asarray(g).ravel(), rtol=1e-8, atol=1e-8 * np.abs(g2).max())


def test_the_guard_through_the_shadows_is_the_same_in_the_structured_evaluation():
    """``planner.guard_occlusions = true`` (the default): the structured evaluation's guard (availability
    kernels with occluder slots) has the full problem's cost and gradient."""
    from solvers.pruning import full_active_set
    from solvers.structured import StructuredProblem

    scenario = scenario_from_mapping({"quadrotors": {"count": 4}, "planner": {"guard_occlusions": True}})
    spec = spec_from_scenario(scenario)
    assert spec.weights.guard_occlusions is True
    problem = planning_problem(spec)
    rng = np.random.default_rng(12)
    mean, cov = _belief(scenario, spec.model, rng)
    structured = StructuredProblem(spec, mean, cov, 5.0, 0.0, full_active_set(spec.model))
    p = problem.parameters(mean, cov, 5.0)
    for w in rng.uniform(-1, 1, (3, problem.n_controls)):
        f, g = problem.cost_and_gradient(w, p)
        f2, g2 = structured.cost_and_gradient(w)
        assert f2 == pytest.approx(float(f), rel=1e-10)
        np.testing.assert_allclose(g2, np.asarray(g).ravel(), rtol=1e-8, atol=1e-8 * np.abs(g2).max())
