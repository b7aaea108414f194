"""The compiled covariance recursion and penalties (solvers/covariance_numba.py) against their
numpy references (solvers/covariance_adjoint.py, solvers/structured.py), and the adjoint
against central finite differences of the traces."""

import numpy as np
import pytest

from occtrack.belief import initial_covariance
from occtrack.scenario import scenario_from_mapping
from solvers.covariance_adjoint import InformationPattern, _target_transition, covariance_backward, covariance_forward
from solvers.covariance_numba import collision_and_altitude, covariance_cost_and_seeds
from solvers.problem import spec_from_scenario
from solvers.pruning import full_active_set
from solvers.structured import _altitude, _collision


def _case(n, horizon, seed):
    scenario = scenario_from_mapping({"quadrotors": {"count": n, "layout": "grid"}, "planner": {"horizon": horizon}})
    spec = spec_from_scenario(scenario)
    model = spec.model
    rng = np.random.default_rng(seed)
    root = rng.normal(size=(model.layout.dim, model.layout.dim)) * 0.05
    cov = initial_covariance(model, scenario) + root @ root.T  # correlated, positive definite
    rows = full_active_set(model, spec.occlusions).measurements
    kept = np.sort(rng.choice(rows, size=max(1, (3 * len(rows)) // 4), replace=False))  # a pruned set
    pattern = InformationPattern.of(model, kept)
    weights = rng.uniform(0.0, 400.0, (horizon, len(kept))) * (rng.uniform(size=(horizon, len(kept))) < 0.8)
    t = model.layout.target.start
    return model, cov, pattern, weights, np.array([t, t + 1]), spec.weights.alpha


def _compiled(model, cov, pattern, weights, target_rows, alpha, gradient=True):
    block, D = _target_transition(model)
    return covariance_cost_and_seeds(
        cov, np.ascontiguousarray(model.process_noise), block.start, np.ascontiguousarray(D),
        pattern.beta.astype(np.int64), pattern.kappa.astype(np.int64), weights, target_rows.astype(np.int64),
        float(alpha), gradient,
    )  # fmt: skip


@pytest.mark.parametrize(("n", "horizon", "seed"), [(3, 2, 0), (3, 4, 1), (10, 2, 2), (10, 3, 3)])
def test_compiled_recursion_equals_the_numpy_reference(n, horizon, seed):
    model, cov, pattern, weights, target_rows, alpha = _case(n, horizon, seed)
    informations = [pattern.information(weights[k]) for k in range(horizon)]
    forward = covariance_forward(model, cov, informations, target_rows)
    seeds = np.stack(covariance_backward(model, forward, [pattern] * horizon, alpha, target_rows))
    traces, compiled_seeds = _compiled(model, cov, pattern, weights, target_rows, alpha)
    np.testing.assert_allclose(traces, forward.traces, rtol=1e-10, atol=0)
    np.testing.assert_allclose(compiled_seeds, seeds, rtol=1e-8, atol=1e-10 * np.abs(seeds).max())
    no_gradient = _compiled(model, cov, pattern, weights, target_rows, alpha, gradient=False)
    np.testing.assert_array_equal(no_gradient[0], traces)
    assert not np.any(no_gradient[1])


def test_compiled_seeds_are_the_derivatives_of_the_traces():
    """Central differences of alpha * sum_k tr(T F_k T^T) in every weight of a few measurements."""
    model, cov, pattern, weights, target_rows, alpha = _case(3, 3, 4)
    _, seeds = _compiled(model, cov, pattern, weights, target_rows, alpha)
    step = 1e-4
    for k, m in [(0, 0), (1, 3), (2, len(pattern.beta) - 1), (0, len(pattern.beta) // 2)]:
        plus, minus = weights.copy(), weights.copy()
        plus[k, m] += step
        minus[k, m] -= step
        difference = (
            alpha
            * (
                _compiled(model, cov, pattern, plus, target_rows, alpha, False)[0].sum()
                - _compiled(model, cov, pattern, minus, target_rows, alpha, False)[0].sum()
            )
            / (2 * step)
        )
        assert seeds[k, m] == pytest.approx(difference, rel=1e-5, abs=1e-9 * alpha)


def test_compiled_penalties_equal_the_numpy_forms():
    rng = np.random.default_rng(5)
    h, n = 3, 7
    quads = rng.uniform(-1.0, 1.0, (h, n, 3)) * [1.0, 1.0, 0.8] + [0.0, 0.0, 0.9]  # some close pairs, some low
    first, second = np.triu_indices(n, 1)
    incidence = np.zeros((len(first), n))
    incidence[np.arange(len(first)), first] = 1.0
    incidence[np.arange(len(first)), second] = -1.0
    for floor, ceiling in [(0.5, 1.4), (0.3, np.inf)]:
        collision, collision_grad, altitude, altitude_grad = collision_and_altitude(quads, 0.5, floor, ceiling)
        reference, reference_grad = _collision(quads, (first, second), incidence, 0.5)
        assert collision == pytest.approx(reference, rel=1e-12) and reference > 0
        np.testing.assert_allclose(collision_grad, reference_grad, rtol=1e-12, atol=1e-14)
        reference, reference_grad = _altitude(quads[..., 2], floor, ceiling)
        assert altitude == pytest.approx(reference, rel=1e-12) and reference > 0
        np.testing.assert_allclose(altitude_grad, reference_grad, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize(("n", "layout", "seed"), [(3, "ring", 0), (10, "ring", 1), (12, "grid", 2)])
def test_structured_cost_and_gradient_equal_with_and_without_numba(n, layout, seed, monkeypatch):
    """The whole evaluation (means, gathers, kernels, recursion, scatter, chain to the controls)
    compiled and in numpy, on a pruned active set and random controls in the box."""
    import solvers.covariance_adjoint as covariance_adjoint
    from solvers.pruning import PruningSettings, active_set
    from solvers.structured import StructuredProblem

    scenario = scenario_from_mapping({"quadrotors": {"count": n, "layout": layout}, "planner": {"horizon": 2}})
    spec = spec_from_scenario(scenario)
    rng = np.random.default_rng(seed)
    model = spec.model
    mean = np.zeros(model.layout.dim)
    mean[: 3 * n] = np.asarray(scenario.quadrotors.start_positions()).ravel() + rng.normal(0, 0.2, 3 * n)
    mean[3 * n : 3 * n + 2] = rng.normal(0, 0.4, 2)
    mean[3 * n + 2 :] = rng.normal(0, 0.4, 2)
    cov = initial_covariance(model, scenario)
    slope = scenario.planner.availability_slope
    active = active_set(model, mean, cov, 2, slope, 0.1, PruningSettings(), spec.occlusions)
    controls = [rng.uniform(-1, 1, 3 * n * 2) * model.max_speed for _ in range(4)]

    def evaluate():
        problem = StructuredProblem(spec, mean, cov, slope, 0.1, active)
        return [problem.cost_and_gradient(w) for w in controls] + [(problem.cost(controls[0]), None)]

    assert covariance_adjoint.numba_module() is not None
    compiled = evaluate()
    monkeypatch.setattr(covariance_adjoint, "_compiled", False)
    assert covariance_adjoint.numba_module() is None and covariance_adjoint.structured_numba() is None
    reference = evaluate()
    for (cost, grad), (cost_ref, grad_ref) in zip(compiled, reference, strict=True):
        assert cost == pytest.approx(cost_ref, rel=1e-11)
        if grad_ref is not None:
            np.testing.assert_allclose(grad, grad_ref, rtol=1e-9, atol=1e-11 * np.abs(grad_ref).max())
