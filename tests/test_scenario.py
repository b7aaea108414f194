"""Scenario files and their validation."""

import math
from pathlib import Path

import numpy as np
import pytest

from occtrack.errors import InputError
from occtrack.scenario import (
    Figure8Trajectory,
    RandomWalkTrajectory,
    SpiralTrajectory,
    load_scenario,
    scenario_from_mapping,
    scenario_keys,
)
from occtrack.sim.trajectories import target_positions

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize(
    "name, kind", [("figure8", Figure8Trajectory), ("spiral", SpiralTrajectory), ("random_walk", RandomWalkTrajectory)]
)
def test_shipped_scenarios_load_with_the_papers_setup(name, kind):
    scenario = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    assert scenario.name == name
    assert isinstance(scenario.trajectory, kind)
    assert scenario.n_quads == 3 and scenario.dt == 0.1
    assert scenario.global_camera.position == (0.0, 0.0, 4.0)
    assert scenario.camera.far == 3.0 and scenario.camera.noise_std == 0.02
    assert scenario.quadrotors.max_speed == 1.0 and scenario.quadrotors.motion_noise_std == 0.1
    assert (scenario.planner.alpha, scenario.planner.beta, scenario.planner.gamma) == (1e6, 1e2, 1.0)


def test_every_key_of_the_shipped_files_is_documented():
    documented = {row[0].split(" ")[0] for row in scenario_keys()}
    import tomllib

    for path in (ROOT / "scenarios").glob("*.toml"):
        data = tomllib.loads(path.read_text())
        for table, value in data.items():
            keys = [f"{table}.{k}" for k in value] if isinstance(value, dict) else [table]
            assert set(keys) <= documented, (path, set(keys) - documented)
    assert all(row[3] for row in scenario_keys())


@pytest.mark.parametrize(
    "mapping, key",
    [
        ({"camera": {"fov": 1.0}}, "camera.fov"),
        ({"camer": {}}, "camer"),
        ({"camera": {"far": -1.0}}, "camera.far"),
        ({"camera": {"near": 5.0}}, "camera.near"),
        ({"camera": {"half_angle_x": 2.0}}, "camera.half_angle_x"),
        ({"dt": "0.1"}, "dt"),
        ({"steps": 2.5}, "steps"),
        ({"steps": 0}, "steps"),
        ({"global_camera": {"position": [0, 0]}}, "global_camera.position"),
        ({"quadrotors": {"count": 2, "initial_positions": [[0, 0, 1]]}}, "quadrotors.initial_positions"),
        (
            {"quadrotors": {"initial_positions": [[0, 0, "a"], [0, 0, 1], [0, 0, 2]]}},
            "quadrotors.initial_positions[0][2]",
        ),
        ({"trajectory": {"kind": "circle"}}, "trajectory.kind"),
        ({"trajectory": {"kind": "spiral", "step_length": 0.1}}, "trajectory.step_length"),
        ({"planner": {"horizon": 0}}, "planner.horizon"),
        ({"target": {"accel_std": math.inf}}, "target.accel_std"),
    ],
)
def test_bad_values_are_rejected_with_the_key_named(mapping, key):
    with pytest.raises(InputError) as info:
        scenario_from_mapping(mapping)
    assert str(info.value).startswith(key + ":"), str(info.value)


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("steps = = 3\n")
    with pytest.raises(InputError, match="bad.toml: not valid TOML"):
        load_scenario(bad)
    bad.write_text("[camera]\nfar = 0\n")
    with pytest.raises(InputError, match=r"bad.toml: camera.far: must be > 0"):
        load_scenario(bad)
    with pytest.raises(InputError, match="no such file"):
        load_scenario(tmp_path / "missing.toml")


def test_default_layout_scales_to_any_team_size():
    scenario = scenario_from_mapping({"quadrotors": {"count": 5}})
    positions = np.asarray(scenario.quadrotors.start_positions())
    assert positions.shape == (5, 3)
    assert len({tuple(p) for p in positions.round(6)}) == 5


def test_trajectories_have_the_papers_shapes():
    rng = np.random.default_rng(0)
    eight = target_positions(Figure8Trajectory(), 300, 0.1, rng)
    np.testing.assert_allclose(eight[0], [0, 0])
    assert eight[:, 0].max() == pytest.approx(2.0, abs=1e-3) and eight[:, 1].min() == pytest.approx(-1.0, abs=1e-3)
    spiral = target_positions(SpiralTrajectory(), 400, 0.1, rng)
    extent = spiral.max(axis=0) - spiral.min(axis=0)
    np.testing.assert_allclose(extent, [1.6, 1.6], atol=0.02)  # about 1.6 m x 1.6 m (paper Sec. IV)
    walk = target_positions(RandomWalkTrajectory(), 200, 0.1, np.random.default_rng(5))
    np.testing.assert_allclose(np.linalg.norm(np.diff(walk, axis=0), axis=1), 0.03)
    np.testing.assert_array_equal(walk, target_positions(RandomWalkTrajectory(), 200, 0.1, np.random.default_rng(5)))
    assert not np.array_equal(walk, target_positions(RandomWalkTrajectory(), 200, 0.1, np.random.default_rng(6)))


def test_waypoint_trajectory_interpolates_and_repeats():
    from occtrack.scenario import WaypointsTrajectory

    path = WaypointsTrajectory(points=((0.0, 0.0, 0.0), (1.0, 1.0, 0.0), (3.0, 1.0, 2.0)))
    positions = target_positions(path, 40, 0.1, np.random.default_rng(0))
    np.testing.assert_allclose(positions[5], [0.5, 0.0])  # t = 0.5 s, halfway along the first leg
    np.testing.assert_allclose(positions[20], [1.0, 1.0])  # t = 2 s, halfway along the second
    np.testing.assert_allclose(positions[40], [1.0, 2.0])  # t = 4 s, held at the last point
    looped = target_positions(WaypointsTrajectory(points=path.points, repeat=True), 40, 0.1, np.random.default_rng(0))
    np.testing.assert_allclose(looped[35], positions[5])  # t = 3.5 s is t = 0.5 s of the second lap


def test_waypoints_from_a_csv_file_next_to_the_scenario(tmp_path):
    (tmp_path / "path.csv").write_text("t,x,y\n0,0,0\n2,1,1\n")
    (tmp_path / "mine.toml").write_text('[trajectory]\nkind = "waypoints"\nfile = "path.csv"\n')
    scenario = load_scenario(tmp_path / "mine.toml")
    assert scenario.trajectory.points == ((0.0, 0.0, 0.0), (2.0, 1.0, 1.0))
    (tmp_path / "bad.csv").write_text("t,x,y\n0,0,0\n1,zero,0\n")
    (tmp_path / "bad.toml").write_text('[trajectory]\nkind = "waypoints"\nfile = "bad.csv"\n')
    with pytest.raises(InputError, match=r"bad.csv: line 3: not a number"):
        load_scenario(tmp_path / "bad.toml")
    (tmp_path / "none.toml").write_text('[trajectory]\nkind = "waypoints"\nfile = "missing.csv"\n')
    with pytest.raises(InputError, match=r"trajectory.file: cannot read"):
        load_scenario(tmp_path / "none.toml")


@pytest.mark.parametrize(
    "points, key",
    [
        ([[1.0, 0, 0], [0.5, 1, 1]], "trajectory.points"),
        ([], "trajectory.points"),
        ([[-1.0, 0, 0]], "trajectory.points"),
    ],
)
def test_bad_waypoints_are_rejected(points, key):
    with pytest.raises(InputError) as info:
        scenario_from_mapping({"trajectory": {"kind": "waypoints", "points": points}})
    assert str(info.value).startswith(key + ":")


def test_a_user_path_runs_in_closed_loop(tmp_path):
    from occtrack.cli import main

    scenario = tmp_path / "square.toml"
    scenario.write_text(
        'name = "square"\nsteps = 12\n[trajectory]\nkind = "waypoints"\nrepeat = true\npoints = [[0, 0, 0], '
        "[2, 0.8, 0], [4, 0.8, 0.8], [6, 0, 0.8], [8, 0, 0]]\n"
    )
    assert main(["simulate", str(scenario), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    assert (tmp_path / "out" / "run_0.csv").exists()
