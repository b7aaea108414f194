"""Closed-loop simulation, its files and the simulate command, end to end."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from occtrack.cli import main
from occtrack.models import TeamModel
from occtrack.scenario import Figure8Trajectory, Scenario, load_scenario
from occtrack.sim.run import planner_rng, simulate
from occtrack.sim.runlog import read_run_csv, run_csv_columns
from occtrack.visibility import true_visibility
from solvers import make_planner

ROOT = Path(__file__).resolve().parent.parent


def test_simulate_command_writes_summary_and_csv(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(
        [
            "simulate",
            str(ROOT / "scenarios" / "spiral.toml"),
            "--runs",
            "2",
            "--seed",
            "5",
            "--steps",
            "12",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "run 0 seed 5" in printed and "run 1 seed 6" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "spiral" and summary["method"] == "ours"
    assert [r["seed"] for r in summary["runs"]] == [5, 6]
    for run in summary["runs"]:
        assert run["steps"] == 12
        for key in ("mean_error_m", "max_error_m", "mean_target_cov_trace", "step_ms_median"):
            assert np.isfinite(run[key])
        assert run["max_error_m"] >= run["mean_error_m"] > 0
        assert 0.0 <= run["visible_fraction_target"] <= 1.0
    for key in ("mean_error_m", "mean_error_m_std", "max_error_m", "max_error_m_std", "step_ms_median"):
        assert np.isfinite(summary[key])
    assert summary["mean_error_m"] == pytest.approx(np.mean([r["mean_error_m"] for r in summary["runs"]]))
    for seed in (5, 6):
        header = (out / f"run_{seed}.csv").read_text().splitlines()[0].split(",")
        assert header == run_csv_columns(3)
        assert header[:6] == ["t", "target_x", "target_y", "target_est_x", "target_est_y", "target_cov_trace"]
        assert header[6:15] == ["q0_x", "q0_y", "q0_z", "q0_est_x", "q0_est_y", "q0_est_z", "u0_x", "u0_y", "u0_z"]
        assert header[-1] == "solve_ms"
        columns = read_run_csv(out / f"run_{seed}.csv")
        assert len(columns["t"]) == 12
        error = np.hypot(columns["target_est_x"] - columns["target_x"], columns["target_est_y"] - columns["target_y"])
        run = next(r for r in summary["runs"] if r["seed"] == seed)
        assert run["mean_error_m"] == pytest.approx(error.mean(), rel=1e-6)
        assert run["max_error_m"] == pytest.approx(error.max(), rel=1e-6)
        controls = np.array([columns[f"u{i}_{a}"] for i in range(3) for a in "xyz"])
        assert np.abs(controls).max() <= 1.0


def test_simulate_plot_writes_figures(tmp_path):
    out = tmp_path / "plots"
    assert main(["simulate", "figure8", "--steps", "10", "--out", str(out), "--plot", "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["figures"] and all(Path(f).stat().st_size > 10_000 for f in summary["figures"])


def test_bad_command_line_input_is_reported_without_traceback(tmp_path, capsys):
    assert main(["simulate", "figure8", "--method", "nope", "--out", str(tmp_path), "--quiet"]) == 2
    assert "method: unknown planner 'nope'" in capsys.readouterr().err
    assert main(["simulate", "no_such_scenario", "--quiet"]) == 2
    assert main(["simulate", "figure8", "--runs", "0"]) == 2


def test_same_seed_same_run_and_different_seed_different_run():
    scenario = load_scenario(ROOT / "scenarios" / "random_walk.toml")
    model = TeamModel.from_scenario(scenario)

    def run(seed):
        return simulate(scenario, make_planner("chain", scenario, model, planner_rng(seed)), seed, steps=30)

    first, again, other = run(3), run(3), run(4)
    np.testing.assert_array_equal(first.target_est, again.target_est)
    np.testing.assert_array_equal(first.quads_true, again.quads_true)
    assert not np.array_equal(first.target_true, other.target_true)


def test_estimator_is_consistent_on_a_static_target():
    """Normalised estimation error squared of the joint state averages about its dimension."""
    scenario = Scenario().replace(trajectory=Figure8Trajectory(amplitude_x=0.0, amplitude_y=0.0))
    model = TeamModel.from_scenario(scenario)
    from occtrack.belief import initial_covariance, predict, update

    nees = []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        truth = np.zeros(model.layout.dim)
        truth[:9] = np.asarray(scenario.quadrotors.start_positions()).reshape(-1)
        cov = initial_covariance(model, scenario)
        mean = truth + rng.multivariate_normal(np.zeros(model.layout.dim), cov)
        for _ in range(40):
            truth[:9] += rng.normal(0, 0.01, 9)
            mean, cov = predict(model, mean, cov, np.zeros(9))
            for index in np.flatnonzero(true_visibility(model, truth)):
                meas = model.measurements[index]
                var = model.noise_variance(model.distance_sq(truth, meas))
                mean, cov = update(model, mean, cov, meas, 1.0, meas.H @ truth + rng.normal(0, np.sqrt(var), 3))
        error = mean - truth
        nees.append(error @ np.linalg.solve(cov, error))
    # A 40-run average of chi-square(13) lies in [10.3, 16.0] with 99 % probability; the
    # target's velocity noise makes the filter slightly conservative, never overconfident.
    assert 8.0 < np.mean(nees) < 16.0


def test_hidden_target_is_not_measured(scenario):
    model = TeamModel.from_scenario(scenario)
    x = np.zeros(model.layout.dim)
    x[0:3] = (0.0, 0.0, 2.5)  # q0 above the target
    x[3:6] = (0.0, 0.0, 1.2)  # q1 right below q0: hides the target from q0
    x[6:9] = (3.0, 3.0, 1.0)  # q2 far away
    seen = dict(zip((m.label for m in model.measurements), true_visibility(model, x), strict=True))
    assert not seen["q0->target"] and seen["q1->target"] and seen["q0->q1"]
    assert seen["global->q0"] and not seen["global->q1"]  # q0 hides q1 from the global camera
    x[3:6] = (0.0, 0.4, 1.2)  # moved aside, out of q0's shadow but inside its view
    seen = dict(zip((m.label for m in model.measurements), true_visibility(model, x), strict=True))
    assert seen["q0->target"] and seen["q0->q1"]


def test_module_entry_point_runs_help():
    result = subprocess.run(
        [sys.executable, "-m", "occtrack", "--help"], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert result.returncode == 0 and "simulate" in result.stdout
