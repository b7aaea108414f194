"""The estimator registry, the Estimator protocol, the typed choices and the module graph of PF-UCLT."""

import json

import numpy as np
import pytest

from occtrack.errors import InputError
from occtrack.pfuclt import choices
from occtrack.pfuclt.baselines.ekf import EKFSettings, JointEKF
from occtrack.pfuclt.baselines.independent import IndependentPFs
from occtrack.pfuclt.estimator import Estimator, StepInput, StepResult
from occtrack.pfuclt.filter import PFUCLT, FilterSettings
from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.methods import ESTIMATORS, METHODS, make_settings, register_estimator
from occtrack.pfuclt.runner import run_method
from occtrack.pfuclt.stepping import RunResult, start_time

UNKNOWN = "unknown method 'nope'; choose one of pfuclt, naive, independent, ekf, mmgo"


@pytest.fixture(scope="module")
def small():
    return generate(GeneratorSettings(robots=2, duration=2.0), np.random.default_rng(4))


def test_registry_lists_every_method_in_order():
    assert METHODS == ("pfuclt", "naive", "independent", "ekf", "mmgo")
    assert [name for name, entry in ESTIMATORS.items() if entry.batch] == ["independent", "mmgo"]


def test_unknown_method_is_one_clear_input_error(small):
    for call in (lambda: run_method(small, "nope", 0), lambda: make_settings("nope", 10)):
        with pytest.raises(InputError) as info:
            call()
        assert str(info.value) == UNKNOWN


def test_a_registered_factory_is_a_method(small):
    class Still:
        """Every robot at its prior, the object at its prior: the smallest Estimator."""

        def __init__(self, ds):
            self.poses = np.asarray([ds.meta.initial_poses[r] for r in ds.meta.robots])
            self.object_position = np.asarray(ds.meta.initial_object)

        def step(self, inp: StepInput) -> StepResult:
            return StepResult(inp.t, self.poses, self.object_position, inp.has_observations)

    register_estimator("still-test")(lambda ds, seed, options: Still(ds))
    try:
        with pytest.raises(ValueError, match="registered twice"):
            register_estimator("still-test")(lambda ds, seed, options: Still(ds))
        result = run_method(small, "still-test", 0)
    finally:
        del ESTIMATORS["still-test"]
    assert isinstance(result, RunResult) and result.robots.shape == (len(result.t), 2, 3)
    np.testing.assert_array_equal(result.object_position, np.tile(small.meta.initial_object, (len(result.t), 1)))


def test_the_estimators_follow_the_protocol(small):
    landmarks, t0 = small.landmark_xy(), start_time(small)
    settings = FilterSettings(particles=10)
    for estimator in (
        PFUCLT(small.meta, landmarks, settings, np.random.default_rng(0), t0),
        JointEKF(small.meta, landmarks, EKFSettings(), t0),
        IndependentPFs(small.meta, landmarks, settings, np.random.default_rng(0), t0),
    ):
        assert isinstance(estimator, Estimator)


def test_choices_keep_their_user_facing_strings():
    assert choices.values(choices.OdometryModel) == ("variance", "linear-std")
    assert choices.values(choices.ObjectModel) == ("constant-velocity", "random-acceleration", "regressed-velocity")
    assert choices.values(choices.Resampling) == ("low-variance", "multinomial", "keep-best-half")
    assert choices.values(choices.ObjectLikelihood) == ("product", "sum")
    assert choices.values(choices.ObjectRecovery) == ("gaussian", "box")
    assert choices.values(choices.RobotRecovery) == ("landmarks", "none")
    assert choices.values(choices.Fusion) == ("average", "weight-sum", "inverse-trace", "best", "best-inverse-trace")
    assert choices.values(choices.DropKind) == ("comm", "vision")
    assert choices.values(choices.FailureScenario) == (
        "permanent-comm",
        "temporary-comm",
        "permanent-vision",
        "temporary-vision",
    )
    settings = FilterSettings(odometry_model="linear-std", resampling="keep-best-half")
    assert settings.odometry_model is choices.OdometryModel.LINEAR_STD
    written = json.dumps(vars(settings))  # as summary.json writes the settings
    assert '"odometry_model": "linear-std"' in written and '"resampling": "keep-best-half"' in written
    with pytest.raises(ValueError) as info:
        FilterSettings(odometry_model="gaussian")
    assert str(info.value) == "unknown odometry model 'gaussian'; choose one of ('variance', 'linear-std')"


def test_runner_and_baselines_do_not_import_each_other():
    """The stepping helpers sit below both: no cycle, counting function-level imports."""
    grimp = pytest.importorskip("grimp")
    graph = grimp.build_graph("occtrack")
    below = [
        "occtrack.pfuclt.stepping",
        "occtrack.pfuclt.estimator",
        "occtrack.pfuclt.filter",
        "occtrack.pfuclt.baselines.ekf",
        "occtrack.pfuclt.baselines.independent",
        "occtrack.pfuclt.baselines.mmgo",
    ]
    for module in below:
        assert not graph.chain_exists(importer=module, imported="occtrack.pfuclt.runner"), module
        assert not graph.chain_exists(importer=module, imported="occtrack.pfuclt.methods"), module
    for module in sorted(m for m in graph.modules if m.startswith("occtrack.pfuclt")):
        for imported in graph.find_modules_directly_imported_by(module):
            assert not graph.chain_exists(importer=imported, imported=module), (module, imported)
