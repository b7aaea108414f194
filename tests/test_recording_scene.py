"""The scene's geometry against occtrack.geometry: the footprint minus the drawn shadows is the
shapely reference's visible region of the ground, and the frusta, ellipses and paths are exact."""

import math

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from occtrack.geometry.reference import DEFAULT_QUAD_SEGS, polygon_error_bound, visible_region
from occtrack.geometry.view import ViewGeometry, footprint_half_widths
from occtrack.models import GLOBAL_CAMERA
from occtrack.recording import scene

VIEW = ViewGeometry(math.tan(0.35), math.tan(0.3), 0.05, 3.0)
RADIUS = 0.15

coordinate = st.floats(-1.5, 1.5)
altitude = st.floats(0.2, 2.9)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    camera=st.tuples(coordinate, coordinate, st.floats(1.0, 2.95)),
    occluders=st.lists(st.tuples(coordinate, coordinate, altitude), min_size=0, max_size=4),
)
def test_footprint_minus_shadows_is_the_reference_visible_region(camera, occluders):
    corners = scene.footprint(camera, VIEW)
    assert corners is not None and np.all(corners[:, 2] == 0.0)
    drawn = Polygon(corners[:, :2])
    discs = [
        Point(x, y).buffer(r, quad_segs=DEFAULT_QUAD_SEGS)
        for x, y, r in scene.ground_shadows(camera, occluders, RADIUS)
    ]
    if discs:
        drawn = drawn.difference(shapely.union_all(discs))
    reference = visible_region(camera, 0.0, occluders, VIEW, RADIUS)
    scale = camera[2] / max(camera[2] - max((o[2] for o in occluders), default=0.0), 1e-3)
    assert drawn.symmetric_difference(reference).area <= 1e-9 + 10 * polygon_error_bound(RADIUS * scale)


def test_only_occluders_between_camera_and_ground_cast_shadows():
    camera = (0.0, 0.0, 2.0)
    shadows = scene.ground_shadows(camera, [(0.5, 0.0, 1.0), (0.0, 0.0, 2.5), (0.0, 0.0, -0.1)], RADIUS)
    assert shadows == [(1.0, 0.0, 2 * RADIUS)]  # projected from the camera: scale 2 / (2 - 1)


def test_camera_occluders_leave_out_the_cameras_own_body():
    quads = np.arange(9.0).reshape(3, 3)
    np.testing.assert_array_equal(scene.camera_occluders(quads, 1), quads[[0, 2]])
    np.testing.assert_array_equal(scene.camera_occluders(quads, GLOBAL_CAMERA), quads)


def test_no_footprint_outside_the_depth_range():
    assert scene.footprint((0.0, 0.0, 3.5), VIEW) is None
    assert scene.footprint((0.0, 0.0, 0.01), VIEW) is None


def test_frustum_edges_join_the_near_and_far_rectangles():
    camera = np.array([0.3, -0.2, 2.5])
    edges = scene.frustum_edges(camera, VIEW).reshape(12, 2, 3)
    for depth in (VIEW.near, VIEW.far):
        hx, hy = footprint_half_widths(VIEW, depth)
        ring = edges[:8] if depth == VIEW.near else edges
        corners = {tuple(np.round(p, 12)) for p in ring.reshape(-1, 3) if math.isclose(p[2], camera[2] - depth)}
        expected = {(round(camera[0] + sx * hx, 12), round(camera[1] + sy * hy, 12), round(camera[2] - depth, 12))
                    for sx in (-1, 1) for sy in (-1, 1)}  # fmt: skip
        assert corners == expected
    sides = edges[8:]
    assert np.allclose(sides[:, 0, 2], camera[2] - VIEW.near) and np.allclose(sides[:, 1, 2], camera[2] - VIEW.far)


def test_ellipse_points_lie_at_sigma_mahalanobis_distance():
    cov = np.array([[0.004, 0.0015], [0.0015, 0.001]])
    a, b, yaw = scene.ellipse(cov, sigma=2.0)
    inverse = np.linalg.inv(cov)
    for angle in np.linspace(0, 2 * np.pi, 9):
        local = np.array([a * np.cos(angle), b * np.sin(angle)])
        rotation = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        p = rotation @ local
        assert math.isclose(p @ inverse @ p, 4.0, rel_tol=1e-9)


def test_planned_path_integrates_the_controls():
    path = scene.planned_path([0.0, 1.0, 2.0], np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.5]]), 0.1)
    np.testing.assert_allclose(path, [[0.0, 1.0, 2.0], [0.1, 1.0, 2.0], [0.1, 0.9, 2.05]])


def test_the_team_forms_equal_the_per_camera_forms():
    rng = np.random.default_rng(4)
    quads = rng.uniform([-1, -1, 0.5], [1, 1, 2.8], size=(4, 3))
    cameras = np.vstack([[0.0, 0.0, 4.0], quads])
    together = scene.team_ground_shadows(cameras, quads, RADIUS)
    for c, index in enumerate([GLOBAL_CAMERA, 0, 1, 2, 3]):
        alone = scene.ground_shadows(cameras[c], scene.camera_occluders(quads, index), RADIUS)
        np.testing.assert_allclose(np.array(together[c]).reshape(-1, 3), np.array(alone).reshape(-1, 3), rtol=1e-12)
    controls = rng.normal(size=(3, 4, 3))
    paths = scene.planned_paths(quads, controls, 0.1)
    for i in range(4):
        np.testing.assert_allclose(paths[i], scene.planned_path(quads[i], controls[:, i], 0.1), rtol=1e-12)
