"""Large teams (issue 12): the 25-quadrotor scenario, its top view, and the benchmark's keys."""

import json
from argparse import Namespace

import numpy as np

from occtrack.models import TeamModel
from occtrack.scenario import load_scenario, scenario_from_mapping
from occtrack.scenario_tables import GRID_ALTITUDES, grid_positions
from occtrack.sim.run import planner_rng, simulate
from solvers import make_planner
from solvers.pruning import Pruning


def test_grid_layout_is_centred_with_checkerboard_altitudes():
    positions = np.array(grid_positions(25, 1.2))
    assert positions.shape == (25, 3)
    np.testing.assert_allclose(positions[:, :2].mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(positions[12], [0.0, 0.0, GRID_ALTITUDES[0]])
    gaps = np.linalg.norm(positions[:, None, :2] - positions[None, :, :2], axis=-1)
    assert np.min(gaps[~np.eye(25, dtype=bool)]) == np.float64(1.2)
    assert set(positions[:, 2]) == set(GRID_ALTITUDES)
    # neighbours along a row alternate altitudes
    assert positions[0, 2] != positions[1, 2] and positions[0, 2] != positions[5, 2]
    uneven = np.array(grid_positions(7, 1.0))
    assert len(uneven) == 7 and len(set(map(tuple, uneven))) == 7


def test_team25_loads_and_simulates_a_few_steps_with_pruning(tmp_path):
    scenario = load_scenario("team25").replace(steps=3)
    assert scenario.n_quads == 25 and scenario.quadrotors.layout == "grid"
    model = TeamModel.from_scenario(scenario)
    planner = make_planner("ours", scenario, model, planner_rng(0))
    inner = getattr(planner, "inner", planner)
    assert inner.pruning is Pruning.ON
    log = simulate(scenario, planner, seed=0)
    assert log.controls.shape == (3, 25, 3) and np.abs(log.controls).max() <= 1.0
    assert np.all(np.isfinite(log.target_est)) and log.errors.max() < 0.5
    assert 0.5 < inner.last_active.pruned_fraction < 1.0
    from occtrack.plots import plot_top_view

    path = plot_top_view(log, scenario, tmp_path / "top.png")
    assert path.stat().st_size > 10_000


def test_small_teams_keep_the_full_problem_by_default():
    scenario = scenario_from_mapping({"quadrotors": {"count": 3}})
    planner = make_planner("ours", scenario, TeamModel.from_scenario(scenario), planner_rng(0))
    assert getattr(planner, "inner", planner).pruning is Pruning.OFF


def test_bench_planner_reports_the_pruning_keys(tmp_path, capsys):
    from solvers.commands import run_bench_planner

    out = tmp_path / "bench.json"
    args = Namespace(quads="2,4", horizon=2, steps=2, seed=0, reference="none", pruning="on", layout="grid", json=out)
    assert run_bench_planner(args) == 0
    rows = json.loads(out.read_text())["results"]
    assert [r["quads"] for r in rows] == [2, 4]
    for row in rows:
        for key in ("step_ms_median", "step_ms_p90", "build_s", "sqp_iterations_median", "pruned_fraction"):
            assert np.isfinite(row[key])
        assert 0.0 <= row["pruned_fraction"] < 1.0 and row["pruning"] == "on"
        assert abs(row["pruning_cost_gap_rel"]) < 0.05
    assert "pruned" in capsys.readouterr().out
