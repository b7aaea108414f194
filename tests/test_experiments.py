"""Smoke tests of the planner experiment and benchmark commands (tiny settings; the figures they
produce at full size are in the closing notes, not asserted here)."""

import json
from pathlib import Path

import pytest

from occtrack.cli import main


def test_table1_writes_json_markdown_and_figures(tmp_path, capsys):
    out = tmp_path / "t1"
    code = main(
        [
            "experiment",
            "table1",
            "--runs",
            "1",
            "--steps",
            "4",
            "--samples",
            "8",
            "--methods",
            "ours,random",
            "--workers",
            "1",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    payload = json.loads((out / "table1.json").read_text())
    assert payload["samples"] == 8
    assert set(payload["cells"]) == {
        f"{t}/{m}" for t in ("figure8", "spiral", "random_walk", "random_walk_persistent") for m in ("ours", "random")
    }
    cell = payload["cells"]["spiral/ours"]
    assert len(cell["runs"]) == 1 and cell["runs"][0]["steps"] == 4
    markdown = (out / "table1.md").read_text()
    assert "0.0015 ± 0.00088" in markdown  # the paper's spiral value for ours, beside ours
    assert "mean squared error (m²)" in markdown and "mean tr(Σ_target) (m²)" in markdown
    assert all((out / f.split("/")[-1]).exists() for f in payload["figures"])
    assert "wrote" in capsys.readouterr().out


def test_fig7_compares_with_and_without_occlusions(tmp_path):
    out = tmp_path / "f7"
    assert (
        main(["experiment", "fig7", "--runs", "2", "--steps", "3", "--workers", "1", "--out", str(out), "--quiet"]) == 0
    )
    payload = json.loads((out / "fig7.json").read_text())
    assert {label.split("/")[1] for label in payload["cells"]} == {"ours", "no-occlusion"}
    paired = payload["paired_mean_error_m"]
    assert set(paired) == {f"{t}/ours − {t}/no-occlusion" for t in ("figure8", "spiral", "random_walk")}
    cells = payload["cells"]
    for t in ("figure8", "spiral", "random_walk"):
        ours, other = ([r["mean_error_m"] for r in cells[f"{t}/{m}"]["runs"]] for m in ("ours", "no-occlusion"))
        assert paired[f"{t}/ours − {t}/no-occlusion"]["mean"] == pytest.approx(sum(ours) / 2 - sum(other) / 2)
    assert "| figure8/ours − figure8/no-occlusion |" in (out / "fig7.md").read_text()


def test_set_overrides_every_scenario_of_the_paper_experiments(tmp_path, capsys):
    from occtrack.experiments.planner_paper import ExperimentOptions, _scenario

    paper = (("planner.guard_time", 0.0), ("planner.visibility_margin_time", 0.0), ("target.adapt_accel", False))
    scenario = _scenario("spiral", ExperimentOptions(overrides=paper, pruning="off"))
    assert (scenario.planner.guard_time, scenario.planner.visibility_margin_time) == (0.0, 0.0)
    assert scenario.target.adapt_accel is False and scenario.planner.pruning == "off"
    assert scenario.trajectory.kind == "spiral"
    out = tmp_path / "f7"
    argv = ["experiment", "fig7", "--runs", "1", "--steps", "2", "--workers", "1", "--out", str(out), "--quiet"]
    assert main([*argv, "--set", "planner.guard_time=0", "--set", "target.adapt_accel=false"]) == 0
    payload = json.loads((out / "fig7.json").read_text())
    assert payload["overrides"] == {"planner.guard_time": 0, "target.adapt_accel": False}
    assert "`planner.guard_time = 0`" in (out / "fig7.md").read_text()
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["experiment", "fig4", "--set", "planner.guard_time=-1", "--out", str(bad)]) == 2
    assert capsys.readouterr().err.strip().endswith("planner.guard_time: must be >= 0.0 s, got -1")
    assert not bad.exists()


def test_unknown_method_is_rejected(tmp_path, capsys):
    assert main(["experiment", "table1", "--methods", "ours,nope", "--out", str(tmp_path)]) == 2
    assert "--methods" in capsys.readouterr().err


def test_bench_planner_writes_the_documented_keys(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert main(["bench", "planner", "--quads", "1,2", "--steps", "3", "--json", str(path)]) == 0
    rows = json.loads(path.read_text())["results"]
    assert [r["quads"] for r in rows] == [1, 2]
    for row in rows:
        for key in (
            "quads",
            "step_ms_median",
            "step_ms_p90",
            "sqp_iterations_median",
            "ipopt_ms_median",
            "cost_gap_rel",
        ):
            assert key in row
        assert row["step_ms_p90"] >= row["step_ms_median"] > 0
    assert "IPOPT" in capsys.readouterr().out


def test_robustness_experiment_counts_losses_and_names_scenario_files(tmp_path):
    """A small grid, one shipped scenario and one scenario file: the JSON's cells and counts
    agree with the per-run metrics, and the table names the file by its stem."""
    import shutil

    from occtrack.experiments.robustness import RobustnessOptions, run_robustness

    scenario_file = tmp_path / "my_path.toml"
    shutil.copy(Path(__file__).resolve().parents[1] / "scenarios" / "zigzag.toml", scenario_file)
    options = RobustnessOptions(
        runs=2, seed=3, steps=12, workers=1, trajectories=("figure8", str(scenario_file)), methods=("hover", "chain"),
        overrides=(), quiet=True,
    )  # fmt: skip
    out = tmp_path / "out"
    run_robustness(out, options)
    payload = json.loads((out / "robustness.json").read_text())
    assert set(payload["cells"]) == {f"{t}/{m}" for t in options.trajectories for m in options.methods}
    for cell in payload["cells"].values():
        runs = cell["per_run"]
        assert [r["seed"] for r in runs] == [3, 4]
        assert cell["runs_with_loss"] == sum(1 for r in runs if r["losses"])
        assert cell["permanent_losses"] == sum(1 for r in runs if r["lost_at_end"])
    table = (out / "robustness.md").read_text()
    assert "| my_path | hover |" in table and "| figure8 | chain |" in table
