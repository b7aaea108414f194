"""Pair pruning (solvers/pruning.py) and the structured evaluation of Eq. 6 (solvers/structured.py).

Conservativeness is checked against dense samples of the reachable states (controls drawn in
the box and at its corners, every step of the horizon) with the full occlusion-aware signed
distance; the structured cost against the full CasADi problem and central finite differences.
"""

import numpy as np
import pytest

from occtrack.belief import initial_covariance
from occtrack.geometry.bounds import frustum_distance_lower_bound, shadow_term_upper_bound
from occtrack.geometry.view import availability, shadow_disc, signed_distance_to_view
from occtrack.models import TARGET
from occtrack.scenario import scenario_from_mapping
from occtrack.visibility import occluder_indices, signed_distances_numeric
from solvers.mpc import BeliefSpacePlanner, PlannerOptions
from solvers.problem import planning_problem, spec_from_scenario
from solvers.pruning import PruningSettings, active_set, full_active_set, reach_boxes
from solvers.structured import StructuredProblem

SLOPE = 5.0  # 1/m, the scenarios' availability slope
MARGIN = 0.12  # m, a target margin


def _scenario(n, layout="grid", horizon=2, **quads):
    return scenario_from_mapping(
        {"quadrotors": {"count": n, "layout": layout, **quads}, "planner": {"horizon": horizon}}
    )


def _belief(spec, scenario, rng, spread=0.25):
    n = spec.model.layout.n_quads
    mean = np.zeros(spec.model.layout.dim)
    mean[: 3 * n] = np.asarray(scenario.quadrotors.start_positions()).ravel() + rng.normal(0, spread, 3 * n)
    mean[3 * n : 3 * n + 2] = rng.normal(0, 0.6, 2)
    mean[3 * n + 2 :] = rng.normal(0, 0.5, 2)
    return mean, initial_covariance(spec.model, scenario) * rng.uniform(0.5, 3.0)


def _reachable_means(spec, mean, rng, samples):
    """Planned means (samples, h, dim) for controls uniform in the box and at its corners."""
    model, h = spec.model, spec.horizon
    m = 3 * model.layout.n_quads
    controls = rng.uniform(-1, 1, (samples, h, m)) * model.max_speed
    controls[: samples // 2] = np.sign(controls[: samples // 2]) * model.max_speed
    means = np.empty((samples, h, model.layout.dim))
    for s in range(samples):
        x = mean
        for k in range(h):
            x = model.transition @ x + model.control_matrix @ controls[s, k]
            means[s, k] = x
    return means.reshape(samples * h, -1)


def test_bounds_hold_at_dense_samples_of_their_boxes():
    """The frustum bound is below the signed distance (with or without occluders) and the
    shadow bound above every active shadow term, at points sampled inside random boxes."""
    scenario = _scenario(3)
    spec = spec_from_scenario(scenario)
    view, radius = spec.model.view, spec.model.body_radius
    rng = np.random.default_rng(11)
    for _ in range(60):
        centre = np.array([[0, 0, 2.6], [0.3, 0.2, 1.0], [0.1, 0.1, 1.8]]) + rng.normal(0, 0.4, (3, 3))
        half = rng.uniform(0.0, 0.5, (3, 3))
        lo, hi = centre - half, centre + half
        sd_lo = frustum_distance_lower_bound(lo[0], hi[0], lo[1], hi[1], view)
        term_hi = shadow_term_upper_bound(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], radius)
        points = rng.uniform(lo, hi, (400, 3, 3))
        for camera, body, occluder in points:
            assert signed_distance_to_view(camera, body, [], view, radius) >= sd_lo - 1e-12
            assert signed_distance_to_view(camera, body, [occluder], view, radius) >= sd_lo - 1e-12
            sx, sy, sr, active = shadow_disc(camera, occluder, body[2], radius)
            if active:
                term = sr - np.hypot(body[0] - camera[0] - sx, body[1] - camera[1] - sy)
                assert term <= term_hi + 1e-12


@pytest.mark.parametrize("layout,n,seed", [("grid", 9, 0), ("grid", 16, 1), ("ring", 6, 2)])
def test_pruning_is_conservative_at_every_reachable_state(layout, n, seed):
    """A pruned measurement's availability stays below the threshold at every sampled reachable
    state, and a kept measurement's signed distance with its kept occluders equals the full one."""
    scenario = _scenario(n, layout)
    spec = spec_from_scenario(scenario)
    model = spec.model
    rng = np.random.default_rng(seed)
    settings = PruningSettings()
    for _ in range(3):
        mean, cov = _belief(spec, scenario, rng)
        active = active_set(model, mean, cov, spec.horizon, SLOPE, MARGIN, settings)
        kept = set(active.measurements.tolist())
        pruned = [i for i in range(len(model.measurements)) if i not in kept]
        occluders = dict(zip(active.measurements.tolist(), active.occluders, strict=True))
        states = _reachable_means(spec, mean, rng, 500)
        lo, hi = reach_boxes(model, mean, cov, spec.horizon, settings.sigmas)
        n_q = model.layout.n_quads
        assert np.all(states[:, : 3 * n_q].reshape(-1, n_q, 3) >= lo[:n_q] - 1e-12)
        assert np.all(states[:, : 3 * n_q].reshape(-1, n_q, 3) <= hi[:n_q] + 1e-12)
        sds = np.array([signed_distances_numeric(model, x) for x in states])
        shift = np.array([MARGIN if m.body == TARGET else 0.0 for m in model.measurements])
        deltas = availability(sds + shift, SLOPE)
        if pruned:
            assert deltas[:, pruned].max() < settings.threshold
        columns = states.T  # every coordinate over all sampled states
        for index in kept:
            m = model.measurements[index]
            camera, body = model.camera_position(columns, m.camera), model.body_position(columns, m.body)
            few = [model.body_position(columns, k) for k in occluders[index]]
            sd = signed_distance_to_view(camera, body, few, model.view, model.body_radius)
            np.testing.assert_allclose(np.broadcast_to(sd, len(states)), sds[:, index], rtol=0, atol=1e-12)
        assert active.pruned_fraction > 0.0 or layout == "ring"
        assert active.occluder_terms < sum(len(occluder_indices(model, m)) for m in model.measurements)


@pytest.mark.parametrize("occlusions,horizon", [(True, 2), (True, 3), (False, 2)])
def test_structured_cost_equals_the_full_problem_when_nothing_is_pruned(occlusions, horizon):
    scenario = _scenario(4, "ring", horizon)
    spec = spec_from_scenario(scenario, occlusions=occlusions)
    problem = planning_problem(spec)
    rng = np.random.default_rng(3)
    for _ in range(4):
        mean, cov = _belief(spec, scenario, rng)
        structured = StructuredProblem(spec, mean, cov, SLOPE, MARGIN, full_active_set(spec.model, occlusions))
        p = problem.parameters(mean, cov, SLOPE, MARGIN)
        for _ in range(3):
            w = rng.uniform(-1, 1, problem.n_controls)
            f, g = problem.cost_and_gradient(w, p)
            f2, g2 = structured.cost_and_gradient(w)
            assert f2 == pytest.approx(float(f), rel=1e-10)
            g = np.asarray(g).ravel()
            np.testing.assert_allclose(g2, g, rtol=1e-8, atol=1e-8 * np.abs(g).max())


def test_pruned_gradient_matches_central_finite_differences():
    scenario = _scenario(6)
    spec = spec_from_scenario(scenario)
    rng = np.random.default_rng(4)
    mean, cov = _belief(spec, scenario, rng)
    structured = StructuredProblem(spec, mean, cov, SLOPE, MARGIN, active_set(spec.model, mean, cov, 2, SLOPE, MARGIN))
    agreed = 0
    for _ in range(4):
        w = rng.uniform(-1, 1, structured.n_controls)
        _, g = structured.cost_and_gradient(w)
        step = 1e-6
        fd = np.array(
            [(structured.cost(w + step * e) - structured.cost(w - step * e)) / (2 * step) for e in np.eye(len(w))]
        )
        agreed += np.allclose(fd, g, rtol=1e-4, atol=1e-4 * (1 + np.abs(g).max()))
    assert agreed >= 3  # a kink of the piecewise-smooth signed distance within +-step is rare


def test_pruned_cost_is_within_tolerance_of_the_full_cost_at_the_plan():
    """At the plan of the pruned problem, the pruned and the full costs agree to 1e-3 relative
    (a pruned measurement's weight is at most threshold^2 of a visible one's)."""
    scenario = _scenario(9)
    spec = spec_from_scenario(scenario)
    problem = planning_problem(spec)
    rng = np.random.default_rng(5)
    planner = BeliefSpacePlanner("ours", spec, 1.0, SLOPE, options=PlannerOptions(pruning="on"))
    for _ in range(4):
        mean, cov = _belief(spec, scenario, rng)
        plan = planner.plan(mean, cov, 0.0)
        w = plan.controls.ravel()
        assert np.abs(w).max() <= 1.0 and planner.last_active.pruned_fraction > 0.2
        full = float(problem.cost(w, problem.parameters(mean, cov, SLOPE, 0.0)))
        assert plan.stats.cost == pytest.approx(full, rel=1e-3)


def test_compiled_kernels_equal_the_interpreted_ones(tmp_path, monkeypatch):
    """The C kernels (solvers/kernel_cache.py) give the interpreter's values; without a compiler
    the interpreted kernel is used."""
    from solvers import kernel_cache
    from solvers.sensing_kernels import MappedKernel, weight_kernel

    model = spec_from_scenario(_scenario(4)).model
    rng = np.random.default_rng(6)
    outputs = []
    for compiled in (False, True):
        kernel = MappedKernel(model, 3, 50, compiled)
        camera, body, occluders, margin = kernel.views(50)
        camera[:] = rng.uniform([-1, -1, 2], [1, 1, 3], (50, 3)) if not outputs else outputs[0][0]
        body[:] = rng.uniform([-1, -1, 0], [1, 1, 1.5], (50, 3)) if not outputs else outputs[0][1]
        occluders[:] = rng.uniform([-1, -1, 1], [1, 1, 2.5], (50, 3, 3)) if not outputs else outputs[0][2]
        margin[:] = 0.1
        kernel.slope[0] = SLOPE
        outputs.append((camera.copy(), body.copy(), occluders.copy(), [a.copy() for a in kernel.evaluate(50)]))
    for interpreted, native in zip(outputs[0][3], outputs[1][3], strict=True):
        np.testing.assert_allclose(native, interpreted, rtol=1e-13, atol=1e-13)
    monkeypatch.setattr(kernel_cache, "_compiler", lambda: None)
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        function = kernel_cache.compiled(weight_kernel(model, 2))
    assert function.name() == "weight2"
