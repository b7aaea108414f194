"""Per-camera settings: each quadrotor's camera and the global one may differ, and the global
camera may be absent. Checked against closed-form footprints and noise."""

import math
import re

import numpy as np
import pytest

from occtrack.errors import InputError
from occtrack.models import GLOBAL_CAMERA, TeamModel
from occtrack.scenario import load_scenario, scenario_from_mapping
from occtrack.sim.run import planner_rng, simulate
from occtrack.visibility import signed_distance_function, signed_distances_numeric, true_visibility
from solvers import make_planner
from solvers.problem import planning_problem, spec_from_scenario
from solvers.pruning import full_active_set
from solvers.structured import StructuredProblem
from tests.conftest import assert_structured_matches_full

MIXED = {
    "quadrotors": {
        "count": 3,
        "initial_positions": [[0.0, 0.0, 2.0], [3.0, 0.0, 2.5], [-3.0, 0.0, 1.5]],
        "cameras": [{"half_angle_x": 0.5, "half_angle_y": 0.2}, {"noise_std": 0.05, "noise_growth": 2.0}, {}],
    },
    "global_camera": {"far": 8.0, "half_angle_x": 0.6, "half_angle_y": 0.6},
}


def _state(model, quads, target):
    x = np.zeros(model.layout.dim)
    x[model.layout.quads] = np.asarray(quads, float).ravel()
    x[model.layout.target_position] = target
    return x


def _sd(model, x, label):
    index = [m.label for m in model.measurements].index(label)
    return signed_distances_numeric(model, x)[index]


def test_each_camera_has_its_own_footprint_in_closed_form():
    scenario = scenario_from_mapping(MIXED)
    model = TeamModel.from_scenario(scenario)
    quads = [[0.0, 0.0, 2.0], [3.0, 0.0, 2.5], [-3.0, 0.0, 1.5]]
    # Quadrotor 0 at 2 m with half angles 0.5 / 0.2 rad: its footprint is 2 tan(0.5) by 2 tan(0.2) half-wide.
    half_x, half_y = 2.0 * math.tan(0.5), 2.0 * math.tan(0.2)
    for dx, dy in [(0.3, 0.1), (0.9, 0.0), (0.0, 0.35), (1.2, 0.0), (0.0, 0.5)]:
        x = _state(model, quads, [dx, dy])
        inside = max(abs(dx) - half_x, abs(dy) - half_y)
        expected = inside if inside <= 0 else math.hypot(max(abs(dx) - half_x, 0), max(abs(dy) - half_y, 0))
        assert _sd(model, x, "q0->target") == pytest.approx(expected, abs=1e-9)
    # Quadrotor 2 keeps [camera]'s 0.35 rad: at 1.5 m its half-width is 1.5 tan(0.35).
    x = _state(model, quads, [-3.0 + 0.4, 0.0])
    assert _sd(model, x, "q2->target") == pytest.approx(0.4 - 1.5 * math.tan(0.35), abs=1e-9)
    # The global camera sees 8 m deep: the ground 4 m below is in view, 4 tan(0.6) half-wide.
    # (Nearer the origin quadrotor 0's shadow, a disc of 0.3 m radius about it, would be closer.)
    x = _state(model, quads, [1.5, 0.5])
    assert _sd(model, x, "global->target") == pytest.approx(max(1.5, 0.5) - 4.0 * math.tan(0.6), abs=1e-9)
    assert true_visibility(model, x)[[m.label for m in model.measurements].index("global->target")]
    # The compiled symbolic form is the same expression.
    symbolic = np.asarray(signed_distance_function(model)(x)).ravel()
    np.testing.assert_allclose(symbolic, signed_distances_numeric(model, x), atol=1e-12)


def test_default_global_camera_does_not_see_the_ground_but_a_deeper_one_does():
    x_default = TeamModel.from_scenario(scenario_from_mapping({}))
    state = _state(x_default, [[0.4, 0.0, 2.6], [-0.2, 0.35, 2.0], [-0.2, -0.35, 1.4]], [1.0, 1.0])
    assert _sd(x_default, state, "global->target") == pytest.approx(4.0 - 3.0)  # 1 m beyond its far plane


def test_each_camera_has_its_own_noise():
    scenario = scenario_from_mapping(MIXED)
    model = TeamModel.from_scenario(scenario)
    x = _state(model, [[0.0, 0.0, 2.0], [3.0, 0.0, 2.5], [-3.0, 0.0, 1.5]], [3.0, 0.0])
    by_label = {m.label: m for m in model.measurements}
    d2 = 2.5**2
    assert model.measurement_variance(x, by_label["q1->target"]) == pytest.approx(0.05**2 * (1 + 4.0 * d2 * d2))
    assert model.measurement_variance(x, by_label["q2->target"]) == pytest.approx(
        0.02**2 * (1 + (6.0**2 + 1.5**2) ** 2)
    )
    assert model.camera_model(GLOBAL_CAMERA).noise_std == 0.02  # unset: as [camera]


def test_without_a_global_camera_there_are_no_global_measurements_and_runs_work():
    scenario = scenario_from_mapping({"global_camera": {"enabled": False}, "steps": 20})
    model = TeamModel.from_scenario(scenario)
    assert all(m.camera != GLOBAL_CAMERA for m in model.measurements)
    assert len(model.measurements) == 3 * 2 + 3
    assert scenario.altitude_bounds == (0.05, 3.0)  # ceiling: the quadrotors' far plane
    # A quadrotor may then start where the global camera would have been.
    scenario_from_mapping({"global_camera": {"enabled": False}, "quadrotors": {"max_altitude": 4.5}})
    log = simulate(scenario, make_planner("ours", scenario, model, planner_rng(0)), 0)
    assert not any(label.startswith("global") for label in log.measurement_labels)
    assert np.isfinite(log.errors).all()


def test_the_structured_problem_groups_measurements_by_camera():
    scenario = scenario_from_mapping(MIXED)
    spec = spec_from_scenario(scenario)
    problem = planning_problem(spec)
    rng = np.random.default_rng(7)
    mean = _state(spec.model, [[0.0, 0.0, 2.0], [0.5, 0.0, 2.5], [-0.5, 0.0, 1.5]], [0.2, 0.1])
    cov = np.eye(spec.model.layout.dim) * 0.01
    structured = StructuredProblem(spec, mean, cov, 5.0, 0.05, full_active_set(spec.model))
    assert_structured_matches_full(problem, structured, mean, cov, rng)


@pytest.mark.parametrize(
    "mapping,field",
    [
        ({"quadrotors": {"cameras": [{"near": 4.0}, {}, {}]}}, "quadrotors.cameras[0].near"),
        ({"quadrotors": {"cameras": [{}]}}, "quadrotors.cameras"),
        ({"quadrotors": {"cameras": [{}, {"fov": 1.0}, {}]}}, "quadrotors.cameras[1].fov"),
        ({"quadrotors": {"cameras": [{}, {}, {"half_angle_x": 2.0}]}}, "quadrotors.cameras[2].half_angle_x"),
        ({"global_camera": {"near": 3.5}}, "global_camera.near"),
        ({"global_camera": {"noise_std": 0.0}}, "global_camera.noise_std"),
        ({"global_camera": {"enabled": "no"}}, "global_camera.enabled"),
    ],
)
def test_bad_camera_settings_are_one_line_errors_naming_the_field(mapping, field):
    with pytest.raises(InputError) as caught:
        scenario_from_mapping(mapping)
    assert str(caught.value).startswith(field) and "\n" not in str(caught.value)


def test_a_scenario_file_with_camera_tables(tmp_path):
    path = tmp_path / "mixed.toml"
    path.write_text(
        '[global_camera]\nenabled = false\n[quadrotors]\ncount = 2\nlayout = "grid"\n'
        "[[quadrotors.cameras]]\nhalf_angle_x = 0.5\n[[quadrotors.cameras]]\nnoise_std = 0.04\n"
    )
    scenario = load_scenario(path)
    assert scenario.quad_camera(0).half_angle_x == 0.5 and scenario.quad_camera(0).noise_std == 0.02
    assert scenario.quad_camera(1).noise_std == 0.04 and not scenario.has_global_camera


def test_recordings_draw_each_camera_with_its_own_view():
    pytest.importorskip("foxglove")
    from occtrack.recording.team import TeamRecorder

    recorder = TeamRecorder(scenario_from_mapping(MIXED), sink=None)
    assert recorder.views[0].tan_half_x == pytest.approx(math.tan(0.5))
    assert recorder.views[2].tan_half_x == pytest.approx(math.tan(0.35))
    assert recorder.views[GLOBAL_CAMERA].far == 8.0

    def cameras(recorder):
        quads = np.zeros((3, 3)) + [0, 0, 2]
        entities = recorder._entities(0, quads, quads, None, np.zeros(3), np.eye(2), None)
        ids = [re.search(r'\bid="([^"]+)"', repr(e)).group(1) for e in entities]  # the SDK's objects have no getters
        return sorted(i for i in ids if i.startswith("camera/"))

    assert cameras(recorder) == ["camera/global", "camera/quad0", "camera/quad1", "camera/quad2"]
    hidden = TeamRecorder(scenario_from_mapping({"global_camera": {"enabled": False}}), sink=None)
    assert cameras(hidden) == ["camera/quad0", "camera/quad1", "camera/quad2"]


def test_new_tables_survive_the_plain_mapping_round_trip_the_services_use():
    import json

    from occtrack.scenario import scenario_to_mapping

    for scenario in (
        scenario_from_mapping(MIXED),
        load_scenario("wall"),
        scenario_from_mapping({"global_camera": {"enabled": False}}),
    ):
        mapping = json.loads(json.dumps(scenario_to_mapping(scenario)))
        assert scenario_from_mapping(mapping) == scenario
