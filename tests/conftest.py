import numpy as np
import pytest

from occtrack.models import TeamModel
from occtrack.scenario import Scenario


@pytest.fixture
def scenario() -> Scenario:
    return Scenario()


@pytest.fixture
def model(scenario) -> TeamModel:
    return TeamModel.from_scenario(scenario)


def random_spd(rng: np.random.Generator, dim: int, scale: float = 1.0) -> np.ndarray:
    root = rng.normal(size=(dim, dim))
    return scale * (root @ root.T / dim + 0.1 * np.eye(dim))


def assert_structured_matches_full(problem, structured, mean, cov, rng, draws=3):
    """Cost and gradient of the structured Eq. 6 equal the full CasADi problem's at ``draws``
    random controls (slope 5 1/m, margin 0.05 m, the parameters ``structured`` was built with)."""
    for _ in range(draws):
        w = rng.uniform(-1, 1, problem.n_controls)
        f, g = problem.cost_and_gradient(w, problem.parameters(mean, cov, 5.0, 0.05))
        f2, g2 = structured.cost_and_gradient(w)
        assert f2 == pytest.approx(float(f), rel=1e-10)
        np.testing.assert_allclose(g2, np.asarray(g).ravel(), rtol=1e-8, atol=1e-8 * np.abs(g2).max())
