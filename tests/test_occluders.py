"""Static occluders (``[[occluders]]``): prisms that hide what is behind them from every camera,
in the planner's signed distance and the simulator's truth; checked against shapely."""

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from shapely.geometry import Polygon

from occtrack.errors import InputError
from occtrack.geometry.prisms import convex_pieces
from occtrack.geometry.reference import (
    hidden_by_prism,
    polygon_error_bound,
    signed_distance_in_plane_exact,
)
from occtrack.geometry.view import ViewGeometry, signed_distance_in_plane, signed_distance_to_view
from occtrack.models import TeamModel
from occtrack.scenario import load_scenario, scenario_from_mapping
from occtrack.visibility import signed_distance_function, signed_distances_numeric, true_visibility
from solvers.problem import planning_problem, spec_from_scenario
from solvers.pruning import full_active_set
from solvers.structured import StructuredProblem
from tests.conftest import assert_structured_matches_full

VIEW = ViewGeometry(math.tan(0.5), math.tan(0.4), 0.05, 10.0)
RADIUS = 0.15
L_SHAPE = [(0.0, 0.0), (1.0, 0.0), (1.0, 0.3), (0.3, 0.3), (0.3, 1.0), (0.0, 1.0)]


def _random_polygon(rng):
    """A rotated rectangle, or an L shape (not convex), somewhere near the origin."""
    centre = rng.uniform(-1.0, 1.0, 2)
    if rng.uniform() < 0.5:
        w, h = rng.uniform(0.05, 1.0, 2)
        corners = np.array([[0, 0], [w, 0], [w, h], [0, h]])
    else:
        corners = np.array(L_SHAPE) * rng.uniform(0.3, 1.0)
    angle = rng.uniform(0, math.pi)
    rotation = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    return [tuple(p) for p in corners @ rotation.T + centre]


def _configuration(rng):
    polygons = [(_random_polygon(rng), rng.uniform(0.3, 2.5)) for _ in range(rng.integers(1, 3))]
    camera = [rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(2.0, 4.0)]
    body_z = 0.0 if rng.uniform() < 0.6 else rng.uniform(0.0, 1.8)
    half = (camera[2] - body_z) * np.array([VIEW.tan_half_x, VIEW.tan_half_y])
    body = [camera[0] + rng.uniform(-1.2, 1.2) * half[0], camera[1] + rng.uniform(-1.2, 1.2) * half[1], body_z]
    discs = [
        [camera[0] + rng.uniform(-1, 1), camera[1] + rng.uniform(-1, 1), rng.uniform(body_z, camera[2])]
        for _ in range(rng.integers(0, 3))
    ]
    return polygons, camera, body, discs


def test_signed_distance_with_polygons_matches_shapely_on_random_configurations():
    rng = np.random.default_rng(15)
    inside = outside = 0
    for _ in range(600):
        polygons, camera, body, discs = _configuration(rng)
        prisms = [piece for vertices, height in polygons for piece in convex_pieces(vertices, height)]
        fast = float(signed_distance_in_plane(camera, body, discs, VIEW, RADIUS, prisms))
        exact = signed_distance_in_plane_exact(camera, body, discs, VIEW, RADIUS, polygons=polygons)
        # The shadow discs are polygons in shapely; the polygons' shadows are exact in both.
        scale = max([(camera[2] - body[2]) / max(camera[2] - d[2], 1e-3) for d in discs], default=0.0)
        tolerance = 1e-9 + polygon_error_bound(RADIUS * scale)
        if exact < -tolerance:  # inside the visible region: exactly minus the distance to its boundary
            inside += 1
            assert fast == pytest.approx(exact, abs=tolerance)
        elif exact > tolerance:  # outside: positive and at most the distance
            outside += 1
            assert 0.0 < fast <= exact + tolerance
    assert inside > 150 and outside > 150


def test_the_sign_is_the_segment_through_prism_test():
    """Independent of the shadow construction: a body in the frustum is hidden exactly when the
    segment from the camera to it passes through a prism."""
    rng = np.random.default_rng(16)
    hidden_seen = 0
    for _ in range(600):
        polygons, camera, body, _ = _configuration(rng)
        prisms = [piece for vertices, height in polygons for piece in convex_pieces(vertices, height)]
        frustum = float(signed_distance_to_view(camera, body, [], VIEW, RADIUS))
        sd = float(signed_distance_to_view(camera, body, [], VIEW, RADIUS, prisms))
        if frustum >= 0 or abs(sd) < 1e-9:
            continue
        hidden = any(hidden_by_prism(camera, body, vertices, height) for vertices, height in polygons)
        hidden_seen += hidden
        assert (sd >= 0) == hidden
    assert hidden_seen > 25


def test_non_convex_polygons_are_split_into_convex_pieces_that_cover_them():
    pieces = convex_pieces(L_SHAPE, 1.0)
    assert len(pieces) == 4  # the L's triangles
    assert sum(Polygon(p.vertices).area for p in pieces) == pytest.approx(Polygon(L_SHAPE).area)
    for piece in pieces:
        assert Polygon(piece.vertices).exterior.is_ccw
    square = convex_pieces([(0, 0), (1, 0), (1, 0.5), (1, 1), (0, 1)], 2.0)  # a collinear vertex dropped
    assert len(square) == 1 and len(square[0].vertices) == 4


def test_symbolic_form_and_its_gradient():
    """The CasADi form equals the numeric one, and its derivative the central difference."""
    scenario = scenario_from_mapping(
        {"occluders": [{"polygon": [[0.8, -0.35], [1.2, -0.35], [1.2, 0.35], [0.8, 0.35]], "height": 2.5}]}
    )
    model = TeamModel.from_scenario(scenario)
    function = signed_distance_function(model)
    x_sym = ca.SX.sym("x", model.layout.dim)
    jacobian = ca.Function("j", [x_sym], [ca.jacobian(function(x_sym), x_sym)])
    rng = np.random.default_rng(17)
    agreed = 0
    for _ in range(20):
        x = np.zeros(model.layout.dim)
        x[:9] = np.array([[1.5, 0.2, 1.2], [0.3, 0.3, 2.0], [-0.5, 0.0, 2.8]]).ravel() + rng.normal(0, 0.2, 9)
        x[9:11] = [1.6, 0.1] + rng.normal(0, 0.3, 2)
        np.testing.assert_allclose(np.asarray(function(x)).ravel(), signed_distances_numeric(model, x), atol=1e-12)
        h = 1e-6
        fd = np.column_stack(
            [
                (signed_distances_numeric(model, x + h * e) - signed_distances_numeric(model, x - h * e)) / (2 * h)
                for e in np.eye(model.layout.dim)
            ]
        )
        agreed += np.allclose(np.asarray(jacobian(x)), fd, atol=1e-5)
    assert agreed >= 18  # a kink within h of a sample is rare


#: A wide, deep global camera that sees the ground, and a 2 m wall that hides part of it.
SEEN_FROM_ABOVE = {
    "global_camera": {"half_angle_x": 0.6, "half_angle_y": 0.6, "far": 5.0, "noise_growth": 0.05},
    "occluders": [{"polygon": [[0.8, -0.35], [1.2, -0.35], [1.2, 0.35], [0.8, 0.35]], "height": 2.0}],
}


def test_the_simulator_truth_and_the_planner_see_the_wall():
    scenario = scenario_from_mapping(SEEN_FROM_ABOVE)
    model = TeamModel.from_scenario(scenario)
    labels = [m.label for m in model.measurements]
    x = np.zeros(model.layout.dim)
    # The wide global camera sees the ground and the team; the 2 m wall hides from it quadrotor 0,
    # 1.2 m up beyond the wall, and the target beside the wall. Quadrotor 1 looks at the target
    # across the wall; quadrotor 0 from beside it; quadrotor 2 flies high above everything.
    x[:9] = [1.5, 0.0, 1.2, 0.5, 0.0, 2.9, 0.0, 0.1, 3.5]
    x[9:11] = [1.3, 0.0]
    visible = dict(zip(labels, true_visibility(model, x), strict=True))
    wall = scenario.occluders[0].polygon
    target = [1.3, 0.0, 0.0]
    for label, camera, body in [
        ("global->q0", model.global_camera, x[0:3]),
        ("global->target", model.global_camera, target),
        ("q1->target", x[3:6], target),
    ]:
        index = labels.index(label)
        view = model.camera_model(model.measurements[index].camera).view
        assert float(signed_distance_to_view(list(camera), list(body), [], view, RADIUS)) < 0  # in the frustum
        assert hidden_by_prism(camera, body, wall, 2.0) and not visible[label]
    assert visible["global->q2"] and visible["q0->target"] and visible["global->q1"]
    # The no-occlusion variant ignores the wall; the planner's compiled form does not.
    plain = np.asarray(signed_distance_function(model, occlusions=False)(x)).ravel()
    assert plain[labels.index("global->q0")] < 0
    assert np.asarray(signed_distance_function(model)(x)).ravel()[labels.index("global->q0")] > 0


def test_the_structured_problem_has_the_static_occluders_too():
    scenario = load_scenario("wall")
    spec = spec_from_scenario(scenario)
    problem = planning_problem(spec)
    rng = np.random.default_rng(18)
    mean = np.zeros(spec.model.layout.dim)
    mean[:9] = [1.8, 0.0, 1.2, 0.5, 0.0, 2.0, 0.0, 1.5, 2.5]
    mean[9:] = [1.45, 0.0, 0.5, 0.2]
    cov = np.eye(spec.model.layout.dim) * 0.01
    structured = StructuredProblem(spec, mean, cov, 5.0, 0.05, full_active_set(spec.model), compiled=False)
    assert_structured_matches_full(problem, structured, mean, cov, rng)


@pytest.mark.parametrize(
    "occluder,field",
    [
        ({"polygon": [[0, 0], [1, 0]], "height": 1.0}, "occluders[0].polygon"),
        ({"polygon": [[0, 0], [1, 1], [1, 0], [0, 1]], "height": 1.0}, "occluders[0].polygon"),  # a bow tie
        ({"polygon": [[0, 0], [1, 0], [2, 0]], "height": 1.0}, "occluders[0].polygon"),  # no area
        ({"polygon": [[0, 0], [1, 0], [1, 1]], "height": 0.0}, "occluders[0].height"),
        ({"polygon": [[0, 0], [1, 0], [1, 1]]}, "occluders[0].height"),
        ({"polygon": [[0, 0], [1, 0], [1, 1]], "height": 1.0, "colour": "red"}, "occluders[0].colour"),
        ({"polygon": [[-1, -1], [1, -1], [1, 1], [-1, 1]], "height": 3.0}, "quadrotors.initial_positions[0]"),
    ],
)
def test_bad_occluders_are_one_line_errors_naming_the_field(occluder, field):
    with pytest.raises(InputError) as caught:
        scenario_from_mapping({"occluders": [occluder]})
    assert str(caught.value).startswith(field) and "\n" not in str(caught.value)


def test_on_the_wall_scenario_ours_tracks_better_than_no_occlusion():
    """scenarios/wall.toml, 2 seeds x 120 steps (the fuller measurement is in docs/planner.md):
    the occlusion-aware planner keeps its views and relays clear of the wall's shadow. Eq. 6
    without the guard term (which holds every team higher, where the wall hides less)."""
    from occtrack.experiments.robustness import with_overrides
    from occtrack.sim.run import planner_rng, simulate
    from solvers import make_planner

    scenario = with_overrides(load_scenario("wall"), [("planner.guard_time", 0.0)])
    model = TeamModel.from_scenario(scenario)
    errors = {}
    for method in ("ours", "no-occlusion"):
        errors[method] = [
            simulate(scenario, make_planner(method, scenario, model, planner_rng(seed)), seed, steps=120).errors.mean()
            for seed in (0, 1)
        ]
    assert np.mean(errors["ours"]) < 0.9 * np.mean(errors["no-occlusion"])
    assert max(errors["ours"]) < 0.1  # and it never loses the target


def test_wall_loop_hides_the_target_across_the_wall_as_its_header_says():
    """scenarios/wall_loop.toml: a quadrotor at altitude z, d m from the target across the wall
    (target 0.3 m from its face, at the wall's middle), sees it exactly when d < 0.3 z (the sight
    line crosses the face at 0.3 z / d m, the wall is 1 m high), up to the edge of its view."""
    scenario = load_scenario("wall_loop")
    model = TeamModel.from_scenario(scenario)
    labels = [m.label for m in model.measurements]
    column = labels.index("q0->target")
    checked = 0
    for z in (1.2, 1.6, 2.4):
        for d in np.linspace(0.05, 0.65 * z, 23):
            if abs(d - 0.3 * z) < 1e-3:
                continue
            x = np.zeros(model.layout.dim)
            x[:9] = [0.0, -0.35 + d, z, 5.0, 5.0, 3.0, -5.0, 5.0, 3.0]  # q1, q2 far away
            x[9:11] = [0.0, -0.35]
            visible = bool(true_visibility(model, x)[column])
            assert visible == (d < 0.3 * z), (z, d)
            assert visible == (not hidden_by_prism(x[:3], [0.0, -0.35, 0.0], scenario.occluders[0].polygon, 1.0))
            checked += 1
    assert checked > 60


def _log_of(positions, target):
    from types import SimpleNamespace

    steps = len(positions) - 1
    return SimpleNamespace(quads_true=positions, target_true=target, steps=steps)


def test_the_occluder_experiment_counts_what_shapely_counts():
    """``occluder_shadows`` (the simulator's test with the walls alone) against shapely's
    segment-through-prism test, and ``across_occluders`` against Liang-Barsky clipping, on random
    positions around the wall of wall_loop."""
    from occtrack.experiments.occluders import across_occluders, occluder_shadows
    from occtrack.models import GLOBAL_CAMERA, TARGET

    scenario = load_scenario("wall_loop")
    model = TeamModel.from_scenario(scenario)
    rng = np.random.default_rng(19)
    steps = 400
    quads = np.column_stack(
        [
            rng.uniform(-1.6, 1.6, 3 * (steps + 1)),
            rng.uniform(-1.0, 1.0, 3 * (steps + 1)),
            rng.uniform(0.3, 2.5, 3 * (steps + 1)),
        ]
    ).reshape(steps + 1, 3, 3)
    target = np.column_stack(
        [rng.uniform(-1.5, 1.5, steps + 1), rng.choice([-1, 1], steps + 1) * rng.uniform(0.06, 0.6, steps + 1)]
    )
    log = _log_of(quads, np.column_stack([target, np.zeros((steps + 1, 2))]))
    in_view, hidden = occluder_shadows(model, log)
    wall = scenario.occluders[0]
    hidden_seen = 0
    for k in range(steps):
        for column, m in enumerate(model.measurements):
            camera = model.global_camera if m.camera == GLOBAL_CAMERA else quads[k + 1, m.camera]
            body = [*target[k + 1], 0.0] if m.body == TARGET else quads[k + 1, m.body]
            view = model.camera_model(m.camera).view
            frustum = float(signed_distance_to_view(list(camera), list(body), [], view, RADIUS)) < 0
            assert in_view[k, column] == frustum
            assert hidden[k, column] == (frustum and hidden_by_prism(camera, body, wall.polygon, wall.height))
            hidden_seen += hidden[k, column]
    assert hidden_seen > 100

    def crosses(a, b, x0=-1.2, x1=1.2, y0=-0.05, y1=0.05):  # Liang-Barsky: does segment a-b meet the box?
        low, high = 0.0, 1.0
        for p, q in (
            (a[0] - b[0], a[0] - x0),
            (b[0] - a[0], x1 - a[0]),
            (a[1] - b[1], a[1] - y0),
            (b[1] - a[1], y1 - a[1]),
        ):
            if p == 0:
                if q < 0:
                    return False
            elif p < 0:
                low = max(low, q / p)
            else:
                high = min(high, q / p)
        return low <= high

    across = across_occluders(scenario, log)
    expected = np.array([[crosses(quads[k + 1, i, :2], target[k + 1]) for i in range(3)] for k in range(steps)])
    np.testing.assert_array_equal(across, expected)
    assert 0.1 < expected.mean() < 0.9


def test_the_occluder_experiment_writes_its_table(tmp_path, capsys):
    from occtrack.cli import main

    out = tmp_path / "occ"
    argv = ["experiment", "occluders", "--runs", "1", "--steps", "8", "--workers", "1", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    table = (out / "occluders.md").read_text()
    assert "| yes | ours |" in table and "| no | no-occlusion |" in table
    payload = json.loads((out / "occluders.json").read_text())
    cell = payload["cells"]["occluders/ours"]
    assert len(cell["target_behind_occluder"]) == 3 and all(0.0 <= f <= 1.0 for f in cell["across_occluder"])
    assert len(payload["figures"]) == 5 and all(Path(f).is_file() for f in payload["figures"])
    capsys.readouterr()
    assert main(["experiment", "occluders", "--scenario", "figure8", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("--scenario figure8: has no [[occluders]]") and "\n" not in err
