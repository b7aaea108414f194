"""Signed distance to the occlusion-clipped field of view (paper Sec. III-D) against shapely."""

import math

import casadi as ca
import numpy as np
import pytest

from occtrack.geometry import (
    ViewGeometry,
    availability,
    shadow_disc,
    signed_distance_in_plane,
    signed_distance_to_rectangle,
    signed_distance_to_view,
)
from occtrack.geometry.reference import polygon_error_bound, signed_distance_in_plane_exact, visible_region

VIEW = ViewGeometry(math.tan(0.5), math.tan(0.4), 0.05, 3.0)
RADIUS = 0.2


def _random_configuration(rng):
    camera = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(2.0, 4.0))
    body_z = camera[2] - rng.uniform(0.3, 2.9)
    half_x = (camera[2] - body_z) * VIEW.tan_half_x
    half_y = (camera[2] - body_z) * VIEW.tan_half_y
    body = (camera[0] + rng.uniform(-1.4, 1.4) * half_x, camera[1] + rng.uniform(-1.4, 1.4) * half_y, body_z)
    occluders = []
    for _ in range(rng.integers(0, 4)):
        oz = rng.uniform(body_z - 0.3, camera[2] + 0.2)  # some not between camera and body
        fraction = (camera[2] - oz) / (camera[2] - body_z)
        ox = camera[0] + fraction * (body[0] - camera[0]) + rng.normal(0, 0.3)
        oy = camera[1] + fraction * (body[1] - camera[1]) + rng.normal(0, 0.3)
        occluders.append((ox, oy, oz))
    return camera, body, occluders


def _largest_shadow_radius(camera, body, occluders):
    radii = [shadow_disc(camera, o, body[2], RADIUS)[2] for o in occluders if body[2] < o[2] < camera[2]]
    return max(radii, default=0.0)


def test_fast_signed_distance_matches_shapely_on_random_configurations():
    """Inside the visible region the fast form is exact up to shapely's polygon approximation
    of the shadow circles; outside it is a positive lower bound of the exact distance."""
    rng = np.random.default_rng(11)
    counts = {"inside": 0, "outside": 0, "band": 0, "shadowed": 0}
    for _ in range(1500):
        camera, body, occluders = _random_configuration(rng)
        fast = float(signed_distance_in_plane(camera, body, occluders, VIEW, RADIUS))
        exact = signed_distance_in_plane_exact(camera, body, occluders, VIEW, RADIUS)
        bound = polygon_error_bound(_largest_shadow_radius(camera, body, occluders)) + 1e-9
        counts["shadowed"] += any(body[2] < o[2] < camera[2] for o in occluders)
        if abs(exact) <= bound:  # within the polygon approximation band, the sign is undecidable
            counts["band"] += 1
            continue
        assert np.sign(fast) == np.sign(exact), (camera, body, occluders, fast, exact)
        if exact < 0:
            counts["inside"] += 1
            assert fast == pytest.approx(exact, abs=bound)
        else:
            counts["outside"] += 1
            assert 0 < fast <= exact + bound
    assert counts["inside"] > 300 and counts["outside"] > 300 and counts["shadowed"] > 500


def test_fast_form_is_exact_for_polygonal_frustum_without_occluders():
    rng = np.random.default_rng(12)
    for _ in range(300):
        camera, body, _ = _random_configuration(rng)
        fast = float(signed_distance_in_plane(camera, body, [], VIEW, RADIUS))
        exact = signed_distance_in_plane_exact(camera, body, [], VIEW, RADIUS)
        assert fast == pytest.approx(exact, abs=1e-8)


def test_rectangle_signed_distance_closed_form():
    assert signed_distance_to_rectangle(0.0, 0.0, 1.0, 2.0) == pytest.approx(-1.0)
    assert signed_distance_to_rectangle(0.5, 1.9, 1.0, 2.0) == pytest.approx(-0.1)
    assert signed_distance_to_rectangle(4.0, 0.0, 1.0, 2.0) == pytest.approx(3.0)
    assert signed_distance_to_rectangle(4.0, 6.0, 1.0, 2.0) == pytest.approx(5.0)  # 3-4-5 corner


def test_shadow_disc_is_the_central_projection_of_the_occluder_disc():
    rng = np.random.default_rng(13)
    camera, occluder, body_z = (0.3, -0.2, 4.0), (0.8, 0.1, 2.5), 0.0
    sx, sy, sr, active = shadow_disc(camera, occluder, body_z, RADIUS)
    assert active
    for angle in rng.uniform(0, 2 * np.pi, 20):
        rim = np.array([occluder[0] + RADIUS * np.cos(angle), occluder[1] + RADIUS * np.sin(angle), occluder[2]])
        ray = rim - np.asarray(camera)
        hit = np.asarray(camera) + ray * (camera[2] - body_z) / (camera[2] - rim[2])
        assert math.hypot(hit[0] - camera[0] - sx, hit[1] - camera[1] - sy) == pytest.approx(sr, rel=1e-12)


def test_quadrotor_between_camera_and_target_hides_it_and_moving_aside_reveals_it():
    camera, target = (0.0, 0.0, 2.5), (0.2, 0.1, 0.0)
    blocker_z = 1.25
    blocker = (0.1, 0.05, blocker_z)  # on the line of sight, halfway down
    assert signed_distance_to_view(camera, target, [], VIEW, RADIUS) < 0
    # Its shadow in the target's plane is a disc of radius RADIUS * 2.5 / 1.25 centred on the target.
    shadow_radius = RADIUS * camera[2] / (camera[2] - blocker_z)
    assert signed_distance_to_view(camera, target, [blocker], VIEW, RADIUS) == pytest.approx(shadow_radius)
    # Moving the blocker sideways by s moves its shadow by 2 s: the shadow slides off the target
    # once 2 s exceeds the shadow radius, i.e. once s exceeds the body radius.
    for shift, visible in ((0.9 * RADIUS, False), (1.1 * RADIUS, True)):
        moved = (blocker[0], blocker[1] + shift, blocker_z)
        sd = signed_distance_to_view(camera, target, [moved], VIEW, RADIUS)
        assert (sd < 0) == visible
        assert sd == pytest.approx(shadow_radius - 2 * shift, abs=1e-8)
    # Above the camera or below the target, a quadrotor hides nothing.
    for z in (3.0, -0.5):
        assert signed_distance_to_view(camera, target, [(0.1, 0.05, z)], VIEW, RADIUS) < 0


def test_depth_limits_bound_the_view():
    camera = (0.0, 0.0, 4.0)
    assert signed_distance_to_view(camera, (0, 0, 0.0), [], VIEW, RADIUS) == pytest.approx(1.0)  # 4 m > far
    assert signed_distance_to_view(camera, (0, 0, 1.5), [], VIEW, RADIUS) < 0
    assert signed_distance_to_view(camera, (0, 0, 4.5), [], VIEW, RADIUS) > 0  # above the camera


def test_availability_is_a_sigmoid_of_the_signed_distance():
    slope = 20.0
    assert availability(0.0, slope) == pytest.approx(0.5)
    assert availability(-1.0, slope) > 1 - 1e-8
    assert availability(1.0, slope) < 1e-8
    sd = np.linspace(-0.5, 0.5, 101)
    values = availability(sd, slope)
    assert np.all(np.diff(values) < 0)
    np.testing.assert_allclose(values, 1 / (1 + np.exp(slope * sd)), rtol=1e-12)
    assert np.isfinite(availability(np.array([-1e6, 1e6]), slope)).all()


def test_symbolic_signed_distance_equals_numeric_and_has_correct_gradient():
    rng = np.random.default_rng(14)
    camera_sym, body_sym, occ_sym = ca.SX.sym("c", 3), ca.SX.sym("b", 3), ca.SX.sym("o", 3)
    sd = signed_distance_to_view(
        [camera_sym[i] for i in range(3)],
        [body_sym[i] for i in range(3)],
        [[occ_sym[i] for i in range(3)]],
        VIEW,
        RADIUS,
    )
    f = ca.Function("sd", [camera_sym, body_sym, occ_sym], [sd, ca.gradient(sd, occ_sym)])
    checked = 0
    for _ in range(200):
        camera, body, occluders = _random_configuration(rng)
        occluder = occluders[0] if occluders else (body[0], body[1], 0.5 * (camera[2] + body[2]))
        value, grad = f(camera, body, occluder)
        numeric = signed_distance_to_view(camera, body, [occluder], VIEW, RADIUS)
        assert float(value) == pytest.approx(float(numeric), abs=1e-12)
        h = 1e-6
        fd = [
            (
                signed_distance_to_view(camera, body, [np.add(occluder, h * e)], VIEW, RADIUS)
                - signed_distance_to_view(camera, body, [np.subtract(occluder, h * e)], VIEW, RADIUS)
            )
            / (2 * h)
            for e in np.eye(3)
        ]
        if np.allclose(fd, np.asarray(grad).ravel(), atol=1e-5):
            checked += 1
    # Central differences straddle a kink (a change of active piece) only rarely.
    assert checked >= 195


def test_visible_region_is_empty_when_an_occluder_covers_the_view():
    camera = (0.0, 0.0, 3.0)
    huge = 10.0
    region = visible_region(camera, 0.0, [(0.0, 0.0, 1.5)], VIEW, huge)
    assert region.is_empty
    assert signed_distance_in_plane_exact(camera, (0, 0, 0), [(0.0, 0.0, 1.5)], VIEW, huge) == math.inf
    assert signed_distance_in_plane(camera, (0, 0, 0), [(0.0, 0.0, 1.5)], VIEW, huge) > 0


def test_compiled_visibility_equals_python_evaluation():
    from occtrack.models import TeamModel
    from occtrack.scenario import scenario_from_mapping
    from occtrack.visibility import signed_distance_function, signed_distances, signed_distances_numeric

    model = TeamModel.from_scenario(scenario_from_mapping({"quadrotors": {"count": 4}}))
    rng = np.random.default_rng(15)
    for _ in range(50):
        x = np.concatenate([rng.uniform([-1, -1, 0.3] * 4, [1, 1, 3.5] * 4), rng.uniform(-1.5, 1.5, 4)])
        expected = np.array([float(v) for v in signed_distances(model, x)])
        np.testing.assert_allclose(np.asarray(signed_distance_function(model)(x)).ravel(), expected, atol=1e-12)
        # the simulator's vectorised form (true visibility) is the same expression
        np.testing.assert_allclose(signed_distances_numeric(model, x), expected, atol=1e-12)
