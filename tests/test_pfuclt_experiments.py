"""Smoke tests of the ``occtrack experiment pfuclt-*`` commands with tiny settings."""

import json

import pytest

from occtrack.cli import main


def _load(out, name):
    report = json.loads((out / f"{name}.json").read_text())
    for fig in report["figures"]:
        assert (out / fig).stat().st_size > 1000
    assert (out / f"{name}.md").read_text().count("| --- |") >= 1  # at least one Markdown table
    return report


def _cm(value):
    return f"{100 * value:.1f}"


def test_fig2_smoke(tmp_path, capsys):
    out = tmp_path / "fig2"
    assert (
        main(["experiment", "pfuclt-fig2", "--runs", "2", "--duration", "3", "--particles", "50", "--out", str(out)])
        == 0
    )
    captured = capsys.readouterr()
    assert "pfuclt-fig2" in captured.err  # tqdm bar
    r = _load(out, "fig2")
    assert r["figures"] == ["fig2.png"]
    assert r["settings"]["landmark_range"] == 2.0 and r["settings"]["target_range"] == float("inf")
    assert r["settings"]["occlusions"] is False and r["settings"]["runs"] == 2
    assert set(r["robot_error_median_m"]) == {"independent", "pfuclt"}
    assert set(r["robot_error_median_m"]["pfuclt"]) == {"1", "2", "3", "4"}
    assert set(r["target_error_median_m"]) == {
        "average",
        "weight-sum",
        "inverse-trace",
        "best",
        "best-inverse-trace",
        "pfuclt",
    }
    assert isinstance(r["pfuclt_beats_every_fusion"], bool) and len(r["runs"]) == 2
    md = (out / "fig2.md").read_text()
    assert md in captured.out  # printed as well as written
    med = r["robot_error_median_m"]["pfuclt"]
    assert "| pfuclt | " + " | ".join(_cm(med[k]) for k in ("1", "2", "3", "4")) + " |" in md
    assert f"| pfuclt | {_cm(r['target_error_median_m']['pfuclt'])} | {_cm(r['target_error_mean_m']['pfuclt'])} |" in md


def test_fig3_smoke(tmp_path):
    out = tmp_path / "fig3"
    assert (
        main(
            [
                "experiment",
                "pfuclt-fig3",
                "--robots",
                "2,3",
                "--datasets",
                "1",
                "--runs",
                "1",
                "--duration",
                "2",
                "--particles",
                "50",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    r = _load(out, "fig3")
    assert r["figures"] == ["fig3.png"]
    assert len(r["results"]) == 2 * 2 * 2  # subexperiments x N x methods
    assert {row["subexperiment"] for row in r["results"]} == {"A", "B"}
    assert all(row["iteration_ms_mean"] > 0 for row in r["results"])
    assert set(r["fits"]) == {"A/pfuclt", "A/naive", "B/pfuclt", "B/naive"}
    assert set(r["fits"]["A/pfuclt"]) == {"slope", "intercept", "r2"}
    md = (out / "fig3.md").read_text()
    a2 = [row["iteration_ms_mean"] for row in r["results"] if row["subexperiment"] == "A" and row["robots"] == 2]
    assert len(a2) == 2 and "Subexperiment A (occlusions off)" in md and "Subexperiment B (occlusions on)" in md


def test_fig4_smoke(tmp_path, capsys):
    out = tmp_path / "fig4"
    assert (
        main(
            [
                "experiment",
                "pfuclt-fig4",
                "--robots",
                "2,3",
                "--datasets",
                "1",
                "--runs",
                "1",
                "--duration",
                "3",
                "--particles",
                "50",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    r = _load(out, "fig4")
    assert r["figures"] == ["fig4.png"]
    assert r["settings"]["obs_range"] == 3.0 and r["settings"]["occlusions"] is True
    assert [e["robots"] for e in r["results"]] == [2, 3]
    for e in r["results"]:
        assert 0 <= e["target_visible_fraction"] <= 1
        for m in ("pfuclt", "naive"):
            assert set(e[m]) == {
                "robot_error_median_m",
                "robot_error_p75_m",
                "target_error_median_m",
                "target_error_p75_m",
                "iteration_ms_median",
            }
    printed = capsys.readouterr().out
    md = (out / "fig4.md").read_text()
    assert md in printed
    e = r["results"][0]["pfuclt"]
    assert f"| 2 | {100 * r['results'][0]['target_visible_fraction']:.0f} % | {_cm(e['robot_error_median_m'])} (" in md


def test_failures_smoke(tmp_path):
    out = tmp_path / "fail"
    assert (
        main(
            [
                "experiment",
                "pfuclt-failures",
                "--duration",
                "6",
                "--particles",
                "50",
                "--mmgo-stride",
                "3",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    r = _load(out, "failures")
    assert r["figures"] == ["fig6.png", "fig7.png", "fig8.png", "fig9.png"]
    assert list(r["scenarios"]) == ["permanent-comm", "temporary-comm", "permanent-vision", "temporary-vision"]
    tc = r["scenarios"]["temporary-comm"]["situations"]
    assert set(tc) == {"0", "1", "2", "3"}
    assert [d["robot"] for d in tc["3"]["drops"]] == [2, 3, 4]
    assert all(d["kind"] == "comm" and d["t1"] is not None for d in tc["3"]["drops"])
    pv = r["scenarios"]["permanent-vision"]["situations"]["2"]
    assert [d["kind"] for d in pv["drops"]] == ["vision", "vision"] and pv["drops"][0]["t1"] is None
    for method in ("pfuclt", "mmgo"):
        assert set(pv[method]["robot_error_median_m"]) == {"1", "2", "3", "4"}
        assert pv[method]["target_error_median_m"] is not None
    md = (out / "failures.md").read_text()
    e = pv["pfuclt"]
    row = "| 2 | pfuclt | " + " | ".join(_cm(e["robot_error_median_m"][k]) for k in ("1", "2", "3", "4"))
    assert "permanent-vision (fig8)" in md and row in md


def test_experiment_errors(tmp_path, capsys):
    assert main(["experiment", "pfuclt-fig2", "--runs", "0", "--out", str(tmp_path)]) == 2
    assert "--runs" in capsys.readouterr().err


def test_experiments_default_to_folders_apart_from_the_planners_and_keep_earlier_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["experiment", "pfuclt-fig4", "--robots", "2", "--datasets", "1", "--runs", "1", "--duration", "2"]
    argv += ["--particles", "30", "--quiet"]
    assert main(argv) == 0
    out = tmp_path / "runs" / "pfuclt-fig4"
    assert sorted(p.name for p in out.iterdir()) == ["fig4.json", "fig4.md", "fig4.png"]
    assert not (tmp_path / "runs" / "fig4").exists()  # the planner's fig4 folder
    first = (out / "fig4.json").read_text()
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(argv))
    assert exc.value.code == 2 and "--overwrite" in capsys.readouterr().err
    assert (out / "fig4.json").read_text() == first
    assert main([*argv, "--no-progress", "--overwrite", "--seed", "1"]) == 0  # the old spelling still works
    assert json.loads((out / "fig4.json").read_text())["settings"]["seed"] == 1


def test_robustness_smoke(tmp_path):
    out = tmp_path / "robustness"
    args = ["experiment", "pfuclt-robustness", "--datasets", "1", "--duration", "6", "--particles", "50"]
    args += ["--methods", "pfuclt,independent", "--sweeps", "outliers,biased", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    r = _load(out, "robustness")
    assert r["figures"] == ["robustness_outliers.png", "robustness_biased.png"]
    rows = r["sweeps"]["outliers"]["results"]
    assert [row["value"] for row in rows] == [0.0, 0.05, 0.2]
    assert set(rows[0]["methods"]) == {"pfuclt", "independent"}
    assert rows[0]["methods"]["independent"]["fusion"] in rows[0]["methods"]["independent"]["target_error_by_fusion"]
    biased = r["sweeps"]["biased"]["results"][1]["methods"]["pfuclt"]
    assert biased["robot_error_biased_median_m"] > 0 and biased["robot_error_median_m"] > 0
    assert "**outliers**" in (out / "robustness.md").read_text()
