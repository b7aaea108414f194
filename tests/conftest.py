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
